"""Spectral self-tuning and the pole search it relies on."""
import numpy as np
import pytest

from timesim.solvers.eigen import modes
from timesim.solvers.poles import oscillating_poles, resonance_poles
from timesim.model.noise import noise_spectrum
from timesim.solvers.tuning import self_tune

from conftest import make_case
from test_freqdomain import lyapunov_mean_square


@pytest.mark.parametrize("kernel, f", [("zero_derivative", 0.0), ("zero_derivative", 0.99),
                                       ("derivative", 0.9), ("exponential", 0.99)])
def test_newton_poles_are_dense_eigenvalues(model_factory, kernel, f):
    activity = 'type = "none"' if f == 0 else f'type = "cancel"\nf = {f}'
    m = model_factory(N=120, kernel=kernel, activity=activity)
    ref = modes(m)
    lam = oscillating_poles(m)
    # every root found is an eigenvalue (Newton to 1e-12; dense eig ~1e-12 relative)
    dist = np.array([np.min(np.abs(ref.oscillating - v)) / abs(v) for v in lam])
    assert dist.max() < 1e-9
    # and every localized eigenvalue but the OW mode is found from the uncoupled starts
    missed = [v for v in ref.localized if np.min(np.abs(lam - v)) > 1e-9 * abs(v)]
    assert len(missed) <= 1


def test_resonance_poles_complete_with_deflation(model_factory, monkeypatch):
    import timesim.solvers.poles as fd
    m = model_factory(N=120, kernel="zero_derivative", activity='type = "cancel"\nf = 0.9')
    monkeypatch.setattr(fd, "DENSE_POLES_MAX_STATES", 0)  # force the O(N) route
    lam, complete = resonance_poles(m)
    ref = modes(m).oscillating
    assert complete and lam.size == ref.size == m.N
    assert all(np.min(np.abs(ref - v)) < 1e-9 * abs(v) for v in lam)


@pytest.mark.parametrize("lost", [[5, 30, 55, 80, 100, -3], list(range(60, 68))],
                         ids=["spread", "consecutive"])
def test_resonance_poles_recovers_several_missed_modes(model_factory, monkeypatch, lost):
    # the Newton starts miss modes across the band (more than one deflated start from
    # the OW resonance can find) or a run of neighbours (a wide gap between found
    # modes); the deflated search must recover all of them
    import timesim.solvers.poles as fd
    m = model_factory(N=120, kernel="zero_derivative", activity='type = "cancel"\nf = 0.9')
    monkeypatch.setattr(fd, "DENSE_POLES_MAX_STATES", 0)
    found = fd.oscillating_poles

    def lossy(model, guesses=None):
        lam = found(model, guesses)
        return np.delete(lam, lost)

    monkeypatch.setattr(fd, "oscillating_poles", lossy)
    lam, complete = resonance_poles(m)
    ref = modes(m).oscillating
    assert complete and lam.size == ref.size == m.N
    assert all(np.min(np.abs(ref - v)) < 1e-9 * abs(v) for v in lam)


def test_resonance_poles_complete_on_an_irregular_online_profile():
    # C(x) from a time-averaged online-adaptation run (N = 1000, white noise, 5x,
    # tau_a = 10 s, tau_avg = 0.5 s, 30-60 s): irregular from point to point, the
    # uncoupled starts miss ~50 modes, and one sits in a gap between found modes
    # that no uncoupled root is far from (found only from the gap's midpoint)
    from pathlib import Path
    C = np.load(Path(__file__).parent / "data" / "C_online_white5x_N1000.npy")
    cfg, m = make_case(N=1000, kernel="zero_derivative", activity='type = "none"')
    lam, complete = resonance_poles(m.with_activity(C))
    assert complete and lam.size == m.N


