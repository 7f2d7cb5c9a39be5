"""Eigenmodes and linear stability of the state-space model (docs/model.md, section 4).

Eigenvalues lambda (1/s) of dX/dt = J X; a mode grows as exp(lambda t), so the
growth rate is Re lambda (1/s) and the angular frequency Im lambda (rad/s).
Oscillating modes (Im lambda > 0) split at ``model.w_res_last``, the resonance
(activity included) of the last BM point x_{N-1}:

* localized: Im lambda > w_res_last (peak near the place whose resonance is Im lambda);
* extended:  Im lambda <= w_res_last (standing-wave-like, spanning the cochlea).

Two routes: :func:`modes` decomposes the dense J (O(N^3)); :func:`stability_fast`
uses shift-invert Arnoldi on the sparse descriptor pencil of
:func:`timesim.solvers.statespace.pencil` (O(N) per factorisation) and finds all extended
modes plus the localized ones near a few probed places.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from timesim.model import Model
from timesim.resources import require_memory
from timesim.solvers.statespace import jacobian, layout, pencil, segment_blocks


# --------------------------------------------------------------------------- results

@dataclass(frozen=True, eq=False)
class Modes:
    """Dense eigen decomposition of J. Eigenvalues in 1/s, positions in m.

    ``oscillating`` = ``extended`` followed by ``localized`` (each sorted by Im).
    ``peak_x[i]`` is the predicted peak of ``localized[i]``: the place whose passive
    resonance is Im lambda, ln(w0 / Im lambda) / k (docs/model.md; for the "talmadge"
    variant ln(w0 / (Im lambda - w1)) / k). With ``vectors=True``: ``shapes[i]`` is
    the h-part (BM displacement at x_1..x_{N-1}) of the eigenvector of
    ``oscillating[i]``, scaled so that its largest entry is exactly 1, and
    ``peak_x_measured[i]`` the position of max |h| of ``localized[i]``.
    """

    eigenvalues: np.ndarray                # (n,) all eigenvalues of J
    oscillating: np.ndarray                # Im > 0, sorted by Im
    extended: np.ndarray                   # 0 < Im <= w_res_last
    localized: np.ndarray                  # Im > w_res_last
    w_res_last: float                      # rad/s, resonance of x_{N-1} (the split)
    peak_x: np.ndarray                     # m, predicted peak of each localized mode
    shapes: np.ndarray | None = None       # (len(oscillating), N-1) complex, max |h| = 1
    peak_x_measured: np.ndarray | None = None  # m, argmax |h| of each localized mode


@dataclass(frozen=True, eq=False)
class UncoupledModes:
    """Eigenvalues (1/s) of the N-1 BM segments without the fluid (uncoupled oscillators).

    ``eigenvalues[n]`` are the 2 + m eigenvalues of the local block D_n (BM point
    x_{n+1}); ``oscillating`` are those with Im > 0, ``segment`` their row in
    ``eigenvalues``; ``resonant[n]`` is the eigenvalue nearest i w_res(x_{n+1}).
    """

    eigenvalues: np.ndarray   # (N-1, 2+m) complex
    oscillating: np.ndarray   # (n_osc,) complex, Im > 0, by segment then Im
    segment: np.ndarray       # (n_osc,) int, index into eigenvalues / model.x
    resonant: np.ndarray      # (N-1,) complex, local resonant mode


@dataclass(frozen=True, eq=False)
class StabilitySummary:
    """Stability verdict from a set of eigenvalues (1/s).

    ``max_growth`` is max Re lambda over the oscillating modes; ``stable`` is true
    when no eigenvalue considered (oscillating or not) has Re lambda >= 0.
    ``unstable`` lists those with Re >= 0 and Im >= 0 (largest growth first), and
    ``unstable_localized[i]`` tells whether ``unstable[i]`` is localized
    (Im > w_res_last) or extended (including non-oscillating ones).
    """

    max_growth: float
    stable: bool
    unstable: np.ndarray
    unstable_localized: np.ndarray
    w_res_last: float


@dataclass(frozen=True, eq=False)
class FastStability(StabilitySummary):
    """:class:`StabilitySummary` from :func:`stability_fast`, with what it found (1/s, m).

    ``extended``: every eigenvalue with 0 < Im <= w_res_last and |Re| <= ``re_cover``
    (complete; more if they happened to fall in the disc), sorted by Im.
    ``non_oscillating``: real eigenvalues in the searched disc, |centre - lambda| <
    ``disc_radius`` around ``disc_center``. ``localized``: the exact localized
    eigenvalues found (by the probes and in the disc), sorted by Im; ``probed_x`` the BM
    positions whose resonance was probed before the ascent.
    """

    extended: np.ndarray
    n_extended: int
    non_oscillating: np.ndarray
    localized: np.ndarray
    probed_x: np.ndarray
    disc_center: complex
    disc_radius: float
    re_cover: float


# --------------------------------------------------------------------------- dense route

def _split(model: Model, eigenvalues: np.ndarray):
    """(order, n_extended): indices of the oscillating eigenvalues sorted by Im."""
    osc = np.flatnonzero(eigenvalues.imag > 0)
    order = osc[np.argsort(eigenvalues[osc].imag, kind="stable")]
    n_ext = int(np.searchsorted(eigenvalues[order].imag, model.w_res_last, side="right"))
    return order, n_ext


def predicted_peak_x(model: Model, w) -> np.ndarray:
    """Position (m) whose local resonance is w (rad/s): for the box model the place
    where w_res_pas(x) = w (see ``Model.place`` for w outside the cochlea)."""
    return model.place(w)


def dense_memory(n_states: int, vectors: bool) -> int:
    """Estimated peak bytes of :func:`dense_eigen`: the dense J built from blocks and
    LAPACK's copy of it (4 real n x n arrays), plus the real and complex eigenvectors
    (3 more) with ``vectors``; at N = 400 and 800 tracemalloc measured 17 and 20 B per
    entry without vectors."""
    return (4 + (3 if vectors else 0)) * 8 * int(n_states) ** 2


def dense_eigen(model: Model, *, vectors: bool = False):
    """(eigenvalues, eigenvectors or None, order, n_extended) of the dense J, with
    ``order`` the oscillating ones (Im > 0) by Im, the first n_extended extended."""
    n = layout(model).n_states
    require_memory(f"dense eigen{'vectors' if vectors else 'values'} of {n} states",
                   dense_memory(n, vectors), "use the sparse fast path (modes --fast) "
                   "or reduce model.N")
    J = jacobian(model)[0]
    if vectors:
        lam, V = sla.eig(J, check_finite=False)
    else:
        lam, V = sla.eigvals(J, check_finite=False), None
    return (lam, V) + _split(model, lam)


def modes(model: Model, *, vectors: bool = False) -> Modes:
    """All eigenvalues of the dense J (3N-1 states for one exponential), split into
    extended and localized; with ``vectors`` also the mode shapes h_n."""
    lam, V, order, n_ext = dense_eigen(model, vectors=vectors)
    osc = lam[order]
    loc = osc[n_ext:]
    shapes = peak_meas = None
    if vectors:
        h = V[layout(model).h][:, order].T
        top = np.abs(h).argmax(axis=1)
        shapes = h / h[np.arange(h.shape[0]), top][:, None]
        peak_meas = model.x[top[n_ext:]]
    return Modes(lam, osc, osc[:n_ext], loc, model.w_res_last, predicted_peak_x(model, loc.imag),
                 shapes, peak_meas)


def uncoupled_eigenvalues(model: Model) -> UncoupledModes:
    """Eigenvalues of the local blocks D_n = D0_n + C_n D1_n (no fluid coupling).

    They are the roots of Z(x_n, -i lambda) = 0: eliminating q_j = sigma_bm scale C
    c_j h / (lambda + r_j) and v = lambda h from (lambda - D_n) X = 0 leaves
    (lambda^2 + xi lambda + K + C [scale sum_j c_j / (lambda + r_j) - lambda dscale]) h
    = Z(x_n, w = -i lambda) h = 0 (kernels.py, with i w = lambda).
    """
    D0, D1, _ = segment_blocks(model)
    lam = np.linalg.eigvals(D0 + model.C[:, None, None] * D1)
    lam = np.take_along_axis(lam, np.argsort(lam.imag, axis=1), axis=1)
    seg, col = np.nonzero(lam.imag > 0)
    near = np.abs(lam - 1j * model.w_res[:, None]).argmin(axis=1)
    return UncoupledModes(lam, lam[seg, col], seg, lam[np.arange(lam.shape[0]), near])


def local_growth(model: Model) -> np.ndarray:
    """First-order local growth rate (1/s) of the resonance at each BM point:
    -Im Z(x_n, w_res) / (2 w_res) (= -(1 - f) xi_n / 2 for C_100f)."""
    w = model.w_res
    return -model.impedance_at(w[None, :])[0].imag / (2 * w)


def stability(modes: Modes) -> StabilitySummary:
    """Verdict from all eigenvalues of a dense :class:`Modes`."""
    return _summary(modes.eigenvalues, modes.oscillating, modes.w_res_last)


def _summary(eigenvalues, oscillating, w_res_last, cls=StabilitySummary, **extra):
    unstable = eigenvalues[(eigenvalues.real >= 0) & (eigenvalues.imag >= 0)]
    unstable = unstable[np.argsort(-unstable.real, kind="stable")]
    max_growth = float(oscillating.real.max()) if oscillating.size else -np.inf
    return cls(max_growth, bool(not np.any(eigenvalues.real >= 0)), unstable,
               unstable.imag > w_res_last, w_res_last, **extra)


# --------------------------------------------------------------------------- fast route

_ARPACK_TOL = 1e-12  # relative residual of the Ritz pairs of (A - sigma mass)^{-1} mass
_ARNOLDI_SEED = 20250101  # seed of the fixed Arnoldi start vector (any value: fixed = reproducible)


class ShiftInvert:
    """Eigenvalues of the pencil (A, mass) nearest a shift sigma, by Arnoldi on
    (A - sigma mass)^{-1} mass, whose eigenvalues are nu = 1 / (lambda - sigma). The
    infinite eigenvalues (algebraic pressure rows, mass = 0) give nu = 0 and are never
    among the largest |nu|."""

    def __init__(self, model: Model):
        A, mass = pencil(model)
        self.A = A.astype(complex)
        self.mass = mass.astype(complex)
        self.d = mass.diagonal()
        self.k_max = int(np.count_nonzero(self.d)) - 1  # finite eigenvalues, less one
        # a fixed Arnoldi start: ARPACK's own random one changes from call to call, and
        # with it the last digits of every result built on these eigenvalues
        rng = np.random.default_rng(_ARNOLDI_SEED)
        n = self.A.shape[0]
        self.v0 = rng.standard_normal(n) + 1j * rng.standard_normal(n)

    def nearest(self, sigma: complex, k: int) -> np.ndarray:
        """The k (at most ``k_max``) eigenvalues (1/s) nearest sigma, nearest first."""
        n = self.A.shape[0]
        k = min(k, self.k_max)
        lu = spla.splu((self.A - sigma * self.mass).tocsc())
        op = spla.LinearOperator((n, n), matvec=lambda v: lu.solve(self.d * v), dtype=complex)
        nu = spla.eigs(op, k=k, which="LM", ncv=min(n, 2 * k + 16), tol=_ARPACK_TOL,
                       v0=self.v0, return_eigenvectors=False)
        lam = sigma + 1 / nu
        return lam[np.argsort(np.abs(lam - sigma))]

    def disc(self, center: complex, radius: float, k: int):
        """(eigenvalues, r) with r >= radius: all eigenvalues with |lambda - center| < r
        (the k nearest, k doubled until the k-th lies at distance >= radius)."""
        while True:
            lam = self.nearest(center, k)
            r = float(np.abs(lam[-1] - center))
            if r >= radius or lam.size < k:
                return lam, r
            k *= 2


def _unique(lam: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Sorted by Im, eigenvalues found by several shifts merged."""
    keep = []
    for v in lam[np.argsort(lam.imag, kind="stable")]:
        if not any(abs(v - u) <= rtol * abs(v) for u in keep[-8:]):
            keep.append(v)
    return np.array(keep, complex)


