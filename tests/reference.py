"""Plain-NumPy twins of the numba kernels, for tests only: slow, dense, no numba.

Each twin restates the defining equations of its kernel (module docstrings of
timesim.timedomain.stepper / step_kernels, timesim.solvers.frequency_kernels, quadrature) and solves
them with dense NumPy linear algebra, taking the model's matrices from
timesim.solvers.statespace. They share no code with the kernels. Units SI throughout.
"""
from __future__ import annotations

import numpy as np

from timesim.solvers.statespace import fluid_matrix, layout, local_dynamics, segment_blocks


# ------------------------------------------------------------------ helpers

def equilibrated_solve(A, rhs):
    """Solve A x = rhs (dense, real or complex) after scaling rows, then columns, to unit
    max-norm; the scalings do not change x, only the rounding (the model's entries span
    ~20 decades in SI units). Returns (x, cond), cond = inf-norm condition number of the
    equilibrated matrix (the amplification of rounding errors in the scaled unknowns)."""
    A = np.asarray(A)
    r = 1.0 / np.abs(A).max(axis=1)
    Ar = A * r[:, None]
    c = 1.0 / np.abs(Ar).max(axis=0)
    As = Ar * c[None, :]
    rhs = np.asarray(rhs)
    rs = rhs * (r[:, None] if rhs.ndim == 2 else r)
    y = np.linalg.solve(As, rs)
    cond = np.linalg.norm(As, np.inf) * np.linalg.norm(np.linalg.inv(As), np.inf)
    return y * (c[:, None] if y.ndim == 2 else c), cond


def model_equations(model, C):
    """(D, B, b0, F, E) of dX/dt = D X + B p + b0 P_ec, F p = E dX/dt, as dense arrays:
    D (n, n) 1/s with the BM blocks D0_n + C_n D1_n for the given C (N-1,); B (n, N)
    m^2/kg (1/sigma on the velocity rows); b0 (n,) m^2/kg; F (N, N) 1/(kg m^-2 s^2);
    E (N,) int, the velocity row of each pressure unknown."""
    lay = layout(model)
    D0, D1, ow = segment_blocks(model)
    C = np.asarray(C, float)
    D = np.zeros((lay.n_states, lay.n_states))
    D[:2, :2] = ow
    s = lay.per_segment
    for n in range(model.N - 1):
        i = lay.v[n]
        D[i:i + s, i:i + s] = D0[n] + C[n] * D1[n]
    _, B, b0 = local_dynamics(model)           # neither depends on C
    return D, B.toarray(), np.asarray(b0, float), fluid_matrix(model).toarray(), \
        lay.velocity_rows


# ------------------------------------------------------------------ (a) one stepper step

def midpoint_step(model, C, X, u, dt):
    """One implicit-midpoint step, straight from the defining equations (1) of
    timesim.timedomain.stepper: unknowns X' (n_states) and the midpoint pressure p (N), with
    Y = (X + X')/2, h = dt/2::

        X' = X + dt (D Y + B p + b0 u),   F p = E (D Y + B p + b0 u),

    one dense solve of size n_states + N. ``model`` any family; ``C`` (N-1,) 1;
    ``X`` (n_states,) in statespace order (m/s, m, Pa, ..); ``u`` Pa, the step-mean
    ear-canal pressure; ``dt`` s. Returns (X' (n_states,), p (N,) Pa, cond)."""
    D, B, b0, F, E = model_equations(model, C)
    n, N = D.shape[0], F.shape[0]
    h = dt / 2
    I = np.eye(n)
    A = np.zeros((n + N, n + N))
    A[:n, :n] = I - h * D                      # X' - h D X' - dt B p = X + h D X + dt b0 u
    A[:n, n:] = -dt * B
    A[n:, :n] = -0.5 * D[E]                    # F p - E B p - E D X'/2 = E D X/2 + E b0 u
    A[n:, n:] = F - B[E]
    rhs = np.concatenate([X + h * (D @ X) + dt * b0 * u, 0.5 * (D @ X)[E] + b0[E] * u])
    sol, cond = equilibrated_solve(A, rhs)
    return sol[:n], sol[n:], cond


def midpoint_step_eliminated(model, C, X, u, dt):
    """The same step by the pressure elimination of docs/numerics.md (time domain), per
    point n with local state z_n, block D_n, 1/sigma_n = B[E_n, n], inj_n = sigma_n b0[E_n]
    (G_me at the OW, else 0), G_n = (I - h D_n)^{-1}::

        ell_n = row 0 of G_n D_n,  gam_n = G_n[0, 0] / sigma_n,
        (F - diag(gam)) p = (ell_n . z_n + gam_n inj_n u)_n           (dense solve here)
        pi_n = p_n + inj_n u,   z'_n = G_n (I + h D_n) z_n + (2h/sigma_n) G_n e_0 pi_n.

    Arguments and units as :func:`midpoint_step`; returns (X', p, cond), cond that of
    the pressure system."""
    D, B, b0, F, E = model_equations(model, C)
    N = F.shape[0]
    h = dt / 2
    rows = [np.arange(E[n], E[n + 1] if n + 1 < N else D.shape[0]) for n in range(N)]
    G, gam, inj = [], np.zeros(N), np.zeros(N)
    sig_inv = B[E, np.arange(N)]
    rhs = np.zeros(N)
    for n, r in enumerate(rows):
        Dn = D[np.ix_(r, r)]
        Gn, _ = equilibrated_solve(np.eye(r.size) - h * Dn, np.eye(r.size))
        G.append(Gn)
        gam[n] = Gn[0, 0] * sig_inv[n]
        inj[n] = b0[E[n]] / sig_inv[n]
        rhs[n] = (Gn @ Dn)[0] @ X[r] + gam[n] * inj[n] * u
    p, cond = equilibrated_solve(F - np.diag(gam), rhs)
    Xn = np.empty_like(X)
    for n, r in enumerate(rows):
        Dn = D[np.ix_(r, r)]
        pi = p[n] + inj[n] * u
        Xn[r] = G[n] @ (X[r] + h * (Dn @ X[r])) + 2 * h * sig_inv[n] * G[n][:, 0] * pi
    return Xn, p, cond


