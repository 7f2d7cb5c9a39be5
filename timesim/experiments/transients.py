"""Time-domain experiment kinds beyond the steady state.

* ``unstable_growth``: a click into an unstable model; the blow-up detector stops
  the run; the growth rates fitted to the recorded h(x, t) vs the eigenvalues.
* ``cochleagram``: BM response to a generated sound (WAV), passive vs active, as
  frame mean squares, vs the quasi-stationary spectral prediction.

Run files: :mod:`timesim.experiments.runfiles`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from timesim.constants import TWO_PI
from timesim.experiments import ExperimentResult, Options
from timesim.experiments.runfiles import run_dir_option, run_folder, timed_run, with_overrides

# --------------------------------------------------------------------------- Exp. 15

RANK_TOL = 1e-10     # DMD: singular values kept, relative to the largest


def dmd_rates(t, h, delays: int) -> np.ndarray:
    """Continuous rates log(mu)/tau (1/s, complex) of the linear map that best advances
    the delay-embedded snapshots of h (n_t, P) sampled every tau = t[1] - t[0]
    (exact DMD, rank: singular values above RANK_TOL of the largest). For data that are
    a sum of damped or growing oscillations these are their rates, measured without
    knowing the model; each real oscillation gives a conjugate pair."""
    tau = float(t[1] - t[0])
    n = h.shape[0] - delays + 1
    H = np.vstack([h[i:i + n].T for i in range(delays)])      # (delays P, n)
    U, sv, Vh = np.linalg.svd(H[:, :-1], full_matrices=False)
    r = int(np.sum(sv > RANK_TOL * sv[0]))
    A = (U[:, :r].conj().T @ H[:, 1:] @ Vh[:r].conj().T) / sv[:r]
    return np.log(np.linalg.eigvals(A).astype(complex)) / tau


def _nearest_rate(rates, target):
    return rates[np.argmin(np.abs(rates - target))]


def unstable_growth(config, options: Options, progress) -> ExperimentResult:
    """Exp. 15: the config's (unstable) model driven by its [input] (a click); the run stops
    at the blow-up; the rates of the recorded h(x, t) over the last ``fit_fraction`` of
    the record are measured by delay-embedded DMD (:func:`dmd_rates`, ``delays``) and
    compared with each growing eigenvalue as the stepped chain shows it
    (:func:`timesim.timedomain.stepper.discrete_rate` of the dense eigenvalues): for each, the
    measured rate is the DMD rate nearest to it.

    Error of a measured rate: the larger distance of the estimates from the two halves of
    the window to the full-window estimate. ``channels``: evenly spaced BM points used
    (fewer rows for the SVD; the growing modes are global)."""
    from timesim.solvers.eigen import modes, stability
    from timesim.model import design
    from timesim.timedomain.stepper import discrete_rate

    frac = options.take("fit_fraction", 0.5, lo=0.05, hi=1.0)
    delays = options.take("delays", 4, kind=int, lo=1, hi=64)
    n_channels = options.take("channels", 100, kind=int, lo=2, hi=100000)
    run_dir = run_dir_option(options)
    options.check_done()
    if config.output.traces != "all":
        raise ValueError(f"[output] traces = {config.output.traces!r}: this experiment needs "
                         '"all" (the fit uses h at every point)')
    model = design(config)
    md = modes(model, vectors=True)
    s = stability(md)
    if s.stable:
        raise ValueError("the model is stable: nothing grows (use an unstable config)")
    osc = md.oscillating
    dt = config.simulation.dt
    growth = np.asarray(discrete_rate(osc, dt)).real
    pick = np.flatnonzero(growth >= 0)
    pick = pick[np.argsort(-growth[pick])]
    lam = osc[pick]
    expected = np.asarray(discrete_rate(lam, dt))
    with run_folder(run_dir) as folder:
        data = timed_run(config, folder, "unstable_growth", progress)
    se, ck = data["series"], data["checkpoint"]
    t = se["trace_t"]
    h = se["trace_h"][:, :, 0].astype(float)              # (n_t, N-1), member 0
    tau = float(np.median(np.diff(t)))
    if np.any(np.abs(expected.imag) * tau >= np.pi):
        raise ValueError(f"[output] record_every = {tau:g} s: too coarse for the growing "
                         f"modes up to {np.abs(expected.imag).max() / TWO_PI:.4g} Hz "
                         "(they alias); record at least twice per period")
    n0 = int(round((1 - frac) * t.size))
    chan = np.unique(np.round(np.linspace(0, h.shape[1] - 1, min(n_channels, h.shape[1]))
                              ).astype(int))
    tw, hw = t[n0:], h[n0:, chan]
    half = tw.size // 2
    if half < 4 * delays:
        raise ValueError(f"only {tw.size} recorded samples in the fit window: record more "
                         "often ([output] record_every) or run longer")
    full = dmd_rates(tw, hw, delays)
    parts = [dmd_rates(tw[:half], hw[:half], delays), dmd_rates(tw[half:], hw[half:], delays)]
    measured = np.array([_nearest_rate(full, e) for e in expected])
    error_re = np.array([max(abs(_nearest_rate(p, e).real - m.real) for p in parts)
                         for e, m in zip(expected, measured)])
    error_im = np.array([max(abs(_nearest_rate(p, e).imag - m.imag) for p in parts)
                         for e, m in zip(expected, measured)])
    extended = lam.imag <= model.w_res_last
    datasets = {
        "x": (model.x, "m", "BM positions"),
        "eigenvalues": (md.eigenvalues, "1/s", "all eigenvalues of J"),
        "w_res_last": (model.w_res_last, "rad/s", "localized/extended split"),
        "growing": (lam, "1/s", "eigenvalues whose discrete rate grows, fastest first"),
        "expected": (expected, "1/s", "discrete_rate(lambda, dt): the rate the stepped "
                     "chain shows"),
        "growing_extended": (extended, "", "True for extended modes"),
        "growing_shapes": (md.shapes[pick], "1", "h-part of those modes, max |h| = 1"),
        "measured": (measured, "1/s", "DMD rate nearest each expected rate"),
        "error_re": (error_re, "1/s", "error of Re measured (two half windows)"),
        "error_im": (error_im, "1/s", "error of Im measured"),
        "dmd_rates": (full, "1/s", "all DMD rates of the fit window"),
        "trace_t": (t, "s", "record times"),
        "rms_over_x": (np.sqrt(np.mean(h ** 2, axis=1)), "m", "RMS of h over x per record"),
        "fit_t0": (float(tw[0]), "s", "start of the fit window"),
        "threshold": (float(data["static"]["threshold"]), "m", "blow-up threshold"),
        "h_last": (h[-1], "m", "h(x) at the last record"),
    }
    attrs = {"run_status": ck["status"], "run_message": ck["message"], "delays": delays,
             "channels": int(chan.size),
             "activity_f": config.activity.f,
             "wall_run_s": float(ck["wall_s"])}
    summary = {"run_status": ck["status"], "run_message": ck["message"],
               "n_growing": int(lam.size), "max_growth_rate": s.max_growth,
               "top_mode_hz": lam[0].imag / TWO_PI, "top_expected_growth": expected[0].real,
               "top_measured_growth": measured[0].real, "top_error": float(error_re[0]),
               "model_time_s": float(t[-1]) if t.size else 0.0}
    return ExperimentResult(datasets, attrs, summary)


# --------------------------------------------------------------------------- Exp. 16

WAV_RATE = 44100


def make_sound(kind: str, duration_s: float, *, f0_hz: float, freqs_hz, rate=WAV_RATE):
    """(samples in [-1, 1], instantaneous frequency per sample or NaN (Hz)) of a test sound:
    ``"vowel"``: harmonics of f0 under three formant peaks (700, 1220, 2600 Hz, /a/),
    ``"chirp"``: exponential sweep freqs_hz[0] -> freqs_hz[-1], ``"tones"``: the tones of
    freqs_hz one after another, equal durations. 10 ms raised-cosine edges (tone bursts:
    2 ms)."""
    from timesim.timedomain.inputs import ramp

    n = int(round(duration_s * rate))
    t = np.arange(n) / rate
    if kind == "vowel":
        k = np.arange(1, int(5000 / f0_hz) + 1)
        fk = k * f0_hz
        env = sum(1.0 / (1 + ((fk - F) / B) ** 2) for F, B in ((700, 130), (1220, 70),
                                                                 (2600, 160)))
        x = (env[:, None] * np.cos(TWO_PI * fk[:, None] * t[None] + k[:, None] ** 2)).sum(0)
        inst = np.full(n, np.nan)
        edge = 0.01
    elif kind == "chirp":
        f1, f2 = float(freqs_hz[0]), float(freqs_hz[-1])
        g = math.log(f2 / f1) / duration_s
        x = np.sin(TWO_PI * f1 * np.expm1(g * t) / g)
        inst = f1 * np.exp(g * t)
        edge = 0.01
    elif kind == "tones":
        seg = n // len(freqs_hz)
        x = np.zeros(n)
        inst = np.full(n, np.nan)
        edge = 0.002
        for j, f in enumerate(freqs_hz):
            s = slice(j * seg, (j + 1) * seg)
            tt = t[s] - t[s][0]
            x[s] = np.sin(TWO_PI * f * tt) * ramp(tt, edge) * ramp(tt[::-1], edge)
            inst[s] = f
    else:
        raise ValueError(f"experiment.sound = {kind!r}: allowed 'vowel', 'chirp', 'tones'")
    x = x * ramp(t, edge) * ramp(t[::-1], edge)
    return x / np.max(np.abs(x)), inst


def _write_wav(path: Path, samples, rate=WAV_RATE):
    from scipy.io import wavfile

    wavfile.write(path, rate, np.round(samples * 32767).astype(np.int16))


def stft_power(pressure, frame_steps: int, window_steps: int) -> np.ndarray:
    """|P_k|^2 (Pa^2), (n_frames, L/2 + 1): rfft of the Hann-windowed (L = window_steps)
    pressure around each frame centre (frames of frame_steps samples, zeros outside)."""
    L = int(window_steps)
    w = np.hanning(L)
    n_frames = pressure.size // frame_steps
    padded = np.concatenate([np.zeros(L), pressure, np.zeros(L)])
    out = np.empty((n_frames, L // 2 + 1))
    for j in range(n_frames):
        start = L + j * frame_steps + frame_steps // 2 - L // 2
        out[j] = np.abs(np.fft.rfft(padded[start:start + L] * w)) ** 2
    return out


def spectral_cochleagram(model, power, dt: float, window_steps: int) -> np.ndarray:
    """Quasi-stationary prediction of the frame mean squares of h (m^2), (n_frames, N-1),
    from :func:`stft_power` ``power``: sum_k |P_k|^2 |H(x, w_k)|^2 / (L sum w^2) (one-sided
    sum counted twice but for DC, Nyquist), H at the warped frequencies of the stepped
    chain. Exact for a stationary sound up to the window's leakage; onsets, build-up,
    ringing and the cochlear delay are not modelled."""
    from timesim.solvers.freqdomain import transfer_function
    from timesim.timedomain.stepper import warped_frequency

    L = int(window_steps)
    omega = TWO_PI * np.fft.rfftfreq(L, dt)[1:]
    H2 = np.abs(transfer_function(model, warped_frequency(omega, dt)).h) ** 2  # (n_w, N-1)
    weight = np.full(omega.size, 2.0)
    if L % 2 == 0:
        weight[-1] = 1.0
    return (weight * power[:, 1:]) @ H2 / (L * np.sum(np.hanning(L) ** 2))


def _frame_mean(values, rate_hz: float, frame_s: float, n_frames: int) -> np.ndarray:
    """Mean of the finite ``values`` (sampled at rate_hz) in each frame; NaN if none."""
    idx = np.floor(np.arange(values.size) / rate_hz / frame_s).astype(int)
    ok = np.isfinite(values) & (idx < n_frames)
    sums = np.bincount(idx[ok], values[ok], minlength=n_frames)
    counts = np.bincount(idx[ok], minlength=n_frames)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / counts, np.nan)


def cochleagram(config, options: Options, progress) -> ExperimentResult:
    """Exp. 16: a generated sound (``sound``: vowel, chirp or tones; written as a 16-bit WAV
    at 44.1 kHz and read back through [input] type = "wav") into the passive model (C = 0)
    and into the config's active model ([activity], e.g. a self-tuned profile); the
    cochleagram is the mean square of h per frame of ``frame_s`` (the run's batch means,
    exact over every step), beside the quasi-stationary spectral prediction."""
    from timesim.timedomain.inputs import read_wav
    from timesim.model import design

    sound = options.take("sound", "vowel", kind=str)
    duration = options.take("duration_s", 0.2, lo=1e-3, hi=60.0)
    f0 = options.take("f0_hz", 125.0, lo=20.0, hi=2000.0)
    freqs = options.take("freqs_hz", [300.0, 6000.0], lo=20.0, hi=20000.0)
    frame_s = options.take("frame_s", 1e-3, lo=1e-5, hi=1.0)
    window_s = options.take("window_s", 0.02, lo=1e-4, hi=1.0)
    run_dir = run_dir_option(options)
    options.check_done()
    dt = config.simulation.dt
    frame_steps = int(round(frame_s / dt))
    if frame_steps < 1 or abs(frame_steps * dt - frame_s) > 1e-9 * frame_s:
        raise ValueError(f"experiment.frame_s = {frame_s}: must be a multiple of dt = {dt}")
    samples, inst = make_sound(sound, duration, f0_hz=f0, freqs_hz=freqs)
    active_model = design(config)
    passive_model = active_model.with_activity(np.zeros_like(active_model.C))
    runs, series = {}, {}
    with run_folder(run_dir) as folder:
        wav = folder / f"{sound}-{duration:g}s.wav"
        _write_wav(wav, samples)
        x_read, rate = read_wav(str(wav))
        for name, act in (("passive", ['activity.type="none"']), ("active", [])):
            cfg = with_overrides(config, act + ['input.type="wav"', f'input.path="{wav}"',
                                       "input.ramp_s=0.0", "simulation.burn_in=0.0",
                                       f"simulation.duration={duration!r}",
                                       f"output.batch={frame_s!r}", 'output.traces="none"'])
            data = timed_run(cfg, folder, f"cochleagram-{name}", progress)
            runs[name] = data
            series[name] = data["series"]["batch_mean_square"].mean(axis=2)
    table = runs["active"]["static"]["input_table"]      # Pa at 1/dt, as the runs heard it
    n_frames = series["passive"].shape[0]
    t_frame = (np.arange(n_frames) + 0.5) * frame_s
    window_steps = int(round(window_s / dt))
    power = stft_power(table, frame_steps, window_steps)[:n_frames]
    spec = {name: spectral_cochleagram(m, power, dt, window_steps)
            for name, m in (("passive", passive_model), ("active", active_model))}
    inst_frames = _frame_mean(inst, WAV_RATE, frame_s, n_frames)
    datasets = {
        "x": (active_model.x, "m", "BM positions"),
        "C": (active_model.C, "1", "activity of the active case"),
        "w_res_passive": (passive_model.w_res, "rad/s", "resonance, passive"),
        "w_res_active": (active_model.w_res, "rad/s", "resonance, active"),
        "frame_t": (t_frame, "s", "frame centres"),
        "td_passive": (series["passive"], "m^2", "time domain: frame mean square of h, passive"),
        "td_active": (series["active"], "m^2", "time domain: frame mean square of h, active"),
        "sp_passive": (spec["passive"], "m^2", "spectral quasi-stationary prediction, passive"),
        "sp_active": (spec["active"], "m^2", "spectral quasi-stationary prediction, active"),
        "sound": (x_read, "1", "the WAV samples as read back (full scale 1)"),
        "sound_rate": (rate, "Hz", "WAV sample rate"),
        "spectrogram_f": (np.fft.rfftfreq(window_steps, dt), "Hz", "spectrogram frequencies"),
        "spectrogram": (power, "Pa^2", "|STFT|^2 of the pressure the runs heard (Hann window "
                        "window_s, centred on each frame), (n_frames, n_f)"),
        "inst_freq": (inst_frames, "Hz", "instantaneous frequency per frame (NaN: none)"),
    }
    attrs = {"sound": sound, "frame_s": frame_s, "window_s": window_s,
             "level_db_spl": config.input.level_db_spl,
             "run_status": ",".join(runs[n]["checkpoint"]["status"] for n in runs)}
    summary = {"sound": sound, "n_frames": n_frames, "run_status": attrs["run_status"],
               "peak_ms_passive_m2": float(series["passive"].max()),
               "peak_ms_active_m2": float(series["active"].max())}
    return ExperimentResult(datasets, attrs, summary)
