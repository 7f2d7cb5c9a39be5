"""Time-domain experiment kinds (issue 4, Exps. 11-16), each beside its spectral counterpart.

Every time-domain run goes through :func:`timesim.run.run` with a run file, so long
runs are checkpointed and resumable: the file is ``run_dir/<label>-<digest>.h5``
(digest: SHA-1 of the run's effective config text), and calling the experiment again
reuses a finished (or unstable) run file, resumes an interrupted or crashed one, and
redoes a failed one. ``run_dir = ""`` puts the run files in a temporary folder that
is deleted afterwards (what the quick variants do).

Kinds:

* ``online_tuning`` (Exp. 11), ``inactive_band_tuning`` (12), ``stiffness_noise_tuning``
  (13), ``coloured_noise_tuning`` (14): online adaptation of C(x) from the config's
  activity (C = 0) under ear-canal noise, one run per *case* (11: (tau_a, tau_avg)
  settings, and ``hold`` runs started at the spectral fixed point; 13: stiffness seeds;
  14: noise colours; in 12-14 each optionally followed by a ``settle`` run at another
  (tau_a, tau_avg) started at its time-averaged C), each compared with the spectral
  fixed point and the spectral <h^2> at the time-averaged online C, with the time at
  the clamp and the averaging number (:func:`timesim.adaptation.averaging_number`)
  per point.
* ``unstable_growth`` (15): a click into an unstable model; the blow-up detector stops
  the run; the growth rates fitted to the recorded h(x, t) vs the eigenvalues.
* ``cochleagram`` (16): BM response to a generated sound (WAV), passive vs active, as
  frame mean squares, vs the quasi-stationary spectral prediction.

Target and spectral fixed point of the tuning kinds: with ``reference_f = f > 0`` the
target is h0 = sqrt(<h^2>) of the same mechanics with C = C_100f (spectral,
tol 1e-6), so the spectral fixed point is known by construction, C* = C_100f (used by
the quick variants: coarse grids only reach small targets, and
:func:`timesim.tuning.self_tune` is slow there); with ``reference_f = 0`` the target is
the config's ``[adaptation] target`` (x passive RMS) and the fixed point is
:func:`timesim.tuning.self_tune` from the config's C with the ``[tuning]`` tol/max_iter
(its status is stored: it does not always converge at N = 1000), or, with
``spectral_tune = false``, not computed (NaN; for N = 4000, where it would take hours).
"""
from __future__ import annotations

import contextlib
import hashlib
import math
import tempfile
from pathlib import Path

import numpy as np

from . import ExperimentResult, Options

TWO_PI = 2.0 * math.pi
REFERENCE_TOL = 1e-6     # relative accuracy of the spectral <h^2> that sets h0
N_SIGMA = 4.0            # error bars: standard errors per reported tolerance


# --------------------------------------------------------------------------- run files

def _run_dir_option(options: Options) -> str:
    return options.take("run_dir", "out/runs", kind=str)


@contextlib.contextmanager
def _run_folder(run_dir: str):
    """The folder for run files: ``run_dir``, or a temporary one when it is ''."""
    if run_dir:
        Path(run_dir).mkdir(parents=True, exist_ok=True)
        yield Path(run_dir)
    else:
        with tempfile.TemporaryDirectory(prefix="timesim-exp-") as tmp:
            yield Path(tmp)


def _with(config, overrides):
    """``config`` with ``section.key=value`` overrides (validated like a file)."""
    from ..config import load_config

    return load_config(text=config.text, overrides=list(overrides))


def timed_run(config, folder: Path, label: str, progress=None) -> dict:
    """Run ``config`` to its run file in ``folder`` (reused, resumed or redone, see the
    module doc) and return :func:`timesim.runfile.read_run` of it."""
    from ..run import info, resume, run
    from ..runfile import read_run

    digest = hashlib.sha1(config.text.encode()).hexdigest()[:12]
    path = folder / f"{label}-{digest}.h5"
    cb = None
    if progress is not None:
        def cb(t, end, wall):
            progress(int(1000 * t), int(1000 * end))
    if path.exists():
        status = info(path)["status"]
        if status in ("interrupted", "crashed"):
            resume(path, progress=cb or False)
        elif status == "running":
            raise ValueError(f"{path}: another process is still writing this run")
        elif status == "failed":
            run(config, path, progress=cb or False, overwrite=True)
    else:
        run(config, path, progress=cb or False)
    data = read_run(path)
    data["path"] = str(path)
    return data


# --------------------------------------------------------------------------- tuning kinds

