"""Parameter sweeps on dask.distributed: one command per grid point, one HDF5 file.

``timesim sweep COMMAND CONFIG --grid KEY=SPEC [--grid ...] --out F.h5`` runs the
command (``modes``, ``spectrum``, ``tune``, ``tone``, ``run``: the ``compute_*``
functions of :mod:`timesim.commands`) at every point of the Cartesian product of the
axes. SPEC is ``a:b:n[:log|lin]`` (n values from a to b, linear by default) or a
comma list ``v1,v2,...`` (each value parsed as TOML). Every point's config is
built (and so validated) before anything is submitted.

Where it runs (:func:`sweep`): a LocalCluster on this machine by default
(``workers`` processes, one thread each, BLAS/OpenMP/numba threads set to 1 in
the workers), any running scheduler with ``scheduler="tcp://host:port"``, or the
calling process itself with ``workers=0`` (no Dask). A worker that dies loses
only the point it was computing: the scheduler reruns it elsewhere (up to
``distributed.scheduler.allowed-failures`` times).

File layout and crash safety: :mod:`timesim.files.sweepfile`.
"""
from __future__ import annotations

import logging
import math
import os
import socket
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from timesim.commands.outcome import CommandError
from timesim.commands.registry import OPTIONS, command_function
from timesim.config.loader import load_config, parse_value, toml_value
from timesim.files.jsonable import jsonable
from timesim.files.sweepfile import SweepFile, read_sweep

SPEC_FORMS = "a:b:n[:log|lin] (n >= 2 values from a to b) or a comma list v1,v2,..."
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}


# --------------------------------------------------------------------------- grid

@dataclass(frozen=True)
class Axis:
    """One grid axis: a config key (``section.key``) and its values (TOML scalars)."""

    key: str
    values: tuple
    spec: str


def _number(text: str, what: str, spec: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"--grid {spec}: {what} {text!r} is not a number; "
                         f"allowed: {SPEC_FORMS}") from None
    if not math.isfinite(v):
        raise ValueError(f"--grid {spec}: {what} {text!r} must be finite")
    return v


def parse_axis(text: str) -> Axis:
    """``KEY=a:b:n[:log|lin]`` or ``KEY=v1,v2,...`` -> :class:`Axis`."""
    if "=" not in text:
        raise ValueError(f"--grid {text!r}: expected KEY=SPEC with SPEC {SPEC_FORMS}")
    key, spec = (s.strip() for s in text.split("=", 1))
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise ValueError(f"--grid {text!r}: key {key!r} must be section.key "
                         "(e.g. kernel.alpha1)")
    if not spec:
        raise ValueError(f"--grid {text!r}: no values; allowed: {SPEC_FORMS}")
    if ":" in spec:
        fields = spec.split(":")
        if len(fields) not in (3, 4):
            raise ValueError(f"--grid {text!r}: {spec!r} is not of the form {SPEC_FORMS}")
        a = _number(fields[0], "start", text)
        b = _number(fields[1], "stop", text)
        try:
            n = int(fields[2])
        except ValueError:
            n = None
        if n is None or n < 2:
            raise ValueError(f"--grid {text!r}: the count {fields[2]!r} must be an integer "
                             ">= 2 (use a comma list for one value)")
        scale = fields[3] if len(fields) == 4 else "lin"
        if scale not in ("log", "lin"):
            raise ValueError(f"--grid {text!r}: scale {scale!r}: allowed 'log' or 'lin'")
        if a == b:
            raise ValueError(f"--grid {text!r}: start and stop are equal")
        if scale == "log":
            if a <= 0 or b <= 0:
                raise ValueError(f"--grid {text!r}: a log axis needs start and stop > 0")
            values = np.geomspace(a, b, n)
        else:
            values = np.linspace(a, b, n)
            if all(f.strip().lstrip("+-").isdigit() for f in fields[:2]) \
                    and (b - a) % (n - 1) == 0:      # integer endpoints and step: ints
                values = np.round(values).astype(int)
        values = tuple(v.item() for v in values)
    else:
        items = [s.strip() for s in spec.split(",")]
        if not all(items):
            raise ValueError(f"--grid {text!r}: empty value in the list; allowed: "
                             f"{SPEC_FORMS}")
        values = tuple(parse_value(s) for s in items)
        for v, s in zip(values, items):
            if isinstance(v, (list, dict)):
                raise ValueError(f"--grid {text!r}: value {s!r} is not a scalar")
    if len(set(map(repr, values))) < len(values):
        raise ValueError(f"--grid {text!r}: repeats a value")
    return Axis(key, values, text)


@dataclass(frozen=True)
class Point:
    """One grid point: flat index (C order), multi-index, values, effective config."""

    flat: int
    index: tuple
    values: tuple
    config_text: str


