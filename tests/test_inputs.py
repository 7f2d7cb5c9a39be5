"""Inputs of the time domain: shaped noise (exact stationary spectrum), tones, clicks, WAV.

The coloured-noise check is exact (no statistics): the stepped chain cochlea + shaping
filter is linear, X' = A X + B w, so its stationary covariance solves the discrete
Lyapunov equation; A and B are built from the code path itself (unit responses of the
filter step and of the cochlea step), and <h_n^2> is compared with the spectral solver.
"""
from functools import lru_cache

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.io import wavfile

from timesim.config.loader import load_config
from timesim.solvers.freqdomain import mean_square_height, transfer_function
from timesim.timedomain.inputs import (InputPlan, Waveform, level_pa, make_input, ramp, resample,
                            shape_noise, shaping_filter)
from timesim.model import design
from timesim.model.noise import noise_spectrum
from timesim.config.specs import InputSpec, NoiseSpec
from timesim.timedomain.run import run
from timesim.solvers.statespace import layout, state_scaling
from timesim.timedomain.stepper import (design_stepper, init_state, member_generators, run_segment,
                             transition_matrices, warped_frequency, white_noise)

STABLE = ('[kernel]\ntype = "zero_derivative"\nalpha1 = 1.0\nalpha2 = 2.0\n'
          '[activity]\ntype = "cancel"\nf = 0.5\n')


@lru_cache(maxsize=None)
def model(N=20, color="white"):
    return design(load_config(text=f'[model]\nN = {N}\n{STABLE}[noise]\ncolor = "{color}"\n'))


def filter_map(filt, dt):
    """Dense one-step map of the filter as the code runs it: responses to unit states
    and to a unit step-mean input. Returns (Axx, Axw, Cxx, Cxw)."""
    nf = filt.n_states
    W = np.zeros((1, nf + 1))
    W[0, nf] = dt
    U, X1 = shape_noise(filt, np.hstack([np.eye(nf), np.zeros((nf, 1))]), W)
    u = U[0] / dt
    return X1[:, :nf], X1[:, nf], u[:nf], u[nf]


@pytest.mark.parametrize("color", ["pink", "blue"])
@pytest.mark.parametrize("dt", [1e-5, 1e-4])
def test_shaped_noise_has_exactly_the_spectral_mean_square(color, dt):
    """Appending the shaping filter and stepping it by the same Cayley rule makes the
    stationary <h_n^2> exactly (1/2pi) int sigma^2 |F|^2 |H_n|^2 dw (inputs.py derives
    it), at any dt: at dt = 1e-4 s, ten times the default, too. Measured agreement with
    the quadrature (tol 1e-7) is 2e-8 (pink) and 9e-7 (blue: the discrete Lyapunov solve
    with filter rates up to 1.3e6 1/s); 1e-5 is that margin, while any discretisation
    slip (e.g. the filter stepped explicitly, or its direct term dropped) is O(1) or
    O((w dt)^2) ~ 1e-2 at dt = 1e-4."""
    m = model(color=color)
    sp = noise_spectrum(NoiseSpec(color=color))
    ref = mean_square_height(m, sp, tol=1e-7).value
    co = design_stepper(m, dt)
    filt = shaping_filter(sp, dt)
    Axx, Axw, Cxx, Cxw = filter_map(filt, dt)
    assert np.allclose(np.hstack([Axx, Axw[:, None]]),
                       np.hstack([filt.one_step_map()[0], filt.one_step_map()[1][:, None]]),
                       rtol=1e-13, atol=1e-13)
    A, Bw = transition_matrices(co)
    T = state_scaling(m)
    As, Bs = A * (T[None, :] / T[:, None]), Bw / T
    Tf = 1 / np.sqrt(sp.poles)          # filter states scaled to comparable size
    n, nf = As.shape[0], Axx.shape[0]
    Aa = np.zeros((n + nf, n + nf))
    Aa[:n, :n] = As
    Aa[:n, n:] = dt * np.outer(Bs, Cxx * Tf)
    Aa[n:, n:] = Axx * (Tf[None, :] / Tf[:, None])
    Ba = np.concatenate([dt * Bs * Cxw, Axw / Tf])
    P = sla.solve_discrete_lyapunov(Aa, sp.sigma ** 2 / dt * np.outer(Ba, Ba))
    lay = layout(m)
    got = np.diag(P)[lay.h] * T[lay.h] ** 2
    assert np.abs(got / ref - 1).max() < 1e-5