def _reference(config, reference_f: float, tune: bool = True):
    """(h0 (m) or None, C*, <h^2>(C*) (m^2), status) of the spectral counterpart (module
    doc); ``tune`` False (with reference_f = 0): no self_tune, C* and <h^2> are NaN."""
    from ..freqdomain import mean_square_height
    from ..model import design
    from ..noise import noise_spectrum

    spectrum = noise_spectrum(config.noise)
    if reference_f > 0:
        ref = design(_with(config, ['activity.type="cancel"', f"activity.f={reference_f!r}"]))
        ms = mean_square_height(ref, spectrum, tol=REFERENCE_TOL).value
        return np.sqrt(ms), ref.C, ms, "exact: target set from C_100f"
    if not tune:
        nan = np.full(config.model.N - 1, np.nan)
        return None, nan, nan, "spectral self-tuning not computed (spectral_tune = false)"
    from ..tuning import self_tune

    ad = config.adaptation
    sets = ([f"tuning.profile={list(map(float, ad.profile))!r}"] if ad.profile is not None
            else [f"tuning.target={ad.target!r}"])
    t = self_tune(design(_with(config, sets)), spectrum=spectrum)
    return t.h0, t.model.C, t.mean_square, f"self_tune: {t.status} after {t.iterations} " \
        f"iterations, residual {t.residual:.3g}"


def _spectral_at(model) -> tuple[np.ndarray, str]:
    """Spectral <h^2> (m^2) of ``model`` under its config's [noise], or NaN if unstable."""
    from ..eigen import stability_fast
    from ..freqdomain import mean_square_height
    from ..noise import noise_spectrum

    s = stability_fast(model)
    if not s.stable:
        return np.full(model.x.size, np.nan), \
            f"unstable (max growth rate {s.max_growth:.3g} 1/s)"
    return mean_square_height(model, noise_spectrum(model.config.noise), tol=1e-4).value, \
        "stable"


def _tuning_case(config, folder, label, reference_f, tune, progress, reference=None, *,
                 start=None, start_name: str = "config's C") -> dict:
    """One online-tuning run and its spectral counterpart, as plain arrays; ``reference``:
    :func:`_reference` of this config, if already computed; ``start``: C(x) the run
    starts from instead of the config's C, described by ``start_name``."""
    from .._runstats import ar1_stderr, batch_lag1
    from ..adaptation import at_clamp, averaging_number, design_adaptation
    from ..model import design

    h0_ref, C_ref, ms_ref, ref_status = reference or _reference(config, reference_f, tune)
    run_cfg = config
    if reference_f > 0:
        run_cfg = _with(config, [f"adaptation.profile={[float(v) for v in h0_ref]!r}"])
    if start is not None:
        run_cfg = _with(run_cfg, ['activity.type="profile"',
                                  f"activity.profile={[float(v) for v in start]!r}"])
    if not run_cfg.adaptation.enabled:
        raise ValueError("[adaptation] enabled = false: the tuning experiments need online "
                         "adaptation (set enabled = true)")
    data = timed_run(run_cfg, folder, label, progress)
    se, st, ck = data["series"], data["static"], data["checkpoint"]
    t = se["adapt_t"]
    C_xt = se["C"].mean(axis=2)
    late = t >= run_cfg.simulation.burn_in
    C_late = se["C"][late]                                    # (n, N-1, M)
    C_mean = C_late.mean(axis=(0, 2))
    model = design(run_cfg)
    at_mean = model.with_activity(C_mean)
    ms_on, on_status = _spectral_at(at_mean)
    r1 = batch_lag1(se["batch_mean_square"])
    n_pts = C_late.shape[1]
    clamped = at_clamp(np.moveaxis(C_late, 1, 0).reshape(n_pts, -1), st["C_lo"], st["C_hi"])
    ad = design_adaptation(model, h0=st["h0"], C_100=st["C_100"])
    return {
        "label": label, "path": data["path"], "status": ck["status"], "message": ck["message"],
        "wall_s": float(ck["wall_s"]), "model_time_s": int(ck["step"]) * float(
            data["attrs"]["dt_s"]),
        "tau_a": run_cfg.adaptation.tau_a, "tau_avg": run_cfg.adaptation.tau_avg,
        "burn_in": run_cfg.simulation.burn_in, "color": run_cfg.noise.color,
        "seed": run_cfg.stiffness.seed,
        "t": t, "C_xt": C_xt, "C_mean": C_mean, "C_std": C_late.std(axis=(0, 2)),
        "C_100": st["C_100"], "h0": st["h0"], "passive_rms": st["passive_rms"],
        "mean_square": ck["mean_square"], "mean_square_stderr": ck["mean_square_stderr"],
        "batch_lag1": r1, "mean_square_stderr_ar1": ar1_stderr(ck["mean_square_stderr"], r1),
        "C_ref": C_ref, "ref_mean_square": ms_ref, "ref_status": ref_status,
        "ms_at_C_mean": ms_on, "ms_at_C_mean_status": on_status,
        "clamp_time": clamped.mean(axis=1),
        "averaging_number": averaging_number(at_mean, ad),
        "start": start_name, "C_bounds": (st["C_lo"], st["C_hi"]),
    }


