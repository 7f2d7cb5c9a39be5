"""Numba kernel of the time stepper: plain arrays in, arrays updated in place.

The scheme, the meaning of every coefficient and the array conventions are
documented in :mod:`timesim.stepper`; this module does arithmetic only (no
validation, no allocation of results, no I/O).

Shapes: ``N`` points (point 0 = oval window, padded to the segment size),
``S`` states per point, ``M`` ensemble members, always innermost so that the
members share the tridiagonal sweep's dependency chain. ``S`` reaches the
kernel as the length of a tuple of zeros (``shape_token(S)``), i.e. through the
argument *type*: each state size compiles once (cached) with fully unrolled
loops, and a call dispatches like any other typed call. (``numba.literally``
did the same but re-ran type inference on every call: ~10-20 ms per call.)

Online adaptation (optional, :class:`AdaptCoeffs`): after each step, for every
BM point i and member m, with h the new displacement::

    msq[i, m] += a (h^2 - msq[i, m])                       (EMA of h^2)
    C[i, m] = clip(C[i, m] + rate[i] (1 - msq[i, m] inv_h0sq[i]), lo[i], hi[i])

in a separate pass over the points after the back substitution (stores to C
inside the sweep, or reading the arrays through the tuple per point, made the
step 2-3x slower; this pass costs ~1-3 ns per point, measured at N = 1000), so
the next step already uses the new C. With ``ad = None`` that branch is pruned
at compile time and the kernel is the plain stepper.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._jit import jit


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
def _steps(co, X, C, u, h2, trace, rec_row, token, ad, msq):
    S = len(token)
    N, _, M = X.shape
    cp = np.zeros((N, M))
    dp = np.zeros((N, M))
    kap = np.zeros((N, M))
    eps = np.zeros((N, M))
    pn = np.zeros(M)
    xs = np.empty(S)
    for it in range(u.shape[0]):
        if M == 1:  # carry the recurrences in registers (no store-load latency)
            cpp = 0.0
            dpp = 0.0
            ui = u[it, 0]
            for n in range(N):
                rhs, d, kx, e = _setup(co, X, C, ui, n, 0, S)
                inv = 1.0 / (d - co.lower[n] * cpp)
                cpp = co.upper[n] * inv
                dpp = (rhs - co.lower[n] * dpp) * inv
                cp[n, 0] = cpp
                dp[n, 0] = dpp
                kap[n, 0] = kx
                eps[n, 0] = e
            p = 0.0
            for n in range(N - 1, -1, -1):
                p = dp[n, 0] - cp[n, 0] * p
                pi = p + co.inj[n] * ui
                w = eps[n, 0] * (kap[n, 0] + co.k0s[n] * pi)
                hn = _update(co, X, xs, n, 0, pi, w, S)
                if n > 0:
                    h2[n - 1, 0] += hn * hn
        else:       # members innermost: M independent chains overlap in the pipeline
            for n in range(N):
                low = co.lower[n]
                nb = n - 1 if n > 0 else 0          # lower[0] = 0: value unused
                for m in range(M):
                    rhs, d, kx, e = _setup(co, X, C, u[it, m], n, m, S)
                    inv = 1.0 / (d - low * cp[nb, m])
                    cp[n, m] = co.upper[n] * inv
                    dp[n, m] = (rhs - low * dp[nb, m]) * inv
                    kap[n, m] = kx
                    eps[n, m] = e
            for m in range(M):
                pn[m] = 0.0
            for n in range(N - 1, -1, -1):
                for m in range(M):
                    p = dp[n, m] - cp[n, m] * pn[m]
                    pn[m] = p
                    pi = p + co.inj[n] * u[it, m]
                    w = eps[n, m] * (kap[n, m] + co.k0s[n] * pi)
                    hn = _update(co, X, xs, n, m, pi, w, S)
                    if n > 0:
                        h2[n - 1, m] += hn * hn
        if ad is not None:  # separate pass: keeps the stores to C out of the sweep
            _adapt_pass(ad.a, ad.rate, ad.inv_h0sq, ad.lo, ad.hi, msq, C, X, co.ih)
        r = rec_row[it]
        if r >= 0:
            for n in range(1, N):
                for m in range(M):
                    trace[r, n - 1, m] = X[n, co.ih, m]


@jit
def _run_steps(co, X, C, u, h2, trace, rec_row, token, ad, msq):
    """Advance ``X`` (N, S, M) by ``u.shape[0]`` steps in place.

    ``C`` (N-1, M): activity per BM point and member, read at every step.
    ``u`` (n_steps, M): step-mean ear-canal pressure (Pa) of each step.
    ``h2`` (N-1, M): += h_n^2 after every step. ``trace`` (n_rec, N-1, M):
    row ``rec_row[i]`` <- h_n after step i when ``rec_row[i] >= 0``.
    ``token`` = shape_token(X.shape[1]). ``ad``: :class:`AdaptCoeffs` or None;
    with it, ``msq`` (N-1, M) and ``C`` are updated after every step.
    """
    _steps(co, X, C, u, h2, trace, rec_row, token, ad, msq)
