"""Kernels: g~ against an independent numerical Fourier transform of g(t)."""
import numpy as np
import pytest
from scipy.integrate import quad

from timesim.model.kernels import impulse_response, kernel_response

from conftest import KERNELS

EXP_KERNELS = [k for k in KERNELS if k != "derivative"]


def numerical_fourier(terms, n, w):
    """int_0^T g(t) e^{-iwt} dt by QUADPACK's oscillatory-weight routine (QAWO);
    T = 50 / min(r) leaves a tail below e^-50."""
    g = lambda t: impulse_response(terms, t)[0, n]  # noqa: E731
    T = 50.0 / terms.r[:, n].min()
    re = quad(g, 0, T, weight="cos", wvar=w, limit=500)[0]
    im = -quad(g, 0, T, weight="sin", wvar=w, limit=500)[0]
    return re + 1j * im


@pytest.mark.parametrize("kernel", EXP_KERNELS)
def test_transform_matches_numerical_fourier(model_factory, kernel):
    m = model_factory(kernel=kernel, activity='type = "none"')
    for n in (2, 20, 37):
        for factor in (0.3, 1.0, 2.0):
            w = factor * m.w_pas[n]
            exact = kernel_response(m.terms, w)[0, n]
            num = numerical_fourier(m.terms, n, w)
            # QAWF reaches ~1e-10 relative here; the two routes share no code.
            assert abs(num - exact) <= 1e-7 * abs(exact), (kernel, n, factor)


def test_zero_derivative_has_flat_transform_at_zero(model_factory):
    m = model_factory(kernel="zero_derivative", activity='type = "none"')
    for n in (0, 15, 38):
        dw = 1e-4 * m.w_pas[n]
        g = kernel_response(m.terms, [-dw, 0.0, dw])[:, n]
        slope = (g[2] - g[0]) / (2 * dw)
        # compare with the slope scale |g~(0)| / w_pas; a plain exponential has O(1) here
        assert abs(slope) * m.w_pas[n] <= 1e-6 * abs(g[1])
    m_exp = model_factory(kernel="exponential", activity='type = "none"')
    g = kernel_response(m_exp.terms, [-1e-4 * m_exp.w_pas[0], 1e-4 * m_exp.w_pas[0]])[:, 0]
    assert abs(g[1] - g[0]) / (2e-4) > 0.1 * abs(g).max()  # the check can fail


def test_approximate_derivative_integrates_to_zero(model_factory):
    m = model_factory(kernel="approximate_derivative", activity='type = "none"')
    g0 = kernel_response(m.terms, 0.0)[0]
    assert np.all(np.abs(g0) <= 1e-12 * m.terms.scale / m.w_pas)


def test_derivative_kernel_is_minus_i_xi_w(model_factory):
    m = model_factory(kernel="derivative", variant="talmadge", activity='type = "none"')
    w = np.array([10.0, 1e3, 1e5])
    assert np.allclose(kernel_response(m.terms, w), -1j * w[:, None] * m.xi[None, :], rtol=1e-14)
    assert m.terms.n_states == 0


def test_piecewise_switches_at_split(model_factory):
    m = model_factory(kernel="piecewise", activity='type = "none"')
    L = m.params.L
    base = m.x < 0.4 * L
    assert np.all(m.terms.c[1, base] == 0)              # exponential: one live term
    assert np.all(m.terms.c[1, ~base] == -4.0)          # zero derivative: -(a2/a1)^2
