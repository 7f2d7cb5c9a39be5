"""Ear-canal inputs of a time-domain run, as per-step pressure integrals.

Every input is delivered to :func:`timesim.timedomain.stepper.run_segment` as
``noise=W`` with ``W[k] = integral of P_ec over step k`` (Pa s), shape
(n_steps, M) or (n_steps, 1) when all members hear the same sound. Step k runs
from t_k = k dt to t_{k+1}; :meth:`InputPlan.increments` returns the rows for
the global steps k0 .. k0 + n - 1, so chunks can be drawn in any sizes and a
resumed run sees exactly the same input.

Noise (``[input] type = "noise"``, or ``add_noise`` on a deterministic input):
the [noise] section's :class:`timesim.model.noise.NoiseSpectrum`, P_ec = F * eta,
<eta(t) eta(t')> = sigma^2 delta(t - t') (sigma = ``noise.level``, Pa s^1/2).

* White (F = 1): W_k iid N(0, sigma^2 dt), drawn per member by
  :func:`timesim.timedomain.stepper.white_noise` outside the kernel, in chunks.
* Pink / blue: the shaping filter x' = A x + B eta, P = C x + D eta of
  ``NoiseSpectrum.state_space()`` (n_f states) stepped by the same
  implicit-midpoint rule as the cochlea. With w_k = W_k / dt the step-mean of
  eta, h = dt/2 and G = (I - h A)^{-1}::

      y_k     = G x_k + h G B w_k                 (midpoint filter state)
      u_k     = C y_k + D w_k                     (step-mean P_ec fed to the cochlea)
      x_{k+1} = 2 y_k - x_k

  The stepped cochlea + filter is then the Cayley transform of the augmented
  system, so every stationary second moment (<h_n^2> in particular) equals the
  integral of :func:`timesim.solvers.freqdomain.mean_square_height` at any dt.

Deterministic inputs (tone, click, wav): pressure samples P_k = P(t_k) at the
step times, integrated by the trapezoidal rule, W_k = dt (P_k + P_{k+1}) / 2
(the stepper's bilinear path: a tone of angular frequency w gets the continuous
response at :func:`timesim.timedomain.stepper.warped_frequency`). Levels are
dB SPL re p_ref = 20 uPa (RMS): a tone has amplitude sqrt(2) p_ref 10^(L/20), a
click has that peak (peak-equivalent SPL), a waveform is scaled to that RMS over
the whole file. Onsets use a raised-cosine ramp 0.5 (1 - cos(pi t / ramp_s)).
Waveforms (WAV file or array) are resampled to 1/dt by
``scipy.signal.resample_poly`` with the exact rational ratio of the two rates.

Derivation (exactness of the stepped filter, the bilinear path): docs/numerics.md
(9. Time-domain inputs).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from timesim.jit import jit
from timesim.model.noise import NoiseSpectrum, noise_spectrum
from timesim.constants import P_REF, TWO_PI
from timesim.config.specs import InputSpec

RATE_RTOL = 1e-9  # resampling ratio must reproduce 1/dt to this relative accuracy
MAX_UP, MAX_DOWN = 10_000, 1_000  # largest polyphase factors (filter length ~ 20 max(up, down))


def level_pa(level_db_spl: float) -> float:
    """RMS pressure (Pa) of a level in dB SPL re 20 uPa."""
    return P_REF * 10.0 ** (level_db_spl / 20.0)


# --------------------------------------------------------------------------- noise

@dataclass(frozen=True, eq=False)
class ShapingFilter:
    """Cayley-stepped shaping filter for step ``dt`` (see the module doc); n_f states."""

    spectrum: NoiseSpectrum
    dt: float
    Gx: np.ndarray   # (n_f, n_f) G
    Gw: np.ndarray   # (n_f,) h G B
    Cx: np.ndarray   # (n_f,) C
    Cw: float        # D

    @property
    def n_states(self) -> int:
        """n_f, the number of filter states."""
        return self.Gx.shape[0]

    def one_step_map(self):
        """(Axx, Axw, Cxx, Cxw): x' = Axx x + Axw w and u = Cxx . x + Cxw w for one step
        with step-mean white input w (dense; for validation and stationary draws)."""
        n = self.n_states
        return (2 * self.Gx - np.eye(n), 2 * self.Gw, self.Cx @ self.Gx,
                float(self.Cx @ self.Gw + self.Cw))


def shaping_filter(spectrum: NoiseSpectrum, dt: float) -> ShapingFilter | None:
    """The filter of a pink/blue spectrum stepped at ``dt``; None for white noise."""
    if spectrum.poles.size == 0:
        return None
    A, B, C, D = spectrum.state_space()
    h = dt / 2
    G = np.linalg.inv(np.eye(A.shape[0]) - h * A)
    return ShapingFilter(spectrum, float(dt), np.ascontiguousarray(G),
                         np.ascontiguousarray(h * G @ B), np.ascontiguousarray(C, float),
                         float(D))


@jit
def _shape(Gx, Gw, Cx, Cw, xf, w, out):
    """Step the filter over w (n, M) step-mean white noise (Pa); xf (n_f, M) in place;
    out (n, M) <- step-mean P_ec."""
    nf, M = xf.shape
    y = np.empty(nf)
    for k in range(w.shape[0]):
        for m in range(M):
            wk = w[k, m]
            acc = Cw * wk
            for i in range(nf):
                s = Gw[i] * wk
                for j in range(nf):
                    s += Gx[i, j] * xf[j, m]
                y[i] = s
                acc += Cx[i] * s
            for i in range(nf):
                xf[i, m] = 2.0 * y[i] - xf[i, m]
            out[k, m] = acc


def shape_noise(filt: ShapingFilter, xf: np.ndarray, W: np.ndarray):
    """(W_shaped, xf_new): step integrals of P_ec (Pa s) from those of eta, W (n, M)."""
    xf = np.array(xf, np.float64, order="C")
    w = np.ascontiguousarray(W / filt.dt)
    u = np.empty_like(w)
    _shape(filt.Gx, filt.Gw, filt.Cx, filt.Cw, xf, w, u)
    return u * filt.dt, xf


# --------------------------------------------------------------------------- deterministic

def ramp(t, ramp_s: float):
    """Raised-cosine onset 0.5 (1 - cos(pi t / ramp_s)) for 0 <= t < ramp_s; 0 before, 1 after."""
    t = np.asarray(t, float)
    if ramp_s <= 0:
        return (t >= 0).astype(float)
    r = 0.5 * (1.0 - np.cos(np.pi * np.clip(t, 0.0, ramp_s) / ramp_s))
    return np.where(t < 0, 0.0, r)


def _steps_of(value_s: float, dt: float) -> int:
    return int(round(value_s / dt))


def tone_pressure(spec: InputSpec, k: np.ndarray, dt: float) -> np.ndarray:
    """P(t_k) (Pa) of the tone at global step indices ``k``."""
    t = k * dt - spec.onset_s
    amp = math.sqrt(2.0) * level_pa(spec.level_db_spl)
    return amp * ramp(t, spec.ramp_s) * np.cos(TWO_PI * spec.freq_hz * t)


def click_pressure(spec: InputSpec, k: np.ndarray, dt: float) -> np.ndarray:
    """P(t_k) (Pa): rectangular clicks of max(1, round(click_s/dt)) samples."""
    on = _steps_of(spec.onset_s, dt)
    width = max(1, _steps_of(spec.click_s, dt))
    rel = k - on
    if spec.period_s > 0:
        period = max(width + 1, _steps_of(spec.period_s, dt))
        inside = (rel >= 0) & (rel % period < width)
    else:
        inside = (rel >= 0) & (rel < width)
    return np.where(inside, math.sqrt(2.0) * level_pa(spec.level_db_spl), 0.0)


def resample(samples, rate_hz: float, dt: float) -> np.ndarray:
    """``samples`` at ``rate_hz`` resampled to 1/dt by resample_poly (exact rational ratio)."""
    from scipy.signal import resample_poly

    x = np.asarray(samples, float)
    target = 1.0 / dt
    ratio = Fraction(target / rate_hz).limit_denominator(MAX_DOWN)
    if abs(float(ratio) * rate_hz / target - 1) > RATE_RTOL or ratio.numerator > MAX_UP:
        raise ValueError(f"waveform rate {rate_hz:g} Hz: no exact rational resampling ratio "
                         f"to 1/dt = {target:.10g} Hz with up <= {MAX_UP}, down <= "
                         f"{MAX_DOWN}; choose dt so that 1/dt is a simple rational multiple "
                         "of the sample rate (e.g. dt = 1e-5 s: 44.1 kHz -> 1000/441)")
    if ratio == 1:
        return x.copy()
    return resample_poly(x, ratio.numerator, ratio.denominator)


def read_wav(path: str, channel: int = 0):
    """(samples as float in [-1, 1], rate_hz) of one channel of a WAV file."""
    from scipy.io import wavfile

    try:
        rate, data = wavfile.read(path)
    except FileNotFoundError:
        raise ValueError(f"InputSpec.path = {path!r}: no such file") from None
    except ValueError as e:
        raise ValueError(f"InputSpec.path = {path!r}: not a readable WAV file ({e})") from None
    data = np.asarray(data)
    if data.ndim == 2:
        if channel >= data.shape[1]:
            raise ValueError(f"InputSpec.channel = {channel}: {path!r} has "
                             f"{data.shape[1]} channel(s)")
        data = data[:, channel]
    elif channel != 0:
        raise ValueError(f"InputSpec.channel = {channel}: {path!r} is mono")
    if data.dtype.kind == "u":        # 8-bit WAV: unsigned, offset 128
        x = (data.astype(float) - 128.0) / 128.0
    elif data.dtype.kind == "i":
        x = data.astype(float) / float(np.iinfo(data.dtype).max)
    else:
        x = data.astype(float)
    return x, float(rate)


@dataclass(frozen=True, eq=False)
class Waveform:
    """A sound at its own sample rate; ``in_pascal`` False: scaled to the spec's level."""

    samples: np.ndarray
    rate_hz: float
    in_pascal: bool = False