_CASE_ARRAYS = {
    "t": ("s", "record times of C(x, t)"),
    "C_xt": ("1", "ensemble-mean C(x, t), (n_t, N-1)"),
    "C_mean": ("1", "time (after burn-in) and ensemble mean of the online C"),
    "C_std": ("1", "standard deviation of the online C after burn-in (time and members)"),
    "C_100": ("1", "C cancelling all friction at resonance (the adaptation's scale)"),
    "h0": ("m", "target RMS height"),
    "passive_rms": ("m", "RMS height with C = 0 (spectral)"),
    "mean_square": ("m^2", "time-domain <h^2> after burn-in (ensemble mean)"),
    "mean_square_stderr": ("m^2", "its batch-means standard error"),
    "batch_lag1": ("1", "lag-1 autocorrelation of the batch means per point (member mean)"),
    "mean_square_stderr_ar1": ("m^2", "stderr x sqrt((1 + r1)/(1 - r1)), r1 = batch_lag1 "
                               "clipped to [0, 0.9]: corrected for correlated batches"),
    "C_ref": ("1", "spectral fixed point of the self-tuning"),
    "ref_mean_square": ("m^2", "spectral <h^2> at C_ref"),
    "ms_at_C_mean": ("m^2", "spectral <h^2> with the time-averaged online C (NaN: unstable)"),
    "clamp_time": ("1", "share of the records after burn-in (and members) with C at its clamp"),
    "averaging_number": ("1", "T_r / tau_h at the time-averaged C (timesim.adaptation."
                         "averaging_number; NaN where not adapted)"),
}
_CASE_ATTRS = ("label", "status", "message", "wall_s", "model_time_s", "tau_a", "tau_avg",
               "burn_in", "color", "seed", "ref_status", "ms_at_C_mean_status", "path",
               "start")


def _tuning_result(config, cases: list[dict]) -> ExperimentResult:
    """Datasets ``<name>_<i>`` per case i, attributes ``case<i>_<name>``, summary."""
    from ..adaptation import active_mask
    from ..model import design

    model = design(config)
    active = active_mask(model)
    datasets = {"x": (model.x, "m", "BM positions x_1..x_{N-1}"),
                "active": (active, "", "False inside the inactive band"),
                "C": (cases[0]["C_mean"], "1", "time-averaged online C of case 0 (usable as "
                      "[activity] path)")}
    attrs = {"n_cases": len(cases)}
    summary = {"cases": []}
    for i, c in enumerate(cases):
        for name, (units, desc) in _CASE_ARRAYS.items():
            datasets[f"{name}_{i}"] = (c[name], units, desc)
        for name in _CASE_ATTRS:
            attrs[f"case{i}_{name}"] = c[name]
        ok = active & np.isfinite(c["mean_square"])
        rel = c["mean_square"][ok] / c["h0"][ok] ** 2 - 1
        err = c["mean_square_stderr_ar1"][ok] / c["h0"][ok] ** 2
        with np.errstate(invalid="ignore", divide="ignore"):
            C_gap = np.where(ok, c["C_mean"] / c["C_ref"] - 1, np.nan)
            spec_gap = c["ms_at_C_mean"][ok] / c["h0"][ok] ** 2 - 1
        has_ref = bool(np.isfinite(C_gap).any())
        summary["cases"].append({
            "label": c["label"], "start": c["start"], "status": c["status"],
            "wall_s": c["wall_s"], "model_time_s": c["model_time_s"],
            "ms_over_h0sq_median": float(np.median(rel + 1)),
            "clamp_time_mean": float(np.mean(c["clamp_time"][ok])),
            "averaging_number_median": float(np.nanmedian(c["averaging_number"][ok])),
            "max_abs_ms_over_h0sq_minus_1": float(np.max(np.abs(rel))),
            "max_abs_over_stderr": float(np.max(np.abs(rel) / err)),
            "C_gap_mean": float(np.nanmean(C_gap)) if has_ref else None,
            "C_gap_rms": float(np.sqrt(np.nanmean(C_gap ** 2))) if has_ref else None,
            "spectral_ms_at_C_mean_over_h0sq_minus_1_mean": float(np.mean(spec_gap)),
            "ref_status": c["ref_status"]})
    return ExperimentResult(datasets, attrs, summary)


def _tuning_options(options: Options):
    """(reference_f, spectral_tune, run_dir): see the module doc."""
    return (options.take("reference_f", 0.0, lo=0.0, hi=1.0),
            options.take("spectral_tune", True, kind=bool), _run_dir_option(options))


