"""Noise spectra: slopes, normalisation, and the state-space realisation."""
import numpy as np
import pytest

from timesim.model.noise import noise_spectrum
from timesim.constants import TWO_PI
from timesim.config.specs import NoiseSpec


@pytest.mark.parametrize("color, slope", [("pink", -1.0), ("blue", 1.0)])
def test_slope_and_centre_gain(color, slope):
    spec = NoiseSpec(color=color, level=2e-3, f_lo_hz=20.0, f_hi_hz=20e3)
    s = noise_spectrum(spec)
    w_c = TWO_PI * np.sqrt(20.0 * 20e3)
    assert np.isclose(s.density(w_c)[0], spec.level ** 2, rtol=1e-12)
    # over the whole stated band: the documented power law within 0.02 dB
    w = TWO_PI * np.geomspace(20.0, 20e3, 400)
    resid = 10 * np.log10(s.density(w) / spec.level ** 2) - 10 * slope * np.log10(w / w_c)
    assert np.max(np.abs(resid)) < 0.02
    fit = np.polyfit(np.log10(w), np.log10(s.density(w)), 1)[0]
    assert abs(fit - slope) < 0.01


@pytest.mark.parametrize("color", ["pink", "blue"])
def test_state_space_realises_the_spectrum(color):
    s = noise_spectrum(NoiseSpec(color=color))
    A, B, C, D = s.state_space()
    w = TWO_PI * np.geomspace(1.0, 1e5, 50)
    F = np.array([C @ np.linalg.solve(1j * wi * np.eye(A.shape[0]) - A, B) + D for wi in w])
    assert np.allclose(F, s.filter_response(w), rtol=1e-10)
    assert np.allclose(np.abs(F) ** 2 * s.sigma ** 2, s.density(w), rtol=1e-10)
    assert np.all(np.linalg.eigvals(A).real < 0)


def test_white_is_flat():
    s = noise_spectrum(NoiseSpec(level=3e-3))
    assert np.allclose(s.density([0.0, 1.0, 1e6]), 9e-6, rtol=1e-15)