def waveform_pressure_table(spec: InputSpec, wave: Waveform, dt: float) -> np.ndarray:
    """The waveform in Pa at the step rate 1/dt (before onset offset and ramp)."""
    src = f"InputSpec.path = {spec.path!r}" if spec.path else "waveform"
    x = np.asarray(wave.samples, float)
    if x.ndim != 1 or x.size < 2:
        raise ValueError(f"{src}: holds {x.size} sample(s) of shape {x.shape}; need a 1-D "
                         "sound of at least 2 samples")
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise ValueError(f"{src}: {bad.size} sample(s) are NaN or infinite, the first at "
                         f"sample {bad[0]} (t = {bad[0] / wave.rate_hz:.6g} s)")
    if not wave.rate_hz > 0:
        raise ValueError(f"{src}: sample rate {wave.rate_hz!r}: must be > 0 Hz")
    if not wave.in_pascal:
        rms = float(np.sqrt(np.mean(x ** 2)))
        if rms == 0:
            raise ValueError(f"{src}: all samples are zero; cannot scale it to "
                             f"level_db_spl = {spec.level_db_spl}")
        x = x * (level_pa(spec.level_db_spl) / rms)
    return resample(x, wave.rate_hz, dt)


def wave_pressure(spec: InputSpec, table: np.ndarray, k: np.ndarray, dt: float) -> np.ndarray:
    """P(t_k) (Pa) of the waveform ``table`` (Pa at 1/dt) at global steps ``k``: from
    ``onset_s``, ramped, then looped (``spec.loop``) or silent after its end."""
    on = _steps_of(spec.onset_s, dt)
    rel = k - on
    if spec.loop:
        idx = np.mod(rel, table.size)
        inside = rel >= 0
    else:
        idx = np.clip(rel, 0, table.size - 1)
        inside = (rel >= 0) & (rel < table.size)
    return np.where(inside, table[idx], 0.0) * ramp(rel * dt, spec.ramp_s)