def _check_pair(key: str, s) -> tuple[float, float]:
    """``s`` as (tau_a, tau_avg), both > 0 (s), or a ValueError naming ``key``."""
    if not isinstance(s, list) or len(s) != 2 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in s):
        raise ValueError(f"experiment.{key} = {s!r}: expected [tau_a, tau_avg] with both > 0 "
                         "(s)")
    return float(s[0]), float(s[1])


def _timing_options(options: Options, prefix: str, sim) -> tuple[float, float]:
    """(``<prefix>_duration``, ``<prefix>_burn_in``) in s, defaults the config's, burn-in
    < duration."""
    duration = options.take(f"{prefix}_duration", sim.duration, lo=1e-9)
    burn_in = options.take(f"{prefix}_burn_in", sim.burn_in, lo=0.0)
    if burn_in >= duration:
        raise ValueError(f"experiment.{prefix}_burn_in = {burn_in!r}: must be < "
                         f"{prefix}_duration = {duration!r} (s)")
    return duration, burn_in


def _retimed(config, tau_a, tau_avg, duration, burn_in):
    return _with(config, [f"adaptation.tau_a={tau_a!r}", f"adaptation.tau_avg={tau_avg!r}",
                          f"simulation.duration={duration!r}",
                          f"simulation.burn_in={burn_in!r}"])


def _settle_option(options: Options, config):
    """The ``settle`` option of Exps. 12-14: None, or (tau_a, tau_avg, duration, burn_in)
    of a second run per case started at that case's time-averaged C (``settle_duration``,
    ``settle_burn_in``: s, default the config's)."""
    settle = options.take("settle", [], kind=(int, float))
    timing = _timing_options(options, "settle", config.simulation)
    return (*_check_pair("settle", settle), *timing) if settle else None


def _settled_cases(config, folder, label, reference_f, tune, progress, settle) -> list[dict]:
    """The online-tuning case of ``config`` and, with ``settle`` (see
    :func:`_settle_option`), the run with the settle (tau_a, tau_avg) started at its
    time-averaged C: a long tau_a from near the fixed point, for targets the config's
    tau_a is too short to hold (:func:`timesim.adaptation.averaging_number`)."""
    reference = _reference(config, reference_f, tune)
    main = _tuning_case(config, folder, label, reference_f, tune, progress, reference)
    if settle is None:
        return [main]
    tau_a, tau_avg = settle[:2]
    # the mean of values at the clamp can round just outside it
    start = np.clip(main["C_mean"], *main["C_bounds"])
    return [main, _tuning_case(_retimed(config, *settle), folder,
                               f"settle-{label}-tau_a{tau_a:g}-tau_avg{tau_avg:g}",
                               reference_f, tune, progress, reference, start=start,
                               start_name=f"time-averaged C of {label}")]


def online_tuning(config, options: Options, progress) -> ExperimentResult:
    """Exp. 11: online self-tuning from the config's C (C = 0) with its [noise]; one run per
    ``settings`` entry [tau_a, tau_avg] (s), each lasting duration x tau_a / tau_a(config)
    with the burn-in scaled alike; case 0 is the config's own setting. Then one run per
    ``hold`` entry [tau_a, tau_avg] started at the spectral fixed point C*, lasting
    ``hold_duration`` (s, default the config's duration) with burn-in ``hold_burn_in``
    (default the config's): does the rule stay at C*?"""
    reference_f, tune, run_dir = _tuning_options(options)
    settings = [_check_pair(f"settings[{j}]", s)
                for j, s in enumerate(options.take("settings", [], kind=list))]
    hold = [_check_pair(f"hold[{j}]", s)
            for j, s in enumerate(options.take("hold", [], kind=list))]
    sim = config.simulation
    hold_duration, hold_burn_in = _timing_options(options, "hold", sim)
    options.check_done()
    ad = config.adaptation
    runs = [(ad.tau_a, ad.tau_avg, sim.duration, sim.burn_in, False)]
    for tau_a, tau_avg in settings:
        scale = tau_a / ad.tau_a
        runs.append((tau_a, tau_avg, sim.duration * scale, sim.burn_in * scale, False))
    runs += [(a, b, hold_duration, hold_burn_in, True) for a, b in hold]
    cases = []
    reference = _reference(config, reference_f, tune)   # the same for every setting
    C_ref = reference[1]
    if hold and not np.all(np.isfinite(C_ref)):
        raise ValueError("experiment.hold: starting at the spectral fixed point needs it "
                         "(reference_f > 0, or spectral_tune = true)")
    with _run_folder(run_dir) as folder:
        for tau_a, tau_avg, duration, burn_in, from_c in runs:
            cfg = _retimed(config, tau_a, tau_avg, duration, burn_in)
            label = ("hold-" if from_c else "") + f"tau_a{tau_a:g}-tau_avg{tau_avg:g}"
            cases.append(_tuning_case(
                cfg, folder, label, reference_f, tune, progress, reference,
                start=C_ref if from_c else None,
                start_name="spectral fixed point" if from_c else "config's C"))
    return _tuning_result(config, cases)


