"""Frequency-domain solver against independent routes: dense state space and Lyapunov."""
import numpy as np
import pytest
import scipy.linalg as sla

from timesim.solvers.freqdomain import (mean_square_height, mean_square_jvp, net_friction_map,
                                        resonance_net_friction, stability_criterion,
                                        tone_response, transfer_function)
from timesim.model.noise import noise_spectrum
from timesim.constants import TWO_PI
from timesim.config.specs import NoiseSpec
from timesim.solvers.statespace import jacobian, layout, state_scaling

from timesim.config.loader import load_config
from timesim.model import design

from conftest import KERNELS, make_model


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


# --------------------------------------------------------------------------- net friction

@pytest.mark.parametrize("variant", ["standard", "talmadge"])
@pytest.mark.parametrize("kernel", list(KERNELS))
def test_net_friction_map_at_resonance(model_factory, kernel, variant):
    # the map on a common frequency axis, read on its diagonal, against the per-point
    # route of resonance_net_friction, and against C_100f's defining identity 1 - f
    m = model_factory(kernel=kernel, variant=variant)
    xi_net = net_friction_map(m, m.w_res)
    assert xi_net.shape == (m.w_res.size, m.x.size)
    diag = np.diagonal(xi_net)
    assert np.allclose(diag, resonance_net_friction(m), rtol=1e-12, atol=0)
    assert np.allclose(diag, 1 - 0.9, rtol=0, atol=1e-10)  # conftest's f = 0.9


@pytest.mark.parametrize("variant", ["standard", "talmadge"])
def test_net_friction_map_exponential_by_hand(variant):
    # g~ = xi w0^2 / (r + i w) gives Im Z = xi w - C xi w0^2 w / (r^2 + w^2), so
    # Xi_net = 1 - C w0^2 / (r^2 + w^2) with r = alpha w_res_pas(x): xi(x) cancels
    alpha, N = 1.5, 40                      # conftest's exponential kernel
    p = make_model(N=N, variant=variant, activity='type = "none"').params
    x = np.arange(1, N) * p.L / N
    # a hand-made profile of the size of C_100 ~ (1 + alpha^2) e^{-2kx}, so that the
    # active term is O(1) and the model keeps a resonance everywhere
    C = (1 + alpha ** 2) * np.exp(-2 * p.k * x) * (0.2 + 0.6 * np.sin(np.arange(1, N)) ** 2)
    prof = ", ".join(repr(float(v)) for v in C)
    m = make_model(N=N, kernel="exponential", variant=variant,
                   activity=f'type = "profile"\nprofile = [{prof}]')
    w_pas = p.w0 * np.exp(-p.k * x) + (p.w1 if variant == "talmadge" else 0.0)
    w = np.geomspace(2 * np.pi * 10, 2 * np.pi * 30e3, 25)[:, None]
    active = C * p.w0 ** 2 / ((alpha * w_pas) ** 2 + w ** 2)
    got = net_friction_map(m, w[:, 0])
    assert np.all(np.abs(got - (1 - active)) <= 1e-12 * (1 + active))


def test_net_friction_map_passive_and_derivative(model_factory):
    passive = model_factory(kernel="zero_derivative", activity='type = "none"')
    w = np.geomspace(100.0, 2e5, 7)
    assert np.all(net_friction_map(passive, w) == 1.0)
    # the derivative kernel g~ = -i w xi: Xi_net = 1 - C at every frequency
    d = model_factory(kernel="derivative", activity='type = "cancel"\nf = 0.99')
    assert np.allclose(net_friction_map(d, w), 1 - d.C[None, :], rtol=0, atol=1e-13)


@pytest.mark.parametrize("omega, match", [([100.0, 0.0], r"omega = 0\.0 \(entry 1\)"),
                                          ([np.nan], "omega = nan"),
                                          ([[1.0, 2.0]], "shape")])
def test_net_friction_map_bad_omega(model_factory, omega, match):
    with pytest.raises(ValueError, match=match):
        net_friction_map(model_factory(), omega)


# --------------------------------------------------------------------------- criterion at x = L

