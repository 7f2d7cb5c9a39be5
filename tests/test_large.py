"""Large-N checks of the spectral solvers, and of the time domain against them (slow:
run with ``pytest -m slow``)."""
from functools import lru_cache

import numpy as np
import pytest

from timesim.solvers.freqdomain import mean_square_height
from timesim.solvers.poles import resonance_poles
from timesim.model.noise import noise_spectrum
from timesim.config.specs import NoiseSpec

from conftest import make_case, make_model
from test_freqdomain import lyapunov_mean_square

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("activity", ['type = "none"', 'type = "cancel"\nf = 0.99'])
def test_mean_square_on_the_O_N_route_matches_lyapunov(activity, monkeypatch):
    """N = 400 (1598 states): poles from Newton + fast path, not dense eig."""
    import timesim.solvers.poles as fd
    m = make_model(N=400, kernel="zero_derivative", activity=activity)
    monkeypatch.setattr(fd, "DENSE_POLES_MAX_STATES", 0)
    poles, complete = resonance_poles(m)
    assert complete
    spectrum = noise_spectrum(NoiseSpec())
    ms = mean_square_height(m, spectrum, tol=1e-4, poles=poles)
    ref = lyapunov_mean_square(m, spectrum)
    assert ms.rel_error.max() <= 1e-4
    assert np.max(np.abs(ms.value / ref - 1)) <= 1e-4


@lru_cache(maxsize=None)
def _tuned_case(target: float):
    """(config, self_tune result) at N = 1000 (white noise, zero-derivative kernel
    (1, 2)) from C = 0."""
    from timesim.model.noise import noise_spectrum
    from timesim.solvers.tuning import self_tune

    cfg, m = make_case(N=1000, kernel="zero_derivative", activity='type = "none"',
                       extra=f"[tuning]\ntarget = {target}\ntol = 2e-3\nmax_iter = 150\n")
    return cfg, self_tune(m, cfg.tuning, noise_spectrum(cfg.noise))


def _tuned(target: float):
    return _tuned_case(target)[1]


@pytest.mark.parametrize("target", [5.0, 10.0])
def test_self_tuning_converges_at_N_1000(target):
    """The issue's demonstration: white noise, zero-derivative kernel (1, 2), from
    C = 0, to h0 = 5x and 10x passive RMS at N = 1000 (3-4 min each).

    tol = 2e-3, not 1e-3: the two most basal points share one resonance peak and
    their <h^2> ratio stays 1.8-2.5e-3 from the passive one (measured at 5x and 10x,
    tuning.py), which puts a floor of ~1e-3 under the max residual (runs ended at
    0.95-1.2e-3 there while every other point was within 1e-4)."""
    from timesim.solvers.eigen import modes, stability

    r = _tuned(target)
    assert r.converged, r.status   # residual <= tol = 2e-3
    # stability of the tuned model by the dense route (the guard used the fast one)
    assert stability(modes(r.model)).max_growth < 0


def test_online_rule_holds_the_spectral_fixed_point_at_N_1000():
    """Time domain vs spectral at N = 1000: the online rule started at the 5x spectral
    fixed point C* with tau_a = 1000 s (averaging number ~10-200, adaptation.py) keeps
    every point's time-domain <h^2> within N_SIGMA = 4 AR(1)-corrected standard
    errors of self_tune's h0^2 = (5x passive RMS)^2 (the run computes its own h0 the
    same way). 100 model-s, burn-in 20 s: ~3 min after the 5x self_tune."""
    from timesim.config.loader import load_config
    from timesim.timedomain.statistics import ar1_stderr, batch_lag1
    from timesim.timedomain.run import run

    cfg, r = _tuned_case(5.0)
    assert r.converged, r.status
    text = (cfg.text + "\n[adaptation]\nenabled = true\ntarget = 5.0\n"
            "tau_a = 1000.0\ntau_avg = 0.5\n[simulation]\ndt = 1e-5\nduration = 100.0\n"
            "burn_in = 20.0\nseed = 3\n[output]\nrecord_every = 1.0\n")
    cfg = load_config(text=text, overrides=[
        'activity.type="profile"', f"activity.profile={[float(v) for v in r.model.C]!r}"])
    out = run(cfg, progress=False)
    assert out.status == "completed", out.message
    err = ar1_stderr(out.mean_square_stderr, batch_lag1(out.series["batch_mean_square"]))
    z = (out.mean_square - r.h0 ** 2) / err
    assert np.all(np.isfinite(z))
    assert np.max(np.abs(z)) <= 4.0, (np.argmax(np.abs(z)), np.max(np.abs(z)))
