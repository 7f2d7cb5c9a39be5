"""Progress display and signal handling of a time-domain run (:mod:`timesim.timedomain.run`)."""
from __future__ import annotations

import signal
import sys
import threading
import time
from contextlib import contextmanager

PROGRESS_LINE_S = 30.0      # without a terminal: one progress line every this many wall s


def announce(mode, label: str, line: str) -> None:
    """Print ``label: line`` on stderr once, for a progress ``mode`` of True (see
    :class:`Progress`): the first line of a run, before its slow work."""
    if mode is True:
        print(f"{label}: {line}", file=sys.stderr, flush=True)


class Progress:
    """tqdm bar on a terminal, else a line every PROGRESS_LINE_S wall seconds on stderr.

    ``mode``: True, False (silent) or a callable ``f(model_time_s, end_time_s, wall_s)``
    called on every update; ``k0``, ``n_end``: first and last global step.
    """

    def __init__(self, mode, k0: int, n_end: int, dt: float, label: str):
        self.cb = mode if callable(mode) else None
        self.on = bool(mode)
        self.dt, self.n_end, self.k0 = dt, n_end, k0
        self.t0 = time.perf_counter()
        self.last_line = self.t0
        self.last_k = None
        self.bar = None
        self.label = label
        if self.on and self.cb is None and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=round(n_end * dt, 9), initial=round(k0 * dt, 9),
                            file=sys.stderr, desc=label, unit="model-s",
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.4g}/{total:.4g} "
                                       "model-s [wall {elapsed}<{remaining}{postfix}]")

    def update(self, k: int) -> None:
        """Show progress at global step ``k``."""
        if not self.on:
            return
        now = time.perf_counter()
        wall = now - self.t0
        rate = (k - self.k0) * self.dt / wall if wall > 0 else 0.0
        if self.cb is not None:
            self.cb(k * self.dt, self.n_end * self.dt, wall)
        elif self.bar is not None:
            if now - self.last_line < 0.2 and k < self.n_end:   # <= 5 redraws per second
                return
            self.last_line = now
            self.bar.n = round(k * self.dt, 9)
            self.bar.set_postfix_str(f"{rate:.3g} model-s/wall-s", refresh=False)
            self.bar.refresh()
        elif (now - self.last_line >= PROGRESS_LINE_S or k >= self.n_end) and \
                k != self.last_k:                          # the final line once
            self.last_line, self.last_k = now, k
            eta = (self.n_end - k) * self.dt / rate if rate > 0 else float("nan")
            print(f"{self.label}: t = {k * self.dt:.6g} / {self.n_end * self.dt:.6g} model-s, "
                  f"wall {wall:.0f} s, ETA {eta:.0f} s, {rate:.3g} model-s/wall-s",
                  file=sys.stderr, flush=True)

    def close(self) -> None:
        """Close the bar, if any."""
        if self.bar is not None:
            self.bar.close()


class CountProgress:
    """Progress of counted work (points, steps): a tqdm bar on a terminal, else a line
    every PROGRESS_LINE_S wall seconds on stderr and a final line once at ``close``."""

    def __init__(self, label: str, unit: str, total: int | None = None, initial: int = 0):
        self.label, self.unit, self.total, self.done = label, unit, total, initial
        self.t0 = self.last_line = time.perf_counter()
        self.bar = None
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=label, unit=unit,
                            file=sys.stderr, leave=False)

    def set(self, done: int, total: int | None = None) -> None:
        """``done`` of ``total`` (if given) units finished."""
        self.done = done
        self.total = self.total if total is None else total
        now = time.perf_counter()
        if self.bar is not None:
            self.bar.total = self.total
            self.bar.n = done
            self.bar.refresh()
        elif now - self.last_line >= PROGRESS_LINE_S:
            self.last_line = now
            self._line(now)

    def add(self, n: int) -> None:
        """``n`` more units finished."""
        self.set(self.done + n)

    def close(self) -> None:
        """Close the bar; without a terminal, print the final line."""
        if self.bar is not None:
            self.bar.close()
        else:
            self._line(time.perf_counter())

    def _line(self, now: float) -> None:
        of = f" / {self.total}" if self.total is not None else ""
        print(f"{self.label}: {self.done}{of} {self.unit}, wall {now - self.t0:.0f} s",
              file=sys.stderr, flush=True)


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM (``signum``) raised as an exception. A subclass, because CPython
    re-kills itself with SIGINT at exit when a bare KeyboardInterrupt has passed through
    certain C frames, even if it was caught later."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def raise_interrupted(signum, frame):
    """Signal handler raising :class:`Interrupted`."""
    raise Interrupted(signum)


@contextmanager
def signals_deferred():
    """SIGINT/SIGTERM held until the block ends, then raised as :class:`Interrupted`
    (main thread only; an ignored signal stays ignored): a file commit is not cut short,
    so the status it writes is the one the file keeps."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got = []
    old = {}
    for s in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(s) is not signal.SIG_IGN:
            old[s] = signal.signal(s, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if got:
        raise Interrupted(got[0])


@contextmanager
def stop_on_signals(flag: list):
    """SIGINT/SIGTERM set flag[0] = signum instead of raising (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}

    def handler(signum, frame):
        if flag[0]:                     # second signal: give up waiting for the chunk
            raise Interrupted(signum)
        flag[0] = signum

    for s in (signal.SIGINT, signal.SIGTERM):
        old[s] = signal.signal(s, handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
