"""Online adaptation of the hair-cell strength C(x) during a time-domain run.

Rule (MODEL.md "Self-tuning", ``[adaptation]``), per BM point and ensemble member::

    tau_avg dm/dt = h^2 - m                          (running mean square of h)
    tau_a   dC/dt = S(x) (1 - m / h0(x)^2)           S = C_100(x) (scaled, default) or 1

* ``h0 = target x passive RMS``: sqrt(<h^2>) of the same mechanics with C = 0 for
  the configured [noise], from :func:`timesim.solvers.freqdomain.mean_square_height`
  (tol 1e-4), or the explicit ``profile`` (m).
* ``C_100(x)``: the activity that cancels all local friction at the (self-consistent)
  resonance, :func:`timesim.model.activity.cancelling_activity` with f = 1. Because
  |C_100| spans about four decades along x and changes sign with some kernels,
  the scaled rule gives the same relative speed everywhere (dC/C_100 = dt/tau_a
  per unit error) and a positive error always reduces friction.
* ``freeze_after``: C is held from that model time on (m is still tracked).
  ``clamp`` bounds C / C_100(x), ``clamp_abs`` bounds C. Points inside the
  [activity] inactive band are not adapted and stay at C = 0.
* The default clamp keeps the local net friction u = 1 - C/C_100 in
  [U_MIN_ONLINE, U_MAX] = [1e-3, 4] (reasons: :class:`timesim.config.specs.AdaptationSpec`);
  a binding clamp changes the rule, so it is reported (:func:`at_clamp`), and an
  initial C outside it is refused rather than clipped (:meth:`Adaptation.check_initial`).

Discretisation (the choice, and why it does not bias). The update runs inside
the stepper's kernel after EVERY step, point by point in the back substitution
(:mod:`timesim.timedomain.step_kernels`), so the next step already uses the new C; it costs a
few flops per point (no extra sweep, no Python per step). With h_{k+1} the
displacement after step k::

    m_{k+1} = m_k + a (h_{k+1}^2 - m_k),              a = 1 - exp(-dt / tau_avg)
    C_{k+1} = clip(C_k + (dt S / tau_a) (1 - m_{k+1} / h0^2), lo, hi)

The EMA is the exact discretisation of the m equation for h^2 held over each
step (its gain at zero frequency is exactly 1, so <m> = <h^2> with no
discretisation bias); the C update is forward Euler with step dt, whose
error is O(dt / tau_a) ~ 1e-6 relative per tau_a (tests/test_adaptation.py
checks both against the closed-form solution of the rule with h = 0, and the
kernel against a per-step NumPy reference). Updating every few steps or per
block instead would only add a lag of the block length; per-step costs
nothing extra, so there is nothing to trade.

Where the rule reaches its target, and where it falls short (README, exp. 11). At a
point whose C never touches its clamp, C stays bounded, so the time average of
1 - m/h0^2 tends to zero and the time-domain <h^2> equals h0^2 (to the drift
tau_a dC / (C_100 T) over a window T), however <h^2> depends on C. A shortfall comes
only from time at the clamp: at u = U_MIN_ONLINE, m < h0^2 and C cannot rise. How often
C gets there is set by two times at the local net friction u = 1 - C/C_100 (scaled rule,
du/dt = -(1 - m/h0^2)/tau_a):

* tau_h = 1 / (xi u): correlation time of the envelope of h^2 (the resonance's
  half-width is xi u / 2);
* T_r = u tau_a / g: the rule's restoring time (g = -d log<h^2>/d log u, 1 for an
  isolated oscillator, 0.3-0.9 at N = 1000).

The rule averages h^2 over ~T_r, so u fluctuates with relative variance ~ tau_h / T_r
= g / (xi u^2 tau_a); in a one-point model (mean h^2 relaxing at rate 1/tau_h, m its
EMA) the loop is linearly stable only if T_r (1/tau_avg + 1/tau_h) > 1.
:func:`averaging_number` is T_r / tau_h with g = 1: where it is not >> 1, u swings
to the clamp and the target is missed. It falls as
1/u^2 toward criticality, so high targets need long tau_a (exp. 11, 5x, N = 1000, number
at the time-averaged C, 5-95 % over x: tau_a = 10 s, 0.1-3, u/u* swings by ~1.3 RMS, 27 %
of the time at the clamp, median <h^2>/h0^2 0.92; tau_a = 1000 s from the fixed point,
9-190, never at the clamp, 1.004).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from timesim.timedomain.step_kernels import AdaptCoeffs
from timesim.model import Model
from timesim.config.specs import AdaptationSpec


def cancelling_scale(model: Model) -> np.ndarray:
    """C_100(x): the C that cancels the whole local friction at the self-consistent
    resonance, for the model's kernel (1 per BM point; sign as the kernel requires)."""
    from timesim.model.activity import cancelling_activity

    if model.fixed_activity:
        raise ValueError(f"[adaptation] enabled = true: not available for [model] family = "
                         f"{model.family!r} (its activity gamma is a fixed parameter)")
    C, _ = cancelling_activity(model.K, model.xi, model.terms, model.x, 1.0)
    return C


