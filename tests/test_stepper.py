"""Time stepper: one-step map, order, exact stationary covariance, ensembles, resuming.

Small N throughout; the kernel compiles once per state size (cache=True).
References are dense and independent of the kernel: statespace.jacobian (J, b),
scipy's expm and Lyapunov solvers, always in the rescaled state of
statespace.state_scaling (entries of J reach 1e11).
"""
from functools import lru_cache

import numpy as np
import pytest
import scipy.linalg as sla

from timesim.timedomain import stepper
from timesim.config.loader import load_config
from timesim.model import design
from timesim.solvers.statespace import jacobian, layout, state_scaling
from timesim.timedomain.stepper import (design_stepper, init_state, member_generators, run_segment,
                             transition_matrices, white_noise)

from conftest import KERNELS

SIGMA = 1e-3  # Pa s^1/2


@lru_cache(maxsize=None)
def model(N=30, alpha=10.0, f=0.9, kernel=None):
    ktext = KERNELS[kernel] if kernel else f'type = "exponential"\nalpha = {alpha}'
    return design(load_config(
        text=f'[model]\nN = {N}\n[kernel]\n{ktext}\n[activity]\ntype = "cancel"\nf = {f}\n'))


def scaled(m, J=None, b=None):
    """(T, T^-1 J T, T^-1 b) with T = state_scaling."""
    T = state_scaling(m)
    if J is None:
        J, b, _ = jacobian(m)
    return T, J * (T[None, :] / T[:, None]), b / T


def cayley(Js, bs, dt):
    h = dt / 2
    eye = np.eye(Js.shape[0])
    return sla.solve(eye - h * Js, eye + h * Js), sla.solve(eye - h * Js, bs)


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_one_step_map_is_the_cayley_transform_of_J(kernel):
    """The O(N) pressure-eliminated step equals (I - hJ)^-1 (I + hJ) and (I - hJ)^-1 b
    built densely from statespace.jacobian, for every kernel and for a C(x) other than
    the model's (entering only through the Sherman-Morrison update). Both sides are
    float64 evaluations of the same matrices (scaled entries O(1)): 1e-11 is ~1e4
    rounding units; any error in the algebra is O(h) or larger."""
    m = model(kernel=kernel)
    C = m.C * (1 + 0.3 * np.random.default_rng(1).standard_normal(m.C.size))
    dt = 5e-6
    A, Bw = transition_matrices(design_stepper(m, dt), C=C)
    J, b, _ = jacobian(m.with_activity(C))
    T, Js, bs = scaled(m, J, b)
    As, Bs = cayley(Js, bs, dt)
    assert np.abs(A * (T[None, :] / T[:, None]) - As).max() < 1e-11 * np.abs(As).max()
    assert np.abs(Bw / T - Bs).max() < 1e-11 * np.abs(Bs).max()


def test_declared_order_against_expm():
    """Free response from a random (scaled) state vs expm(J t) x0 at t = 0.2 ms (about
    four periods of the basal modes): the fitted slope of log error vs log dt over
    four halvings must match ``stepper.order`` within 0.3. The error is 9e-4 at the largest
    dt (2 us), so all four points are in the asymptotic range (measured slope 2.00)."""
    m = model()
    T, Js, _ = scaled(m)
    y0 = np.random.default_rng(2).standard_normal(Js.shape[0])
    t_end = 2e-4
    ref = T * (sla.expm(Js * t_end) @ y0)
    dts = 2e-6 / 2.0 ** np.arange(4)
    errs = []
    for dt in dts:
        co = design_stepper(m, dt)
        st = init_state(co, X0=T * y0)
        st, _ = run_segment(co, st, n_steps=int(round(t_end / dt)))
        x = stepper.to_statespace(co, st.X)[:, 0]
        errs.append(np.linalg.norm((x - ref) / T) / np.linalg.norm(ref / T))
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert abs(slope - stepper.order) < 0.3, (slope, errs)
    assert errs[-1] < 1e-2


def _h_variances(m, P, T):
    lay = layout(m)
    return np.diag(P)[lay.h] * T[lay.h] ** 2


