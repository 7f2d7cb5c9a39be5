"""Ear-canal noise spectra, shared by the spectral and the time-domain solvers.

Convention: P_ec is white noise of level sigma shaped by a rational filter F,
P_ec = F * eta with <eta(t) eta(t')> = sigma^2 delta(t - t') (sigma in Pa s^1/2).
Its two-sided power spectral density is S(w) = sigma^2 |F(i w)|^2 (Pa^2 s), and

    <h^2> = (1/2 pi) int_{-inf}^{inf} S(w) |H(w)|^2 dw.

White: F = 1. Pink: a cascade of first-order sections
F(s) = g prod_k (s + z_k)/(s + p_k) with poles p_k = (w_lo/10) rho^k and zeros
z_k = p_k rho^(1/2), two sections per decade from w_lo/10 to 10 w_hi, so that
|F|^2 falls by one decade per decade of frequency: over [w_lo, w_hi] within
0.02 dB of an exact 1/w law (measured in tests/test_noise.py), flat below
w_lo/10 and above 10 w_hi. Blue uses the reciprocal sections.
The gain g makes |F(i w_c)| = 1 at the band's geometric centre w_c. The same
(poles, zeros, gain) give the state-space realisation the time domain steps,
so the spectrum integrated here is exactly the one it realises.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from timesim.jit import jit
from timesim.constants import TWO_PI
from timesim.config.specs import NoiseSpec

SECTIONS_PER_DECADE = 2
MARGIN = 10.0  # the sections extend this factor beyond each band edge


@jit
def filter_gain2(w, zeros, poles, gain2):
    """|F(i w)|^2 = gain2 prod (w^2 + z^2) / (w^2 + p^2)."""
    acc = gain2
    for k in range(zeros.size):
        acc *= (w * w + zeros[k] * zeros[k]) / (w * w + poles[k] * poles[k])
    return acc


@jit
def _fill_gain2(omega, zeros, poles, gain2, out):
    for i in range(omega.size):
        out[i] = filter_gain2(omega[i], zeros, poles, gain2)


@dataclass(frozen=True, eq=False)
class NoiseSpectrum:
    """Shaping filter F(s) = sqrt(gain2) prod (s + zeros)/(s + poles) (rad/s), level sigma."""

    spec: NoiseSpec
    zeros: np.ndarray  # rad/s
    poles: np.ndarray  # rad/s
    gain2: float       # 1, squared gain of F

    @property
    def sigma(self) -> float:
        """Pa s^1/2, level of the driving white noise."""
        return self.spec.level

    def density(self, omega) -> np.ndarray:
        """Two-sided PSD S(w) = sigma^2 |F(i w)|^2 (Pa^2 s)."""
        omega = np.atleast_1d(np.asarray(omega, float))
        out = np.empty(omega.size)
        _fill_gain2(omega, self.zeros, self.poles, self.gain2, out)
        return self.sigma ** 2 * out

    def filter_response(self, omega) -> np.ndarray:
        """F(i w) (complex, dimensionless)."""
        s = 1j * np.atleast_1d(np.asarray(omega, float))[:, None]
        return math.sqrt(self.gain2) * np.prod((s + self.zeros) / (s + self.poles), axis=1)

    def state_space(self):
        """(A, B, C, D) of F: x' = A x + B eta, P_ec = C x + D eta (cascade of sections)."""
        n = self.poles.size
        g = math.sqrt(self.gain2)
        A = np.diag(-self.poles)
        d = self.zeros - self.poles
        for k in range(n):
            A[k, :k] = d[:k]          # y_{k-1} = eta + sum_{j<k} (z_j - p_j) v_j
        return A, np.ones(n), g * d, g


def noise_spectrum(spec: NoiseSpec) -> NoiseSpectrum:
    """Design the shaping filter for ``spec``."""
    if spec.color == "white":
        return NoiseSpectrum(spec, np.zeros(0), np.zeros(0), 1.0)
    w_lo, w_hi = TWO_PI * spec.f_lo_hz, TWO_PI * spec.f_hi_hz
    a, b = w_lo / MARGIN, w_hi * MARGIN
    n = math.ceil(SECTIONS_PER_DECADE * math.log10(b / a))
    rho = (b / a) ** (1.0 / (n - 0.5))
    p = a * rho ** np.arange(n)
    z = p * math.sqrt(rho)
    if spec.color == "blue":
        p, z = z, p
    out = NoiseSpectrum(spec, z, p, 1.0)
    w_c = math.sqrt(w_lo * w_hi)
    g2 = 1.0 / float(out.density(w_c)[0] / spec.level ** 2)
    return NoiseSpectrum(spec, z, p, g2)
