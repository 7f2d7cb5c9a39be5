"""Hair-cell response kernels and the BM impedance Z(x, w); each formula lives here only.

A kernel is a sum of causal exponentials per BM point n (plus an optional
instantaneous-derivative term), stored as :class:`KernelTerms`::

    g(x_n, t) = theta(t) scale_n sum_j c[j, n] exp(-r[j, n] t)
    g~(x_n, w) = scale_n sum_j c[j, n] / (r[j, n] + i w)  -  i w dscale_n

with ``scale_n = xi(x_n) w0^2`` (1/s^3) and rates ``r = alpha w_res_pas`` (1/s).
Fourier convention: f~(w) = int dt exp(-i w t) f(t). The impedance (1/s^2) is

    Z(x_n, w) = K_n - w^2 + i xi_n w + C_n g~(x_n, w).

State-space realisation: one state per term, dq/dt = sigma_bm scale C c h - r q,
p_hc = sum_j q_j; the derivative term adds no state (it scales the friction by 1 - C).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from timesim.config.specs import KernelSpec


class KernelTerms(NamedTuple):
    """Per-point exponential terms: c, r of shape (m, n_bm); scale, dscale of shape (n_bm,)."""

    c: np.ndarray       # 1 (or rad/s times 1/(1/s) for convolved: dimensionless overall)
    r: np.ndarray       # 1/s, decay rates
    scale: np.ndarray   # 1/s^3, xi(x) w0^2
    dscale: np.ndarray  # 1/s, coefficient of -i w (instantaneous derivative kernel)

    @property
    def n_states(self) -> int:
        """Extra ODE states per BM point."""
        return self.c.shape[0]


def _single_terms(spec: KernelSpec, w_pas: np.ndarray, w0: float):
    """(c, r, has_derivative) for a non-piecewise kernel on points with passive resonance w_pas."""
    one = np.ones_like(w_pas)
    t = spec.type
    if t == "exponential":
        return np.array([one]), np.array([spec.alpha * w_pas]), False
    if t == "derivative":
        return np.zeros((0, w_pas.size)), np.zeros((0, w_pas.size)), True
    if t == "exponentials":
        c = np.array([cj * one for cj in spec.coefficients])
        r = np.array([aj * w_pas for aj in spec.alphas])
        return c, r, False
    r1, r2 = spec.alpha1 * w_pas, spec.alpha2 * w_pas
    if t == "approximate_derivative":
        c2 = -(spec.alpha2 / spec.alpha1) * one
    elif t == "zero_derivative":
        c2 = -(spec.alpha2 / spec.alpha1) ** 2 * one
    elif t == "convolved":
        c1 = w0 / (r2 - r1)
        return np.array([c1, -c1]), np.array([r1, r2]), False
    else:  # pragma: no cover - KernelSpec validates the type
        raise ValueError(f"KernelSpec.type = {t!r}: not a single kernel")
    return np.array([one, c2]), np.array([r1, r2]), False


def kernel_terms(spec: KernelSpec, x: np.ndarray, w_pas: np.ndarray, xi: np.ndarray,
                 w0: float, L: float) -> KernelTerms:
    """Exponential terms of ``spec`` at BM positions ``x`` (m)."""
    if spec.type == "piecewise":
        apex = x >= spec.split * L
        parts = [_single_terms(s, w_pas, w0) for s in (spec.base, spec.apex)]
        m = max(p[0].shape[0] for p in parts)
        c = np.zeros((m, x.size))
        r = np.tile(w_pas, (m, 1))  # padded terms: c = 0, any positive rate
        deriv = np.zeros(x.size)
        for (cj, rj, dj), mask in zip(parts, (~apex, apex)):
            c[: cj.shape[0], mask] = cj[:, mask]
            r[: rj.shape[0], mask] = rj[:, mask]
            deriv[mask] = float(dj)
    else:
        c, r, d = _single_terms(spec, w_pas, w0)
        deriv = np.full(x.size, float(d))
    return KernelTerms(np.ascontiguousarray(c, float), np.ascontiguousarray(r, float),
                       xi * w0 ** 2, xi * deriv)


def g_parts(w, n, c, r, scale, dscale):
    """(Re, Im) of g~(x_n, w) for real or complex w, in real arithmetic (numba's complex
    division is several times slower). The one source of the formula: the frequency
    kernels jit it as a point function (n an index), and the NumPy functions below call
    it on arrays (n = slice(None), w broadcasting against (n_bm,))."""
    d_im = w.real                         # i w = -Im w + i Re w
    acc_re = 0.0
    acc_im = 0.0
    for j in range(c.shape[0]):
        d_re = r[j, n] - w.imag
        q = c[j, n] / (d_re * d_re + d_im * d_im)
        acc_re = acc_re + q * d_re
        acc_im = acc_im - q * d_im
    return scale[n] * acc_re + w.imag * dscale[n], scale[n] * acc_im - w.real * dscale[n]


def g_point(w, n, c, r, scale, dscale):
    """g~(x_n, w) (1/s^3) from :func:`g_parts` (NumPy use)."""
    re, im = g_parts(w, n, c, r, scale, dscale)
    return re + 1j * im


def z_of_g(w, n, K, xi, C, g):
    """Z(x_n, w) in 1/s^2 from g = g~(x_n, w) (point or array use as :func:`g_point`)."""
    return K[n] - w * w + 1j * xi[n] * w + C[n] * g


def z_point(w, n, K, xi, C, c, r, scale, dscale):
    """Z(x_n, w) in 1/s^2 (NumPy use; the frequency kernels jit their own from
    :func:`z_of_g` and :func:`g_point`)."""
    return z_of_g(w, n, K, xi, C, g_point(w, n, c, r, scale, dscale))


_ALL = slice(None)


def kernel_response(terms: KernelTerms, omega) -> np.ndarray:
    """g~(x_n, w) (1/s^3) for every BM point, shape (len(omega), n_bm)."""
    w = np.atleast_1d(np.asarray(omega, float))[:, None]
    g = g_point(w, _ALL, terms.c, terms.r, terms.scale, terms.dscale)
    return np.broadcast_to(g, (w.shape[0], terms.scale.size)).astype(complex)


def kernel_response_at(terms: KernelTerms, omega) -> np.ndarray:
    """g~(x_n, omega[..., n]) (1/s^3): frequencies per point, omega (n_bm,) or (k, n_bm)."""
    w = np.asarray(omega, float)
    shape = np.broadcast_shapes(w.shape, terms.scale.shape)
    g = g_point(np.broadcast_to(w, shape), _ALL, terms.c, terms.r, terms.scale, terms.dscale)
    return np.broadcast_to(g, shape).astype(complex)


def impedance_at(K, xi, C, terms: KernelTerms, omega) -> np.ndarray:
    """Z(x_n, omega[i, n]) (1/s^2) for per-point frequencies omega of shape (k, n_bm)."""
    w2 = np.asarray(omega, float).reshape(-1, K.size)
    return z_point(w2, _ALL, K, xi, C, terms.c, terms.r, terms.scale, terms.dscale)


def impulse_response(terms: KernelTerms, t) -> np.ndarray:
    """g(x_n, t) (1/s^3) of the exponential terms, shape (len(t), n_bm); t >= 0 (s)."""
    t = np.atleast_1d(np.asarray(t, float))[:, None, None]
    return terms.scale * (terms.c[None] * np.exp(-terms.r[None] * t)).sum(axis=1)


def impedance_grid(K, xi, C, terms: KernelTerms, omega) -> np.ndarray:
    """Z(x_n, w) (1/s^2), shape (len(omega), n_bm)."""
    w = np.atleast_1d(np.asarray(omega, float))[:, None]
    z = z_point(w, _ALL, K, xi, C, terms.c, terms.r, terms.scale, terms.dscale)
    return np.broadcast_to(z, (w.shape[0], K.size)).astype(complex)
