"""Time-domain runs: chunks of steps, statistics, checkpoints, resume, info.

    result = run(config, "out.h5")          # or out=None: everything in memory
    result = resume("out.h5", until=20.0)   # continue from the last checkpoint
    summary = info("out.h5")                # dict: status, model_time_s, x_m, ...

A run steps the model of ``config`` (:func:`timesim.model.design`) with the
implicit-midpoint stepper (:mod:`timesim.stepper`) at ``[simulation] dt`` for
``duration`` model seconds, M = ``ensemble`` members (spread over ``threads``
numba threads, :func:`timesim._runplan.stepper_threads`), driven by the
``[input]`` (:mod:`timesim.inputs`), optionally adapting C(x) online
(:mod:`timesim.adaptation`), and writes a run file (:mod:`timesim.runfile`).

Loop (:mod:`timesim._runloop`). The steps are cut into chunks of at most
``CHUNK_STEPS`` (:mod:`timesim._runplan`) steps that
also end at every checkpoint, batch boundary, the end of the burn-in, the
freeze time of the adaptation and (with adaptation) every record time; all
these are multiples of the step counted from t = 0 (``round(T / dt)``), so a
run cut anywhere and resumed has exactly the same chunk ends after its first
chunk and, since the kernel, the noise streams, the shaping filter and the
adaptation are all chunk-size invariant, ends bit-identical to an
uninterrupted run. Per chunk: draw the input (:meth:`InputPlan.increments`),
one :func:`timesim.stepper.run_segment` call, a blow-up check (O(N M)), the
bookkeeping below; writes are buffered and committed at checkpoints.

Statistics (:mod:`timesim._runstats`). Steps before ``burn_in`` are discarded. From then on the steps
are grouped into batches of ``[output] batch`` model seconds (default:
(duration - burn_in) / 32); each member's batch mean of h_n^2 is a sample
b_{j,m} (stored as the series ``batch_mean_square``). The reported
``mean_square`` is the ensemble mean of each member's mean over all
statistics steps (the last, partial batch included); its standard error is
std(b) / sqrt(n_b M) over all full batches j and members m. That error is
right when batches are longer than the correlation time of h^2; :func:`info`
reports the largest lag-1 autocorrelation of the batch means as a check (the
passive cochlea's slowest extended mode decays at only ~0.1 1/s: from rest,
discard a burn-in of several 10 s, or start from ``start = "stationary"``).

Blow-up. After each chunk: any non-finite value, or any |h_n| above the
threshold (``max_height``, or by default ``blowup_factor`` = 1e4 times the
passive response scale of the input: the largest passive RMS height for noise,
peak pressure x max |H_passive| for deterministic input), stops the run. The
chunk is replayed step by step to find the first offending step; the message
names its time, position and member and the probable cause (eigenvalues of
the model with the C(x) of that moment: an unstable extended or localized
mode; or, with a stable model, the threshold); the data up to the start of
that chunk are kept, with status "unstable".

Signals (:mod:`timesim._runprogress`). SIGINT (Ctrl-C) and SIGTERM end the current chunk, commit a
checkpoint and close the file with status "interrupted" (resumable).
"""
from __future__ import annotations

import signal
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import runfile
from ._runloop import _Loop
from ._runplan import _Run
from ._runstats import batch_lag1, batch_statistics
from .params import Config


# --------------------------------------------------------------------------- results

