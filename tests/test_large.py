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
