"""The numba kernels against their plain-NumPy twins in tests/reference.py.

Every call of a real kernel or wrapper goes through one of the adapters right below
(kernel_*), so that a change of kernel signatures or module paths touches only them.

Tolerances come from the standard forward-error bound of a backward-stable solve,
||error|| <= c u cond ||x|| (u = 2^-53 the unit roundoff, cond the condition number
of the system actually solved, c a modest constant), with c = 100 for every test:
each side is O(1) operations per entry on banded or small blocks (the tridiagonal
growth factor is <= 2), so c ~ 10 would do; 100 leaves a margin of 10 without
hiding a real bug, whose error is O(h D) ~ 1 for an algebra slip in the step,
O(1) for a wrong pivot or node. The condition numbers are computed by the twins
(of the equilibrated dense systems they solve), never read off the comparison.
"""
from pathlib import Path

import numpy as np
import pytest

import reference as ref
from timesim.config import load_config
from timesim.config.specs import NoiseSpec
from timesim.model import design
from timesim.model.noise import noise_spectrum
from timesim.solvers import frequency_kernels, quadrature
from timesim.solvers.frequency_kernels import freq_args
from timesim.solvers.statespace import jacobian, state_scaling
from timesim.timedomain.stepper import design_stepper, init_state, run_segment, to_statespace

U = np.finfo(float).eps / 2   # unit roundoff of float64
C_ROUND = 100.0               # the constant c of the module docstring
RUNS = Path(__file__).resolve().parents[1] / "runs"


# ------------------------------------------------------------------ adapters (only these call kernels)

def kernel_step(model, dt, X, C, u):
    """One stepper step through the public wrapper: X (n_states, M) statespace vectors,
    C (N-1, M), u (M,) Pa step-mean input (as two equal pressure samples: u exactly);
    no adaptation. Returns X' (n_states, M)."""
    co = design_stepper(model, dt)
    st = init_state(co, n_members=X.shape[1], X0=X, C=C)
    st, _ = run_segment(co, st, pressure=np.vstack([u, u]))
    return to_statespace(co, st.X)


def kernel_tridiagonal_solve(lower, diag, upper, rhs):
    """Solve the J tridiagonal systems in the columns of lower (n-1, J), diag (n, J),
    upper (n-1, J), rhs (n, J) with frequency_kernels' factor + substitute; returns x (n, J)."""
    c = np.complex128
    lo, d, up, x = (np.array(a, c, order="C") for a in (lower, diag, upper, rhs))
    n, J = d.shape
    du2, piv = np.empty((n, J), c), np.empty((n, J), np.int8)
    frequency_kernels._factor_tridiagonal(lo, d, up, du2, piv)
    frequency_kernels._substitute(lo, d, up, du2, piv, x)
    return x


def kernel_panel_sums(model, spectrum, a, b, inv):
    """(k_out, e_out) of frequency_kernels.panel_sums for panels [a_p, b_p] (inv as there), the
    quadrature's rule and the spectrum's shaping filter; each (n_panels, N-1)."""
    a, b = np.ascontiguousarray(a, float), np.ascontiguousarray(b, float)
    k = np.empty((a.size, model.N - 1))
    e = np.empty_like(k)
    noise = frequency_kernels.NoiseFilter(spectrum.zeros, spectrum.poles, spectrum.gain2)
    frequency_kernels.panel_sums(a, b, float(inv), quadrature.RULE, freq_args(model), noise,
                                 k, e)
    return k, e


def quadrature_rule():
    return quadrature.RULE


# ------------------------------------------------------------------ models

def box_model():
    """runs/quickstart.toml at N = 24: zero-derivative kernel (two exponentials per
    point), C_99 activity (C from -2.2 to -3e-4, nonzero everywhere)."""
    return design(load_config(RUNS / "quickstart.toml", overrides=["model.N=24"]))


def neely_kim_model():
    """runs/neely_kim_1986.toml at N = 12 (gamma = 0.85 at every point)."""
    return design(load_config(RUNS / "neely_kim_1986.toml", overrides=["model.N=12"]))


MODELS = {"box": box_model, "neely_kim": neely_kim_model}


# ------------------------------------------------------------------ (a) stepper step

@pytest.mark.parametrize("family", sorted(MODELS))
def test_step_matches_midpoint_twin(family):
    """Three steps of two members (the model's C, and another C(x)) from random states
    with random inputs: each kernel step equals both twins' step from the same state,
    within C_ROUND u (cond_twin + cond_pressure) in the max-norm of the state scaled by
    statespace.state_scaling (entries O(1)): cond_twin that of the dense (X', p) system,
    cond_pressure that of the tridiagonal pressure system, which the kernel solves too
    (its s x s local inverses are better conditioned than either)."""
    m = MODELS[family]()
    dt = 1e-5
    rng = np.random.default_rng(11)
    if family == "box":
        C_other = m.C * (1 + 0.2 * rng.standard_normal(m.C.size))
    else:
        C_other = rng.uniform(0.5, 1.0, m.C.size)
    C = np.column_stack([m.C, C_other])
    M = C.shape[1]
    T = state_scaling(m)
    X = T[:, None] * rng.standard_normal((T.size, M))
    # input scale: unit scaled response, so the input path weighs like the state
    u_unit = np.array([np.abs(ref.midpoint_step(m, C[:, k], np.zeros(T.size), 1.0, dt)[0]
                              / T).max() for k in range(M)])
    for _ in range(3):
        u = rng.standard_normal(M) / u_unit
        Xk = kernel_step(m, dt, X, C, u)
        for k in range(M):
            X1, p1, cond1 = ref.midpoint_step(m, C[:, k], X[:, k], u[k], dt)
            X2, p2, cond2 = ref.midpoint_step_eliminated(m, C[:, k], X[:, k], u[k], dt)
            tol = C_ROUND * U * (cond1 + cond2)
            scale = np.abs(X1 / T).max()
            assert np.abs((X2 - X1) / T).max() <= tol * scale      # the twins agree
            assert np.abs(p2 - p1).max() <= tol * np.abs(p1).max()
            assert np.abs((Xk[:, k] - X1) / T).max() <= tol * scale
        X = Xk