# --------------------------------------------------------------------------- plan

@dataclass(frozen=True, eq=False)
class InputPlan:
    """Everything a run needs to produce the step integrals W of P_ec (Pa s)."""

    spec: InputSpec
    dt: float
    spectrum: NoiseSpectrum | None      # None: no noise
    filter: ShapingFilter | None        # None: white (or no) noise
    table: np.ndarray | None = None     # waveform in Pa at 1/dt (type "wav")

    @property
    def has_noise(self) -> bool:
        """True when the input includes ear-canal noise."""
        return self.spectrum is not None

    @property
    def n_filter(self) -> int:
        """n_f, the shaping filter's state count (0 for white or no noise)."""
        return 0 if self.filter is None else self.filter.n_states

    def pressure(self, k) -> np.ndarray:
        """Deterministic P(t_k) (Pa) at global steps ``k`` (zeros for pure noise)."""
        k = np.asarray(k, np.int64)
        t = self.spec.type
        if t == "tone":
            return tone_pressure(self.spec, k, self.dt)
        if t == "click":
            return click_pressure(self.spec, k, self.dt)
        if t == "wav":
            return wave_pressure(self.spec, self.table, k, self.dt)
        return np.zeros(k.shape)

    def peak_pressure(self) -> float:
        """Pa, the largest |P| of the deterministic part (0 for pure noise)."""
        t = self.spec.type
        if t in ("tone", "click"):
            return math.sqrt(2.0) * level_pa(self.spec.level_db_spl)
        if t == "wav":
            return float(np.max(np.abs(self.table)))
        return 0.0

    def increments(self, k0: int, n: int, generators, xf):
        """(W, xf_new): W (n, M) or (n, 1) step integrals of P_ec for steps k0 .. k0+n-1.

        ``generators`` (one per member) and the filter state ``xf`` (n_f, M) advance;
        drawing in any chunk sizes gives the same numbers (PCG64 streams)."""
        from timesim.timedomain.stepper import white_noise

        W = None
        if self.has_noise:
            W = white_noise(generators, n, self.spectrum.sigma, self.dt)
            if self.filter is not None:
                W, xf = shape_noise(self.filter, xf, W)
        if self.spec.type != "noise":
            P = self.pressure(np.arange(k0, k0 + n + 1))
            D = (0.5 * self.dt) * (P[:-1] + P[1:])
            W = D[:, None] if W is None else W + D[:, None]
        return W, xf


def make_input(spec: InputSpec, noise_spec, dt: float, *, waveform: Waveform | None = None,
               table=None) -> InputPlan:
    """The :class:`InputPlan` for ``spec`` (and the [noise] spec ``noise_spec``) at step dt.

    ``table``: the waveform already in Pa at 1/dt (as stored in a run file)."""
    spectrum = noise_spectrum(noise_spec) if (spec.type == "noise" or spec.add_noise) else None
    filt = shaping_filter(spectrum, dt) if spectrum is not None else None
    if table is not None:
        table = np.asarray(table, float)
    elif spec.type == "wav":
        if waveform is None:
            if not spec.path:
                raise ValueError("InputSpec.path = None: is required for type 'wav' "
                                 "(or pass waveform=Waveform(samples, rate_hz) to run)")
            x, rate = read_wav(spec.path, spec.channel)
            waveform = Waveform(x, rate)
        table = waveform_pressure_table(spec, waveform, dt)
    elif waveform is not None:
        raise ValueError(f"InputSpec.type = {spec.type!r}: a waveform was given; "
                         "set [input] type = \"wav\"")
    return InputPlan(spec, float(dt), spectrum, filt, table)
