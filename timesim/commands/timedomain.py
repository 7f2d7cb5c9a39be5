"""``run``, ``resume``, ``info``: time-domain runs and their run files, and the
in-memory run that sweeps call per point."""
from __future__ import annotations

import signal

from timesim.commands.outcome import Outcome
from timesim.timedomain.run import RunResult, info, resume, run

EXIT_UNSTABLE = 1


def exit_code(status: str, signum: int = 0) -> int:
    """0 completed; 128 + the signal number interrupted; 1 otherwise (unstable)."""
    if status == "completed":
        return 0
    if status == "interrupted":
        return 128 + (signum or signal.SIGINT)
    return EXIT_UNSTABLE


def _last_signal(res: RunResult) -> int:
    if res.status != "interrupted":
        return 0
    return signal.SIGTERM if "SIGTERM" in res.message else signal.SIGINT


def run_summary(res: RunResult, command: str) -> dict:
    """The JSON summary of a finished (or stopped) run."""
    return {"command": command, "status": res.status, "message": res.message,
            "path": str(res.path) if res.path else None,
            "model_time_s": res.model_time_s, "x_m": res.x,
            "rms_height_m": res.rms_height, "rms_height_stderr_m": res.rms_height_stderr,
            "n_batches": res.n_batches, "C": res.C.mean(axis=1),
            "wall_s": res.wall_s, "io_fraction": res.io_fraction,
            "n_at_clamp": res.n_at_clamp}


def start_run(cfg, out, *, progress: bool = True, overwrite: bool = False) -> Outcome:
    """A checkpointed run of ``cfg`` into the run file ``out``."""
    res = run(cfg, out, progress=progress, overwrite=overwrite)
    return Outcome(run_summary(res, "run"), exit_code(res.status, _last_signal(res)), "run")


def resume_run(path, until: float | None = None, *, progress: bool = True) -> Outcome:
    """Continue the run file ``path`` from its last checkpoint (to ``until`` model s)."""
    res = resume(path, until=until, progress=progress)
    return Outcome(run_summary(res, "resume"), exit_code(res.status, _last_signal(res)),
                   "run")


def run_info(path) -> Outcome:
    """Status and statistics of the run file ``path``."""
    return Outcome(info(path) | {"command": "info"}, 0, "run")


def compute_run(cfg) -> Outcome:
    """A time-domain run kept in memory (no run file, no progress): the summary of
    ``run`` and the run's statistics as datasets."""
    res = run(cfg, None, progress=False)
    sets = {
        "x": (res.x, "m", "BM positions x_1..x_{N-1}"),
        "mean_square": (res.mean_square, "m^2", "ensemble mean of <h^2> after burn-in"),
        "mean_square_stderr": (res.mean_square_stderr, "m^2",
                               "batch-means standard error of mean_square"),
        "rms_height": (res.rms_height, "m", "sqrt(mean_square)"),
        "C": (res.C, "1", "final C(x) per member, (N-1, M)"),
    }
    return Outcome(run_summary(res, "run"), exit_code(res.status), "run", sets,
                   {"status": res.status, "model_time_s": res.model_time_s})