# ------------------------------------------------------------------ (b) tridiagonal solve

def random_systems(rng, n, J, case):
    """J random complex tridiagonal systems of size n: 'dominant' (diagonal 4x the
    off-diagonals: few row swaps), 'tiny_pivots' (every third diagonal entry, the first
    one included, 1e-6 of the off-diagonals: elimination without pivoting grows the
    entries ~1e6-fold; row swaps at about half the rows or more), 'zero_pivots' (those
    entries exactly 0: elimination without pivoting divides by 0). All stay well
    conditioned (a uniformly tiny diagonal would not: singular for odd n)."""
    def c(*shape):
        return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
    lower, diag, upper, rhs = c(n - 1, J), c(n, J), c(n - 1, J), c(n, J)
    if case == "dominant":
        diag *= 4.0
    elif case == "tiny_pivots":
        diag[::3] *= 1e-6
    else:
        diag[::3] = 0.0
    return lower, diag, upper, rhs


TRIDIAGONAL_CASES = ("dominant", "tiny_pivots", "zero_pivots")


@pytest.mark.parametrize("case", TRIDIAGONAL_CASES)
@pytest.mark.parametrize("n", [1, 2, 3, 8, 40])
def test_tridiagonal_solve_matches_gauss(case, n):
    """Each column's solution equals numpy.linalg.solve on the dense matrix and the
    textbook elimination twin, within C_ROUND u cond_inf(A) ||x||_inf."""
    if case == "zero_pivots" and n == 1:
        pytest.skip("a 1 x 1 zero matrix is singular")
    rng = np.random.default_rng([n, TRIDIAGONAL_CASES.index(case)])
    J = 3
    lower, diag, upper, rhs = random_systems(rng, n, J, case)
    xk = kernel_tridiagonal_solve(lower, diag, upper, rhs)
    for j in range(J):
        A = ref.tridiagonal_dense(lower[:, j], diag[:, j], upper[:, j])
        x_np = np.linalg.solve(A, rhs[:, j])
        x_tw = ref.gauss_solve(A, rhs[:, j])
        tol = C_ROUND * U * np.linalg.cond(A, np.inf) * np.abs(x_np).max()
        assert np.abs(x_tw - x_np).max() <= tol
        assert np.abs(xk[:, j] - x_np).max() <= tol
        assert np.abs(xk[:, j] - x_tw).max() <= tol


# ------------------------------------------------------------------ (c) quadrature panel sums

def panels_for(model):
    """(finite panel edges a, b; tail panels a, b; w_max): a log-spaced cover of
    [0, w_max], one panel of +-3 half-widths on the sharpest resonance of J, and the
    tail [w_max, inf) in t = w_max / w in four panels."""
    lam = np.linalg.eigvals(jacobian(model)[0])
    lam = lam[lam.imag > 0]
    sharp = lam[np.argmax(lam.imag / -lam.real)]
    w_max = 10.0 * float(model.w_res.max())
    edges = np.concatenate([[0.0], np.geomspace(model.w_res.min() / 20, w_max, 9)])
    a = np.append(edges[:-1], sharp.imag + 3 * sharp.real)
    b = np.append(edges[1:], sharp.imag - 3 * sharp.real)
    t = np.linspace(0.0, 1.0, 5)
    return a, b, t[:-1], t[1:], w_max


SPECTRA = {"box": "pink", "neely_kim": "white"}


@pytest.mark.parametrize("family", sorted(MODELS))
def test_panel_sums_match_dense_quadrature(family):
    """k_out and e_out of every panel (finite and tail) equal the twin's sums of dense
    frequency-domain solves. Per panel, delta = C_ROUND u max_j cond_j bounds the
    normwise (over the BM points) relative error of H(w_j) of either route, so each
    |H_n|^2 is off by <= 3 delta max_n |H_n|^2 and, with S = sum_j (|wk_j| + |wg_j|)
    max_n f_j (f the integrand), |dK| <= 3 delta S; the error estimate is Lipschitz in
    (K, |K - G|) with constants (0.5, 1.5), so |dE| <= 6 delta S."""
    m = MODELS[family]()
    spectrum = noise_spectrum(NoiseSpec(color=SPECTRA[family]))
    rule = quadrature_rule()
    a, b, ta, tb, w_max = panels_for(m)
    for pa, pb, inv in ((a, b, 0.0), (ta, tb, w_max)):
        f, cond = ref.panel_integrand(m, pa, pb, inv, rule, spectrum.zeros, spectrum.poles,
                                      spectrum.gain2)
        K, E = ref.panel_sums(f, rule)
        delta = C_ROUND * U * cond.max(axis=1)
        assert delta.max() < 1e-4                  # the bound is tight enough to mean much
        S = np.einsum("j,pj->p", np.abs(rule[1]) + np.abs(rule[2]), f.max(axis=2))
        k, e = kernel_panel_sums(m, spectrum, pa, pb, inv)
        assert np.all(np.abs(k - K) <= 3 * (delta * S)[:, None])
        assert np.all(np.abs(e - E) <= 6 * (delta * S)[:, None])
