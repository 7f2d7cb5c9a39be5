"""Large-N checks of the spectral solvers (slow: run with ``pytest -m slow``)."""
import numpy as np
import pytest

from timesim.freqdomain import mean_square_height, resonance_poles
from timesim.noise import noise_spectrum
from timesim.params import NoiseSpec

from conftest import make_model
from test_freqdomain import lyapunov_mean_square

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("activity", ['type = "none"', 'type = "cancel"\nf = 0.99'])
def test_mean_square_on_the_O_N_route_matches_lyapunov(activity, monkeypatch):
    """N = 400 (1598 states): poles from Newton + fast path, not dense eig."""
    import timesim.freqdomain as fd
    m = make_model(N=400, kernel="zero_derivative", activity=activity)
    monkeypatch.setattr(fd, "DENSE_POLES_MAX_STATES", 0)
    poles, complete = resonance_poles(m)
    assert complete
    spectrum = noise_spectrum(NoiseSpec())
    ms = mean_square_height(m, spectrum, tol=1e-4, poles=poles)
    ref = lyapunov_mean_square(m, spectrum)
    assert ms.rel_error.max() <= 1e-4
    assert np.max(np.abs(ms.value / ref - 1)) <= 1e-4


@pytest.mark.parametrize("target", [5.0, 10.0])
def test_self_tuning_converges_at_N_1000(target):
    """The issue's demonstration: white noise, zero-derivative kernel (1, 2), from
    C = 0, to h0 = 5x and 10x passive RMS at N = 1000 (3-4 min each, 2026-12-14).

    tol = 2e-3, not 1e-3: the two most basal points share one resonance peak and
    their <h^2> ratio stays 1.8-2.5e-3 from the passive one (measured at 5x and 10x,
    tuning.py), which puts a floor of ~1e-3 under the max residual (runs ended at
    0.95-1.2e-3 there while every other point was within 1e-4)."""
    from timesim.eigen import modes, stability
    from timesim.tuning import self_tune

    m = make_model(N=1000, kernel="zero_derivative", activity='type = "none"',
                   extra=f"[tuning]\ntarget = {target}\ntol = 2e-3\nmax_iter = 150\n")
    r = self_tune(m)
    assert r.converged, r.status   # residual <= tol = 2e-3
    # stability of the tuned model by the dense route (the guard used the fast one)
    assert stability(modes(r.model)).max_growth < 0