def inactive_band_tuning(config, options: Options, progress) -> ExperimentResult:
    """Exp. 12: online self-tuning with the [activity] inactive band (C = 0 there), and
    optionally a ``settle`` run (:func:`_settle_option`)."""
    reference_f, tune, run_dir = _tuning_options(options)
    settle = _settle_option(options, config)
    options.check_done()
    if config.activity.inactive is None:
        raise ValueError("[activity] inactive: not set; this experiment needs a band [a, b]")
    with _run_folder(run_dir) as folder:
        cases = _settled_cases(config, folder, "inactive_band", reference_f, tune, progress,
                               settle)
    return _tuning_result(config, cases)


def stiffness_noise_tuning(config, options: Options, progress) -> ExperimentResult:
    """Exp. 13: online self-tuning with multiplicative stiffness noise, one run per seed
    (and its ``settle`` run, :func:`_settle_option`)."""
    reference_f, tune, run_dir = _tuning_options(options)
    seeds = options.take("seeds", [1, 2, 3], kind=int, lo=0)
    settle = _settle_option(options, config)
    options.check_done()
    if config.stiffness.noise <= 0:
        raise ValueError(f"[stiffness] noise = {config.stiffness.noise}: must be > 0 here")
    if not isinstance(seeds, list) or not seeds:
        raise ValueError(f"experiment.seeds = {seeds!r}: expected a non-empty list")
    with _run_folder(run_dir) as folder:
        cases = [c for s in seeds for c in _settled_cases(
            _with(config, [f"stiffness.seed={s}"]), folder, f"seed{s}", reference_f, tune,
            progress, settle)]
    return _tuning_result(config, cases)


def coloured_noise_tuning(config, options: Options, progress) -> ExperimentResult:
    """Exp. 14: online self-tuning under each noise colour of ``colors`` (and its
    ``settle`` run, :func:`_settle_option`)."""
    reference_f, tune, run_dir = _tuning_options(options)
    colors = options.take("colors", ["pink", "blue"], kind=str)
    settle = _settle_option(options, config)
    options.check_done()
    if not isinstance(colors, list) or not colors:
        raise ValueError(f"experiment.colors = {colors!r}: expected a non-empty list")
    with _run_folder(run_dir) as folder:
        cases = [c for col in colors for c in _settled_cases(
            _with(config, [f'noise.color="{col}"']), folder, col, reference_f, tune,
            progress, settle)]
    return _tuning_result(config, cases)


# --------------------------------------------------------------------------- Exp. 15

RANK_TOL = 1e-10     # DMD: singular values kept, relative to the largest


def dmd_rates(t, h, delays: int) -> np.ndarray:
    """Continuous rates log(mu)/tau (1/s, complex) of the linear map that best advances
    the delay-embedded snapshots of h (n_t, P) sampled every tau = t[1] - t[0]
    (exact DMD, rank: singular values above RANK_TOL of the largest). For data that are
    a sum of damped or growing oscillations these are their rates, measured without
    knowing the model; each real oscillation gives a conjugate pair."""
    tau = float(t[1] - t[0])
    n = h.shape[0] - delays + 1
    H = np.vstack([h[i:i + n].T for i in range(delays)])      # (delays P, n)
    U, sv, Vh = np.linalg.svd(H[:, :-1], full_matrices=False)
    r = int(np.sum(sv > RANK_TOL * sv[0]))
    A = (U[:, :r].conj().T @ H[:, 1:] @ Vh[:r].conj().T) / sv[:r]
    return np.log(np.linalg.eigvals(A).astype(complex)) / tau


def _nearest_rate(rates, target):
    return rates[np.argmin(np.abs(rates - target))]