@dataclass(eq=False)
class RunResult:
    """What :func:`run` and :func:`resume` return (SI units; per-point arrays (N-1,))."""

    path: Path | None
    status: str                 # "completed" | "interrupted" | "unstable" | "failed"
    message: str
    model_time_s: float
    x: np.ndarray               # m
    mean_square: np.ndarray     # m^2, ensemble mean of <h^2> after burn-in
    mean_square_stderr: np.ndarray  # m^2, batch-means standard error
    C: np.ndarray               # (N-1, M) final C
    state: object               # timesim.stepper.State at the end
    n_batches: int
    wall_s: float               # wall seconds of this call's loop
    io_fraction: float          # share of that wall time spent writing
    series: dict = field(default_factory=dict)  # out=None: recorded series in memory
    n_at_clamp: int = 0         # (point, member) pairs whose final C sits at an adaptation bound

    @property
    def rms_height(self) -> np.ndarray:
        return np.sqrt(self.mean_square)

    @property
    def rms_height_stderr(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.mean_square_stderr / (2 * np.sqrt(self.mean_square))


# --------------------------------------------------------------------------- API

def _result(loop: _Loop, status, message, wall) -> RunResult:
    mean, err, _ = loop.statistics()
    series = {}
    if isinstance(loop.w, runfile.MemoryWriter):
        for name, (shape, dtype, _, _) in loop.r.series_layout().items():
            series[name] = loop.w.data(name, shape, dtype)
    st = loop.state
    n_clamp = 0
    if loop.r.adapt is not None:
        from .adaptation import at_clamp

        n_clamp = int(at_clamp(st.C, loop.r.adapt.lo, loop.r.adapt.hi).sum())
    return RunResult(getattr(loop.w, "path", None), status, message, st.step * loop.r.dt,
                     loop.r.model.x, mean, err, st.C, st, loop.n_b, wall,
                     loop.io_s / wall if wall > 0 else 0.0, series, n_clamp)


def run(config: Config, out=None, *, progress=True, overwrite: bool = False,
        waveform=None) -> RunResult:
    """Run ``config`` from t = 0 to ``[simulation] duration``; write the run file ``out``
    (None: keep everything in memory, no checkpoints on disk).

    ``progress``: True (tqdm bar on a terminal, else a line every 30 s on stderr),
    False, or a callable ``f(model_time_s, end_time_s, wall_s)``. ``waveform``:
    a :class:`timesim.inputs.Waveform` for ``[input] type = "wav"`` instead of its path.
    """
    r = _Run(config, waveform=waveform)
    if out is None:
        writer = runfile.MemoryWriter(r.series_layout())
        loop = _Loop(r, writer)
        loop.fresh()
        for name, rows in loop.initial_rows().items():
            writer.append(name, rows)
    else:
        writer = None
        loop = _Loop(r, None)
        loop.fresh()
        writer = runfile.RunWriter.create(
            out, config_text=config.text, attrs=r.attrs(), static=r.static_data(),
            series=r.series_layout(), slot=r.slot_layout(), first=loop.values(0.0),
            initial=loop.initial_rows(), overwrite=overwrite,
            compression=config.output.compression, bulky=("trace_h",))
        loop.w = writer
    try:
        status, message, wall, _ = loop.loop(progress, "timesim run")
    finally:
        writer.close()
    return _result(loop, status, message, wall)


def resume(path, until: float | None = None, *, progress=True) -> RunResult:
    """Continue the run file ``path`` from its last checkpoint to ``until`` (model s;
    default: the end it had). A completed run can be extended with a later ``until``."""
    from .config import load_config

    data = runfile.read_run(path)
    changed = [f"{k} {data['attrs'].get(k)} -> {v}" for k, v in runfile.versions().items()
               if str(data["attrs"].get(k)) != str(v)]
    if changed:
        import warnings
        warnings.warn(f"{path}: written with other versions ({', '.join(changed)}); the "
                      "continuation is valid but not guaranteed bit-identical to an "
                      "uninterrupted run", stacklevel=2)
    cfg = load_config(text=data["config"])
    stored = {k: v for k, v in data["static"].items()}
    r = _Run(cfg, stored=stored, attrs=data["attrs"])
    ck = data["checkpoint"]
    if not ck:
        raise ValueError(f"{path}: holds no checkpoint to resume from")
    writer = runfile.RunWriter.reopen(path)
    loop = _Loop(r, writer)
    try:
        loop.restore(ck)
        if until is not None:
            n = int(round(until / r.dt))
            if n < loop.state.step:
                raise ValueError(f"--until {until:g} s: the run is already at "
                                 f"t = {loop.state.step * r.dt:.6g} s")
            loop.n_end = n
        if ck["status"] == "unstable" and until is None:
            raise ValueError(f"{path}: the run stopped as unstable ({ck['message']}); "
                             "resuming would blow up again")
        status, message, wall, _ = loop.loop(progress, "timesim resume")
    finally:
        writer.close()
    return _result(loop, status, message, wall)


def info(path) -> dict:
    """Summary of a run file (works while it runs and after a crash). SI units; per-point
    arrays over x_1 .. x_{N-1}; C is the ensemble mean of the final C (``C_members``: all)."""
    data = runfile.read_run(path)
    ck, a, st, se = data["checkpoint"], data["attrs"], data["static"], data["series"]
    status = ck.get("status", "running")
    alive = None
    if status == "running" and ck:
        import socket
        if ck.get("host") == socket.gethostname():
            alive = runfile.pid_alive(int(ck["pid"]))
            if not alive:
                status = "crashed"
    dt = float(a["dt_s"])
    mean, err, member = batch_statistics(ck["bsum"], ck["bsq"], int(ck["n_batches"]),
                                         ck["total_h2"], int(ck["n_total"]), ck["h2_sum"],
                                         int(ck["n_sum"]))
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(mean)
        rms_err = err / (2 * rms)
    B = se["batch_mean_square"]
    lag1 = float(np.nanmax(batch_lag1(B))) if B.shape[0] >= 4 else None
    C = np.asarray(ck["C"])
    wall = float(ck["wall_s"])
    out = {
        "status": status,
        "message": ck.get("message", ""),
        "model_time_s": int(ck["step"]) * dt,
        "end_time_s": int(ck["end_step"]) * dt,
        "step": int(ck["step"]),
        "dt_s": dt,
        "N": int(a["N"]),
        "n_members": int(a["n_members"]),
        "seed": int(a["seed"]),
        "input_type": a["input_type"],
        "noise_color": a["noise_color"],
        "adaptation": bool(a["adaptation"]),
        "x_m": st["x"],
        "mean_square_m2": mean,
        "mean_square_stderr_m2": err,
        "rms_height_m": rms,
        "rms_height_stderr_m": rms_err,
        "n_batches": int(ck["n_batches"]),
        "batch_s": int(a["batch_steps"]) * dt,
        "burn_in_s": int(a["burn_in_steps"]) * dt,
        "batch_lag1_autocorr_max": lag1,
        "C": C.mean(axis=1),
        "C_members": C,
        "wall_time_s": wall,
        "model_s_per_wall_s": (int(ck["step"]) * dt / wall) if wall > 0 else None,
        "threshold_m": float(a["threshold_m"]),
        "writer_alive": alive,
        "checkpoint_utc": ck.get("written_utc", ""),
        "timesim_version": a.get("timesim_version", ""),
        "rows": {k: int(v.shape[0]) for k, v in se.items()},
    }
    if "passive_rms" in st:
        out["passive_rms_m"] = st["passive_rms"]
    if "h0" in st:
        out["h0_m"] = st["h0"]
        with np.errstate(invalid="ignore", divide="ignore"):
            out["C_over_C100"] = out["C"] / st["C_100"]
    if "C_lo" in st:
        from .adaptation import at_clamp

        hit = at_clamp(C, st["C_lo"], st["C_hi"])
        out["n_at_clamp"] = int(hit.sum())           # (point, member) pairs at a bound
        out["x_at_clamp_m"] = st["x"][hit.any(axis=1)]
    if "h0" in st and "adapt_t" in se:
        out.update(_averaging(data, out["burn_in_s"]))
    return out


def _averaging(data, burn_in: float) -> dict:
    """The averaging number (:func:`timesim.adaptation.averaging_number`) of an adaptive
    run at its time-averaged C: the mean of the C records after ``burn_in`` (model s)
    over time and members, or the current C while there are none."""
    from ._runplan import stored_config
    from .adaptation import averaging_number, design_adaptation
    from .config import load_config
    from .model import design

    se, st = data["series"], data["static"]
    late = np.asarray(se["adapt_t"]) >= burn_in
    C_rec = np.asarray(se["C"])
    C_avg = C_rec[late].mean(axis=(0, 2)) if late.any() else \
        np.asarray(data["checkpoint"]["C"]).mean(axis=1)
    model = design(stored_config(load_config(text=data["config"]), st))
    ad = design_adaptation(model, h0=st["h0"], C_100=st["C_100"])
    try:
        at_avg = model.with_activity(C_avg)
    except ValueError as e:      # e.g. no resonance left at some point: report, go on
        return {"averaging_number_error": str(e)}
    return {"averaging_number": averaging_number(at_avg, ad),
            "averaging_C_records": int(late.sum())}


# --------------------------------------------------------------------------- CLI

EXIT_UNSTABLE = 1


def _exit_code(status: str, signum: int = 0) -> int:
    if status == "completed":
        return 0
    if status == "interrupted":
        return 128 + (signum or signal.SIGINT)
    return EXIT_UNSTABLE


def _summary(res: RunResult, command: str) -> tuple[dict, str]:
    mean = res.mean_square
    i = int(np.nanargmax(mean)) if np.isfinite(mean).any() else 0
    summary = {"command": command, "status": res.status, "message": res.message,
               "path": str(res.path) if res.path else None,
               "model_time_s": res.model_time_s, "x_m": res.x,
               "rms_height_m": res.rms_height, "rms_height_stderr_m": res.rms_height_stderr,
               "n_batches": res.n_batches, "C": res.C.mean(axis=1),
               "wall_s": res.wall_s, "io_fraction": res.io_fraction,
               "n_at_clamp": res.n_at_clamp}
    lines = [("status", res.status), ("model time", f"{res.model_time_s:.6g} s"),
             ("wall time", f"{res.wall_s:.4g} s (writing {100 * res.io_fraction:.2g}%)"),
             ("batches", res.n_batches)]
    if np.isfinite(mean).any():
        lines.append(("max rms height", f"{np.sqrt(mean[i]):.4g} m at x = "
                      f"{res.x[i] * 1e3:.4g} mm"))
    if res.n_at_clamp:
        lines.append(("C at its clamp", f"{res.n_at_clamp} point-member(s) "
                      "(adaptation.clamp binds; see timesim info)"))
    if res.message:
        lines.append(("message", res.message))
    if res.path:
        lines.append(("file", str(res.path)))
    w = max(len(k) for k, _ in lines)
    return summary, "\n".join(f"{k:<{w}}  {v}" for k, v in lines)


def cmd_run(args):
    """``timesim run CONFIG --out F.h5 [--set k=v]... [--force] [--quiet] [--json]``."""
    from .config import load_config

    cfg = load_config(args.config, overrides=getattr(args, "set", None) or ())
    res = run(cfg, args.out, progress=not getattr(args, "quiet", False),
              overwrite=getattr(args, "force", False))
    summary, human = _summary(res, "run")
    return summary, human, _exit_code(res.status, _last_signal(res))


def cmd_resume(args):
    """``timesim resume F.h5 [--until T] [--quiet] [--json]``."""
    res = resume(args.file, until=getattr(args, "until", None),
                 progress=not getattr(args, "quiet", False))
    summary, human = _summary(res, "resume")
    return summary, human, _exit_code(res.status, _last_signal(res))


def cmd_info(args):
    """``timesim info F.h5 [--json]``."""
    d = info(args.file)
    d["command"] = "info"
    rms = d["rms_height_m"]
    ok = np.isfinite(rms)
    lines = [("status", d["status"]), ("model time", f"{d['model_time_s']:.6g} of "
              f"{d['end_time_s']:.6g} s (dt {d['dt_s']:g} s, {d['n_members']} member(s))"),
             ("input", d["input_type"] + (f" ({d['noise_color']} noise)"
                                          if d["input_type"] == "noise" else "")),
             ("adaptation", d["adaptation"]),
             ("batches", f"{d['n_batches']} of {d['batch_s']:.4g} s after a burn-in of "
              f"{d['burn_in_s']:.4g} s")]
    if d["batch_lag1_autocorr_max"] is not None:
        lines.append(("batch lag-1 corr.", f"{d['batch_lag1_autocorr_max']:.3f} (max over x; "
                      "> 0.3: batches too short, stderr underestimated)"))
    if ok.any():
        i = int(np.nanargmax(rms))
        lines.append(("max rms height", f"{rms[i]:.4g} +- {d['rms_height_stderr_m'][i]:.2g} m "
                      f"at x = {d['x_m'][i] * 1e3:.4g} mm"))
    if d.get("n_at_clamp"):
        xs = d["x_at_clamp_m"] * 1e3
        lines.append(("C at its clamp", f"{d['n_at_clamp']} point-member(s), x = "
                      f"{xs.min():.4g} .. {xs.max():.4g} mm (adaptation.clamp binds)"))
    if "averaging_number_error" in d:
        lines.append(("averaging number", f"not available: {d['averaging_number_error']}"))
    if "averaging_number" in d:
        A = d["averaging_number"]
        ok_a = np.isfinite(A)
        if ok_a.any():
            j = int(np.nanargmin(A))
            at = (f"mean C of {d['averaging_C_records']} records after the burn-in"
                  if d["averaging_C_records"] else "current C")
            lines.append(("averaging number", f"median {np.nanmedian(A):.3g}, min {A[j]:.3g} "
                          f"at x = {d['x_m'][j] * 1e3:.4g} mm, < 1 at "
                          f"{int((A[ok_a] < 1).sum())} of {int(ok_a.sum())} points ({at}; "
                          "needs >> 1 to hold the target)"))
    if d["model_s_per_wall_s"]:
        lines.append(("speed", f"{d['model_s_per_wall_s']:.3g} model-s per wall-s"))
    if d["message"]:
        lines.append(("message", d["message"]))
    w = max(len(k) for k, _ in lines)
    human = "\n".join(f"{k:<{w}}  {v}" for k, v in lines)
    x = d["x_m"]
    idx = np.unique(np.round(np.linspace(0, x.size - 1, min(x.size, 12))).astype(int))
    human += "\n\n" + "\n".join(
        [f"{'x (mm)':>8}  {'C':>11}  {'rms h (m)':>11}  {'stderr (m)':>11}"] +
        [f"{x[j] * 1e3:8.4g}  {d['C'][j]:11.4g}  {rms[j]:11.4g}  "
         f"{d['rms_height_stderr_m'][j]:11.3g}" for j in idx])
    return d, human, 0


def _last_signal(res: RunResult) -> int:
    if res.status != "interrupted":
        return 0
    return signal.SIGTERM if "SIGTERM" in res.message else signal.SIGINT


def add_subcommands(sub, common_options):
    """Add ``run``, ``resume``, ``info`` to cli.py's argparse subparsers;
    ``common_options``: the parent parser with CONFIG, --set, --json (used by ``run``)."""
    p = sub.add_parser("run", parents=[common_options],
                       help="time-domain run (HDF5 run file, checkpoints, progress bar)")
    p.add_argument("--out", required=True, metavar="F.h5", help="run file to create")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("resume", help="continue a run file from its last checkpoint")
    p.add_argument("file", metavar="F.h5")
    p.add_argument("--until", type=float, metavar="T",
                   help="model time (s) to run to (default: the run's end); may extend it")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=cmd_resume)

    p = sub.add_parser("info", help="status and statistics of a run file")
    p.add_argument("file", metavar="F.h5")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=cmd_info)
