"""Numba kernel of the time stepper: plain arrays in, arrays updated in place.

The scheme and the meaning of every coefficient: docs/numerics.md (section 8,
time-domain stepper); :mod:`timesim.timedomain.stepper` designs the coefficients and
validates the inputs; this module does arithmetic only (no validation, no allocation of
results, no I/O).

Shapes: ``N`` points (point 0 = oval window, padded to the segment size), ``S`` states
per point, ``M`` ensemble members (innermost in the arrays). ``S`` reaches the kernel as
the length of a tuple of zeros (``shape_token(S)``), i.e. through the argument *type*:
each state size compiles once (cached) with fully unrolled loops.

Members are stepped one at a time over the whole call, each on a contiguous copy of its
state (:func:`_member`), and spread over numba threads by :func:`run_steps_parallel`.
With C fixed over the call (no adaptation) the midpoint system is factored once per
member (:func:`_factor`): what remains on the per-step recurrences is a
multiply-subtract per point, no division.

Online adaptation (optional, :class:`AdaptCoeffs`): after each step, for every BM point
i and member m, with h the new displacement::

    msq[i, m] += a (h^2 - msq[i, m])                       (EMA of h^2)
    C[i, m] = clip(C[i, m] + rate[i] (1 - msq[i, m] inv_h0sq[i]), lo[i], hi[i])

in a separate pass over the points after the back substitution (stores to C inside the
sweep, or reading the arrays through the tuple per point, make the step 2-3x slower),
so the next step already uses the new C. With ``ad = None`` those branches are pruned at
compile time and the kernel is the plain (factored) stepper.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from numba import prange

from timesim.jit import jit, jit_parallel


class Recording(NamedTuple):
    """What a kernel call accumulates and records (arrays updated in place)."""

    h2: np.ndarray       # (N-1, M): += h_n^2 after every step
    trace: np.ndarray    # (n_rec, P, M): h at the BM points ``points`` on recorded steps
    rows: np.ndarray     # (n_steps,) int: the trace row of each step, -1 if not recorded
    points: np.ndarray   # (P,) int: trace points, indices 0..N-2 into the BM points


class StepCoeffs(NamedTuple):
    """Read-only one-step coefficients for a fixed dt (h = dt/2), per point n.

    With G_n = (I - h D0_n)^{-1} and the activity part D1_n = a_n b_n^T (rank 1):
    """

    phi: np.ndarray    # (N, S, S) Phi_n = G_n (I + h D0_n), the C = 0 Cayley map
    psi: np.ndarray    # (N, S)    2 h G_n e_0 / sigma_n: X' per unit local pressure
    ell: np.ndarray    # (N, S)    row 0 of G_n D0_n: midpoint acceleration per unit X_n
    gam: np.ndarray    # (N,)      G_n[0, 0] / sigma_n: midpoint acceleration per unit pressure
    g2: np.ndarray     # (N, S)    2 h G_n a_n
    g0: np.ndarray     # (N,)      (G_n a_n)[0]
    k: np.ndarray      # (N, S)    b_n^T G_n
    k0s: np.ndarray    # (N,)      h (b_n^T G_n)[0] / sigma_n
    hbeta: np.ndarray  # (N,)      h b_n^T G_n a_n
    diag: np.ndarray   # (N,)      F_nn - gam_n: diagonal of the C = 0 midpoint system
    lower: np.ndarray  # (N,)      F_{n,n-1} (lower[0] = 0)
    upper: np.ndarray  # (N,)      F_{n,n+1} (upper[N-1] = 0: p_N = 0)
    inj: np.ndarray    # (N,)      pressure added per unit input (G_me at point 0, else 0)
    ih: int            # local index of the displacement (h_n, d_ow) in a point's state


class AdaptCoeffs(NamedTuple):
    """Per-step coefficients of the online update of C (see the module doc)."""

    a: float              # 1, EMA weight per step, 1 - exp(-dt / tau_avg)
    rate: np.ndarray      # (N-1,) 1, dt dC/dt per unit of (1 - m/h0^2); 0 = frozen
    inv_h0sq: np.ndarray  # (N-1,) 1/m^2, 1 / h0^2
    lo: np.ndarray        # (N-1,) 1, lower clamp of C (-inf: none)
    hi: np.ndarray        # (N-1,) 1, upper clamp of C (+inf: none)


def shape_token(S: int) -> tuple:
    """(0,) * S: carries the state size S in its numba type (UniTuple(int64, S))."""
    return (0,) * int(S)


@jit
def _adapt_pass(a, rate, inv_h0sq, lo, hi, msq, C, X, ih):
    """EMA of h^2 and Euler step of C at every BM point and member (after a step).
    Flat array arguments: reading them through the AdaptCoeffs tuple inside the loop
    costs ~25 ns per point (reference counting), this ~4 ns."""
    N, _, M = X.shape
    for n in range(1, N):
        i = n - 1
        for m in range(M):
            hn = X[n, ih, m]
            mm = msq[i, m] + a * (hn * hn - msq[i, m])
            msq[i, m] = mm
            c = C[i, m] + rate[i] * (1.0 - mm * inv_h0sq[i])
            if c < lo[i]:
                c = lo[i]
            elif c > hi[i]:
                c = hi[i]
            C[i, m] = c


@jit
def _setup(co, X, C, u, n, m, S):
    """Row n of the midpoint system for member m: (rhs, diagonal, k.z, eps)."""
    kx = 0.0
    lx = 0.0
    for j in range(S):
        x = X[n, j, m]
        kx += co.k[n, j] * x
        lx += co.ell[n, j] * x
    c = C[n - 1, m] if n > 0 else 0.0
    e = c / (1.0 - co.hbeta[n] * c)
    dg = e * co.g0[n] * co.k0s[n]
    rhs = lx + e * co.g0[n] * kx + (co.gam[n] + dg) * co.inj[n] * u
    return rhs, co.diag[n] - dg, kx, e


@jit
def _update(co, X, xs, n, m, pi, w, S):
    """z_n <- Phi0 z_n + psi0 pi + g2 w (w = eps (k.z + (h/sigma) k_0 pi)); returns new h_n."""
    for j in range(S):
        xs[j] = X[n, j, m]
    for i in range(S):
        acc = co.psi[n, i] * pi + co.g2[n, i] * w
        for j in range(S):
            acc += co.phi[n, i, j] * xs[j]
        X[n, i, m] = acc
    return X[n, co.ih, m]


@jit
def _factor(co, C, eps, eg0, gd, inv, cp):
    """For a C (N-1, 1) fixed over the call: per point n the Sherman-Morrison factor
    eps, eps g0, gam + dg (the pressure gain), and the Thomas forward factors inv (the
    reciprocal pivot) and cp of the midpoint system, i.e. its LU factorisation. The
    arithmetic is that of :func:`_member`'s per-step pivots (same operations, same order), so
    factoring once is bit-identical to re-factoring every step."""
    cpp = 0.0
    for n in range(inv.size):
        c = C[n - 1, 0] if n > 0 else 0.0
        e = c / (1.0 - co.hbeta[n] * c)
        dg = e * co.g0[n] * co.k0s[n]
        iv = 1.0 / ((co.diag[n] - dg) - co.lower[n] * cpp)
        cpp = co.upper[n] * iv
        eps[n] = e
        eg0[n] = e * co.g0[n]
        gd[n] = co.gam[n] + dg
        inv[n] = iv
        cp[n] = cpp


@jit
def _local(co, X, n, S):
    """(k . z_n, ell_n . z_n) of the single member of X (N, S, 1)."""
    kx = 0.0
    lx = 0.0
    for j in range(S):
        x = X[n, j, 0]
        kx += co.k[n, j] * x
        lx += co.ell[n, j] * x
    return kx, lx


@jit
def _member(co, X, C, u, rec, token, ad, msq, m):
    """Advance member m over all ``u.shape[0]`` steps (arguments of :func:`run_steps`),
    on a contiguous copy of its state with its own scratch rows, so the recurrences
    stay in registers and addresses carry no member stride. C fixed (``ad`` None):
    the midpoint system is factored once (:func:`_factor`), leaving no division on
    the recurrence; with ``ad`` the pivots are recomputed every step from the new C."""
    S = len(token)
    N = X.shape[0]
    h2, trace, rec_row, rec_pts = rec
    xs = np.empty(S)
    cp = np.zeros(N)
    dp = np.zeros(N)
    kap = np.zeros(N)
    eps = np.zeros(N)
    eg0 = np.zeros(N)
    gd = np.zeros(N)
    inv = np.zeros(N)
    X1 = X[:, :, m:m + 1].copy()
    C1 = C[:, m:m + 1].copy()
    h21 = h2[:, m:m + 1].copy()
    if ad is None:
        _factor(co, C1, eps, eg0, gd, inv, cp)
    else:
        msq1 = msq[:, m:m + 1].copy()
    for it in range(u.shape[0]):
        ui = u[it, m]
        cpp = 0.0
        dpp = 0.0
        for n in range(N):
            if ad is None:
                kx, lx = _local(co, X1, n, S)
                rhs = lx + eg0[n] * kx + gd[n] * co.inj[n] * ui
                dpp = (rhs - co.lower[n] * dpp) * inv[n]
            else:
                rhs, d, kx, e = _setup(co, X1, C1, ui, n, 0, S)
                iv = 1.0 / (d - co.lower[n] * cpp)
                cpp = co.upper[n] * iv
                dpp = (rhs - co.lower[n] * dpp) * iv
                cp[n] = cpp
                eps[n] = e
            dp[n] = dpp
            kap[n] = kx
        p = 0.0
        for n in range(N - 1, -1, -1):
            p = dp[n] - cp[n] * p
            pi = p + co.inj[n] * ui
            w = eps[n] * (kap[n] + co.k0s[n] * pi)
            hn = _update(co, X1, xs, n, 0, pi, w, S)
            if n > 0:
                h21[n - 1, 0] += hn * hn
        if ad is not None:      # separate pass: keeps the stores to C out of the sweep
            _adapt_pass(ad.a, ad.rate, ad.inv_h0sq, ad.lo, ad.hi, msq1, C1, X1, co.ih)
        r = rec_row[it]
        if r >= 0:
            for j in range(rec_pts.size):
                trace[r, j, m] = X1[rec_pts[j] + 1, co.ih, 0]
    X[:, :, m:m + 1] = X1
    h2[:, m:m + 1] = h21
    if ad is not None:
        C[:, m:m + 1] = C1
        msq[:, m:m + 1] = msq1


@jit
def run_steps(co, X, C, u, rec, token, ad, msq):
    """Advance ``X`` (N, S, M) by ``u.shape[0]`` steps in place, member by member.

    ``C`` (N-1, M): activity per BM point and member, read at every step.
    ``u`` (n_steps, M): step-mean ear-canal pressure (Pa) of each step.
    ``rec``: the :class:`Recording` (h^2 sums, trace rows). ``token`` =
    shape_token(X.shape[1]).
    ``ad``: :class:`AdaptCoeffs` or None; with it, ``msq`` (N-1, M) and ``C`` are
    updated after every step (without it ``msq`` is not touched).
    """
    for m in range(X.shape[2]):
        _member(co, X, C, u, rec, token, ad, msq, m)


@jit_parallel
def run_steps_parallel(co, X, C, u, rec, token, ad, msq):
    """:func:`run_steps` with the members spread over the numba threads (each runs
    its members for the whole call: no synchronisation between steps). Members are
    independent and each is stepped by the same code, so every number is
    bit-identical to the serial kernel."""
    for m in prange(X.shape[2]):
        _member(co, X, C, u, rec, token, ad, msq, m)