def test_self_tuning_reaches_target_checked_by_lyapunov():
    # coarse grids reach only modest targets (the fluid coupling damps the modes)
    cfg, m = make_case(N=60, kernel="zero_derivative", activity='type = "none"',
                   extra="[tuning]\ntarget = 1.1\ntol = 1e-4\nmax_iter = 80\n")
    r = self_tune(m, cfg.tuning, noise_spectrum(cfg.noise))
    assert r.converged, r.status
    assert r.residual <= 1e-4 and r.max_growth_rate < 0
    assert r.newton_steps > 0   # the end game is Newton-Krylov
    ref = lyapunov_mean_square(r.model, noise_spectrum(cfg.noise))
    # independent route: tuning tol + quadrature tol (1e-4) on both <h^2> and h0^2
    assert np.max(np.abs(ref / r.h0 ** 2 - 1)) <= 1e-4 + 3e-4
    passive = lyapunov_mean_square(m, noise_spectrum(cfg.noise))
    assert np.allclose(r.h0 ** 2, 1.1 ** 2 * passive, rtol=2e-4)


def test_no_progress_stops_with_the_best_iterate(monkeypatch):
    # tol 1e-12 is not met in 80 iterations: the end game stalls. First with the
    # exact-Jacobian step made useless (dz = 0 decreases nothing): it takes its 4 steps
    # of the plain rule, stops by itself, returns its best iterate and names the worst
    # points. Then as shipped: the stall takes the exact-Jacobian step (here, at the
    # quadrature's noise level ~1e-10, it cannot do much better than GMRES did).
    import timesim.solvers.tuning as tuning
    monkeypatch.setattr(tuning, "NO_PROGRESS", 3)
    cfg, m = make_case(N=60, kernel="zero_derivative", activity='type = "none"',
                   extra="[tuning]\ntarget = 1.1\ntol = 1e-12\nmax_iter = 80\n"
                         "relax_iter = 4\n")
    block = tuning._block_newton_step

    def useless_block_step(*args):
        v, dz, floor, n = block(*args)
        return v, 0 * dz, floor, n

    with monkeypatch.context() as mp:
        mp.setattr(tuning, "_block_newton_step", useless_block_step)
        r = self_tune(m, cfg.tuning, noise_spectrum(cfg.noise))
    assert not r.converged and r.status.startswith("stalled: no progress"), r.status
    assert "then 4 relaxation steps" in r.status and r.relaxation_steps == 4
    assert r.worst.startswith("x = ") and r.iterations < 80 + 4 and np.isnan(r.floor)
    assert r.residual == r.residual_history.min() < 1e-3
    ms = tuning.mean_square_height(r.model, noise_spectrum(cfg.noise)).value
    assert np.isclose(np.max(np.abs(1 - ms / r.h0 ** 2)), r.residual, rtol=1e-6)

    b = self_tune(m, cfg.tuning, noise_spectrum(cfg.noise))
    assert not b.converged and b.status.startswith("stalled: no progress"), b.status
    assert np.isfinite(b.floor) and b.residual < 1e-3
    assert ("exact-Jacobian" in b.status) == (b.floor > 1e-12)
    ms = tuning.mean_square_height(b.model, noise_spectrum(cfg.noise)).value
    assert np.isclose(np.max(np.abs(1 - ms / b.h0 ** 2)), b.residual, rtol=1e-6)


