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
    p = model.config.model
    t = model.terms
    mech = np.array([model.a_bm, p.sigma_bm, model.a_ow, p.sigma_ow, p.xi_ow, p.w_ow, p.G_me])
    return _freq.FreqArgs(model.K, model.xi, model.C, t.c, t.r, t.scale, t.dscale, mech)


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


def stability_criterion(model: Model, n_grid: int = 2000):
    """Analytic criterion for extended modes, per BM point: unstable where
    Im Z(x, w) < 0 for some 0 < w < w_res(x). Returns (unstable (M,) bool,
    w_worst (M,) rad/s: the w of most negative Im Z, NaN where stable)."""
    u = np.linspace(0, 1, n_grid + 1)[1:-1]
    w = u[:, None] * model.w_res[None, :]
    im = impedance_at(model.K, model.xi, model.C, model.terms, w).imag
    unstable = (im < 0).any(axis=0)
    worst = w[np.argmin(im, axis=0), np.arange(model.x.size)]
    return unstable, np.where(unstable, worst, np.nan)


class MeanSquare(NamedTuple):
    x: np.ndarray          # m
    value: np.ndarray      # m^2, <h_n^2>
    rel_error: np.ndarray  # 1, quadrature error estimate per point
    n_evaluations: int     # tridiagonal solves used


def local_half_width(model: Model) -> np.ndarray:
    """gamma_n = |Im Z(x_n, w_res)| / (2 w_res) (rad/s): half-width of the local resonance."""
    z = impedance_at(model.K, model.xi, model.C, model.terms, model.w_res[None, :])[0]
    return np.abs(z.imag) / (2 * model.w_res)


DENSE_POLES_MAX_STATES = 1200  # up to this state size all eigenvalues guide the quadrature


def mean_square_height(model: Model, spectrum: NoiseSpectrum, *, tol: float = 1e-4,
                       poles=None) -> MeanSquare:
    """<h_n^2> = (1/2pi) int S(w) |H_n(w)|^2 dw over all real w, to relative ``tol``.

    ``poles``: eigenvalues (1/s) whose resonance peaks the quadrature must resolve.
    By default: all of them (dense, cheap) when J has at most
    ``DENSE_POLES_MAX_STATES`` states, else the extended modes from
    :func:`timesim.eigen.stability_fast`, the localized peaks being placed from the
    local net friction (narrowed by a fluid-loading bound, see below).
    """
    loading = 1.0
    if poles is None:
        from .statespace import jacobian, layout
        if layout(model).n_states <= DENSE_POLES_MAX_STATES:
            poles = np.linalg.eigvals(jacobian(model)[0])
        else:
            from .eigen import stability_fast
            poles = stability_fast(model).extended
            # Fluid loading narrows coupled localized peaks below the local half-width
            # on coarse grids (measured x0.74 at N = 200, x0.95 at N = 1000); this
            # factor bounds that narrowing from below.
            loading = 1.0 / (1.0 + 2.0 / (model.a_bm * model.config.model.sigma_bm))
    poles = np.asarray(poles, complex)
    poles = poles[poles.imag > 0]
    if np.any(poles.real >= 0):
        raise ValueError(f"mean_square_height: the model is unstable (max growth rate "
                         f"{poles.real.max():.3g} 1/s); <h^2> is infinite")
    floor = 1e-6 * float(np.min(model.xi)) + 1e-9
    gamma = np.maximum(loading * local_half_width(model), floor)
    src = [(lam.imag, max(-lam.real, floor)) for lam in poles]
    w_max = 10.0 * float(np.max(model.w_res))
    edges = quadrature.initial_panels(model.w_res, gamma, src, w_max, kappa=2.0)
    integral, rel, n = quadrature.integrate(freq_args(model), spectrum, edges, w_max, tol=tol)
    return MeanSquare(model.x, spectrum.sigma ** 2 * integral / np.pi, rel, n)
