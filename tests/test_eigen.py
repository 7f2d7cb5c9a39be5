"""Eigenmodes and stability (timesim.solvers.eigen): dense route, uncoupled oscillators, fast path.

Tolerances:
* 1e-7 relative between eigenvalues from two exact routes (dense LAPACK on J versus
  shift-invert Arnoldi on the sparse pencil). Both are backward stable; the eigenvalues
  of these non-normal models have condition numbers up to ~1e4 relative to ||J|| ~ 1e11
  after balancing, and ARPACK stops at a 1e-12 relative residual, so ~1e-10 agreement is
  expected and 1e-7 leaves a wide margin while still failing on any wrong eigenvalue
  (neighbouring modes are >= 1e-3 apart relatively).
* 1e-8 relative to K_n for |Z(x_n, -i lambda)| at an uncoupled root: eigvals of a 3x3 or
  4x4 block with entries up to ~1e11 (1/s^2) has backward error ~ 1e-16 ||D_n||, and the
  residual of Z is at most a few ||D_n|| / K_n (<= ~1e3) times that.
"""
import numpy as np
import pytest

from timesim.config.loader import load_config
from timesim.solvers.eigen import (local_growth, modes, stability, stability_fast,
                           uncoupled_eigenvalues)
from timesim.model import design
from timesim.solvers.statespace import jacobian, pencil

RTOL = 1e-7

KERNELS = {
    "exponential": 'type="exponential"\nalpha=2',
    "approximate_derivative": 'type="approximate_derivative"\nalpha1=1\nalpha2=2',
    "zero_derivative": 'type="zero_derivative"\nalpha1=1\nalpha2=2',
    "convolved": 'type="convolved"\nalpha1=1\nalpha2=2',
    "derivative": 'type="derivative"',
    "piecewise": 'type="piecewise"\nbase={type="exponential", alpha=2}\n'
                 'apex={type="zero_derivative", alpha1=1, alpha2=2}',
}
C99 = '[activity]\ntype="cancel"\nf=0.99\n'


def build(N, kernel, activity="", variant="standard"):
    return design(load_config(text=f'[model]\nN={N}\nvariant="{variant}"\n'
                              f'[kernel]\n{KERNELS[kernel]}\n{activity}'))


def match(found, reference):
    """Relative distance from each eigenvalue in ``found`` to the nearest in ``reference``."""
    found, reference = np.atleast_1d(found), np.asarray(reference)
    return np.array([np.abs(reference - v).min() / abs(v) for v in found])


def impedance_at(model, w, n):
    """Z(x_n, w) (1/s^2) at complex frequencies w[i] and BM indices n[i] (formula of kernels.py)."""
    t = model.terms
    g = t.scale[n] * (t.c[:, n] / (t.r[:, n] + 1j * w)).sum(axis=0) - 1j * w * t.dscale[n]
    return model.K[n] - w ** 2 + 1j * model.xi[n] * w + model.C[n] * g


@pytest.mark.parametrize("kernel, states", [
    ("exponential", lambda N: 3 * N - 1),
    ("zero_derivative", lambda N: 2 + 4 * (N - 1)),  # 2 + 4(N - 1) states: 4N - 2, not 4N - 1
    ("derivative", lambda N: 2 * N),
])
def test_state_count(kernel, states):
    N = 40
    m = build(N, kernel, C99)
    J = jacobian(m)[0]
    assert J.shape == (states(N), states(N))
    A, mass = pencil(m)
    assert A.shape == (states(N) + N,) * 2
    assert modes(m).eigenvalues.size == states(N)


@pytest.mark.parametrize("variant", ["standard", "talmadge"])
@pytest.mark.parametrize("kernel", list(KERNELS))
def test_passive_limit_is_damped(kernel, variant):
    m = build(40, kernel, "", variant)
    assert np.all(m.C == 0)
    md = modes(m)
    assert md.oscillating.size >= m.x.size
    assert md.oscillating.real.max() < 0
    s = stability(md)
    assert s.stable and s.unstable.size == 0


@pytest.mark.parametrize("variant", ["standard", "talmadge"])
@pytest.mark.parametrize("kernel", ["exponential", "zero_derivative", "convolved", "derivative"])
def test_uncoupled_eigenvalues_are_roots_of_Z(kernel, variant):
    m = build(60, kernel, C99, variant)
    # the test's Z is the model's Z on the real axis ...
    w = np.geomspace(50.0, 2e5, 7)
    n = np.arange(m.x.size)
    Z = np.array([impedance_at(m, np.full(n.size, wi, complex), n) for wi in w])
    np.testing.assert_allclose(Z, m.impedance(w), rtol=1e-12, atol=1e-12 * m.K.max())
    # ... and vanishes, relative to K_n, at every oscillating root lambda (w = -i lambda)
    u = uncoupled_eigenvalues(m)
    assert u.eigenvalues.shape == (m.x.size, 2 + m.terms.n_states)
    assert np.all(u.oscillating.imag > 0)
    res = impedance_at(m, -1j * u.oscillating, u.segment)
    assert np.all(np.abs(res) <= 1e-8 * m.K[u.segment])
    # every point has its resonant root, close to i w_res and with the local growth rate
    assert np.all(np.abs(u.resonant.imag - m.w_res) < 0.01 * m.w_res)
    assert np.all(np.abs(u.resonant.real - local_growth(m)) < 0.1 * m.xi)