# ------------------------------------------------------------------ (b) tridiagonal solve

def tridiagonal_dense(lower, diag, upper):
    """Dense n x n matrix with sub-, main and super-diagonal lower (n-1,), diag (n,),
    upper (n-1,) (any units; complex allowed)."""
    return np.diag(diag) + np.diag(lower, -1) + np.diag(upper, 1)


def gauss_solve(A, rhs):
    """x with A x = rhs by textbook Gaussian elimination with partial pivoting (row of the
    largest |entry| in the column), then back substitution; dense, O(n^3), complex ok."""
    A = np.array(A, complex)
    x = np.array(rhs, complex)
    n = A.shape[0]
    for k in range(n - 1):
        i = k + int(np.argmax(np.abs(A[k:, k])))
        A[[k, i]], x[[k, i]] = A[[i, k]], x[[i, k]]
        m = A[k + 1:, k] / A[k, k]
        A[k + 1:, k:] -= m[:, None] * A[k, k:]
        x[k + 1:] -= m * x[k]
    for k in range(n - 1, -1, -1):
        x[k] = (x[k] - A[k, k + 1:] @ x[k + 1:]) / A[k, k]
    return x


# ------------------------------------------------------------------ (c) quadrature panel sums

def transfer_dense(model, w):
    """(h (N-1,) m/Pa, cond): BM displacement per Pa of ear-canal pressure at angular
    frequency w (rad/s, Fourier convention exp(-i w t) f(t) dt, so d/dt -> i w) from the
    model's equations in the frequency domain, one dense solve in (X, p)::

        (i w I - D) X - B p = b0,   -i w E X + F p = 0

    (the same H = c (i w I - J)^{-1} b as statespace.jacobian's J, b, c, without forming
    J); cond as in :func:`equilibrated_solve`."""
    D, B, b0, F, E = model_equations(model, model.C)
    n, N = D.shape[0], F.shape[0]
    A = np.zeros((n + N, n + N), complex)
    A[:n, :n] = 1j * w * np.eye(n) - D
    A[:n, n:] = -B
    A[n + np.arange(N), E] = -1j * w
    A[n:, n:] = F
    sol, cond = equilibrated_solve(A, np.concatenate([b0, np.zeros(N)]))
    return sol[layout(model).h], cond


def filter_gain2(w, zeros, poles, gain2):
    """|F(i w)|^2 (1) of the shaping filter F(s) = sqrt(gain2) prod (s + z_k)/(s + p_k)
    (zeros, poles in rad/s) at angular frequency w (rad/s)."""
    s = 1j * w
    return gain2 * float(np.prod(np.abs(s + zeros) ** 2 / np.abs(s + poles) ** 2))


def panel_nodes(a, b, inv, x):
    """(w rad/s, dw/dx) at the rule points x in [-1, 1] of panel [a, b]; with inv > 0 the
    panel variable is t (1), w = inv / t, for the tail [inv, inf) (inv rad/s)."""
    t = 0.5 * (a + b) + 0.5 * (b - a) * np.asarray(x, float)
    dt_dx = 0.5 * (b - a)
    if inv > 0:
        return inv / t, dt_dx * inv / t ** 2
    return t, np.full(t.shape, dt_dx)


def panel_integrand(model, a, b, inv, rule, zeros, poles, gain2):
    """(f, cond): f[p, j, n] = (dw/dx) |F(i w)|^2 |H_n(w)|^2 (m^2/Pa^2 rad/s) at node j
    of panel [a_p, b_p] (nodes rule[0], ``inv`` as in :func:`panel_nodes`) for every BM
    point n; cond[p, j] that of the dense solve (:func:`transfer_dense`)."""
    x = rule[0]
    f = np.zeros((len(a), x.size, model.N - 1))
    cond = np.zeros((len(a), x.size))
    for p in range(len(a)):
        w, dw = panel_nodes(a[p], b[p], inv, x)
        for j in range(x.size):
            H, cond[p, j] = transfer_dense(model, w[j])
            f[p, j] = dw[j] * filter_gain2(w[j], zeros, poles, gain2) * np.abs(H) ** 2
    return f, cond


def panel_sums(f, rule):
    """(K, E) per panel p and BM point n from the integrand f of :func:`panel_integrand`
    (m^2/Pa^2 rad/s): K[p, n] the Kronrod sum of |F(i w)|^2 |H_n(w)|^2 dw over the panel
    (m^2/Pa^2 rad/s = m^2/(Pa^2 s)), E[p, n] its error estimate (same units): d = |K - G|
    against the embedded Gauss sum G, scaled like QUADPACK's with K in place of its
    resasc, K min(1, (200 d / K)^1.5), never above d. ``rule`` (3, n_nodes): nodes in
    [-1, 1], Kronrod weights, Gauss weights (0 off the Gauss nodes)."""
    K = np.einsum("j,pjn->pn", rule[1], f)
    G = np.einsum("j,pjn->pn", rule[2], f)
    d = np.abs(K - G)
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = np.where(K > 0, K * np.minimum(1.0, (200 * d / K) ** 1.5), d)
    return K, np.minimum(d, scaled)