@pytest.mark.parametrize("alpha, f", [(10.0, 0.9), (2.0, 0.5)])
def test_stationary_variance_is_exact_at_any_dt(alpha, f):
    """The discrete chain X' = A X + B_w W, W ~ N(0, sigma^2 dt), has exactly the
    continuous stationary covariance (see stepper's docstring), so <h_n^2> from
    solve_discrete_lyapunov matches solve_continuous_lyapunov for dt far beyond any
    accuracy limit. The solvers agree to ~1e-9 here; 1e-6 is that margin, while any
    slip in the noise injection is >= 1e-4 already at dt = 1 us (next test)."""
    m = model(alpha=alpha, f=f)
    assert np.linalg.eigvals(jacobian(m)[0]).real.max() < 0, "test needs a stable model"
    T, Js, bs = scaled(m)
    hc = _h_variances(m, sla.solve_continuous_lyapunov(Js, -SIGMA ** 2 * np.outer(bs, bs)), T)
    for dt in (1e-6, 1e-5, 1e-4):
        A, Bw = transition_matrices(design_stepper(m, dt))
        As, Bs = A * (T[None, :] / T[:, None]), Bw / T
        hd = _h_variances(m, sla.solve_discrete_lyapunov(As, SIGMA ** 2 * dt * np.outer(Bs, Bs)), T)
        assert np.abs(hd / hc - 1).max() < 1e-6, dt


def test_white_noise_fed_as_pressure_samples_is_second_order():
    """The deterministic input path (u_k = (P_k + P_{k+1})/2) fed iid samples of variance
    sigma^2/dt: the stationary variance is then biased by O((omega dt)^2) (the bilinear
    transform's frequency Jacobian); the error must shrink as dt^2 (slope 2 +- 0.3) and be
    negative (too little variance). Exact discrete Lyapunov of the chain augmented by P_k."""
    m = model()
    T, Js, bs = scaled(m)
    hc = _h_variances(m, sla.solve_continuous_lyapunov(Js, -SIGMA ** 2 * np.outer(bs, bs)), T)
    dts = np.array([1e-6, 2e-6, 4e-6])
    errs = []
    for dt in dts:
        co = design_stepper(m, dt)
        n = co.n_states
        # response to one step of the sample path: P_k = 1 Pa, P_{k+1} = 0 and vice versa
        st = init_state(co, n_members=n + 2, X0=np.hstack([np.diag(T), np.zeros((n, 2))]))
        P = np.zeros((2, n + 2))
        P[0, n], P[1, n + 1] = 1.0, 1.0
        st, _ = run_segment(co, st, pressure=P)
        x = stepper.to_statespace(co, st.X) / T[:, None]
        Aa = np.zeros((n + 1, n + 1))
        Aa[:n, :n], Aa[:n, n] = x[:, :n], x[:, n]
        Ba = np.append(x[:, n + 1], 1.0)
        Pa = sla.solve_discrete_lyapunov(Aa, SIGMA ** 2 / dt * np.outer(Ba, Ba))
        err = _h_variances(m, Pa[:n, :n], T) / hc - 1
        assert err.max() < 0
        errs.append(np.abs(err).max())
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert abs(slope - 2) < 0.3, (slope, errs)


def test_tone_is_the_continuous_response_at_the_warped_frequency():
    """Trapezoidal sampled input = bilinear transform: started on the steady state
    X = Re(H(omega_a) e^{i omega t}), H = (i omega_a - J)^-1 b and
    omega_a = (2/dt) tan(omega dt/2), the stepped tone stays on it (no transient).
    Relative error 1e-8: rounding accumulated over 400 steps of an O(1) map."""
    m = model()
    T, Js, bs = scaled(m)
    dt, w = 4e-6, 2 * np.pi * 3000.0
    wa = 2 / dt * np.tan(w * dt / 2)
    H = T * np.linalg.solve(1j * wa * np.eye(Js.shape[0]) - Js, bs)
    co = design_stepper(m, dt)
    n_steps = 400
    t = np.arange(n_steps + 1) * dt
    st = init_state(co, X0=H.real)
    st, _ = run_segment(co, st, pressure=np.cos(w * t))
    x = stepper.to_statespace(co, st.X)[:, 0]
    ref = (H * np.exp(1j * w * t[-1])).real
    assert np.linalg.norm((x - ref) / T) < 1e-8 * np.linalg.norm(H / T)