def test_the_exact_jacobian_step_solves_the_finite_difference_block():
    """The stall's exact-Jacobian step moves only the point that misses by more than
    tol and its BLOCK_HALF_WIDTH neighbours, by the solution of the block system for the
    Jacobian of F = log(<h^2>/h0^2) in z = log(u + s), here by central differences of
    the full quadrature (tol 1e-10), clipped as every Newton step; the tolerance is
    the first-order perturbation bound kappa(J) |dJ| / |J| with dJ the change of the
    difference quotient from step 0.16 to 0.08, times 10. The quotient is Richardson's
    R(h) = (4 D(h/2) - D(h)) / 3 of the central ones, D(h) = J + a h^2 + b h^4 + N / h:
    its h^2 terms cancel. N is not the tolerance but the quadrature's float32 per-panel
    sums (~1e-8 in F, whatever the tol), so plain D at h ~ 1e-2 is noise-bound (its
    change from 1e-2 to 5e-3 doubles when h halves, instead of quartering) and the
    bound a draw of that noise; R at 16x the step, where D still follows h^2 (4.00:1),
    leaves b h^4 / 4 and ~6x less noise, both within the change from R(h) to R(h/2)."""
    import timesim.solvers.tuning as tuning
    from timesim.solvers.freqdomain import mean_square_height

    cfg, m = make_case(N=30, kernel="zero_derivative",
                   activity='type = "cancel"\nf = 0.5')
    sp = noise_spectrum(cfg.noise)
    passive = tuning.passive_mean_square(m, sp, 1e-10)
    ms = mean_square_height(m, sp, tol=1e-10)
    h0 = np.sqrt(ms.value)
    h0[5] *= 1.01                       # only point 5 misses (by 2 %)
    active = np.ones(m.x.size, bool)
    _, offset = tuning._offset(m, ms, passive)
    v, dz, floor, n = tuning._block_newton_step(m, sp, ms, h0, active, offset, 1e-3)
    cols = np.arange(5 + tuning.BLOCK_HALF_WIDTH + 1)
    assert n == cols.size and np.all(dz[cols.size:] == 0) and dz[5] < 0

    def F(z):
        C = tuning._activity_at(m, np.exp(z) - offset)
        return np.log(mean_square_height(m.with_activity(C), sp, tol=1e-10).value
                      / h0 ** 2)[cols]

    z = np.log(v)

    def central(eps):
        return np.column_stack([(F(z + eps * e) - F(z - eps * e)) / (2 * eps)
                                for e in np.eye(z.size)[cols]])

    D = [central(h) for h in (0.16, 0.08, 0.04)]
    J, J2 = (4 * D[1] - D[0]) / 3, (4 * D[2] - D[1]) / 3     # R(0.16), R(0.08)
    want = tuning._clip_step(v, offset, cols, np.linalg.solve(J, -F(z)))
    bound = 10 * np.linalg.cond(J) * np.linalg.norm(J - J2, 2) / np.linalg.norm(J, 2)
    assert bound < 0.1
    assert np.linalg.norm(dz[cols] - want) <= bound * np.linalg.norm(want)
    assert floor < 1e-6                 # a full-rank block: the linear model meets F = 0


def test_a_relaxation_step_is_the_scaled_rule_and_halves_until_stable():
    """The stall fallback's step is C + D C_100 (1 - <h^2>/h0^2) with the passive C_100
    (the online rule's scale), C = 0 kept in the inactive band; a step that would make
    the model unstable is retried with D halved, and the result is stable."""
    from timesim.timedomain.adaptation import cancelling_scale
    from timesim.config.specs import TuningSpec
    from timesim.solvers.tuning import _evaluate, _Relaxation

    cfg, m = make_case(N=40, kernel="zero_derivative",
                   activity='type = "cancel"\nf = 0.5\ninactive = [0.45, 0.55]')
    sp = noise_spectrum(cfg.noise)
    active = m.C != 0
    assert (~active).sum() >= 2
    poles, _ = _evaluate(m, sp, 1e-4, None)
    ratio = np.linspace(0.5, 1.5, m.x.size)
    relax = _Relaxation(TuningSpec(relax_step=0.1, relax_iter=5))
    trial, (p1, _) = relax.step(m, ratio, active, sp, 1e-4, poles)
    want = np.where(active, m.C + 0.1 * cancelling_scale(m) * (1 - ratio), 0.0)
    assert np.array_equal(trial.C, want) and relax.D == 0.1 and relax.left == 4
    assert np.all(p1.real < 0)
    # a miss of +2 everywhere at D = 1 asks for C = C_50 + 2 C_100: growing modes (max
    # growth ~ +6 1/s); at D = 1/2, C = C_50 + C_100 is stable
    big = _Relaxation(TuningSpec(relax_step=1.0, relax_iter=5))
    trial, (p2, _) = big.step(m, np.full(m.x.size, -1.0), active, sp, 1e-4, poles)
    assert big.D == 0.5 and big.done == 1 and np.all(p2.real < 0)
    assert np.array_equal(trial.C, np.where(active, m.C + 0.5 * cancelling_scale(m) * 2.0, 0))


def test_unreachable_target_is_reported():
    cfg, m = make_case(N=40, kernel="zero_derivative", activity='type = "none"',
                   extra="[tuning]\ntarget = 10.0\nmax_iter = 60\n")
    r = self_tune(m, cfg.tuning, noise_spectrum(cfg.noise))
    assert not r.converged and r.status.startswith("stalled: target unreachable")