@pytest.mark.parametrize("kind", ["white", "pink", "tone+noise"])
def test_increments_do_not_depend_on_chunking(kind):
    """Chunks of any size give bit-identical input (PCG64 streams, filter state carried)."""
    noise = NoiseSpec(color="white" if kind == "white" else "pink")
    spec = InputSpec(type="tone", add_noise=True) if kind == "tone+noise" else InputSpec()
    plan = make_input(spec, noise, 1e-5)
    g1, g2 = member_generators(4, 3), member_generators(4, 3)
    xf = np.zeros((plan.n_filter, 3))
    one, x1 = plan.increments(0, 3000, g1, xf)
    a, xa = plan.increments(0, 1234, g2, xf)
    b, xb = plan.increments(1234, 1766, g2, xa)
    assert np.array_equal(np.concatenate([a, b]), one) and np.array_equal(xb, x1)
    if kind == "white":   # the white path is the stepper's white_noise, untouched
        assert np.array_equal(one, white_noise(member_generators(4, 3), 3000, 1e-3, 1e-5))


def test_tone_pressure_level_ramp_and_trapezoid():
    """Tone: amplitude sqrt(2) p_ref 10^(L/20) (as tone_response), raised-cosine onset,
    zero before onset; W_k = dt (P_k + P_{k+1})/2."""
    dt = 1e-5
    spec = InputSpec(type="tone", freq_hz=500.0, level_db_spl=80.0, ramp_s=0.01, onset_s=0.002)
    plan = make_input(spec, NoiseSpec(), dt)
    k = np.arange(0, 5001)
    P = plan.pressure(k)
    t = k * dt - 0.002
    amp = np.sqrt(2) * 20e-6 * 10 ** 4
    expect = np.where(t < 0, 0.0, amp * ramp(t, 0.01) * np.cos(2 * np.pi * 500 * t))
    assert np.allclose(P, expect, rtol=0, atol=1e-12 * amp)
    assert P[k * dt < 0.002].max() == 0 and np.isclose(np.abs(P[t > 0.01]).max(), amp, rtol=1e-3)
    W, _ = plan.increments(100, 4900, [], None)
    assert np.allclose(W[:, 0], dt * (P[100:-1] + P[101:]) / 2, rtol=1e-15, atol=0)
    assert np.isclose(ramp(0.005, 0.01), 0.5) and ramp(-1e-9, 0.01) == 0 and ramp(1, 0.01) == 1


def test_click_area_width_and_period():
    """Rectangular clicks of round(click_s/dt) samples at the peak-equivalent level; the
    trapezoidal integral of one click is its peak x duration."""
    dt = 1e-5
    spec = InputSpec(type="click", level_db_spl=60.0, click_s=1e-4, onset_s=1e-3,
                     period_s=5e-3)
    plan = make_input(spec, NoiseSpec(), dt)
    P = plan.pressure(np.arange(2000))
    peak = np.sqrt(2) * level_pa(60.0)
    on = np.flatnonzero(P)
    assert on[0] == 100 and list(on[:10]) == list(range(100, 110)) and on[10] == 600
    W, _ = plan.increments(0, 1000, [], None)
    assert np.isclose(W[:550, 0].sum(), peak * 1e-4, rtol=1e-12)
    assert plan.peak_pressure() == peak


def test_tone_run_matches_the_stepper_and_the_transfer_function():
    """(1) the run layer's tone input is the stepper's trapezoidal pressure path (same
    traces to 1e-10 relative: W = dt(P_k + P_k+1)/2 then u = W/dt differs from the
    stepper's u by an ulp per step, accumulated by the lightly damped resonances over
    25 000 steps: measured 2.4e-12);
    (2) after 0.2 s the recorded response is the continuous steady state at the warped
    frequency (2/dt) tan(w dt/2), amplitude and phase: measured 0.14% of the peak (the
    onset transient, decaying as exp(-gamma t) with gamma ~ 25 1/s for f = 0.5); bound 1%.
    A level or phase convention slip (sqrt 2, sin vs cos, sign) is >= 40%."""
    f_hz, dt = 2000.0, 1e-5
    cfg = load_config(text=f'[model]\nN = 30\n{STABLE}[input]\ntype = "tone"\n'
                           f'freq_hz = {f_hz}\nlevel_db_spl = 60\nramp_s = 0.005\n'
                           '[simulation]\nduration = 0.25\n'
                           '[output]\ntraces = "all"\nrecord_every = 1e-5\n')
    res = run(cfg, None, progress=False)
    t, h = res.series["trace_t"], res.series["trace_h"][:, :, 0]
    m = design(cfg)
    co = design_stepper(m, dt)
    n = h.shape[0]
    P = make_input(cfg.input, cfg.noise, dt).pressure(np.arange(n + 1))
    st, out = run_segment(co, init_state(co), pressure=P, record_every=1)
    assert np.abs(out.trace[:, :, 0] - h).max() < 1e-10 * np.abs(h).max()
    H = transfer_function(m, warped_frequency(2 * np.pi * f_hz, dt)).h[0]
    H = H * np.sqrt(2) * level_pa(60.0)
    sel = t >= 0.2
    w = 2 * np.pi * f_hz
    basis = np.column_stack([np.cos(w * t[sel]), -np.sin(w * t[sel])])
    coef = np.linalg.lstsq(basis, h[sel], rcond=None)[0]
    assert np.abs(coef[0] + 1j * coef[1] - H).max() < 1e-2 * np.abs(H).max()


