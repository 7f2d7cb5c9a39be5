"""Frequency-domain solver: transfer functions, tone responses, mean-square heights.

All frequencies are angular (rad/s) unless a name ends in ``_hz``. Transfer
functions are per pascal of ear-canal pressure: H_n(w) = h~_n / P~_ec (m/Pa).
The tridiagonal system solved per frequency is documented in ``_freq.py``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import _freq, quadrature
from .kernels import impedance_at
from .model import Model
from .noise import NoiseSpectrum
from .params import TWO_PI

P_REF = 20e-6  # Pa, 0 dB SPL (RMS)


def freq_args(model: Model) -> _freq.FreqArgs:
    t = model.terms
    mech = np.array([model.a_bm, model.sigma_bm, model.a_ow, model.sigma_ow, model.xi_ow,
                     model.w_ow, model.G_me])
    return _freq.FreqArgs(model.K, model.xi, model.C, t.c, t.r, t.scale, t.dscale, mech,
                          model.tm)


class TransferFunction(NamedTuple):
    omega: np.ndarray  # rad/s, shape (n_w,)
    h: np.ndarray      # m/Pa, complex, shape (n_w, M): BM displacement per P_ec
    ow: np.ndarray     # m/Pa, complex, shape (n_w,): OW displacement per P_ec


def transfer_function(model: Model, omega) -> TransferFunction:
    """H_n(w) for every BM point at the angular frequencies ``omega`` (rad/s, > 0)."""
    omega = np.atleast_1d(np.asarray(omega, float))
    if np.any(omega <= 0) or not np.all(np.isfinite(omega)):
        raise ValueError("omega: frequencies must be finite and > 0 rad/s")
    h = np.empty((omega.size, model.x.size), complex)
    ow = np.empty(omega.size, complex)
    _freq.transfer(omega, freq_args(model), h, ow)
    return TransferFunction(omega, h, ow)


class ToneResponse(NamedTuple):
    freq_hz: float
    x: np.ndarray          # m
    amplitude: np.ndarray  # m, peak BM displacement for the given tone
    phase: np.ndarray      # rad, phase of h relative to P_ec, unwrapped along x
    level_db_spl: float


def tone_response(model: Model, freq_hz: float, level_db_spl: float = 0.0) -> ToneResponse:
    """Steady-state response to P_ec = sqrt(2) P_ref 10^(L/20) cos(2 pi f t)."""
    if not np.isfinite(freq_hz) or freq_hz <= 0:
        raise ValueError(f"freq_hz = {freq_hz!r}: must be > 0")
    H = transfer_function(model, TWO_PI * freq_hz).h[0]
    peak = np.sqrt(2) * P_REF * 10 ** (level_db_spl / 20)
    return ToneResponse(freq_hz, model.x, peak * np.abs(H), np.unwrap(np.angle(H)),
                        level_db_spl)


def _impedance_at(model: Model, omega) -> np.ndarray:
    """Z(x_n, omega[i, n]) (1/s^2) of either model family, omega (k, M)."""
    if model.family != "box":
        return model.impedance_at(omega)
    return impedance_at(model.K, model.xi, model.C, model.terms, omega)


def stability_criterion(model: Model, n_grid: int = 2000):
    """Analytic criterion for extended modes, per BM point: unstable where
    Im Z(x, w) < 0 for some 0 < w < w_res(x). Returns (unstable (M,) bool,
    w_worst (M,) rad/s: the w of most negative Im Z, NaN where stable)."""
    u = np.linspace(0, 1, n_grid + 1)[1:-1]
    w = u[:, None] * model.w_res[None, :]
    im = _impedance_at(model, w).imag
    unstable = (im < 0).any(axis=0)
    worst = w[np.argmin(im, axis=0), np.arange(model.x.size)]
    return unstable, np.where(unstable, worst, np.nan)


class MeanSquare(NamedTuple):
    x: np.ndarray          # m
    value: np.ndarray      # m^2, <h_n^2>
    rel_error: np.ndarray  # 1, quadrature error estimate per point
    n_evaluations: int     # tridiagonal solves used
    panels: tuple          # final quadrature panels (a, b, w_max), for mean_square_jvp


def resonance_net_friction(model: Model) -> np.ndarray:
    """u_n = Xi_net(x_n, w_res(x_n)) = Im Z / (xi_n w_res) (1, signed): the local net
    friction at resonance, 1 when passive, 1 - f under C_100f."""
    z = _impedance_at(model, model.w_res[None, :])[0]
    return z.imag / (model.xi * model.w_res)


def local_half_width(model: Model) -> np.ndarray:
    """gamma_n = |Im Z(x_n, w_res)| / (2 w_res) (rad/s): half-width of the local resonance."""
    return 0.5 * model.xi * np.abs(resonance_net_friction(model))


DENSE_POLES_MAX_STATES = 1200  # up to this state size all eigenvalues come from dense eig
MISSING_ROUNDS = 10            # rounds of deflated search for modes still missing


def _merge(lam: np.ndarray, rtol: float = 1e-8) -> np.ndarray:
    """Oscillating eigenvalues (Im > 0), duplicates merged, sorted by Im."""
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(lam.imag)]
    if lam.size < 2:
        return lam
    new = np.concatenate([[True], np.abs(np.diff(lam)) > rtol * np.abs(lam[1:])])
    return lam[new]


def _newton(model, w0, cap, known, tol):
    out = np.empty_like(w0)
    ok = np.empty(w0.size, np.bool_)
    _freq.newton_roots(w0, cap, np.ascontiguousarray(known, complex), freq_args(model), tol,
                       60, out, ok)
    return out[ok]


def oscillating_poles(model: Model, guesses=None, *, tol: float = 1e-12) -> np.ndarray:
    """Oscillating eigenvalues lambda (1/s) of J found as roots w = -i lambda of the
    frequency-domain determinant by Newton (O(N) per evaluation, see ``_freq.py``).

    Starts from ``guesses`` (eigenvalues, e.g. of a nearby model) or, by default,
    from each segment's uncoupled resonant root and the OW resonance. Each start is
    held within half a neighbour spacing, so it converges to its nearest root.
    """
    from .eigen import uncoupled_eigenvalues

    free_last = guesses is None
    if guesses is None:
        # the OW mode is strongly coupled and far from its local resonance: start it free
        guesses = np.concatenate([uncoupled_eigenvalues(model).resonant,
                                  [-0.5 * model.xi_ow + 1j * model.w_ow]])
    w0 = np.ascontiguousarray(-1j * np.asarray(guesses, complex))
    srt = np.sort(w0.real)
    gaps = np.diff(srt) if srt.size > 1 else np.array([srt[0]])
    cap = 0.5 * np.interp(w0.real, 0.5 * (srt[1:] + srt[:-1]) if srt.size > 1 else srt, gaps)
    cap = np.maximum(cap, 1e-3 * np.abs(w0))
    if free_last:
        cap[-1] = np.inf
    return _merge(1j * _newton(model, w0, cap, np.zeros(0, complex), tol))


def resonance_poles(model: Model, *, previous=None, extended=None):
    """(oscillating eigenvalues (1/s), complete).

    Small J: dense. Otherwise the extended modes (``extended``, else from
    :func:`timesim.eigen.stability_fast`) merged with :func:`oscillating_poles`
    started from ``previous`` (eigenvalues of a nearby model, e.g. the last
    self-tuning iterate) or from the uncoupled roots; modes still missing (the OW
    mode, typically; on strongly tuned grids also a mode beside an apex resonance)
    are sought by deflated Newton (:func:`_missing_starts`). ``complete``: at least N
    oscillating modes (one per BM segment and the OW) were found.
    """
    from .statespace import jacobian, layout

    # Neely-Kim: dense always (the Newton route seeds one root per element, it has two)
    if layout(model).n_states <= DENSE_POLES_MAX_STATES or model.family != "box":
        return _merge(np.linalg.eigvals(jacobian(model)[0])), True
    if extended is None:
        from .eigen import stability_fast
        extended = stability_fast(model).extended
    guesses = None
    if previous is not None:
        previous = np.asarray(previous, complex)
        guesses = previous[previous.imag > model.w_res_last]
    lam = _merge(np.concatenate([extended, oscillating_poles(model, guesses)]))
    for _ in range(MISSING_ROUNDS):
        missing = model.N - lam.size
        if missing <= 0:
            break
        start = _missing_starts(model, lam, missing + 2)
        w = _newton(model, start, np.full(start.size, np.inf), -1j * lam, 1e-12)
        more = _merge(np.concatenate([lam, 1j * w]))
        if more.size == lam.size:
            break
        lam = more
    return lam, lam.size >= model.N


def _missing_starts(model: Model, lam: np.ndarray, k: int) -> np.ndarray:
    """Starts w (rad/s) for a deflated search of modes missing from ``lam``: the OW
    resonance, the k uncoupled resonant roots farthest (relative to |lambda|) from
    every mode found, and the midpoints of the 4k widest gaps between consecutive
    localized modes (relative to the uncoupled roots' local spacing; coupling
    widens some gaps where no mode is missing, hence more of these)."""
    from .eigen import uncoupled_eigenvalues

    free = uncoupled_eigenvalues(model).resonant
    ow = np.array([model.w_ow + 0.5j * model.xi_ow])
    loc = lam[lam.imag > model.w_res_last]
    if loc.size < 2 or free.size < 2:
        return np.concatenate([ow, -1j * free])
    j = np.clip(np.searchsorted(lam.imag, free.imag), 1, lam.size - 1)
    gap = np.minimum(np.abs(free - lam[j - 1]), np.abs(free - lam[j])) / np.abs(free)
    far = free[np.argsort(-gap)[:k]]
    fs = np.sort(free.imag)
    mid = 0.5 * (loc[1:] + loc[:-1])
    spacing = np.interp(mid.imag, 0.5 * (fs[1:] + fs[:-1]), np.diff(fs))
    wide = mid[np.argsort(-np.diff(loc.imag) / spacing)[:4 * k]]
    return np.concatenate([ow, -1j * far, -1j * wide])


def mean_square_height(model: Model, spectrum: NoiseSpectrum, *, tol: float = 1e-4,
                       poles=None, complete: bool = True) -> MeanSquare:
    """<h_n^2> = (1/2pi) int S(w) |H_n(w)|^2 dw over all real w, to relative ``tol``.

    ``poles``: the oscillating eigenvalues (1/s) whose resonance peaks the quadrature
    must resolve, default :func:`resonance_poles`. If they are not known to be
    ``complete``, the band of local resonances is also filled at a density set by
    the local net friction, narrowed by a bound on fluid loading (slower, but safe).
    """
    if poles is None:
        poles, complete = resonance_poles(model)
    poles = _merge(np.asarray(poles, complex))
    if np.any(poles.real >= 0):
        raise ValueError(f"mean_square_height: the model is unstable (max growth rate "
                         f"{poles.real.max():.3g} 1/s); <h^2> is infinite")
    floor = 1e-6 * float(np.min(model.xi)) + 1e-9
    band = None
    if not complete:
        # fluid loading narrows coupled peaks below the local half-width on coarse
        # grids (measured x0.74 at N = 200, x0.95 at N = 1000); this bounds it.
        loading = 1.0 / (1.0 + 2.0 / (model.a_bm * model.sigma_bm))
        band = (model.w_res, np.maximum(loading * local_half_width(model), floor))
    src = [(lam.imag, max(-lam.real, floor)) for lam in poles]
    w_max = 10.0 * float(np.max(model.w_res))
    edges = quadrature.initial_panels(src, w_max, band=band, kappa=8.0)
    integral, rel, n, panels = quadrature.integrate(freq_args(model), spectrum, edges, w_max,
                                                    tol=tol)
    return MeanSquare(model.x, spectrum.sigma ** 2 * integral / np.pi, rel, n, panels)


def mean_square_jvp(model: Model, spectrum: NoiseSpectrum, ms: MeanSquare, dC) -> np.ndarray:
    """Directional derivatives of <h_n^2> (m^2 per unit C) along dC, shape (M,) or
    (M, k) for k directions: the exact derivative of the quadrature sum of ``ms``
    (computed for ``model``) on its final panels, one extra substitution per node and
    direction. Accurate to about the quadrature's tolerance relative to the peaks."""
    if model.family != "box":
        raise NotImplementedError(f"mean_square_jvp: family {model.family!r}: only the box "
                                  "model's C enters through the kernel g~")
    dC = np.asarray(dC, float)
    V = dC[:, None] if dC.ndim == 1 else dC
    if V.shape[0] != model.x.size:
        raise ValueError(f"mean_square_jvp: dC has {V.shape[0]} rows; need N - 1 = "
                         f"{model.x.size}")
    d = quadrature.integrate_jvp(freq_args(model), spectrum, ms.panels, V)
    d *= spectrum.sigma ** 2 / np.pi
    return d[:, 0] if dC.ndim == 1 else d