def unstable_growth(config, options: Options, progress) -> ExperimentResult:
    """Exp. 15: the config's (unstable) model driven by its [input] (a click); the run stops
    at the blow-up; the rates of the recorded h(x, t) over the last ``fit_fraction`` of
    the record are measured by delay-embedded DMD (:func:`dmd_rates`, ``delays``) and
    compared with each growing eigenvalue as the stepped chain shows it
    (:func:`timesim.stepper.discrete_rate` of the dense eigenvalues): for each, the
    measured rate is the DMD rate nearest to it.

    Error of a measured rate: the larger distance of the estimates from the two halves of
    the window to the full-window estimate. ``channels``: evenly spaced BM points used
    (fewer rows for the SVD; the growing modes are global)."""
    from ..eigen import modes, stability
    from ..model import design
    from ..stepper import discrete_rate

    frac = options.take("fit_fraction", 0.5, lo=0.05, hi=1.0)
    delays = options.take("delays", 4, kind=int, lo=1, hi=64)
    n_channels = options.take("channels", 100, kind=int, lo=2, hi=100000)
    run_dir = _run_dir_option(options)
    options.check_done()
    if config.output.traces != "all":
        raise ValueError(f"[output] traces = {config.output.traces!r}: this experiment needs "
                         '"all" (the fit uses h at every point)')
    model = design(config)
    md = modes(model, vectors=True)
    s = stability(md)
    if s.stable:
        raise ValueError("the model is stable: nothing grows (use an unstable config)")
    osc = md.oscillating
    dt = config.simulation.dt
    growth = np.asarray(discrete_rate(osc, dt)).real
    pick = np.flatnonzero(growth >= 0)
    pick = pick[np.argsort(-growth[pick])]
    lam = osc[pick]
    expected = np.asarray(discrete_rate(lam, dt))
    with _run_folder(run_dir) as folder:
        data = timed_run(config, folder, "unstable_growth", progress)
    se, ck = data["series"], data["checkpoint"]
    t = se["trace_t"]
    h = se["trace_h"][:, :, 0].astype(float)              # (n_t, N-1), member 0
    tau = float(np.median(np.diff(t)))
    if np.any(np.abs(expected.imag) * tau >= np.pi):
        raise ValueError(f"[output] record_every = {tau:g} s: too coarse for the growing "
                         f"modes up to {np.abs(expected.imag).max() / TWO_PI:.4g} Hz "
                         "(they alias); record at least twice per period")
    n0 = int(round((1 - frac) * t.size))
    chan = np.unique(np.round(np.linspace(0, h.shape[1] - 1, min(n_channels, h.shape[1]))
                              ).astype(int))
    tw, hw = t[n0:], h[n0:, chan]
    half = tw.size // 2
    if half < 4 * delays:
        raise ValueError(f"only {tw.size} recorded samples in the fit window: record more "
                         "often ([output] record_every) or run longer")
    full = dmd_rates(tw, hw, delays)
    parts = [dmd_rates(tw[:half], hw[:half], delays), dmd_rates(tw[half:], hw[half:], delays)]
    measured = np.array([_nearest_rate(full, e) for e in expected])
    error_re = np.array([max(abs(_nearest_rate(p, e).real - m.real) for p in parts)
                         for e, m in zip(expected, measured)])
    error_im = np.array([max(abs(_nearest_rate(p, e).imag - m.imag) for p in parts)
                         for e, m in zip(expected, measured)])
    extended = lam.imag <= model.w_res_last
    datasets = {
        "x": (model.x, "m", "BM positions"),
        "eigenvalues": (md.eigenvalues, "1/s", "all eigenvalues of J"),
        "w_res_last": (model.w_res_last, "rad/s", "localized/extended split"),
        "growing": (lam, "1/s", "eigenvalues whose discrete rate grows, fastest first"),
        "expected": (expected, "1/s", "discrete_rate(lambda, dt): the rate the stepped "
                     "chain shows"),
        "growing_extended": (extended, "", "True for extended modes"),
        "growing_shapes": (md.shapes[pick], "1", "h-part of those modes, max |h| = 1"),
        "measured": (measured, "1/s", "DMD rate nearest each expected rate"),
        "error_re": (error_re, "1/s", "error of Re measured (two half windows)"),
        "error_im": (error_im, "1/s", "error of Im measured"),
        "dmd_rates": (full, "1/s", "all DMD rates of the fit window"),
        "trace_t": (t, "s", "record times"),
        "rms_over_x": (np.sqrt(np.mean(h ** 2, axis=1)), "m", "RMS of h over x per record"),
        "fit_t0": (float(tw[0]), "s", "start of the fit window"),
        "threshold": (float(data["static"]["threshold"]), "m", "blow-up threshold"),
        "h_last": (h[-1], "m", "h(x) at the last record"),
    }
    attrs = {"run_status": ck["status"], "run_message": ck["message"], "delays": delays,
             "channels": int(chan.size),
             "activity_f": config.activity.f,
             "wall_run_s": float(ck["wall_s"])}
    summary = {"run_status": ck["status"], "run_message": ck["message"],
               "n_growing": int(lam.size), "max_growth_rate": s.max_growth,
               "top_mode_hz": lam[0].imag / TWO_PI, "top_expected_growth": expected[0].real,
               "top_measured_growth": measured[0].real, "top_error": float(error_re[0]),
               "model_time_s": float(t[-1]) if t.size else 0.0}
    return ExperimentResult(datasets, attrs, summary)


# --------------------------------------------------------------------------- Exp. 16

