"""Resonance with activity and the friction-cancelling activity C_100f.

Both solve a scalar equation per BM point, F_n(w) = 0, by a log-spaced scan
around the passive resonance (factor 4 either way) that brackets the root
nearest to it, then bisection to machine precision (vectorised over points):

* resonance, for a given C:   Re Z(x, w) = K - w^2 + C Re g~(x, w) = 0;
* C_100f, self-consistently:  C(w) = -f xi w / Im g~(x, w) and Re Z(x, w; C(w)) = 0,
  i.e. K - w^2 - f xi w Re g~ / Im g~ = 0; with ``resonance = "passive"`` the
  same formula for C is evaluated at w = w_res_pas instead.
"""
from __future__ import annotations

import numpy as np

from timesim.model.kernels import KernelTerms, kernel_response_at

_SCAN = np.exp(np.linspace(np.log(0.25), np.log(4.0), 801))


def _bracket_and_bisect(F, w_ref: np.ndarray, x: np.ndarray, what: str,
                        pole=None) -> np.ndarray:
    """Root of F(w) (vectorised over points) nearest to w_ref; raises if none."""
    grid = _SCAN[:, None] * w_ref[None, :]
    vals = F(grid)
    change = np.sign(vals[:-1]) * np.sign(vals[1:]) <= 0
    if pole is not None:  # a sign change through a pole of F is not a root
        pv = pole(grid)
        change &= np.sign(pv[:-1]) == np.sign(pv[1:])
    dist = np.abs(np.log(_SCAN[:-1] * _SCAN[1:]) / 2)[:, None] * np.ones_like(vals[:-1])
    dist[~change] = np.inf
    j = np.argmin(dist, axis=0)
    bad = ~np.isfinite(dist[j, np.arange(w_ref.size)])
    if bad.any():
        i = np.flatnonzero(bad)
        raise ValueError(f"no {what} found within a factor 4 of the passive resonance at "
                         f"{i.size} BM point(s), first at x = {x[i[0]]:.4g} m; the activity "
                         "is too strong or the kernel has no resonance there")
    lo, hi = grid[j, np.arange(w_ref.size)], grid[j + 1, np.arange(w_ref.size)]
    flo = F(lo)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        fm = F(mid)
        left = np.sign(fm) == np.sign(flo)
        lo, flo = np.where(left, mid, lo), np.where(left, fm, flo)
        hi = np.where(left, hi, mid)
        if np.all(hi - lo <= 4 * np.finfo(float).eps * hi):
            break
    return 0.5 * (lo + hi)


def resonance_frequency(K, C, terms: KernelTerms, x) -> np.ndarray:
    """w_res(x) (rad/s) with activity C: the root of Re Z(x, w) = 0 nearest sqrt(K)."""
    K, C = np.asarray(K, float), np.asarray(C, float)

    def F(w):
        return K - w * w + C * kernel_response_at(terms, w).real

    return _bracket_and_bisect(F, np.sqrt(K), x, "resonance (Re Z = 0)")


def cancelling_activity(K, xi, terms: KernelTerms, x, f,
                        resonance: str = "self_consistent"):
    """C_100f(x) and the resonance w_res (rad/s) it produces.

    Returns ``(C, w_res)``; C cancels the fraction f (scalar or one per point) of
    the local friction xi at w_res.
    """
    K, xi, f = np.asarray(K, float), np.asarray(xi, float), np.asarray(f, float)

    def C_at(w):
        g = kernel_response_at(terms, w)
        with np.errstate(divide="ignore", invalid="ignore"):
            return -f * xi * w / g.imag, g

    if np.all(f == 0):
        return np.zeros_like(K), np.sqrt(K)
    if resonance == "passive":
        C = _finite_or_raise(C_at(np.sqrt(K))[0], x)
        return C, resonance_frequency(K, C, terms, x)

    def F(w):
        C, g = C_at(w)
        # where Im g = 0 on the scan, C is inf and F may be nan: not a sign change
        with np.errstate(invalid="ignore"):
            return K - w * w + C * g.real

    w_res = _bracket_and_bisect(F, np.sqrt(K), x, "self-consistent resonance",
                                pole=lambda w: kernel_response_at(terms, w).imag)
    return _finite_or_raise(C_at(w_res)[0], x), w_res


def _finite_or_raise(C, x):
    bad = ~np.isfinite(C)
    if bad.any():
        raise ValueError(f"Im g~ = 0 at the resonance of x = {x[bad][0]:.4g} m: no finite "
                         "C cancels friction there with this kernel")
    return C