def build_points(config, axes, sets=()) -> tuple:
    """(base Config, [Point]): the config file (or text via ``load_config``'s ``text=``
    when ``config`` is a Config) with ``sets`` then each point's axis values applied;
    every point's config is validated here (the error names the axis and value)."""
    from timesim.config.specs import Config

    keys = [a.key for a in axes]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise ValueError(f"--grid {dup[0]}: the same key on two axes")
    if isinstance(config, Config):
        base = load_config(text=config.text, overrides=sets)
    else:
        base = load_config(config, overrides=sets)
    points = []
    shape = tuple(len(a.values) for a in axes)
    for flat, index in enumerate(np.ndindex(*shape)):
        values = tuple(a.values[i] for a, i in zip(axes, index))
        sets_here = [f"{a.key}={toml_value(v)}" for a, v in zip(axes, values)]
        try:
            cfg = load_config(text=base.text, overrides=sets_here)
        except ValueError as e:
            where = ", ".join(sets_here)
            raise ValueError(f"--grid point {where}: {e}") from None
        points.append(Point(flat, tuple(int(i) for i in index), values, cfg.text))
    return base, points


# --------------------------------------------------------------------------- per point

@dataclass(frozen=True, eq=False)
class PointResult:
    """What one point returns: the JSON ``summary``, the exit ``status``, the datasets
    (name -> (data, units, description)), an ``error`` message (status != 0 without
    data), and where and how long it ran."""

    summary: dict
    status: int
    datasets: dict = field(default_factory=dict)
    error: str = ""
    wall_s: float = 0.0
    host: str = ""
    pid: int = 0


def command_point(command: str, options: dict, config_text: str) -> PointResult:
    """Run ``command`` (a key of :data:`timesim.commands.registry.OPTIONS`) on one config. The
    failures the CLI reports as exit statuses (CommandError, ValueError, OSError: 2;
    RuntimeError: 1) become the point's result; anything else propagates."""
    func = command_function(command)
    t0 = time.perf_counter()
    where = dict(host=socket.gethostname(), pid=os.getpid())
    try:
        o = func(load_config(text=config_text), **options)
    except (CommandError, ValueError, OSError, RuntimeError) as e:
        status = e.status if isinstance(e, CommandError) else (
            1 if isinstance(e, RuntimeError) else 2)
        return PointResult({"command": command, "error": str(e)}, status, error=str(e),
                           wall_s=time.perf_counter() - t0, **where)
    return PointResult(jsonable(o.summary), o.status, o.datasets,
                       wall_s=time.perf_counter() - t0, **where)


def check_options(command: str, options: dict) -> dict:
    """The command's options with defaults filled in; unknown ones refused by name."""
    if command not in OPTIONS:
        raise ValueError(f"sweep: command {command!r}; allowed: {', '.join(OPTIONS)}")
    allowed = OPTIONS[command]
    for k in options:
        if k not in allowed:
            raise ValueError(f"sweep {command}: --{k} is not an option of {command} "
                             f"(its options: {', '.join('--' + a for a in allowed) or 'none'})")
    out = allowed | options
    missing = [k for k, v in out.items() if v is None]
    if missing:
        raise ValueError(f"sweep {command}: --{missing[0]} is required")
    for k, lo, hi in (("tol", 0.0, 1.0), ("freq", 0.0, math.inf)):
        if k in options and not lo < options[k] < hi:
            raise ValueError(f"sweep {command}: --{k} {options[k]}: must be in ({lo}, {hi})")
    return out


# --------------------------------------------------------------------------- engine

def local_cluster(workers: int):
    """A LocalCluster of ``workers`` processes with one thread each (and one BLAS,
    OpenMP and numba thread), without a dashboard."""
    from dask.distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        dashboard_address=None, silence_logs=logging.ERROR,
                        env=dict(WORKER_ENV))


def map_points(func: Callable, points, on_batch: Callable, *, kwargs=None,
               scheduler=None, workers: int = 2, client=None, progress=None) -> list:
    """Call ``func(point, **kwargs)`` (a module-level function, so that workers can
    import it) for every :class:`Point` and ``on_batch([(point, result), ...])`` in the
    calling process as results arrive. ``client``: a dask Client to use; else
    ``scheduler`` (address) or a LocalCluster of ``workers``; ``workers = 0``: in this
    process, in order. Returns [(point, message)] of the points whose call raised (or
    whose workers kept dying); ``progress(n)`` is called with each batch size."""
    kwargs = dict(kwargs or {})
    failed = []
    if not points:
        return failed
    if client is None and scheduler is None and workers == 0:
        for p in points:
            try:
                r = func(p, **kwargs)
            except Exception as e:  # a bug at one point must not lose the others
                failed.append((p, f"{type(e).__name__}: {e}"))
                continue
            on_batch([(p, r)])
            if progress:
                progress(1)
        return failed

    from dask.distributed import Client, as_completed

    own_cluster = own_client = None
    if client is None:
        if scheduler is None:
            own_cluster = local_cluster(workers)
            own_client = client = Client(own_cluster)
        else:
            own_client = client = connect(scheduler)
    try:
        run = uuid.uuid4().hex[:8]
        keys = [f"sweep-{run}-{i}" for i in range(len(points))]
        futures = client.map(func, points, key=keys, pure=False, **kwargs)
        of = {f.key: p for f, p in zip(futures, points)}
        for batch in as_completed(futures).batches():
            ok = []
            for fut in batch:
                p = of[fut.key]
                if fut.status == "finished":
                    ok.append((p, fut.result()))
                elif fut.status == "error":
                    e = fut.exception()
                    failed.append((p, f"{type(e).__name__}: {e}"))
                else:
                    failed.append((p, f"task {fut.status}"))
                fut.release()
            if ok:
                on_batch(ok)
            if progress:
                progress(len(batch))
    finally:
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()
    return failed