WAV_RATE = 44100


def make_sound(kind: str, duration_s: float, *, f0_hz: float, freqs_hz, rate=WAV_RATE):
    """(samples in [-1, 1], instantaneous frequency per sample or NaN (Hz)) of a test sound:
    ``"vowel"``: harmonics of f0 under three formant peaks (700, 1220, 2600 Hz, /a/),
    ``"chirp"``: exponential sweep freqs_hz[0] -> freqs_hz[-1], ``"tones"``: the tones of
    freqs_hz one after another, equal durations. 10 ms raised-cosine edges (tone bursts:
    2 ms)."""
    from ..inputs import ramp

    n = int(round(duration_s * rate))
    t = np.arange(n) / rate
    if kind == "vowel":
        k = np.arange(1, int(5000 / f0_hz) + 1)
        fk = k * f0_hz
        env = sum(1.0 / (1 + ((fk - F) / B) ** 2) for F, B in ((700, 130), (1220, 70),
                                                                 (2600, 160)))
        x = (env[:, None] * np.cos(TWO_PI * fk[:, None] * t[None] + k[:, None] ** 2)).sum(0)
        inst = np.full(n, np.nan)
        edge = 0.01
    elif kind == "chirp":
        f1, f2 = float(freqs_hz[0]), float(freqs_hz[-1])
        g = math.log(f2 / f1) / duration_s
        x = np.sin(TWO_PI * f1 * np.expm1(g * t) / g)
        inst = f1 * np.exp(g * t)
        edge = 0.01
    elif kind == "tones":
        seg = n // len(freqs_hz)
        x = np.zeros(n)
        inst = np.full(n, np.nan)
        edge = 0.002
        for j, f in enumerate(freqs_hz):
            s = slice(j * seg, (j + 1) * seg)
            tt = t[s] - t[s][0]
            x[s] = np.sin(TWO_PI * f * tt) * ramp(tt, edge) * ramp(tt[::-1], edge)
            inst[s] = f
    else:
        raise ValueError(f"experiment.sound = {kind!r}: allowed 'vowel', 'chirp', 'tones'")
    x = x * ramp(t, edge) * ramp(t[::-1], edge)
    return x / np.max(np.abs(x)), inst


def _write_wav(path: Path, samples, rate=WAV_RATE):
    from scipy.io import wavfile

    wavfile.write(path, rate, np.round(samples * 32767).astype(np.int16))


