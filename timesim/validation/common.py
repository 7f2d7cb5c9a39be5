"""Shared pieces of the validation checks: the :class:`Check` record, profile
reduction, the dense one-step map of the stepped chain, constants and budgets."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

N_SIGMA = 4.0          # standard errors per tolerance
U_ROUND = np.finfo(float).eps / 2

QUICK_N, FULL_N = 40, 200
# work per check in segment-steps (points x steps x members)
BUDGET = {
    True: dict(noise=2e8, adapt=1.5e8, tone=2e7, mode=1e7, members=8),
    False: dict(noise=4e9, adapt=2e9, tone=4e8, mode=2e8, members=8),
}


@dataclass(frozen=True)
class Check:
    """One validation result. ``measured`` and ``expected`` are in ``unit``; a check
    passes when |measured - expected| <= tolerance (or, for the PSD, when the ratio
    lies inside its chi-square interval widened by the deterministic errors)."""

    name: str
    measured: float
    expected: float
    tolerance: float
    passed: bool
    note: str = ""
    unit: str = ""
    skipped: bool = False
    details: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def status(self) -> str:
        """The table's status: pass, FAIL or skipped."""
        return "skipped" if self.skipped else ("pass" if self.passed else "FAIL")

    def as_dict(self, details: bool = True) -> dict:
        """The check as a JSON-ready dict (with ``details``, the per-point arrays)."""
        d = {"name": self.name, "status": self.status, "passed": self.passed,
             "skipped": self.skipped, "measured": self.measured, "expected": self.expected,
             "tolerance": self.tolerance, "unit": self.unit, "note": self.note}
        if details and self.details:
            d["details"] = self.details
        return d


def skipped_check(name: str, note: str) -> Check:
    """A check that could not run; ``note`` says why."""
    return Check(name, math.nan, math.nan, math.nan, True, note, skipped=True)


def worst_point_check(name, measured, expected, tol, unit, note, x=None, report_at=None, **extra):
    """Check over a profile (passes if every point does), reported at the point of
    largest |dev| / tol, or at index ``report_at`` (the worst one is then in the note)."""
    measured, expected, tol = (np.asarray(a, float) for a in (measured, expected, tol))
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.abs(measured - expected) / tol
    score = np.where(np.isfinite(score), score, np.inf)
    w = int(np.argmax(score))
    i = w if report_at is None else int(report_at)
    passed = bool(np.all(np.abs(measured - expected) <= tol))
    where = f" at x = {x[w] * 1e3:.3g} mm" if x is not None else ""
    shown = "" if report_at is None else \
        (f"shown at x = {x[i] * 1e3:.3g} mm; " if x is not None else f"shown at {i}; ")
    note = (f"{shown}worst of {measured.size}{where} (|dev|/tol = {score[w]:.2f}); "
            + note).rstrip("; ")
    det = {"measured": measured, "expected": expected, "tolerance": tol}
    if x is not None:
        det["x_m"] = np.asarray(x)
    det.update(extra)
    return Check(name, float(measured[i]), float(expected[i]), float(tol[i]), passed, note,
                 unit, details=det)


# --------------------------------------------------------------------------- dense chain

class Chain:
    """Dense one-step map of the stepped chain (validation only), in the rescaled state
    of :func:`timesim.solvers.statespace.state_scaling` (Y = X / T), optionally augmented by the
    Cayley-stepped noise-shaping filter: Z' = A Z + B W, W ~ N(0, sigma^2 dt) the step
    integral of the driving white noise."""

    def __init__(self, model, co, filt=None, sigma=None):
        from timesim.solvers.statespace import layout, state_scaling
        from timesim.timedomain.stepper import transition_matrices

        A, Bw = transition_matrices(co)
        T = state_scaling(model)
        n = T.size
        As, Bs = A * (T[None, :] / T[:, None]), Bw / T
        self.model, self.co, self.T, self.n_cochlea = model, co, T, n
        self.h = layout(model).h
        self.dt = co.dt
        if filt is None:
            self.A, self.B = As, Bs
        else:
            Axx, Axw, Cxx, Cxw = filt.one_step_map()
            nf = Axx.shape[0]
            Aa = np.zeros((n + nf, n + nf))
            Aa[:n, :n] = As
            Aa[:n, n:] = co.dt * np.outer(Bs, Cxx)
            Aa[n:, n:] = Axx
            self.A, self.B = Aa, np.concatenate([Bs * Cxw, Axw / co.dt])
        self.sigma = sigma
        self._eig = self._P = None

    @property
    def eig(self):
        """(mu, V, Vinv) of A."""
        if self._eig is None:
            mu, V = np.linalg.eig(self.A)
            self._eig = (mu, V, np.linalg.inv(V))
        return self._eig

    @property
    def P(self) -> np.ndarray:
        """Stationary covariance of Z (scaled): P = A P A^T + sigma^2 dt B B^T."""
        if self._P is None:
            Q = self.sigma ** 2 * self.dt * np.outer(self.B, self.B)
            P = sla.solve_discrete_lyapunov(self.A, Q)
            self._P = 0.5 * (P + P.T)
        return self._P

    def max_multiplier(self) -> float:
        """Largest |mu| over the eigenvalues of A (>= 1: no stationary state)."""
        return float(np.abs(self.eig[0]).max())

    def draw(self, rng, M: int):
        """(X0 (n_states, M) physical, xf0 (n_f, M)): exact stationary draws."""
        P = self.P
        try:
            Lc = np.linalg.cholesky(P)
        except np.linalg.LinAlgError:  # PSD to rounding: clip the tiny negative eigenvalues
            lam, V = np.linalg.eigh(P)
            Lc = V * np.sqrt(np.maximum(lam, 0.0))
        Z = Lc @ rng.standard_normal((P.shape[0], M))
        n = self.n_cochlea
        return self.T[:, None] * Z[:n], np.ascontiguousarray(Z[n:])

    def variance(self) -> np.ndarray:
        """Stationary <h_n^2> (m^2) of the chain."""
        return np.diag(self.P)[self.h] * self.T[self.h] ** 2

    def modal_weights(self, idx) -> np.ndarray:
        """a (len(idx), n): R_n(k) = <h_n(t+k dt) h_n(t)> = sum_i a_ni mu_i^k (m^2)."""
        mu, V, Vi = self.eig
        rows = self.h[np.asarray(idx)]
        return (self.T[rows] ** 2)[:, None] * V[rows, :] * (Vi @ self.P[:, rows]).T

    def tau_int(self) -> np.ndarray:
        """Integrated autocorrelation time (s) of h_n^2 per BM point, two-sided:
        sum_k rho(k), rho = R(k)^2 / R(0)^2 for a Gaussian process."""
        mu = self.eig[0]
        a = self.modal_weights(np.arange(self.h.size))
        R0 = a.sum(axis=1).real
        Wm = np.outer(mu, mu)
        Wm = Wm / (1.0 - Wm)
        s = np.einsum("ni,ij,nj->n", a, Wm, a).real
        return (1.0 + 2.0 * s / R0 ** 2) * self.dt


def where_text(x, mask) -> str:
    """`` (x = a, b, ... mm)`` for the first six positions where ``mask`` holds; "" if none."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return ""
    return " (x = " + ", ".join(f"{x[i] * 1e3:.3g}" for i in idx[:6]) + \
        (" ..." if idx.size > 6 else "") + " mm)"


def check_rng(seed: int, key: int):
    """PCG64 generator of ``SeedSequence(seed, spawn_key=(key,))`` (stationary draws)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(key,))))
