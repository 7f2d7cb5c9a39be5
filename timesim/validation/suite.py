"""Validation of the time domain against the spectral solvers: ``timesim validate CONFIG``.

``validate(config, quick=False)`` steps the model of ``config`` with the
time-domain stepper (:mod:`timesim.timedomain.stepper`) and compares the results
with the eigen and frequency-domain solvers. It returns a list of :class:`Check`,
each with the measured and expected value, a tolerance derived from an error
estimate (none is hand-picked) and a pass flag. Every reference needs the dense
one-step map of the stepped chain (:class:`~timesim.validation.common.Chain`), so
the checks run on a grid of ``N = min(N_config, 40)`` points (``quick``, what CI
runs) or ``min(N_config, 200)`` (full); ``n_points`` overrides. The step is the
config's ``[simulation] dt``, the seed its ``seed``.

Checks (``Check.name`` prefixes), one module each:

1. ``mean square`` (:mod:`~timesim.validation.noise`): <h_n^2> under white and
   coloured noise, from an exact stationary draw, vs
   :func:`timesim.solvers.freqdomain.mean_square_height`; tolerance 4 standard
   errors (batch means, never below the exact one from the chain's integrated
   autocorrelation time) plus the quadrature's error estimate.
2. ``free response`` (:mod:`~timesim.validation.free_response`): the fitted rate of
   a start on Re(v), v an eigenvector of J, vs ``discrete_rate(lambda, dt)``.
3. ``tone`` (:mod:`~timesim.validation.tone`): steady-state amplitude and phase vs
   ``transfer_function`` at the warped frequency (2/dt) tan(w dt/2).
4. ``adaptation`` (:mod:`~timesim.validation.adaptation`): the online rule started
   at the spectral fixed point C_50 of the target h0 = sqrt(<h^2>(C_50)).
5. ``PSD`` (:mod:`~timesim.validation.noise`, the runs of check 1): band-averaged
   Welch estimates vs the exact expectation of the estimator, within chi-square
   intervals at a family-wise level of 2 Phi(-4).

Stochastic checks use fixed seeds, so a run is deterministic; the tolerances are
still statistical statements (4 sigma, or its chi-square equivalent). Method and
tolerances of every check: docs/validation.md (``timesim validate``).
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from timesim.constants import TWO_PI
from timesim.validation.adaptation import check_adaptation
from timesim.validation.common import BUDGET, FULL_N, QUICK_N, Check, Chain, skipped_check
from timesim.validation.free_response import check_free_response
from timesim.validation.noise import noise_checks
from timesim.validation.tone import check_tone


# --------------------------------------------------------------------------- driver

def _load(config):
    from timesim.config.loader import load_config
    from timesim.config.specs import Config

    if isinstance(config, Config):
        return config
    return load_config(config)


def validate(config, *, quick: bool = False, n_points: int | None = None,
             progress=None) -> list[Check]:
    """Run every check for ``config`` (a :class:`~timesim.config.specs.Config` or a TOML
    path).

    ``quick``: N = min(N, 40) and short runs (CI, ~1 min); otherwise N = min(N, 200)
    and long runs (minutes). ``n_points`` sets N directly (the dense references grow
    as N^3). ``progress(message)`` is called between stages. Checks that cannot run
    (an unstable model has no stationary state; no adaptation module) are returned
    with ``skipped = True``.
    """
    from timesim.model import design
    from timesim.model.noise import noise_spectrum
    from timesim.config.specs import NoiseSpec
    from timesim.timedomain.stepper import design_stepper

    progress = progress or (lambda msg: None)
    cfg = _load(config)
    N = n_points or min(cfg.model.N, QUICK_N if quick else FULL_N)
    cfg = replace(cfg, model=replace(cfg.model, N=int(N)))
    model = design(cfg)
    dt = cfg.simulation.dt
    seed = cfg.simulation.seed
    budget = BUDGET[bool(quick)]
    co = design_stepper(model, dt)
    t0 = time.perf_counter()
    checks = []
    white = noise_spectrum(replace(cfg.noise, color="white"))
    chain = Chain(model, co, sigma=white.sigma)
    checks += check_free_response(model, co, chain, budget, progress)
    stable = chain.max_multiplier() < 1
    why = (f"the model is unstable (largest one-step multiplier "
           f"{chain.max_multiplier():.12g}): no stationary or steady state")
    if stable:
        checks += noise_checks("white noise", model, co, chain, white, None, seed, 0, quick,
                                budget, progress)
        color = cfg.noise.color if cfg.noise.color != "white" else "pink"
        try:
            from timesim.timedomain.inputs import shaping_filter
            colored = noise_spectrum(NoiseSpec(color=color, level=cfg.noise.level,
                                               f_lo_hz=cfg.noise.f_lo_hz,
                                               f_hi_hz=cfg.noise.f_hi_hz))
            filt = shaping_filter(colored, dt)
        except ImportError as e:  # pragma: no cover
            filt = None
            checks.append(skipped_check(f"mean square, {color} noise", f"no shaping filter ({e})"))
        if filt is not None:
            cchain = Chain(model, co, filt, sigma=colored.sigma)
            checks += noise_checks(f"{color} noise", model, co, cchain, colored, filt, seed,
                                    1, quick, budget, progress)
        inp = cfg.input
        if inp.type == "tone":
            freqs = [inp.freq_hz]
        else:
            L = cfg.model.L
            freqs = [round(float(np.interp(f * L, model.x, model.w_res)) / TWO_PI)
                     for f in (0.3, 0.65)]
        for fz in freqs:
            checks += check_tone(model, co, chain, fz, inp.level_db_spl, inp.ramp_s, budget,
                                  progress)
    else:
        for name in ("mean square", "PSD", "tone"):
            checks.append(skipped_check(name, why))
    if not model.fixed_activity:
        checks += check_adaptation(model, cfg, white, seed, quick, budget, progress)
    else:
        checks.append(skipped_check("adaptation", f"family {model.family!r}: its activity gamma is "
                            "a fixed parameter (no adaptation loop)"))
    progress(f"validation done in {time.perf_counter() - t0:.1f} s")
    return checks