def stft_power(pressure, frame_steps: int, window_steps: int) -> np.ndarray:
    """|P_k|^2 (Pa^2), (n_frames, L/2 + 1): rfft of the Hann-windowed (L = window_steps)
    pressure around each frame centre (frames of frame_steps samples, zeros outside)."""
    L = int(window_steps)
    w = np.hanning(L)
    n_frames = pressure.size // frame_steps
    padded = np.concatenate([np.zeros(L), pressure, np.zeros(L)])
    out = np.empty((n_frames, L // 2 + 1))
    for j in range(n_frames):
        start = L + j * frame_steps + frame_steps // 2 - L // 2
        out[j] = np.abs(np.fft.rfft(padded[start:start + L] * w)) ** 2
    return out


def spectral_cochleagram(model, power, dt: float, window_steps: int) -> np.ndarray:
    """Quasi-stationary prediction of the frame mean squares of h (m^2), (n_frames, N-1),
    from :func:`stft_power` ``power``: sum_k |P_k|^2 |H(x, w_k)|^2 / (L sum w^2) (one-sided
    sum counted twice but for DC, Nyquist), H at the warped frequencies of the stepped
    chain. Exact for a stationary sound up to the window's leakage; onsets, build-up,
    ringing and the cochlear delay are not modelled."""
    from ..freqdomain import transfer_function
    from ..stepper import warped_frequency

    L = int(window_steps)
    omega = TWO_PI * np.fft.rfftfreq(L, dt)[1:]
    H2 = np.abs(transfer_function(model, warped_frequency(omega, dt)).h) ** 2  # (n_w, N-1)
    weight = np.full(omega.size, 2.0)
    if L % 2 == 0:
        weight[-1] = 1.0
    return (weight * power[:, 1:]) @ H2 / (L * np.sum(np.hanning(L) ** 2))


def _frame_mean(values, rate_hz: float, frame_s: float, n_frames: int) -> np.ndarray:
    """Mean of the finite ``values`` (sampled at rate_hz) in each frame; NaN if none."""
    idx = np.floor(np.arange(values.size) / rate_hz / frame_s).astype(int)
    ok = np.isfinite(values) & (idx < n_frames)
    sums = np.bincount(idx[ok], values[ok], minlength=n_frames)
    counts = np.bincount(idx[ok], minlength=n_frames)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / counts, np.nan)


def cochleagram(config, options: Options, progress) -> ExperimentResult:
    """Exp. 16: a generated sound (``sound``: vowel, chirp or tones; written as a 16-bit WAV
    at 44.1 kHz and read back through [input] type = "wav") into the passive model (C = 0)
    and into the config's active model ([activity], e.g. a self-tuned profile); the
    cochleagram is the mean square of h per frame of ``frame_s`` (the run's batch means,
    exact over every step), beside the quasi-stationary spectral prediction."""
    from ..inputs import read_wav
    from ..model import design

    sound = options.take("sound", "vowel", kind=str)
    duration = options.take("duration_s", 0.2, lo=1e-3, hi=60.0)
    f0 = options.take("f0_hz", 125.0, lo=20.0, hi=2000.0)
    freqs = options.take("freqs_hz", [300.0, 6000.0], lo=20.0, hi=20000.0)
    frame_s = options.take("frame_s", 1e-3, lo=1e-5, hi=1.0)
    window_s = options.take("window_s", 0.02, lo=1e-4, hi=1.0)
    run_dir = _run_dir_option(options)
    options.check_done()
    dt = config.simulation.dt
    frame_steps = int(round(frame_s / dt))
    if frame_steps < 1 or abs(frame_steps * dt - frame_s) > 1e-9 * frame_s:
        raise ValueError(f"experiment.frame_s = {frame_s}: must be a multiple of dt = {dt}")
    samples, inst = make_sound(sound, duration, f0_hz=f0, freqs_hz=freqs)
    active_model = design(config)
    passive_model = active_model.with_activity(np.zeros_like(active_model.C))
    runs, series = {}, {}
    with _run_folder(run_dir) as folder:
        wav = folder / f"{sound}-{duration:g}s.wav"
        _write_wav(wav, samples)
        x_read, rate = read_wav(str(wav))
        for name, act in (("passive", ['activity.type="none"']), ("active", [])):
            cfg = _with(config, act + ['input.type="wav"', f'input.path="{wav}"',
                                       "input.ramp_s=0.0", "simulation.burn_in=0.0",
                                       f"simulation.duration={duration!r}",
                                       f"output.batch={frame_s!r}", 'output.traces="none"'])
            data = timed_run(cfg, folder, f"cochleagram-{name}", progress)
            runs[name] = data
            series[name] = data["series"]["batch_mean_square"].mean(axis=2)
    table = runs["active"]["static"]["input_table"]      # Pa at 1/dt, as the runs heard it
    n_frames = series["passive"].shape[0]
    t_frame = (np.arange(n_frames) + 0.5) * frame_s
    window_steps = int(round(window_s / dt))
    power = stft_power(table, frame_steps, window_steps)[:n_frames]
    spec = {name: spectral_cochleagram(m, power, dt, window_steps)
            for name, m in (("passive", passive_model), ("active", active_model))}
    inst_frames = _frame_mean(inst, WAV_RATE, frame_s, n_frames)
    datasets = {
        "x": (active_model.x, "m", "BM positions"),
        "C": (active_model.C, "1", "activity of the active case"),
        "w_res_passive": (passive_model.w_res, "rad/s", "resonance, passive"),
        "w_res_active": (active_model.w_res, "rad/s", "resonance, active"),
        "frame_t": (t_frame, "s", "frame centres"),
        "td_passive": (series["passive"], "m^2", "time domain: frame mean square of h, passive"),
        "td_active": (series["active"], "m^2", "time domain: frame mean square of h, active"),
        "sp_passive": (spec["passive"], "m^2", "spectral quasi-stationary prediction, passive"),
        "sp_active": (spec["active"], "m^2", "spectral quasi-stationary prediction, active"),
        "sound": (x_read, "1", "the WAV samples as read back (full scale 1)"),
        "sound_rate": (rate, "Hz", "WAV sample rate"),
        "spectrogram_f": (np.fft.rfftfreq(window_steps, dt), "Hz", "spectrogram frequencies"),
        "spectrogram": (power, "Pa^2", "|STFT|^2 of the pressure the runs heard (Hann window "
                        "window_s, centred on each frame), (n_frames, n_f)"),
        "inst_freq": (inst_frames, "Hz", "instantaneous frequency per frame (NaN: none)"),
    }
    attrs = {"sound": sound, "frame_s": frame_s, "window_s": window_s,
             "level_db_spl": config.input.level_db_spl,
             "run_status": ",".join(runs[n]["checkpoint"]["status"] for n in runs)}
    summary = {"sound": sound, "n_frames": n_frames, "run_status": attrs["run_status"],
               "peak_ms_passive_m2": float(series["passive"].max()),
               "peak_ms_active_m2": float(series["active"].max())}
    return ExperimentResult(datasets, attrs, summary)
