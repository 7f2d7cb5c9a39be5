"""Frequency-domain solver: transfer functions, tone responses, mean-square heights.

All frequencies are angular (rad/s) unless a name ends in ``_hz``. Transfer
functions are per pascal of ear-canal pressure: H_n(w) = h~_n / P~_ec (m/Pa).
The tridiagonal system solved per frequency is documented in ``frequency_kernels.py``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from timesim.constants import P_REF, TWO_PI
from timesim.model import Model
from timesim.model.noise import NoiseSpectrum
from timesim.solvers import frequency_kernels, quadrature
from timesim.solvers.frequency_kernels import freq_args
from timesim.solvers.poles import merge_oscillating, resonance_poles


class TransferFunction(NamedTuple):
    """H_n(w) = h_n / P_ec (m/Pa) per BM point, and d_ow / P_ec, at the angular frequencies
    omega."""
    omega: np.ndarray  # rad/s, shape (n_w,)
    h: np.ndarray      # m/Pa, complex, shape (n_w, n_bm): BM displacement per P_ec
    ow: np.ndarray     # m/Pa, complex, shape (n_w,): OW displacement per P_ec


def _positive_omega(omega) -> np.ndarray:
    """``omega`` as a 1-D float array, refused unless every entry is finite and > 0."""
    omega = np.atleast_1d(np.asarray(omega, float))
    if omega.ndim != 1:
        raise ValueError(f"omega: has shape {omega.shape}; need a 1-D list of frequencies")
    bad = ~(np.isfinite(omega) & (omega > 0))
    if bad.any():
        raise ValueError(f"omega = {float(omega[bad][0])!r} (entry {np.flatnonzero(bad)[0]}): "
                         "frequencies must be finite and > 0 rad/s")
    return omega


def transfer_function(model: Model, omega) -> TransferFunction:
    """H_n(w) for every BM point at the angular frequencies ``omega`` (rad/s, > 0)."""
    omega = _positive_omega(omega)
    h = np.empty((omega.size, model.x.size), complex)
    ow = np.empty(omega.size, complex)
    frequency_kernels.transfer(omega, freq_args(model), h, ow)
    return TransferFunction(omega, h, ow)


class ToneResponse(NamedTuple):
    """Steady-state response to a pure tone: peak amplitude (m) and phase (rad) along x."""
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


CRITERION_POINTS = ("all", "apex")


def stability_criterion(model: Model, n_grid: int = 2000, *, at: str = "all"):
    """Analytic criterion for extended modes, per BM point: unstable where
    Im Z(x, w) < 0 for some 0 < w < w_res(x), sampled at w = (k / n_grid) w_res(x),
    k = 1 .. n_grid - 1. Returns (unstable bool, w_worst rad/s: the w of most negative
    Im Z, NaN where stable), of shape (n_bm,) for ``at = "all"`` and (1,) for
    ``at = "apex"``, the apex-most BM point x_{N-1} = L - dx alone (the point x = L is
    the helicotrema, p = 0, with no BM element; the same point sets ``w_res_last``)."""
    if at not in CRITERION_POINTS:
        raise ValueError(f"stability_criterion: at = {at!r}; allowed: "
                         f"{', '.join(map(repr, CRITERION_POINTS))}")
    u = np.linspace(0, 1, n_grid + 1)[1:-1]
    w = u[:, None] * model.w_res[None, :]
    im = model.impedance_at(w).imag
    if at == "apex":
        w, im = w[:, -1:], im[:, -1:]
    unstable = (im < 0).any(axis=0)
    worst = w[np.argmin(im, axis=0), np.arange(w.shape[1])]
    return unstable, np.where(unstable, worst, np.nan)


class MeanSquare(NamedTuple):
    """<h_n^2> (m^2) per BM point with its quadrature error estimate."""
    x: np.ndarray          # m
    value: np.ndarray      # m^2, <h_n^2>
    rel_error: np.ndarray  # 1, quadrature error estimate per point
    n_evaluations: int     # tridiagonal solves used
    panels: tuple          # final quadrature panels (a, b, w_max), for mean_square_jvp


def _relative_friction(model: Model, z: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Xi_net = Im Z / (xi w) (1) of impedances z (1/s^2) at the frequencies w (rad/s),
    z and w broadcast against the BM points on their last axis."""
    return z.imag / (model.xi * w)


def net_friction_map(model: Model, omega) -> np.ndarray:
    """Xi_net(x_n, w) = Im Z(x_n, w) / (xi(x_n) w) (1, signed), shape (len(omega), n_bm):
    the net friction (passive friction plus the hair cells' contribution) relative to
    the passive friction xi(x_n), at the BM points x_n = ``model.x`` and the angular
    frequencies ``omega`` (rad/s, finite, > 0). 1 where C = 0; < 0 where the place pumps
    energy in at w. Times ``model.xi`` it is the net friction per unit mass (1/s)."""
    omega = _positive_omega(omega)
    return _relative_friction(model, model.impedance(omega), omega[:, None])


def resonance_net_friction(model: Model) -> np.ndarray:
    """u_n = Xi_net(x_n, w_res(x_n)) (1, signed): the local net friction at resonance,
    1 when passive, 1 - f under C_100f."""
    w = model.w_res[None, :]
    return _relative_friction(model, model.impedance_at(w), w)[0]


def local_half_width(model: Model) -> np.ndarray:
    """gamma_n = |Im Z(x_n, w_res)| / (2 w_res) (rad/s): half-width of the local resonance."""
    return 0.5 * model.xi * np.abs(resonance_net_friction(model))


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
    poles = merge_oscillating(np.asarray(poles, complex))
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
    """Directional derivatives of <h_n^2> (m^2 per unit C) along dC, shape (n_bm,) or
    (n_bm, k) for k directions: the exact derivative of the quadrature sum of ``ms``
    (computed for ``model``) on its final panels, one extra substitution per node and
    direction. Accurate to about the quadrature's tolerance relative to the peaks."""
    if model.fixed_activity:
        raise NotImplementedError(f"mean_square_jvp: family {model.family!r}: its activity "
                                  "is a fixed parameter")
    dC = np.asarray(dC, float)
    V = dC[:, None] if dC.ndim == 1 else dC
    if V.shape[0] != model.x.size:
        raise ValueError(f"mean_square_jvp: dC has {V.shape[0]} rows; need N - 1 = "
                         f"{model.x.size}")
    d = quadrature.integrate_jvp(freq_args(model), spectrum, ms.panels, V)
    d *= spectrum.sigma ** 2 / np.pi
    return d[:, 0] if dC.ndim == 1 else d
