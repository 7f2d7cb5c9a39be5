"""Frequency-domain solver against independent routes: dense state space and Lyapunov."""
import numpy as np
import pytest
import scipy.linalg as sla

from timesim.solvers.freqdomain import (mean_square_height, mean_square_jvp, stability_criterion,
                                tone_response, transfer_function)
from timesim.model.noise import noise_spectrum
from timesim.constants import TWO_PI
from timesim.config.specs import NoiseSpec
from timesim.solvers.statespace import jacobian, layout, state_scaling

from conftest import KERNELS


@pytest.mark.parametrize("variant", ["standard", "talmadge"])
@pytest.mark.parametrize("kernel", list(KERNELS))
def test_transfer_matches_state_space(model_factory, kernel, variant):
    m = model_factory(kernel=kernel, variant=variant)
    J, b, c = jacobian(m)
    T = state_scaling(m)  # solve the scaled system for accuracy; J has entries ~1e11
    Js, bs = J / T[:, None] * T[None, :], b / T
    w = np.geomspace(30.0, 3e5, 60)
    tf = transfer_function(m, w)
    lay = layout(m)
    for i, wi in enumerate(w):
        y = np.linalg.solve(1j * wi * np.eye(J.shape[0]) - Js, bs)
        h_ss = y[lay.h] * T[lay.h]
        rel = np.abs(tf.h[i] - h_ss) / np.abs(h_ss)
        assert rel.max() < 1e-8, (wi, rel.max())
        assert abs(tf.ow[i] - y[1] * T[1]) < 1e-8 * abs(y[1] * T[1])


def _augmented(m, spectrum):
    """Scaled (J, b) of the state augmented with the noise filter, and the scaling T."""
    J, b, _ = jacobian(m)
    A, B, C, D = spectrum.state_space()
    n, nf = J.shape[0], A.shape[0]
    Ja = np.zeros((n + nf, n + nf))
    Ja[:n, :n], Ja[:n, n:], Ja[n:, n:] = J, np.outer(b, C), A
    ba = np.concatenate([b * D, B])
    T = np.concatenate([state_scaling(m), np.ones(nf)])
    return Ja / T[:, None] * T[None, :], ba / T, T


def lyapunov_mean_square(m, spectrum):
    """<h_n^2> from the stationary covariance of the state augmented with the noise filter."""
    Js, bs, T = _augmented(m, spectrum)
    P = sla.solve_continuous_lyapunov(Js, -np.outer(bs, bs) * spectrum.sigma ** 2)
    h = layout(m).h
    return np.diag(P)[h] * T[h] ** 2


def lyapunov_mean_square_jvp(m, spectrum, dC):
    """d<h_n^2> along dC from the Lyapunov route: J is affine in C, so with
    dJ = (J(C + eps dC) - J(C)) / eps (exact for any eps, up to rounding), dP solves
    J dP + dP J^T + dJ P + P dJ^T = 0."""
    Js, bs, T = _augmented(m, spectrum)
    eps = 1e-3
    dJ = (_augmented(m.with_activity(m.C + eps * dC), spectrum)[0] - Js) / eps
    P = sla.solve_continuous_lyapunov(Js, -np.outer(bs, bs) * spectrum.sigma ** 2)
    dP = sla.solve_continuous_lyapunov(Js, -(dJ @ P + P @ dJ.T))
    h = layout(m).h
    return np.diag(dP)[h] * T[h] ** 2


CASES = [("zero_derivative", 'type = "none"'), ("zero_derivative", 'type = "cancel"\nf = 0.9'),
         ("derivative", 'type = "cancel"\nf = 0.99'), ("piecewise", 'type = "cancel"\nf = 0.5')]


@pytest.mark.parametrize("color", ["white", "pink", "blue"])
@pytest.mark.parametrize("kernel, activity", CASES)
def test_mean_square_matches_lyapunov(model_factory, kernel, activity, color):
    m = model_factory(N=30, kernel=kernel, activity=activity)
    spectrum = noise_spectrum(NoiseSpec(color=color, level=1e-3))
    tol = 1e-4
    ms = mean_square_height(m, spectrum, tol=tol)
    ref = lyapunov_mean_square(m, spectrum)
    assert ms.rel_error.max() <= tol
    # the quadrature's stated accuracy is tol; the Lyapunov solve is ~1e-10
    assert np.max(np.abs(ms.value / ref - 1)) <= tol


