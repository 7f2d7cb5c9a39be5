"""The stepper at large dt (50-100 us), where the purposes that need only averages may
run (docs/numerics.md, 8): the blow-up detector still stops an unstable model, a stable
one runs through, a tone still gets the exact response at the warped frequency, and the
mean square stays exact although the stiff kernel states ring at the Nyquist frequency.
"""
import numpy as np
import pytest

from timesim.config.loader import load_config
from timesim.model import design
from timesim.model.noise import noise_spectrum
from timesim.solvers.freqdomain import mean_square_height, transfer_function
from timesim.timedomain.inputs import level_pa
from timesim.timedomain.run import run
from timesim.timedomain.statistics import ar1_stderr, batch_lag1
from timesim.timedomain.stepper import design_stepper, warped_frequency

STABLE = ('[kernel]\ntype = "zero_derivative"\nalpha1 = 1.0\nalpha2 = 2.0\n'
          '[activity]\ntype = "cancel"\nf = 0.5\n')


@pytest.mark.parametrize("dt", [5e-5, 1e-4])
def test_blow_up_is_still_caught_at_large_dt(dt):
    """Exponential kernel alpha = 1 at f = 1.3, N = 20 (extended modes growing at up to
    4.4 1/s, as in test_run): stopped as unstable, with the default threshold; the same
    mechanics at f = 0.5 run the full 2 s with the same threshold rule."""
    bad = load_config(text='[model]\nN = 20\n[kernel]\ntype = "exponential"\nalpha = 1.0\n'
                           '[activity]\ntype = "cancel"\nf = 1.3\n[simulation]\n'
                           f'dt = {dt!r}\nduration = 10.0\n[checkpoint]\nevery = 0.1\n')
    res = run(bad, None, progress=False)
    assert res.status == "unstable", res.message
    assert "unstable extended mode" in res.message
    assert 0.5 < res.model_time_s < 10.0 and np.isfinite(res.state.X).all()
    good = load_config(text='[model]\nN = 20\n[kernel]\ntype = "exponential"\nalpha = 1.0\n'
                            '[activity]\ntype = "cancel"\nf = 0.5\n[simulation]\n'
                            f'dt = {dt!r}\nduration = 2.0\n[checkpoint]\nevery = 0.5\n')
    res = run(good, None, progress=False)
    assert res.status == "completed", res.message


def test_tone_at_large_dt_is_the_response_at_the_warped_frequency():
    """1 kHz at dt = 100 us (0.2 x Nyquist): the steady amplitude and phase at every point
    are tone_response at the warped 1.034 kHz within 1 % of the peak (the onset
    transient left after 0.3 s; as test_inputs at dt = 10 us); the unwarped frequency's
    response differs by more, so the check can fail."""
    f_hz, dt = 1000.0, 1e-4
    cfg = load_config(text=f'[model]\nN = 30\n{STABLE}[input]\ntype = "tone"\n'
                           f'freq_hz = {f_hz}\nlevel_db_spl = 60\nramp_s = 0.005\n'
                           '[simulation]\ndt = 1e-4\nduration = 0.4\n'
                           '[output]\ntraces = "all"\nrecord_every = 1e-4\n')
    res = run(cfg, None, progress=False)
    t, h = res.series["trace_t"], res.series["trace_h"][:, :, 0]
    m = design(cfg)
    w = 2 * np.pi * f_hz
    sel = t >= 0.3
    basis = np.column_stack([np.cos(w * t[sel]), -np.sin(w * t[sel])])
    coef = np.linalg.lstsq(basis, h[sel], rcond=None)[0]
    z = coef[0] + 1j * coef[1]
    amp = np.sqrt(2) * level_pa(60.0)
    H_warped = amp * transfer_function(m, warped_frequency(w, dt)).h[0]
    H_plain = amp * transfer_function(m, w).h[0]
    assert np.abs(z - H_warped).max() < 1e-2 * np.abs(H_warped).max()
    assert np.abs(z - H_plain).max() > 3e-2 * np.abs(H_plain).max()


def test_mean_square_is_exact_at_large_dt_despite_nyquist_ringing():
    """dt = 100 us, N = 30: the kernel states' eigenvalues -r have r dt/2 > 1 (up to 5.6)
    over the basal third of the points, so their step factors (1 - r dt/2)/(1 + r dt/2) are negative (they ring at
    the Nyquist frequency: docs/numerics.md, 8); the stationary <h_n^2> from a
    stationary start still matches the spectral one within 4 AR(1)-corrected standard
    errors at every point (as test_run's check at dt = 10 us)."""
    cfg = load_config(text=f'[model]\nN = 30\n{STABLE}[noise]\ncolor = "white"\n'
                           '[simulation]\ndt = 1e-4\nduration = 8.0\nensemble = 4\n'
                           'start = "stationary"\nseed = 5\n[output]\nbatch = 0.4\n')
    m = design(cfg)
    r = m.terms.r
    assert np.count_nonzero(r.max(axis=0) * cfg.simulation.dt / 2 > 1) >= 5
    design_stepper(m, cfg.simulation.dt)              # the rule accepts this dt
    res = run(cfg, None, progress=False)
    ref = mean_square_height(m, noise_spectrum(cfg.noise)).value
    err = ar1_stderr(res.mean_square_stderr, batch_lag1(res.series["batch_mean_square"]))
    z = (res.mean_square - ref) / err
    assert np.abs(z).max() < 4, z