@pytest.mark.parametrize("kernel", list(KERNELS))
def test_criterion_at_apex_is_the_last_point(model_factory, kernel):
    m = model_factory(N=60, kernel=kernel, activity='type = "cancel"\nf = 0.99')
    unstable, w_worst = stability_criterion(m)
    apex, w_apex = stability_criterion(m, at="apex")
    assert apex.shape == w_apex.shape == (1,)
    assert apex[0] == unstable[-1]
    assert np.array_equal(w_apex, w_worst[-1:], equal_nan=True)


def test_criterion_at_apex_sees_only_the_apex_kernel(model_factory):
    # conftest's piecewise kernel: exponential alpha = 1 for x < 0.4 L, flagged at
    # f = 0.9 (1 < sqrt(0.9/0.1) = 3), zero derivative (1, 2) at the apex, not flagged
    m = model_factory(N=60, kernel="piecewise")
    unstable, _ = stability_criterion(m)
    base = m.x < 0.4 * m.params.L
    assert unstable[base].all() and not unstable[~base].any()
    assert not stability_criterion(m, at="apex")[0][0]


@pytest.mark.parametrize("variant", ["standard", "talmadge"])
@pytest.mark.parametrize("resonance", ["passive", "self_consistent"])
@pytest.mark.parametrize("f", [0.9, 0.99])
def test_criterion_exponential_apex_equals_all(variant, resonance, f):
    # For g~ = xi w0^2 / (r + i w), r = alpha w_pas, and C_100f evaluated at w_R:
    # Xi_net(x, w) = 1 - f (r^2 + w_R^2) / (r^2 + w^2), increasing in w, so a point is
    # flagged iff Xi_net(x, 0+) < 0, i.e. (1 - f) alpha^2 < f u_R^2 with u_R = w_R / w_pas:
    # u_R = 1 ("passive"), u_R^2 = 1 + f alpha xi / w_pas ("self_consistent", from
    # w_res^2 = K + f xi r). u_R never decreases towards the apex (xi / w_pas grows),
    # so the apex verdict is the all-x verdict ("flagged somewhere"). On the sampled
    # grid the verdict is decided by its first frequency w_1 = w_res / n_grid.
    alphas = list(np.geomspace(1.0, 20.0, 12))
    if resonance == "self_consistent":
        # between the thresholds of the first and the last BM point, which solve
        # (1 - f) a^2 = f (1 + f a eps) with eps = xi / w_pas: only part of the BM is flagged
        passive = make_model(N=60, variant=variant, activity='type = "none"')
        eps = passive.xi[[0, -1]] / passive.w_pas[[0, -1]]
        a_x = (f * f * eps + np.sqrt((f * f * eps) ** 2 + 4 * (1 - f) * f)) / (2 * (1 - f))
        alphas.append(float(np.sqrt(a_x[0] * a_x[1])))
    for alpha in alphas:
        m = design(load_config(text=f'[model]\nN = 60\nvariant = "{variant}"\n[kernel]\n'
                                    f'type = "exponential"\nalpha = {float(alpha)!r}\n'
                                    f'[activity]\ntype = "cancel"\nf = {f}\n'
                                    f'resonance = "{resonance}"\n'))
        u_R2 = 1 + (f * alpha * m.xi / m.w_pas if resonance == "self_consistent" else 0 * m.xi)
        n_grid = 2000
        lhs = (1 - f) * alpha ** 2
        rhs = f * u_R2 - (m.w_res / (n_grid * m.w_pas)) ** 2
        clear = np.abs(lhs - rhs) > 1e-9 * rhs   # rounding of Im Z
        unstable, _ = stability_criterion(m, n_grid)
        assert np.array_equal(unstable[clear], (lhs < rhs)[clear]), alpha
        assert stability_criterion(m, at="apex")[0][0] == unstable.any(), alpha
        if resonance == "passive":   # one verdict everywhere: alpha < sqrt(f / (1 - f))
            assert unstable.all() or not unstable.any()
            if abs(alpha - np.sqrt(f / (1 - f))) > 1e-3 * alpha:   # the grid moves it ~1e-7
                assert unstable.any() == (alpha < np.sqrt(f / (1 - f)))
    if resonance == "self_consistent":   # the last alpha: flagged near the apex only
        assert unstable[-1] and not unstable[0]


def test_criterion_bad_at(model_factory):
    with pytest.raises(ValueError, match=r"at = 'base'.*'all', 'apex'"):
        stability_criterion(model_factory(), at="base")
