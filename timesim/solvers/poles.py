"""Oscillating eigenvalues of J (1/s) found without a dense eigensolver: Newton on the
frequency-domain determinant (O(N) per evaluation), seeded by the uncoupled resonances
and completed by a deflated search; what the quadrature of <h^2> must resolve."""
from __future__ import annotations

import numpy as np

from timesim.model import Model
from timesim.solvers import frequency_kernels
from timesim.solvers.eigen import stability_fast, uncoupled_eigenvalues
from timesim.solvers.frequency_kernels import freq_args
from timesim.solvers.statespace import jacobian, layout

DENSE_POLES_MAX_STATES = 1200  # up to this state size all eigenvalues come from dense eig
MISSING_ROUNDS = 10            # rounds of deflated search for modes still missing


def merge_oscillating(lam: np.ndarray, rtol: float = 1e-8) -> np.ndarray:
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
    frequency_kernels.newton_roots(w0, cap, np.ascontiguousarray(known, complex),
                                   freq_args(model), tol, 60, out, ok)
    return out[ok]


def oscillating_poles(model: Model, guesses=None, *, tol: float = 1e-12) -> np.ndarray:
    """Oscillating eigenvalues lambda (1/s) of J found as roots w = -i lambda of the
    frequency-domain determinant by Newton (O(N) per evaluation, docs/numerics.md).

    Starts from ``guesses`` (eigenvalues, e.g. of a nearby model) or, by default,
    from each segment's uncoupled resonant root and the OW resonance. Each start is
    held within half a neighbour spacing, so it converges to its nearest root.
    """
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
    return merge_oscillating(1j * _newton(model, w0, cap, np.zeros(0, complex), tol))


def resonance_poles(model: Model, *, previous=None, extended=None):
    """(oscillating eigenvalues (1/s), complete).

    Small J: dense. Otherwise the extended modes (``extended``, else from
    :func:`timesim.solvers.eigen.stability_fast`) merged with :func:`oscillating_poles`
    started from ``previous`` (eigenvalues of a nearby model, e.g. the last
    self-tuning iterate) or from the uncoupled roots; modes still missing (the OW
    mode, typically; on strongly tuned grids also a mode beside an apex resonance)
    are sought by deflated Newton (:func:`_missing_starts`). ``complete``: at least N
    oscillating modes (one per BM segment and the OW) were found.
    """
    # Neely-Kim: dense always (the Newton route seeds one root per element, it has two)
    if layout(model).n_states <= DENSE_POLES_MAX_STATES or not model.fast_stability:
        return merge_oscillating(np.linalg.eigvals(jacobian(model)[0])), True
    if extended is None:
        extended = stability_fast(model).extended
    guesses = None
    if previous is not None:
        previous = np.asarray(previous, complex)
        guesses = previous[previous.imag > model.w_res_last]
    lam = merge_oscillating(np.concatenate([extended, oscillating_poles(model, guesses)]))
    for _ in range(MISSING_ROUNDS):
        missing = model.N - lam.size
        if missing <= 0:
            break
        start = _missing_starts(model, lam, missing + 2)
        w = _newton(model, start, np.full(start.size, np.inf), -1j * lam, 1e-12)
        more = merge_oscillating(np.concatenate([lam, 1j * w]))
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