@pytest.mark.parametrize("kernel, activity, color", [
    ("zero_derivative", 'type = "cancel"\nf = 0.9', "white"),
    ("derivative", 'type = "cancel"\nf = 0.99', "pink"),
    ("piecewise", 'type = "cancel"\nf = 0.5', "blue")])
def test_mean_square_jvp_matches_lyapunov_derivative(model_factory, kernel, activity, color):
    m = model_factory(N=30, kernel=kernel, activity=activity)
    spectrum = noise_spectrum(NoiseSpec(color=color, level=1e-3))
    ms = mean_square_height(m, spectrum, tol=1e-4)
    rng = np.random.default_rng(7)
    V = rng.normal(size=(m.x.size, 2)) * m.C[:, None]
    d = mean_square_jvp(m, spectrum, ms, V)
    assert d.shape == V.shape
    assert np.array_equal(mean_square_jvp(m, spectrum, ms, V[:, 1]), d[:, 1])
    for j in range(2):
        ref = lyapunov_mean_square_jvp(m, spectrum, V[:, j])
        # the derivative of a quadrature sum resolved to 1e-4 for <h^2>; its integrand
        # has sharper (double) peaks, so allow 10x the quadrature tolerance
        assert np.max(np.abs(d[:, j] - ref)) <= 1e-3 * np.max(np.abs(ref))


def test_quadrature_panel_limit_fails_clearly(model_factory):
    """The panel budget (memory) is a limit with a message, not an out-of-memory."""
    from timesim.solvers import quadrature
    from timesim.solvers.frequency_kernels import freq_args
    m = model_factory(N=30, kernel="zero_derivative", activity='type = "cancel"\nf = 0.9')
    w_max = 10.0 * float(np.max(m.w_res))
    edges = np.linspace(0.0, w_max, 5)
    with pytest.raises(RuntimeError, match=r"not converged with \d+ panels \(limit 8;"):
        quadrature.integrate(freq_args(m), noise_spectrum(NoiseSpec(level=1e-3)), edges,
                             w_max, tol=1e-8, max_panels=8)
    # an initial grid already over budget is refused before anything is allocated
    fine = np.linspace(0.0, w_max, 20)
    with pytest.raises(RuntimeError, match=r"initial grid needs 19 panels \(limit 8,"):
        quadrature.integrate(freq_args(m), noise_spectrum(NoiseSpec(level=1e-3)), fine,
                             w_max, max_panels=8)


def test_mean_square_scales_with_level_squared(model_factory):
    m = model_factory(N=30, kernel="zero_derivative", activity='type = "none"')
    a = mean_square_height(m, noise_spectrum(NoiseSpec(level=1e-3))).value
    b = mean_square_height(m, noise_spectrum(NoiseSpec(level=3e-3))).value
    assert np.allclose(b, 9 * a, rtol=1e-12)


def test_unstable_model_is_refused(model_factory):
    m = model_factory(N=30, kernel="exponential", activity='type = "cancel"\nf = 0.99')
    with pytest.raises(ValueError, match="unstable"):
        mean_square_height(m, noise_spectrum(NoiseSpec()))


def test_tone_response_peaks_at_the_place(model_factory):
    m = model_factory(N=200, kernel="zero_derivative", activity='type = "none"')
    for f_hz in (300.0, 2000.0):
        r = tone_response(m, f_hz, level_db_spl=60.0)
        x_peak = r.x[np.argmax(r.amplitude)]
        x_place = np.log(m.params.w0 / (TWO_PI * f_hz)) / m.params.k
        assert abs(x_peak - x_place) < 0.1 * m.params.L
        H = transfer_function(m, TWO_PI * f_hz).h[0]
        assert np.allclose(r.amplitude, np.sqrt(2) * 20e-6 * 1e3 * np.abs(H), rtol=1e-12)
        assert np.all(np.diff(r.phase[: np.argmax(r.amplitude)]) < 0)  # travelling wave lag


@pytest.mark.parametrize("kernel, predicted", [("exponential", True), ("zero_derivative", False),
                                               ("derivative", False)])
def test_stability_criterion_agrees_with_eigenvalues(model_factory, kernel, predicted):
    m = model_factory(N=60, kernel=kernel, activity='type = "cancel"\nf = 0.99')
    unstable, w_worst = stability_criterion(m)
    assert unstable.any() == predicted
    lam = np.linalg.eigvals(jacobian(m)[0])
    ext = lam[(lam.imag > 0) & (lam.imag < m.w_res_last)]
    assert (ext.real.max() > 0) == predicted
    assert np.all(np.isnan(w_worst[~unstable]))
