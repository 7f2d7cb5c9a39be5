"""State-space form  dX/dt = J X + b P_ec,  h = c X.

State X = (v_ow, d_ow, then per BM segment n = 1..N-1: v_n, h_n, q_1n .. q_mn),
size 2 + (2 + m)(N - 1) for m kernel exponentials (3N - 1 for one).

Local dynamics without the fluid: dX/dt = D X + B p + b0 P_ec, where D is
block diagonal (one (2+m)x(2+m) block per segment, D_n = D0_n + C_n D1_n, and
a 2x2 OW block), B puts p_0 / sigma_ow and p_n / sigma_bm on the velocity rows
and b0 = G_me / sigma_ow on the OW velocity row. The fluid says F p = E dX/dt
(E selects the velocity rows; F is tridiagonal), hence

    M p = E D X + E b0 P_ec,   M = F - E B   (tridiagonal, constant in C),
    J = D + B M^{-1} E D,      b = b0 + B M^{-1} E b0.

``pressure_matrix`` is the same matrix the time-domain stepper factorises.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from timesim.model import Model


class Layout(NamedTuple):
    """Where each state of X sits: per-element indices of v, h and the other local states."""
    n_states: int        # total size of X
    per_segment: int     # 2 + m
    v: np.ndarray        # index of v_n for each BM segment
    h: np.ndarray        # index of h_n
    q: np.ndarray        # (m, n_bm) indices of the other local states (kernel, TM)
    velocity_rows: np.ndarray  # E: row of X for each pressure unknown p_0..p_{N-1}


def layout(model: Model) -> Layout:
    """The :class:`Layout` of X for ``model`` (``n_local`` states per BM element)."""
    s = model.n_local
    m = s - 2
    n_bm = model.x.size
    base = 2 + s * np.arange(n_bm)
    q = base[None, :] + 2 + np.arange(m)[:, None]
    return Layout(2 + s * n_bm, s, base, base + 1, q, np.concatenate([[0], base]))


def segment_blocks(model: Model):
    """(D0, D1, ow) of the model's family: D_n = D0[n] + C_n D1[n], shape (n_bm, s, s);
    ``ow`` is the 2x2 OW block acting on (v_ow, d_ow)."""
    return model.segment_blocks()


def local_dynamics(model: Model):
    """(D, B, b0): sparse D (n x n), sparse B (n x N), dense b0 (n,)."""
    lay = layout(model)
    D0, D1, ow = segment_blocks(model)
    blocks = D0 + model.C[:, None, None] * D1
    D = sp.block_diag([ow, *blocks], format="csr")
    rows = lay.velocity_rows
    scale = np.concatenate([[1 / model.sigma_ow], model.bm_coupling])
    B = sp.csr_matrix((scale, (rows, np.arange(model.N))), shape=(lay.n_states, model.N))
    b0 = np.zeros(lay.n_states)
    b0[0] = model.G_me / model.sigma_ow
    return D, B, b0


def fluid_matrix(model: Model) -> sp.csr_matrix:
    """F (N x N, 1/(kg m^-2 s^2)): accelerations = F p."""
    N, a, a_ow = model.N, model.a_bm, model.a_ow
    main = np.full(N, -2 * a)
    main[0] = -a_ow
    upper = np.full(N - 1, a)
    upper[0] = a_ow
    lower = np.full(N - 1, a)
    return sp.diags([lower, main, upper], [-1, 0, 1], format="csr")


def pressure_matrix(model: Model) -> np.ndarray:
    """M = F - E B in LAPACK banded form (3, N): rows upper, main, lower."""
    F = fluid_matrix(model)
    ab = np.zeros((3, model.N))
    ab[0, 1:] = F.diagonal(1)
    ab[1] = F.diagonal(0)
    ab[2, :-1] = F.diagonal(-1)
    ab[1, 0] -= 1 / model.sigma_ow
    ab[1, 1:] -= model.bm_coupling
    return ab


def jacobian(model: Model):
    """Dense (J, b, c): J (n x n, 1/s), b (n,), c (M x n) selecting h_n."""
    lay = layout(model)
    D, B, b0 = local_dynamics(model)
    E = lay.velocity_rows
    ab = pressure_matrix(model)
    ED = D[E].toarray()
    rhs = np.column_stack([ED, b0[E]])
    sol = sla.solve_banded((1, 1), ab, rhs)       # M^{-1} [E D, E b0]
    J = D.toarray() + B @ sol[:, :-1]
    b = b0 + B @ sol[:, -1]
    c = sp.csr_matrix((np.ones(model.x.size), (np.arange(model.x.size), lay.h)),
                      shape=(model.x.size, lay.n_states))
    return J, b, c


def pencil(model: Model):
    """Sparse descriptor pencil (A, E_mass) in z = (X, p): E_mass dz/dt = A z.

    Rows: dX/dt = D X + B p;  0 = E D X + (E B - F) p  (p kept algebraic).
    """
    lay = layout(model)
    D, B, _ = local_dynamics(model)
    E = lay.velocity_rows
    A = sp.bmat([[D, B], [D[E], B[E] - fluid_matrix(model)]], format="csc")
    n = lay.n_states
    mass = sp.diags(np.concatenate([np.ones(n), np.zeros(model.N)]), format="csc")
    return A, mass


def state_scaling(model: Model) -> np.ndarray:
    """Diagonal T with X = T Y making the entries of T^{-1} J T comparable (for Lyapunov)."""
    return model.state_scaling()