def test_ensemble_members_equal_single_runs():
    """M members in lockstep (own C and own noise) give bit-identical states, <h^2>
    accumulators and traces to M separate M = 1 runs (the M = 1 path is separate code)."""
    m = model()
    co = design_stepper(m, 5e-6)
    M, n_steps = 3, 200
    rng = np.random.default_rng(3)
    C = m.C[:, None] * (1 + 0.2 * rng.standard_normal((m.C.size, M)))
    W = white_noise(member_generators(7, M), n_steps, SIGMA, co.dt)
    ens, out = run_segment(co, init_state(co, n_members=M, C=C), noise=W, record_every=50)
    for j in range(M):
        one, out1 = run_segment(co, init_state(co, C=C[:, j]), noise=W[:, j], record_every=50)
        assert np.array_equal(ens.X[..., j], one.X[..., 0])
        assert np.array_equal(ens.h2_sum[:, j], one.h2_sum[:, 0])
        assert np.array_equal(out.trace[..., j], out1.trace[..., 0])
    assert out.trace.shape == (4, m.N - 1, M) and list(out.trace_step) == [50, 100, 150, 200]


def test_threads_and_trace_points_change_no_number(monkeypatch):
    """threads = 2 (members spread over numba threads) gives bit-identical states,
    accumulators, adapted C, running means and traces to the serial kernel, with and
    without adaptation; traces at chosen points are exactly those columns of the
    all-point traces. M = 3 puts two members on one thread and one on the other.
    (PARALLEL_MIN_WORK = 0: calls this small would otherwise stay on one thread.)"""
    from timesim.config.specs import AdaptationSpec
    from timesim.timedomain.adaptation import design_adaptation

    import numba

    if numba.get_num_threads() < 2:
        pytest.skip("needs NUMBA_NUM_THREADS >= 2")
    monkeypatch.setattr(stepper, "PARALLEL_MIN_WORK", 0)
    m = model(kernel="zero_derivative")      # s = 4, as in test_run's check: one compilation
    co = design_stepper(m, 5e-6)
    M, n_steps = 3, 300
    ad = design_adaptation(m, AdaptationSpec(enabled=True), h0=np.full(m.C.size, 1e-9),
                           C_100=2 * m.C)
    pts = np.array([0, 7, m.N - 2])
    for adapt in (None, ad.coeffs(co.dt)):
        runs = []
        for threads, points in ((1, None), (2, None), (2, pts), (1, pts)):
            st = init_state(co, n_members=M)._replace(msq=np.full((m.N - 1, M), 1e-18))
            W = white_noise(member_generators(4, M), n_steps, SIGMA, co.dt)
            runs.append(run_segment(co, st, noise=W, record_every=7, trace_points=points,
                                    adapt=adapt, threads=threads))
        (ref, out), rest = runs[0], runs[1:]
        assert out.trace.shape == (n_steps // 7, m.N - 1, M)
        if adapt is not None:
            assert not np.array_equal(ref.C, st.C)          # the adaptation moved C
        for (new, o), (_, points) in zip(rest, ((2, None), (2, pts), (1, pts))):
            assert np.array_equal(new.X, ref.X) and np.array_equal(new.h2_sum, ref.h2_sum)
            assert np.array_equal(new.C, ref.C)
            if adapt is not None:
                assert np.array_equal(new.msq, ref.msq)
            assert np.array_equal(o.trace, out.trace if points is None else out.trace[:, pts])
    with pytest.raises(ValueError, match="trace_points"):
        run_segment(co, init_state(co), n_steps=2, record_every=1, trace_points=[m.N - 1])
    with pytest.raises(ValueError, match="threads"):
        run_segment(co, init_state(co), n_steps=2, threads=0)


def test_factored_sweep_equals_refactoring_every_step():
    """Without adaptation the kernel factors the midpoint system once per call; with an
    adaptation that changes nothing (rate 0, no clamp) it re-factors every step from C.
    Same operations in the same order: the two must agree bit for bit."""
    from timesim.timedomain.step_kernels import AdaptCoeffs

    m = model(kernel="zero_derivative")
    co = design_stepper(m, 5e-6)
    M, Nm = 2, m.N - 1
    C = m.C[:, None] * (1 + 0.1 * np.random.default_rng(5).standard_normal((Nm, M)))
    W = white_noise(member_generators(9, M), 400, SIGMA, co.dt)
    st = init_state(co, n_members=M, C=C)
    plain, _ = run_segment(co, st, noise=W)
    still = AdaptCoeffs(0.5, np.zeros(Nm), np.ones(Nm), np.full(Nm, -np.inf), np.full(Nm, np.inf))
    held, _ = run_segment(co, st._replace(msq=np.zeros((Nm, M))), noise=W, adapt=still)
    assert np.array_equal(held.C, st.C)
    assert np.array_equal(plain.X, held.X) and np.array_equal(plain.h2_sum, held.h2_sum)


@pytest.mark.parametrize("M", [1, 2])
def test_resuming_is_bit_identical(M):
    """Two segments (noise drawn in two chunks from the same generators) end exactly where
    one segment does: state, step, <h^2> accumulator and the recorded trace rows."""
    co = design_stepper(model(), 5e-6)
    g1 = member_generators(11, M)
    one, out = run_segment(co, init_state(co, n_members=M),
                           noise=white_noise(g1, 300, SIGMA, co.dt), record_every=40)
    g2 = member_generators(11, M)
    st = init_state(co, n_members=M)
    st, outa = run_segment(co, st, noise=white_noise(g2, 130, SIGMA, co.dt), record_every=40)
    st, outb = run_segment(co, st, noise=white_noise(g2, 170, SIGMA, co.dt), record_every=40)
    assert st.step == one.step == 300 and st.n_sum == 300
    assert np.array_equal(st.X, one.X) and np.array_equal(st.h2_sum, one.h2_sum)
    assert np.array_equal(np.concatenate([outa.trace, outb.trace]), out.trace)
    assert np.array_equal(np.concatenate([outa.trace_step, outb.trace_step]), out.trace_step)


def test_member_noise_does_not_depend_on_ensemble_size_or_chunks():
    """Member j's stream is the spawned child j of SeedSequence(seed); its increments
    have variance sigma^2 dt: 4e4 draws give a relative standard error of
    sqrt(2/4e4) = 0.7%, the bound is 4 of those (fixed seed: deterministic)."""
    dt = 1e-5
    four = white_noise(member_generators(5, 4), 10_000, SIGMA, dt)
    third = white_noise(member_generators(5, 1, first=2), 10_000, SIGMA, dt)
    assert np.array_equal(four[:, 2], third[:, 0])
    g = member_generators(5, 4)
    chunks = np.concatenate([white_noise(g, 3_000, SIGMA, dt), white_noise(g, 7_000, SIGMA, dt)])
    assert np.array_equal(chunks, four)
    assert abs(four.var() / (SIGMA ** 2 * dt) - 1) < 4 * np.sqrt(2 / four.size)
    assert not np.array_equal(four[:, 0], four[:, 1])


def test_invalid_inputs_are_rejected_by_name():
    m = model()
    with pytest.raises(ValueError, match="dt"):
        design_stepper(m, -1.0)
    co = design_stepper(m, 1e-5)
    st = init_state(co, n_members=2)
    with pytest.raises(ValueError, match="exactly one"):
        run_segment(co, st)
    with pytest.raises(ValueError, match="noise has shape"):
        run_segment(co, st, noise=np.zeros((5, 3)))
    with pytest.raises(ValueError, match="C has shape"):
        init_state(co, C=np.zeros(5))
    with pytest.raises(ValueError, match="diagonally dominant"):
        run_segment(co, st._replace(C=np.full_like(st.C, -1e6)), n_steps=1)
    bad = st._replace(X=np.full_like(st.X, np.nan))
    assert not run_segment(co, bad, n_steps=1)[1].finite


@pytest.mark.parametrize("extra", [
    '[model]\nN = 30\nvariant = "talmadge"',
    '[model]\nN = 30\nxi_ow = 5e4',
    '[model]\nN = 30\n[stiffness]\nnoise = 0.01\nseed = 3',
    '[model]\nN = 30\n[activity]\ntype = "cancel"\nf = 0.9\ninactive = [0.45, 0.55]',
])
def test_one_step_map_for_the_perturbed_models(extra):
    """Variant, OW friction, stiffness noise and an inactive band all enter through
    statespace's blocks; the step stays the Cayley transform (same bound as above)."""
    text = extra if "[activity]" in extra else extra + '\n[activity]\ntype = "cancel"\nf = 0.9'
    m = design(load_config(text=text + '\n[kernel]\ntype = "exponential"\nalpha = 5'))
    dt = 5e-6
    A, Bw = transition_matrices(design_stepper(m, dt))
    T, Js, bs = scaled(m)
    As, Bs = cayley(Js, bs, dt)
    assert np.abs(A * (T[None, :] / T[:, None]) - As).max() < 1e-11 * np.abs(As).max()
    assert np.abs(Bw / T - Bs).max() < 1e-11 * np.abs(Bs).max()