# --------------------------------------------------------------------------- sweep

@dataclass(frozen=True, eq=False)
class SweepReport:
    """Outcome of :func:`sweep`: the grid, what was computed, skipped and failed, and
    every stored point's summary (``points``: multi-index -> dict)."""

    command: str
    out: Path
    axes: list
    shape: tuple
    n_computed: int
    n_skipped: int
    failed: list                # [(multi-index, message)]
    points: dict
    wall_s: float


def command_task(point: Point, *, command: str, options: dict) -> PointResult:
    """:func:`command_point` on a :class:`Point` (what :func:`sweep` maps)."""
    return command_point(command, options, point.config_text)


def sweep(command: str, config, axes, out, *, options=None, sets=(), scheduler=None,
          workers: int = 2, client=None, progress: bool = True) -> SweepReport:
    """Run ``command`` over the grid ``axes`` ([Axis] or SPEC strings) into ``out``,
    skipping points already stored there (see the module doc)."""
    t0 = time.perf_counter()
    axes = [a if isinstance(a, Axis) else parse_axis(a) for a in axes]
    if not axes:
        raise ValueError("sweep: at least one --grid axis is needed")
    options = check_options(command, dict(options or {}))
    if workers < 0:
        raise ValueError(f"--workers {workers}: must be >= 0 (0: in this process)")
    base, points = build_points(config, axes, sets)
    own_client = None
    if client is None and scheduler is not None:   # connect before the file exists
        client = own_client = connect(scheduler)
    try:
        return _sweep(command, out, options, base, points, axes, workers, client,
                      progress, t0)
    finally:
        if own_client is not None:
            own_client.close()


def connect(scheduler: str):
    """A dask Client of the scheduler at ``scheduler`` (address), or a ValueError naming it."""
    from dask.distributed import Client

    try:
        return Client(scheduler)
    except (OSError, TimeoutError, ValueError) as e:
        raise ValueError(f"--scheduler {scheduler!r}: cannot connect ({e})") from None


def _sweep(command, out, options, base, points, axes, workers, client, progress, t0):
    store = SweepFile.open(out, command=command, options=options, base=base, axes=axes,
                           n_points=len(points))
    todo = [p for p in points if not store.done[p.index]]
    run_id = uuid.uuid4().hex[:12]
    bar = None
    if progress:
        from timesim.timedomain.progress import CountProgress
        bar = CountProgress(f"sweep {command}", "points", len(points), len(points) - len(todo))
    try:
        failed = map_points(command_task, todo, lambda batch: store.commit(batch, run_id),
                            kwargs={"command": command, "options": options},
                            workers=workers, client=client,
                            progress=bar.add if bar else None)
    finally:
        if bar is not None:
            bar.close()
    data = read_sweep(store.path)
    return SweepReport(command, store.path, axes, store.shape, len(todo) - len(failed),
                       len(points) - len(todo), [(p.index, m) for p, m in failed],
                       data["points"], time.perf_counter() - t0)


def sweep_summary(command: str, config, axes, out, **kw) -> dict:
    """:func:`sweep` (keyword arguments passed on) and its JSON summary: the grid, the
    counts, the failures and per point its values, status and the command's summary."""
    rep = sweep(command, config, axes, out, **kw)
    keys = [a.key for a in rep.axes]
    rows = []
    for idx in sorted(rep.points):
        pt = rep.points[idx]
        rows.append({"index": list(idx),
                     "values": {k: a.values[i] for k, a, i in zip(keys, rep.axes, idx)},
                     "status": int(pt["attrs"]["status"]), "error": pt["attrs"]["error"],
                     "summary": pt["summary"]})
    return {"command": "sweep", "sweep_command": rep.command, "out": str(rep.out),
            "axes": {a.key: list(a.values) for a in rep.axes}, "shape": list(rep.shape),
            "n_points": int(np.prod(rep.shape)), "n_computed": rep.n_computed,
            "n_skipped": rep.n_skipped, "n_failed": len(rep.failed),
            "failed": [{"index": list(i), "message": m} for i, m in rep.failed],
            "wall_s": rep.wall_s, "points": rows}