def passive_rms(model: Model, spectrum, tol: float = 1e-4) -> np.ndarray:
    """sqrt(<h^2>) (m) of the same mechanics with C = 0 for the noise ``spectrum``."""
    from timesim.solvers.freqdomain import mean_square_height

    passive = model.with_activity(np.zeros_like(model.C))
    return np.sqrt(mean_square_height(passive, spectrum, tol=tol).value)


@dataclass(frozen=True, eq=False)
class Adaptation:
    """Designed adaptation for one model (per BM point arrays, SI units)."""

    spec: AdaptationSpec
    h0: np.ndarray      # m, target RMS height
    C_100: np.ndarray   # 1, friction-cancelling activity (sets the scaled rate)
    active: np.ndarray  # bool, adapted points
    rate: np.ndarray    # 1/s, dC/dt per unit (1 - m/h0^2): S / tau_a, 0 where inactive
    lo: np.ndarray      # 1, lower clamp of C
    hi: np.ndarray      # 1, upper clamp of C

    def coeffs(self, dt: float, *, frozen: bool = False) -> AdaptCoeffs:
        """Kernel coefficients for step ``dt``; ``frozen``: m tracked, C held."""
        a = -math.expm1(-dt / self.spec.tau_avg)
        rate = np.zeros_like(self.rate) if frozen else dt * self.rate
        return AdaptCoeffs(a, rate, 1.0 / self.h0 ** 2, self.lo, self.hi)

    def initial_msq(self, n_members: int) -> np.ndarray:
        """(N-1, M) m^2: h0^2 (``m_init = "target"``) or 0 (``"zero"``)."""
        m0 = self.h0 ** 2 if self.spec.m_init == "target" else np.zeros_like(self.h0)
        return np.repeat(m0[:, None], n_members, axis=1)

    def check_initial(self, C: np.ndarray, x: np.ndarray) -> None:
        """Refuse a starting C (N-1, M) outside the clamps (the inactive band, where
        lo = hi = 0, included): clipping it would silently change the initial model."""
        bad = at_clamp(C, self.lo, self.hi, strict=True) | \
            (~self.active[:, None] & (C != 0))
        if bad.any():
            i, m = np.argwhere(bad)[0]
            with np.errstate(divide="ignore", invalid="ignore"):
                r = C[i, m] / self.C_100[i]
            raise ValueError(
                f"[adaptation] clamp {self.spec.clamp} / clamp_abs {self.spec.clamp_abs}: the "
                f"initial C is outside at {int(bad.sum())} point(s), first at x = {x[i]:.4g} m "
                f"(C = {C[i, m]:.6g}, C/C_100 = {r:.6g}, allowed C in [{self.lo[i]:.6g}, "
                f"{self.hi[i]:.6g}]); widen the clamp or start from another [activity]")

    def freeze_step(self, dt: float) -> int | None:
        """First global step at which C is held (None: never)."""
        f = self.spec.freeze_after
        return None if not math.isfinite(f) else int(round(f / dt))