def stability_fast(model: Model, *, re_cover: float | None = None, k_disc: int = 16,
                   n_critical: int = 4, n_sweep: int = 8, k_local: int = 8,
                   max_ascent: int = 64) -> FastStability:
    """Stability verdict without a dense decomposition: shift-invert Arnoldi on the
    sparse pencil of :func:`~timesim.solvers.statespace.pencil` (z = (X, p), p algebraic).

    What it guarantees:

    * Extended modes, **all** of them in the rectangle 0 < Im lambda <= w_res_last,
      |Re lambda| <= ``re_cover`` (1/s; default w_res_last / 8), exact to Arnoldi
      precision (relative ~1e-10; tiny N aside, where k is capped by the number of
      finite eigenvalues): one shift sigma = i w_res_last / 2, with k (from ``k_disc`` plus the
      number of uncoupled eigenvalues in the disc) doubled until the k-th nearest
      eigenvalue lies outside the disc |lambda - sigma| < hypot(re_cover,
      w_res_last / 2) that contains the rectangle. Real eigenvalues in the searched
      disc are returned as ``non_oscillating``, localized ones join ``localized``.
    * Localized modes: exact eigenvalues, but only the ``k_local`` nearest each probe
      shift sigma_n = g_n + i w_res(x_n), g_n = -Im Z(x_n, w_res) / (2 w_res) the local
      growth rate (:func:`local_growth`), at (i) the ``n_critical`` places with the
      largest g_n, (ii) ``n_sweep`` places evenly spaced along the BM, both ends
      included, and (iii) an ascent from the least damped of these windows: the
      window moves along the localized branch until its least damped mode is interior
      (a local maximum of Re lambda over consecutive modes), at most ``max_ascent``
      steps. A maximum of Re lambda elsewhere on the branch can be missed. The local
      criterion alone cannot rank places: the fluid coupling moves localized growth
      rates by more than (1 - f) xi / 2, and for C_100f the g_n are all equal.

    ``max_growth``, ``stable`` and ``unstable`` refer to the eigenvalues found.
    """
    wl = model.w_res_last
    a = wl / 8 if re_cover is None else float(re_cover)
    si = ShiftInvert(model)
    center, need = 0.5j * wl, float(np.hypot(a, wl / 2))
    inside = np.abs(uncoupled_eigenvalues(model).eigenvalues - center) < need
    lam, radius = si.disc(center, need, k_disc + int(inside.sum()))
    real = np.abs(lam.imag) <= 1e-9 * np.abs(lam)
    non_osc = np.sort(lam[real].real)
    osc = lam[~real & (lam.imag > 0)]
    extended = _unique(osc[osc.imag <= wl])
    found = [osc[osc.imag > wl]]

    def probe(sigma):
        w = si.nearest(sigma, k_local)
        w = w[w.imag > wl]
        found.append(w)
        return w[np.argsort(w.imag)]

    growth = local_growth(model)
    places = np.unique(np.concatenate([
        np.argsort(-growth, kind="stable")[:n_critical],
        np.round(np.linspace(0, growth.size - 1, max(n_sweep, 2))).astype(int)]))
    windows = [probe(growth[n] + 1j * model.w_res[n]) for n in places]
    window = max(windows, key=lambda w: w.real.max(initial=-np.inf))
    for _ in range(max_ascent):
        if window.size < 2:
            break
        j = int(np.argmax(window.real))
        if 0 < j < window.size - 1:
            break
        step = 0.5 * (window[-1].imag - window[0].imag) * (1 if j else -1)
        new = probe(window[j] + 1j * step)
        if new.size == 0 or new.real.max() <= window[j].real:
            break
        window = new
    localized = _unique(np.concatenate(found))
    return _summary(np.concatenate([non_osc, extended, localized]),
                    np.concatenate([extended, localized]), wl, FastStability,
                    extended=extended, n_extended=int(extended.size),
                    non_oscillating=non_osc, localized=localized, probed_x=model.x[places],
                    disc_center=center, disc_radius=radius, re_cover=a)