def test_split_uses_w_res_last():
    m = build(60, "exponential", C99)
    wl = m.w_res_last
    assert wl == m.w_res[-1]
    md = modes(m)
    assert md.w_res_last == wl
    assert np.all(md.extended.imag <= wl) and np.all(md.localized.imag > wl)
    assert md.extended.size + md.localized.size == md.oscillating.size
    # the split is the active resonance at x_{N-1}, not the passive one at x = L:
    p = m.params
    w_L = p.w0 * np.exp(-p.k * p.L)
    assert np.any((md.extended.imag > w_L) & (md.extended.imag <= wl))
    f = stability_fast(m)
    assert f.w_res_last == wl
    assert np.all(f.extended.imag <= wl) and np.all(f.localized.imag > wl)


def test_fast_route_is_bit_reproducible():
    """The Arnoldi start is fixed, so stability_fast gives the same bits on every call,
    whatever ran before it (ARPACK's own random start changed them at ~1e-9 1/s, and
    with them self_tune's C* and the digests of run files built on it)."""
    m = build(300, "zero_derivative", '[activity]\ntype = "cancel"\nf = 0.97')
    first = stability_fast(m)
    stability_fast(build(120, "exponential"))          # another ARPACK history
    again = stability_fast(m)
    assert first.extended.size >= 5
    assert np.array_equal(first.extended, again.extended)
    assert first.max_growth == again.max_growth


def test_mode_shapes_and_peaks():
    m = build(120, "exponential")  # passive: w_res = w_res_pas
    md = modes(m, vectors=True)
    assert np.all(match(md.oscillating, modes(m).oscillating) < RTOL)  # geev with/without vectors
    assert md.shapes.shape == (md.oscillating.size, m.x.size)
    np.testing.assert_allclose(np.abs(md.shapes).max(axis=1), 1.0, rtol=1e-14)
    p = m.params
    np.testing.assert_allclose(md.peak_x, np.log(p.w0 / md.localized.imag) / p.k, rtol=1e-14)
    # localized modes peak near the place of their resonance (within 5% of L)
    assert np.all(np.abs(md.peak_x_measured - md.peak_x) < 0.05 * p.L)


CASES = {
    "passive": ("exponential", "", "standard"),
    "exponential_C99": ("exponential", C99, "standard"),
    "zero_derivative_C99": ("zero_derivative", C99, "standard"),
    "approximate_derivative_C99": ("approximate_derivative", C99, "standard"),
    "talmadge_exponential_C99": ("exponential", C99, "talmadge"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_fast_path_matches_dense(case):
    kernel, activity, variant = CASES[case]
    m = build(80, kernel, activity, variant)
    md = modes(m)
    dense = stability(md)
    fast = stability_fast(m)
    # every eigenvalue the fast path returns is an eigenvalue of J
    for part in (fast.extended, fast.localized, fast.non_oscillating):
        assert np.all(match(part, md.eigenvalues) < RTOL)
    # all extended modes inside the guaranteed rectangle, each one found once
    want = md.extended[np.abs(md.extended.real) <= fast.re_cover]
    got = fast.extended[np.abs(fast.extended.real) <= fast.re_cover]
    assert fast.n_extended == fast.extended.size and got.size == want.size > 0
    assert np.all(match(want, got) < RTOL)
    # same least damped mode and verdict
    i = np.argmax(md.oscillating.real)
    assert abs(fast.max_growth - dense.max_growth) <= RTOL * abs(md.oscillating[i])
    assert fast.stable == dense.stable
    assert fast.disc_radius >= np.hypot(fast.re_cover, m.w_res_last / 2)
    if case == "exponential_C99":  # unstable extended (collective) modes, as in the paper
        assert np.any(md.extended.real > 0)
        assert np.any(~fast.unstable_localized)


def test_stability_summary_fields():
    m = build(60, "exponential", C99)
    md = modes(m)
    s = stability(md)
    assert s.max_growth == md.oscillating.real.max()
    expect = md.eigenvalues[(md.eigenvalues.real >= 0) & (md.eigenvalues.imag >= 0)]
    assert sorted(s.unstable.tolist(), key=abs) == sorted(expect.tolist(), key=abs)
    assert np.all(np.diff(s.unstable.real) <= 0)
    np.testing.assert_array_equal(s.unstable_localized, s.unstable.imag > m.w_res_last)
    assert not s.stable and s.max_growth > 0