def averaging_number(model: Model, adaptation: Adaptation) -> np.ndarray:
    """T_r / tau_h per BM point (1; NaN where not adapted): the rule's restoring time
    u / |du/dt per unit error| over the correlation time 1 / (xi |u|) of the envelope of
    h^2, at ``model``'s C (e.g. the time-averaged online C), u the local net friction at
    resonance. The rule holds C near its fixed point only where this is >> 1."""
    from timesim.solvers.freqdomain import resonance_net_friction

    u = resonance_net_friction(model)
    rate_u = np.abs(adaptation.rate / adaptation.C_100)   # |du/dt| per unit error, 1/s
    with np.errstate(divide="ignore", invalid="ignore"):
        out = model.xi * u ** 2 / rate_u
    return np.where(adaptation.active & (rate_u > 0), out, np.nan)


def at_clamp(C: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, strict: bool = False):
    """Bool like C (N-1, M): C at (``strict``: beyond) its clamp, at adapted points only
    (lo < hi; the inactive band has lo = hi = 0)."""
    lo, hi = lo[:, None], hi[:, None]
    hit = (C < lo) | (C > hi) if strict else (C <= lo) | (C >= hi)
    return hit & (lo < hi)


def design_adaptation(model: Model, spec: AdaptationSpec, *, spectrum=None,
                      h0=None, C_100=None, passive=None, tol: float = 1e-4) -> Adaptation:
    """The :class:`Adaptation` of ``spec`` under the noise ``spectrum``.

    ``h0``/``C_100``/``passive`` (passive RMS) may be passed precomputed, e.g. read back
    from a run file, so that a resumed run uses bit-identical coefficients; the
    ``spectrum`` is needed only when h0 comes from the passive RMS computed here."""
    M = model.x.size
    active = model.active_mask()
    if C_100 is None:
        C_100 = cancelling_scale(model)
    C_100 = np.asarray(C_100, float)
    if h0 is None:
        if spec.profile is not None:
            h0 = np.array(spec.profile, float)
            if h0.shape != (M,):
                raise ValueError(f"AdaptationSpec.profile: has {h0.size} values; need one "
                                 f"per BM point, N - 1 = {M}")
        else:
            if passive is None:
                if spectrum is None:
                    raise ValueError("design_adaptation: the target is relative to the "
                                     "passive RMS; pass the noise spectrum or passive")
                passive = passive_rms(model, spectrum, tol)
            h0 = spec.target * np.asarray(passive, float)
    h0 = np.asarray(h0, float)
    if h0.shape != (M,) or not np.all(np.isfinite(h0) & (h0 > 0)):
        raise ValueError(f"adaptation target h0: need {M} finite values > 0 (m)")
    scale = C_100 if spec.scaled else np.ones(M)
    rate = np.where(active, scale / spec.tau_a, 0.0)
    lo = np.full(M, -np.inf)
    hi = np.full(M, np.inf)
    if spec.clamp is not None:
        a, b = spec.clamp
        with np.errstate(invalid="ignore"):   # inf * 0 where C_100 = 0
            lo_r = np.nan_to_num(np.minimum(a * C_100, b * C_100), nan=0.0)
            hi_r = np.nan_to_num(np.maximum(a * C_100, b * C_100), nan=0.0)
        lo, hi = np.maximum(lo, lo_r), np.minimum(hi, hi_r)
    if spec.clamp_abs is not None:
        lo, hi = np.maximum(lo, spec.clamp_abs[0]), np.minimum(hi, spec.clamp_abs[1])
    if np.any(lo > hi):
        i = int(np.argmax(lo > hi))
        raise ValueError(f"AdaptationSpec.clamp {spec.clamp} and clamp_abs {spec.clamp_abs}: "
                         f"empty range of C at x = {model.x[i]:.4g} m "
                         f"(C_100 = {C_100[i]:.4g})")
    lo = np.where(active, lo, 0.0)
    hi = np.where(active, hi, 0.0)
    return Adaptation(spec, h0, C_100, active, rate, lo, hi)
