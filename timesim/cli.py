"""Command line: ``timesim {modes,spectrum,tune,tone} CONFIG [options]``.

Every command reads a TOML config (validated by :func:`timesim.config.load_config`),
accepts ``--set section.key=value`` (repeatable) overrides, prints a short table,
or with ``--json`` one JSON object on stdout (SI units; the key names carry the
unit: ``_hz``, ``_m``, ``_rad``, growth rates in 1/s), and with ``--out F.h5``
writes an HDF5 file (:mod:`timesim.io`). Progress and notices go to stderr.

Exit status: 0 success; 1 ``tune`` did not converge, or a numerical failure;
2 bad usage, a bad config (one line ``timesim: error: <message>``), or
``spectrum`` on an unstable model.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

TWO_PI = 2.0 * math.pi


class CommandError(Exception):
    """A clean, one-line failure with an exit status."""

    def __init__(self, message: str, status: int = 2):
        super().__init__(message)
        self.status = status


@dataclass(frozen=True, eq=False)
class Outcome:
    """What a command computes from a config: its JSON ``summary``, the ``human``
    table, the exit ``status``, and the ``datasets`` (name -> (data, units,
    description)) and ``attrs`` that ``--out`` writes as a file of ``kind``."""

    summary: dict
    human: str
    status: int
    kind: str
    datasets: dict = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- helpers

def _config(args):
    from .config import load_config

    return load_config(args.config, overrides=args.set or ())


def _jsonable(v):
    """Plain JSON types; non-finite floats become null (JSON has no inf/nan)."""
    if isinstance(v, dict):
        return {k: _jsonable(e) for k, e in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(e) for e in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    return v


def _fmt(v, spec=".4g"):
    if v is None:
        return "n/a"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        return format(float(v), spec)
    return str(v)


def _kv(rows) -> str:
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {_fmt(v)}" for k, v in rows)


def _table(headers, columns, n_max=12) -> str:
    """Aligned table of at most ``n_max`` rows evenly picked from ``columns``."""
    n = len(columns[0]) if columns else 0
    idx = np.unique(np.round(np.linspace(0, n - 1, min(n, n_max))).astype(int)) if n else []
    cells = [headers] + [[_fmt(c[i]) for c in columns] for i in idx]
    width = [max(len(r[j]) for r in cells) for j in range(len(headers))]
    lines = ["  ".join(s.rjust(w) for s, w in zip(r, width)) for r in cells]
    if n > len(idx):
        lines.append(f"({len(idx)} of {n} rows shown; --json or --out for all)")
    return "\n".join(lines)


def _emit(args, summary: dict, human: str):
    if args.json:
        json.dump(_jsonable(summary), sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(human)


def _finish(args, cfg, o: Outcome):
    """Write ``o`` to ``--out`` (if given); the (summary, human, status) of a cmd_*."""
    if getattr(args, "out", None):
        from .io import resolved_config_text, write_result

        write_result(args.out, o.kind, cfg.text, o.datasets, attrs=o.attrs,
                     config_resolved=resolved_config_text(cfg))
        print(f"timesim: wrote {args.out}", file=sys.stderr)
    return o.summary, o.human, o.status


def _common_sets(model):
    return {
        "x": (model.x, "m", "BM positions x_1..x_{N-1}"),
        "w_res": (model.w_res, "rad/s", "resonance with activity, Re Z(x, w_res) = 0"),
        "C": (model.C, "1", "hair-cell strength C(x)"),
    }


# --------------------------------------------------------------------------- modes

W_RES_LAST_NOTE = ("resonance (activity included) of the last BM point x_{N-1}; oscillating "
                   "modes with Im(lambda) <= this are extended, above it localized")
FAST_LOCALIZED_NOTE = ("not available with --fast: the fast path finds only the localized "
                       "modes near its probe shifts, not all of them")


def compute_modes(cfg, *, fast: bool = False, vectors: bool = False) -> Outcome:
    """``timesim modes``: eigenvalues and the stability verdict (dense, or the sparse
    fast path with ``fast``); ``vectors`` adds mode shapes (dense only)."""
    from .eigen import modes, predicted_peak_x, stability, stability_fast
    from .model import design
    from .statespace import layout

    if vectors and fast:
        raise ValueError("modes: --vectors needs the dense route; drop --fast")
    model = design(cfg)
    if model.family == "neely_kim":
        from .neely_kim_cli import compute_modes as compute_modes_neely_kim
        return compute_modes_neely_kim(cfg, model, fast=fast, vectors=vectors)
    n_states = layout(model).n_states
    if fast:
        s = stability_fast(model)
        extended, localized = s.extended, s.localized
        oscillating = np.concatenate([extended, localized])
        eigenvalues = np.concatenate([s.non_oscillating, oscillating])
        n_localized = None
    else:
        md = modes(model, vectors=vectors)
        s = stability(md)
        extended, localized, oscillating = md.extended, md.localized, md.oscillating
        eigenvalues = md.eigenvalues
        n_localized = int(localized.size)
    least = oscillating[np.argmax(oscillating.real)] if oscillating.size else None
    x_last = float(model.x[-1])
    summary = {
        "command": "modes",
        "method": "fast" if fast else "dense",
        "N": model.N,
        "n_states": n_states,
        "n_localized": n_localized,
        "n_extended": int(extended.size),
        "extended_hz": extended.imag / TWO_PI,
        "extended_growth_rate": extended.real,
        "w_res_last_hz": model.w_res_last / TWO_PI,
        "x_last_m": x_last,
        "w_res_last_note": W_RES_LAST_NOTE,
        "max_growth_rate": s.max_growth,
        "least_damped_hz": None if least is None else least.imag / TWO_PI,
        "least_damped_localized": None if least is None else bool(least.imag > s.w_res_last),
        "stable": s.stable,
        "n_unstable": int(s.unstable.size),
        "n_unstable_extended": int(np.count_nonzero(~s.unstable_localized)),
        "n_unstable_localized": int(np.count_nonzero(s.unstable_localized)),
    }
    if fast:
        summary["n_localized_note"] = FAST_LOCALIZED_NOTE
        summary["n_localized_found"] = int(localized.size)
        summary["extended_re_cover"] = s.re_cover

    rows = [("method", summary["method"]), ("N (states)", f"{model.N} ({n_states})"),
            ("localized modes", n_localized if n_localized is not None
             else f"n/a with --fast ({localized.size} found near probes)"),
            ("extended modes", int(extended.size)),
            ("w_res at x_{N-1}", f"{model.w_res_last / TWO_PI:.4g} Hz "
             f"(x = {x_last * 1e3:.4g} mm; split extended/localized)"),
            ("max growth rate", f"{s.max_growth:.4g} 1/s"),
            ("stable", s.stable)]
    if s.unstable.size:
        rows.append(("unstable modes", f"{summary['n_unstable']} "
                     f"({summary['n_unstable_extended']} extended, "
                     f"{summary['n_unstable_localized']} localized)"))
    human = _kv(rows)
    if extended.size:
        human += "\n\nextended modes\n" + _table(
            ["f (Hz)", "growth (1/s)"], [extended.imag / TWO_PI, extended.real], n_max=20)

    sets = _common_sets(model)
    sets |= {
        "eigenvalues": (eigenvalues, "1/s", "eigenvalues of J" if not fast else
                        "eigenvalues found by the fast path (real, extended, localized)"),
        "extended": (extended, "1/s", "extended modes, 0 < Im <= w_res_last, by Im"),
        "localized": (localized, "1/s", "localized modes, Im > w_res_last, by Im"),
        "peak_x": (predicted_peak_x(model, localized.imag), "m",
                   "predicted peak of each localized mode: w_res_pas(x) = Im lambda"),
        "w_res_last": (model.w_res_last, "rad/s", W_RES_LAST_NOTE),
        "max_growth_rate": (s.max_growth, "1/s", "max Re lambda over oscillating modes"),
    }
    if vectors:
        sets["oscillating"] = (oscillating, "1/s", "extended then localized, each by Im")
        sets["shapes"] = (md.shapes, "1", "h-part of the eigenvector of oscillating[i] at "
                          "x_1..x_{N-1}, scaled so that its largest entry is 1")
        sets["peak_x_measured"] = (md.peak_x_measured, "m", "argmax |h| of each localized mode")
    return Outcome(summary, human, 0, "modes", sets,
                   {"method": summary["method"], "stable": s.stable})


def cmd_modes(args):
    cfg = _config(args)
    return _finish(args, cfg, compute_modes(cfg, fast=args.fast, vectors=args.vectors))


# --------------------------------------------------------------------------- spectrum

def compute_spectrum(cfg, *, tol: float = 1e-4) -> Outcome:
    """``timesim spectrum``: <h^2> to relative accuracy ``tol``; a CommandError
    (status 2) on an unstable model."""
    from .eigen import stability_fast
    from .freqdomain import mean_square_height, resonance_poles, stability_criterion
    from .model import design
    from .noise import noise_spectrum

    if not 0 < tol < 1:
        raise ValueError(f"--tol {tol}: must be in (0, 1)")
    model = design(cfg)
    crit, w_worst = stability_criterion(model)
    n_crit = int(np.count_nonzero(crit))
    crit_text = (f"the analytic criterion predicts unstable extended modes (Im Z < 0 below "
                 f"resonance at {n_crit} of {crit.size} points)" if n_crit else
                 "the analytic criterion predicts stable extended modes")
    if model.family == "box":
        s = stability_fast(model)
        if not s.stable:
            lam = s.unstable[0]
            kind = "localized" if s.unstable_localized[0] else "extended"
            raise CommandError(f"the model is unstable: max growth rate {lam.real:.4g} 1/s "
                               f"({kind} mode at {lam.imag / TWO_PI:.4g} Hz, "
                               f"{s.unstable.size} unstable mode(s)); <h^2> is infinite "
                               f"({crit_text})", 2)
        poles, complete = resonance_poles(model, extended=s.extended)
    else:  # Neely-Kim: every eigenvalue from the dense J (real ones can grow too)
        from .freqdomain import _merge
        from .statespace import jacobian

        lam = np.linalg.eigvals(jacobian(model)[0])
        if np.any(lam.real >= 0):
            top = lam[np.argmax(lam.real)]
            raise CommandError(f"the model is unstable: max growth rate {top.real:.4g} 1/s "
                               f"(mode at {abs(top.imag) / TWO_PI:.4g} Hz); <h^2> is infinite "
                               f"({crit_text})", 2)
        poles, complete = _merge(lam), True
    if np.any(poles.real >= 0):
        lam = poles[np.argmax(poles.real)]
        raise CommandError(f"the model is unstable: max growth rate {lam.real:.4g} 1/s "
                           f"(mode at {lam.imag / TWO_PI:.4g} Hz); <h^2> is infinite "
                           f"({crit_text})", 2)
    spectrum = noise_spectrum(cfg.noise)
    ms = mean_square_height(model, spectrum, tol=tol, poles=poles, complete=complete)
    rms = np.sqrt(ms.value)
    rms_err = 0.5 * ms.rel_error
    summary = {
        "command": "spectrum",
        "N": model.N,
        "x_m": model.x,
        "rms_height_m": rms,
        "rms_rel_error": rms_err,
        "w_res_hz": model.w_res / TWO_PI,
        "C": model.C,
        "tol": tol,
        "n_evaluations": ms.n_evaluations,
        "noise_color": cfg.noise.color,
        "noise_level": cfg.noise.level,
        "stable": True,
        "max_growth_rate": float(poles.real.max()),
        "criterion_unstable": bool(n_crit),
        "criterion_n_points": n_crit,
    }
    human = _kv([("N", model.N),
                 ("noise", f"{cfg.noise.color}, level {cfg.noise.level:.4g} Pa s^1/2"),
                 ("stable", f"yes (max growth rate {poles.real.max():.4g} 1/s)"),
                 ("criterion", crit_text),
                 ("max rel. error", f"{rms_err.max():.2e} of the RMS "
                  f"({ms.rel_error.max():.2e} of <h^2>; tol {tol:g})"),
                 ("frequency solves", ms.n_evaluations)])
    human += "\n\n" + _table(["x (mm)", "w_res (Hz)", "C", "rms h (m)", "rel. err"],
                             [model.x * 1e3, model.w_res / TWO_PI, model.C, rms, rms_err])
    sets = _common_sets(model) | {
        "rms_height": (rms, "m", "sqrt(<h^2>) for the configured noise"),
        "mean_square": (ms.value, "m^2", "<h^2> = (1/2pi) int S |H|^2 dw over all real w"),
        "rel_error": (ms.rel_error, "1", "quadrature error estimate of mean_square"),
        "criterion_unstable": (crit, "", "Im Z(x, w) < 0 for some 0 < w < w_res(x)"),
        "criterion_w_worst": (w_worst, "rad/s", "w of most negative Im Z (NaN if stable)"),
        "max_growth_rate": (float(poles.real.max()), "1/s",
                            "max Re lambda over the oscillating modes found"),
    }
    return Outcome(summary, human, 0, "spectrum", sets,
                   {"noise_color": cfg.noise.color, "noise_level_Pa_s^1/2": cfg.noise.level,
                    "tol": tol})


def cmd_spectrum(args):
    cfg = _config(args)
    return _finish(args, cfg, compute_spectrum(cfg, tol=args.tol))


# --------------------------------------------------------------------------- tune

def _progress(args, total):
    """(callback(iteration, residual), close()) writing to stderr."""
    if args.quiet:
        return None, lambda: None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=total, desc="tuning", file=sys.stderr, unit="it")

        def cb(it, res):
            bar.n = it
            bar.set_postfix(residual=f"{res:.3e}")

        return cb, bar.close

    def cb(it, res):
        print(f"tune: iteration {it:4d}  residual {res:.4e}", file=sys.stderr, flush=True)

    return cb, lambda: None


def compute_tune(cfg, *, progress=None) -> Outcome:
    """``timesim tune``: spectral self-tuning of C(x); status 1 if not converged.
    ``progress(iteration, residual)`` is called per iteration (None: silent)."""
    from .model import design
    from .tuning import self_tune

    model = design(cfg)
    r = self_tune(model, progress=progress)
    C, x = r.model.C, r.model.x
    i_min, i_max = int(np.argmin(C)), int(np.argmax(C))
    rms = np.sqrt(r.mean_square)
    growth = r.max_growth_rate
    summary = {
        "command": "tune",
        "N": model.N,
        "iterations": r.iterations,
        "newton_steps": r.newton_steps,
        "relaxation_steps": r.relaxation_steps,
        "residual": r.residual,
        "floor": r.floor,
        "converged": r.converged,
        "status": r.status,
        "worst_points": r.worst,
        "max_growth_rate": growth,
        "tol": cfg.tuning.tol,
        "max_iter": cfg.tuning.max_iter,
        "target": None if cfg.tuning.profile is not None else float(cfg.tuning.target),
        "C_min": C[i_min], "C_min_x_m": x[i_min],
        "C_max": C[i_max], "C_max_x_m": x[i_max],
        "x_m": x,
        "C": C,
        "h0_m": r.h0,
        "rms_height_m": rms,
        "residual_history": r.residual_history,
    }
    human = _kv([("N", model.N), ("status", r.status),
                 ("iterations", f"{r.iterations} ({r.newton_steps} Newton-Krylov, "
                  f"{r.relaxation_steps} relaxation)"),
                 ("residual", f"{r.residual:.3e} (tol {cfg.tuning.tol:g}; "
                  "max |1 - <h^2>/h0^2| over active points)"),
                 ("worst points", r.worst),
                 ("floor", "no exact-Jacobian step" if np.isnan(r.floor) else
                  f"{r.floor:.3e} (left by the last exact-Jacobian step's linear model)"),
                 ("max growth rate", f"{growth:.4g} 1/s"),
                 ("C min", f"{C[i_min]:.4g} at x = {x[i_min] * 1e3:.4g} mm"),
                 ("C max", f"{C[i_max]:.4g} at x = {x[i_max] * 1e3:.4g} mm")])
    human += "\n\n" + _table(["x (mm)", "C", "h0 (m)", "rms h (m)"], [x * 1e3, C, r.h0, rms])
    sets = _common_sets(r.model) | {
        "max_growth_rate": (growth, "1/s", "max Re lambda of the final model"),
        "h0": (r.h0, "m", "target RMS height"),
        "mean_square": (r.mean_square, "m^2", "<h^2> of the returned (best) iterate"),
        "residual_history": (r.residual_history, "1",
                             "max |1 - <h^2>/h0^2| over active points, per iteration"),
    }
    return Outcome(summary, human, 0 if r.converged else 1, "tune", sets,
                   {"status": r.status, "converged": r.converged,
                    "iterations": r.iterations, "residual": r.residual})


def cmd_tune(args):
    cfg = _config(args)
    cb, close = _progress(args, cfg.tuning.max_iter)
    try:
        o = compute_tune(cfg, progress=cb)
    finally:
        close()
    return _finish(args, cfg, o)


# --------------------------------------------------------------------------- tone

def compute_tone(cfg, *, freq: float, level: float = 0.0) -> Outcome:
    """``timesim tone``: steady-state response to a tone of ``freq`` Hz at ``level``
    dB SPL."""
    from .eigen import predicted_peak_x
    from .freqdomain import tone_response
    from .model import design

    model = design(cfg)
    t = tone_response(model, freq, level_db_spl=level)
    i = int(np.argmax(t.amplitude))
    place = float(predicted_peak_x(model, TWO_PI * freq))
    summary = {
        "command": "tone",
        "N": model.N,
        "freq_hz": freq,
        "level_db_spl": level,
        "x_m": t.x,
        "amplitude_m": t.amplitude,
        "phase_rad": t.phase,
        "peak_x_m": t.x[i],
        "peak_amplitude_m": t.amplitude[i],
        "place_x_m": place,
    }
    human = _kv([("tone", f"{freq:g} Hz at {level:g} dB SPL"),
                 ("peak", f"{t.amplitude[i]:.4g} m at x = {t.x[i] * 1e3:.4g} mm"),
                 ("passive place", f"x = {place * 1e3:.4g} mm (w_res_pas(x) = 2 pi f)")])
    human += "\n\n" + _table(["x (mm)", "amplitude (m)", "phase (rad)"],
                             [t.x * 1e3, t.amplitude, t.phase])
    sets = _common_sets(model) | {
        "amplitude": (t.amplitude, "m", "peak BM displacement"),
        "phase": (t.phase, "rad", "phase of h relative to P_ec, unwrapped along x"),
        "freq": (freq, "Hz", "tone frequency"),
        "level": (level, "dB SPL", "tone level re 20 uPa RMS"),
    }
    return Outcome(summary, human, 0, "tone", sets)


def cmd_tone(args):
    cfg = _config(args)
    return _finish(args, cfg, compute_tone(cfg, freq=args.freq, level=args.level))


# --------------------------------------------------------------------------- run (sweeps)

def compute_run(cfg) -> Outcome:
    """A time-domain run kept in memory (no run file, no progress): the summary of
    ``timesim run`` and the run's statistics as datasets. ``timesim run`` itself writes
    a checkpointed run file instead (:mod:`timesim.run`)."""
    from .run import _exit_code, _summary, run

    res = run(cfg, None, progress=False)
    summary, human = _summary(res, "run")
    sets = {
        "x": (res.x, "m", "BM positions x_1..x_{N-1}"),
        "mean_square": (res.mean_square, "m^2", "ensemble mean of <h^2> after burn-in"),
        "mean_square_stderr": (res.mean_square_stderr, "m^2",
                               "batch-means standard error of mean_square"),
        "rms_height": (res.rms_height, "m", "sqrt(mean_square)"),
        "C": (res.C, "1", "final C(x) per member, (N-1, M)"),
    }
    return Outcome(summary, human, _exit_code(res.status), "run", sets,
                   {"status": res.status, "model_time_s": res.model_time_s})


# command -> (compute function, its keyword options with defaults): what `timesim sweep`
# calls per point
COMMANDS = {
    "modes": (compute_modes, {"fast": False, "vectors": False}),
    "spectrum": (compute_spectrum, {"tol": 1e-4}),
    "tune": (compute_tune, {}),
    "tone": (compute_tone, {"freq": None, "level": 0.0}),
    "run": (compute_run, {}),
}


# --------------------------------------------------------------------------- experiment

def cmd_experiment(args):
    from .experiments import load_experiment, run_experiment

    exp = load_experiment(args.config, quick=args.quick, overrides=args.set or ())
    out = args.out or exp.default_out()
    bar = None
    if not args.json:
        from tqdm import tqdm
        bar = tqdm(desc=exp.name, unit="step", file=sys.stderr, leave=False)

    def progress(done, total):
        if bar is not None:
            bar.total = total
            bar.n = done
            bar.refresh()

    try:
        summary = run_experiment(exp, out, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    print(f"timesim: wrote {out}", file=sys.stderr)
    human = _kv([(k, v) for k, v in summary.items() if not isinstance(v, (list, np.ndarray))])
    return {"command": "experiment"} | summary, human, 0


# --------------------------------------------------------------------------- parser

def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("config", metavar="CONFIG", help="TOML config file (see README)")
    common.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override a config key (value parsed as TOML); repeatable")
    common.add_argument("--json", action="store_true",
                        help="print one JSON object on stdout instead of a table")

    def out(p):
        p.add_argument("--out", metavar="F.h5", help="write the results to this HDF5 file")

    parser = argparse.ArgumentParser(
        prog="timesim", description="Active 1D cochlea model: eigenmodes, noise spectra, "
        "spectral self-tuning, tone responses, and time-domain runs with ear-canal noise "
        "and online adaptation of C(x).")
    parser.add_argument("--version", action="version", version=f"timesim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("modes", parents=[common], help="eigenmodes and stability")
    p.add_argument("--fast", action="store_true",
                   help="sparse shift-invert path: all extended modes, localized ones near "
                        "probes only (n_localized not reported)")
    p.add_argument("--vectors", action="store_true",
                   help="also compute mode shapes (stored with --out; dense route only)")
    out(p)
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser("spectrum", parents=[common],
                       help="RMS BM height for the configured ear-canal noise")
    p.add_argument("--tol", type=float, default=1e-4,
                   help="relative accuracy of <h^2> (default 1e-4)")
    out(p)
    p.set_defaults(func=cmd_spectrum)

    p = sub.add_parser("tune", parents=[common], help="spectral self-tuning of C(x)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    out(p)
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("tone", parents=[common], help="pure-tone amplitude and phase")
    p.add_argument("--freq", type=float, required=True, metavar="HZ", help="tone frequency")
    p.add_argument("--level", type=float, default=0.0, metavar="DB",
                   help="level in dB SPL (default 0)")
    out(p)
    p.set_defaults(func=cmd_tone)

    p = sub.add_parser("experiment", parents=[common],
                       help="one experiment of runs/experiments/ to one HDF5 result")
    p.add_argument("--quick", action="store_true",
                   help="apply the file's experiment.quick overrides (small N, short time)")
    p.add_argument("--out", metavar="F.h5",
                   help="result file (default out/experiments/NAME[.quick].h5)")
    p.set_defaults(func=cmd_experiment)

    from .run import add_subcommands  # time domain: run, resume, info
    add_subcommands(sub, common)
    from .validate import add_subcommand  # time domain vs spectral solvers
    add_subcommand(sub, common)
    from .sweep import add_subcommand as add_sweep  # parameter grids on Dask
    add_sweep(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "vectors", False) and args.fast:
        parser.error("modes: --vectors needs the dense route; drop --fast")
    if args.command == "spectrum" and not 0 < args.tol < 1:
        parser.error(f"--tol {args.tol}: must be in (0, 1)")
    try:
        if getattr(args, "out", None):     # --out a/b/F.h5 makes a/b/ as needed
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        summary, human, status = args.func(args)
    except CommandError as e:
        print(f"timesim: error: {e}", file=sys.stderr)
        return e.status
    except ValueError as e:
        print(f"timesim: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        where = f": {e.filename}" if e.filename else ""
        print(f"timesim: error: {e.strerror or e}{where}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        print(f"timesim: error: {e}", file=sys.stderr)
        return 1
    _emit(args, summary, human)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
