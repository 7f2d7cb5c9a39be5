"""Eigenmodes of a model with a second (tectorial-membrane) element state, e.g. the
Neely-Kim family: BM and TM mode shapes, zero crossings, spread.

J and its eigen decomposition come from the shared solvers (statespace.jacobian,
eigen's split at ``model.w_res_last``); this module adds what the second degree of
freedom and the mode comparison need.

Per oscillating mode, from the BM part xi_b of its eigenvector (x_1..x_{N-1}):

* zero crossings: sign changes along x of Re(e^{-i phi} xi_b), phi = arg(sum xi_b^2)/2
  the phase that makes the shape as real as possible (for a standing wave it is
  exactly real); samples with |Re| < 1e-6 max |xi_b| are skipped;
* participation ratio PR = (sum |xi_b|^2)^2 / ((N-1) sum |xi_b|^4), between 1/(N-1)
  (one point) and 1 (uniform): the spread measure.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from timesim.solvers.eigen import dense_eigen, predicted_peak_x
from timesim.solvers.statespace import jacobian, layout


@dataclass(frozen=True, eq=False)
class ElementModes:
    """Eigen decomposition of the Neely-Kim J (1/s; m). ``oscillating`` = extended then
    localized, each by Im. With vectors: ``bm[i]``, ``tm[i]`` the xi_b and xi_t parts of
    the eigenvector of ``oscillating[i]``, both divided by the entry of largest |xi_b|
    (so max |bm[i]| = 1 exactly and tm keeps its size relative to the BM)."""

    eigenvalues: np.ndarray
    oscillating: np.ndarray
    n_extended: int
    w_res_last: float
    peak_x: np.ndarray                    # m, place whose w_res is Im lambda (NaN outside)
    bm: np.ndarray | None = None          # (n_osc, N-1) complex
    tm: np.ndarray | None = None          # (n_osc, N-1) complex
    zero_crossings: np.ndarray | None = None  # (n_osc,) int
    participation: np.ndarray | None = None   # (n_osc,) PR of the BM shape

    @property
    def extended(self) -> np.ndarray:
        """Extended modes (1/s), 0 < Im <= w_res_last, by Im."""
        return self.oscillating[:self.n_extended]

    @property
    def localized(self) -> np.ndarray:
        """Localized modes (1/s), Im > w_res_last, by Im."""
        return self.oscillating[self.n_extended:]


def zero_crossings(shape: np.ndarray, floor: float = 1e-6) -> int:
    """Sign changes of Re(e^{-i phi} shape) along x (module doc)."""
    phi = 0.5 * np.angle(np.sum(shape * shape))
    re = (shape * np.exp(-1j * phi)).real
    re = re[np.abs(re) >= floor * np.abs(shape).max()]
    return int(np.count_nonzero(np.signbit(re[1:]) != np.signbit(re[:-1])))


def participation_ratio(shape: np.ndarray) -> float:
    """(sum |v|^2)^2 / (n sum |v|^4), in [1/n, 1]."""
    a2 = np.abs(shape) ** 2
    return float(a2.sum() ** 2 / (a2.size * (a2 ** 2).sum()))


def element_modes(model, *, vectors: bool = False) -> ElementModes:
    """All eigenvalues of the dense J, the split, and with ``vectors`` the shapes."""
    lam, V, order, n_ext = dense_eigen(model, vectors=vectors)
    osc = lam[order]
    peak = predicted_peak_x(model, osc.imag)
    if not vectors:
        return ElementModes(lam, osc, n_ext, model.w_res_last, peak)
    lay = layout(model)
    bm = V[lay.h][:, order].T
    tm = V[lay.q[model.tm_state - 2]][:, order].T    # the TM displacement state
    top = bm[np.arange(bm.shape[0]), np.abs(bm).argmax(axis=1)][:, None]
    bm, tm = bm / top, tm / top
    zc = np.array([zero_crossings(v) for v in bm], int)
    pr = np.array([participation_ratio(v) for v in bm])
    return ElementModes(lam, osc, n_ext, model.w_res_last, peak, bm, tm, zc, pr)


def max_growth(model) -> float:
    """max Re lambda (1/s) over all eigenvalues of the dense J."""
    return float(sla.eigvals(jacobian(model)[0], check_finite=False).real.max())


def stability_boundary(model, lo: float = 0.0, hi: float = 2.0, tol: float = 1e-4):
    """(gamma_lo, gamma_hi): bisection in a uniform gamma for the first sign change of
    max Re lambda, to width ``tol``; the model at ``lo`` must be stable and at ``hi``
    unstable (ValueError otherwise). gamma_lo is stable, gamma_hi unstable."""
    def grows(g):
        return max_growth(model.with_activity(np.full(model.x.size, g))) >= 0

    if grows(lo) or not grows(hi):
        raise ValueError(f"stability_boundary: need stable gamma = {lo} and unstable "
                         f"gamma = {hi}")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if grows(mid) else (mid, hi)
    return lo, hi
