"""Stability threshold of the exponential kernel in its rate alpha (r = alpha w_res_pas),
by bisection on the sign of the largest eigenvalue growth rate (docs/validation.md).

A model is unstable when some eigenvalue of J has Re lambda >= 0 (the verdict of
:mod:`timesim.solvers.eigen`); the bisection keeps a bracket [alpha_lo, alpha_hi]
whose two ends have opposite verdicts and halves it in log alpha.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from timesim.config.checks import check_choice, check_integer, fail
from timesim.config.specs import ActivitySpec, Config, KernelSpec
from timesim.model import Model, design
from timesim.solvers.eigen import stability_fast
from timesim.solvers.mode_analysis import max_growth

ROUTES = ("fast", "dense")
RESONANCES = ("self_consistent", "passive")


@dataclass(frozen=True)
class AlphaThreshold:
    """Bracket of the exponential kernel's stability threshold in alpha (1).

    ``growth_lo``, ``growth_hi`` (1/s) are the largest growth rates max Re lambda of
    the models at ``alpha_lo`` and ``alpha_hi``; exactly one of them is >= 0
    (unstable). ``alpha_hi / alpha_lo <= 1 + rtol``. ``n_evaluations`` counts the eigen
    verdicts computed, both initial ends included.
    """

    alpha_lo: float
    alpha_hi: float
    growth_lo: float
    growth_hi: float
    n_evaluations: int
    f: float
    N: int
    resonance: str
    route: str


def largest_growth(model: Model, route: str = "fast") -> float:
    """max Re lambda (1/s) over the eigenvalues of J that ``route`` computes: "dense"
    all of them; "fast" those :func:`~timesim.solvers.eigen.stability_fast` finds (every
    extended mode, the real ones in its disc, the localized ones near its probes)."""
    check_choice("largest_growth", "route", route, ROUTES)
    if route == "dense":
        return max_growth(model)
    s = stability_fast(model)
    found = np.concatenate([s.non_oscillating, s.extended.real, s.localized.real])
    return float(found.max())


def _exponential_config(config: Config, alpha: float, f: float, resonance: str,
                        N: int) -> Config:
    """``config`` with the kernel exponential(alpha), the activity C_100f (``f``,
    ``resonance``; the config's inactive band kept) and N grid points. Its ``text`` is
    empty: the result is not the file it came from."""
    activity = ActivitySpec(type="cancel", f=f, resonance=resonance,
                            inactive=config.activity.inactive)
    return replace(config, model=replace(config.model, N=N),
                   kernel=KernelSpec(type="exponential", alpha=alpha), activity=activity,
                   text="")


def exponential_threshold(config: Config, f: float, *, resonance: str | None = None,
                          N: int | None = None, bracket=(1.0, 100.0), rtol: float = 0.01,
                          route: str = "fast") -> AlphaThreshold:
    """Bisect the exponential kernel's rate alpha (1) for the sign change of the largest
    growth rate (:func:`largest_growth`) at C = C_100f.

    ``config``: a box-family config with an exponential kernel (its alpha is replaced);
    the rest of it (variant, mechanics, stiffness noise, inactive band) is kept. ``f``
    in (0, 1); ``resonance`` and ``N`` default to the config's. ``bracket`` = (lo, hi),
    0 < lo < hi, must have opposite verdicts at its ends; it is halved geometrically
    until hi / lo <= 1 + ``rtol``.
    """
    c = "exponential_threshold"
    if config.model.family != "box":
        raise ValueError(f"{c}: config has [model] family = {config.model.family!r}; "
                         'needs family = "box" (the exponential kernel is a box-model kernel)')
    if config.kernel.type != "exponential":
        raise ValueError(f"{c}: config has [kernel] type = {config.kernel.type!r}; "
                         'needs type = "exponential"')
    if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0 < f < 1:
        fail(c, "f", f, "must be a number in (0, 1), the fraction of friction cancelled")
    resonance = config.activity.resonance if resonance is None else resonance
    check_choice(c, "resonance", resonance, RESONANCES)
    N = config.model.N if N is None else N
    check_integer(c, "N", N, 4)
    check_choice(c, "route", route, ROUTES)
    if isinstance(rtol, bool) or not isinstance(rtol, (int, float)) or not 0 < rtol < 1:
        fail(c, "rtol", rtol, "must be a number in (0, 1)")
    try:
        lo, hi = (float(v) for v in bracket)
    except (TypeError, ValueError):
        fail(c, "bracket", bracket, "must be two numbers (lo, hi)")
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        fail(c, "bracket", bracket, "must be finite with 0 < lo < hi")

    def growth(alpha):
        return largest_growth(design(_exponential_config(config, alpha, f, resonance, N)),
                              route)

    g_lo, g_hi = growth(lo), growth(hi)
    n = 2
    if (g_lo >= 0) == (g_hi >= 0):
        fail(c, "bracket", bracket, f"has the same verdict at both ends (largest growth "
             f"rates {g_lo:.4g} and {g_hi:.4g} 1/s, >= 0 unstable); widen it")
    while hi / lo > 1 + rtol:
        mid = math.sqrt(lo * hi)
        g = growth(mid)
        n += 1
        if (g >= 0) == (g_lo >= 0):
            lo, g_lo = mid, g
        else:
            hi, g_hi = mid, g
    return AlphaThreshold(lo, hi, g_lo, g_hi, n, float(f), N, resonance, route)