def write_wav(path, x, rate, dtype):
    if dtype == np.int16:
        data = np.round(x * 32767).astype(np.int16)
    elif dtype == np.uint8:
        data = np.round(x * 127 + 128).astype(np.uint8)
    else:
        data = x.astype(np.float32)
    wavfile.write(path, rate, data)


@pytest.mark.parametrize("dtype", [np.int16, np.uint8, np.float32])
def test_wav_is_read_scaled_and_resampled(tmp_path, dtype):
    """A 44.1 kHz, 1 kHz sine read from WAV, scaled to 70 dB SPL RMS, resampled to 100 kHz
    by resample_poly (up/down = 1000/441): away from the ends it equals the sine at the new
    rate within the quantisation (8-bit: 1/127) plus the FIR passband ripple (< 1e-3)."""
    rate = 44100
    x = 0.5 * np.sin(2 * np.pi * 1000 * np.arange(4410) / rate)
    p = tmp_path / "tone.wav"
    write_wav(p, x, rate, dtype)
    spec = InputSpec(type="wav", path=str(p), level_db_spl=70.0, ramp_s=0.0)
    plan = make_input(spec, NoiseSpec(), 1e-5)
    assert plan.table.size == 10000
    tt = np.arange(10000) * 1e-5
    expect = np.sqrt(2) * level_pa(70.0) * np.sin(2 * np.pi * 1000 * tt)
    mid = slice(500, 9500)
    tol = {np.int16: 2e-3, np.uint8: 2e-2, np.float32: 2e-3}[dtype]
    assert np.abs(plan.table[mid] - expect[mid]).max() < tol * np.abs(expect).max()
    assert np.isclose(np.sqrt(np.mean(plan.table[mid] ** 2)), level_pa(70.0), rtol=tol)
    P = plan.pressure(np.arange(12000))
    assert np.all(P[10000:] == 0)                    # silence after the end (loop = false)
    looped = make_input(InputSpec(type="wav", path=str(p), loop=True, ramp_s=0.0),
                        NoiseSpec(), 1e-5)
    assert np.array_equal(looped.pressure(np.arange(10000, 10100)), looped.table[:100])


def test_array_waveform_in_pascal_and_errors(tmp_path):
    w = Waveform(np.array([0.0, 1.0, 0.0, -1.0] * 10), 50_000.0, in_pascal=True)
    plan = make_input(InputSpec(type="wav", ramp_s=0.0), NoiseSpec(), 1e-5, waveform=w)
    assert plan.table.size == 80 and np.isclose(np.abs(plan.table).max(), 1.0, rtol=0.2)
    with pytest.raises(ValueError, match="no exact rational resampling ratio"):
        resample(np.zeros(10), 44100.0 * np.pi, 1e-5)
    with pytest.raises(ValueError, match=r"InputSpec\.path = None: is required"):
        make_input(InputSpec(type="wav"), NoiseSpec(), 1e-5)
    with pytest.raises(ValueError, match="no such file"):
        make_input(InputSpec(type="wav", path=str(tmp_path / "missing.wav")), NoiseSpec(), 1e-5)
    mono = tmp_path / "m.wav"
    write_wav(mono, np.zeros(100) + 0.1, 8000, np.int16)
    with pytest.raises(ValueError, match=r"InputSpec\.channel = 1: .* is mono"):
        make_input(InputSpec(type="wav", path=str(mono), channel=1), NoiseSpec(), 1e-5)
    write_wav(mono, np.zeros(100), 8000, np.int16)
    with pytest.raises(ValueError, match="all samples are zero"):
        make_input(InputSpec(type="wav", path=str(mono)), NoiseSpec(), 1e-5)
    with pytest.raises(ValueError, match="a waveform was given"):
        make_input(InputSpec(type="tone"), NoiseSpec(), 1e-5, waveform=w)


def test_white_plan_has_no_filter():
    plan = make_input(InputSpec(), NoiseSpec(), 1e-5)
    assert isinstance(plan, InputPlan) and plan.filter is None and plan.has_noise
    assert shaping_filter(noise_spectrum(NoiseSpec()), 1e-5) is None
    assert not make_input(InputSpec(type="click"), NoiseSpec(), 1e-5).has_noise
