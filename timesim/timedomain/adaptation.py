"""Online adaptation of the hair-cell strength C(x) during a time-domain run.

Rule (``[adaptation]``), per BM point and ensemble member::

    tau_avg dm/dt = h^2 - m                          (running mean square of h)
    tau_a   dC/dt = S(x) (1 - m / h0(x)^2)           S = C_100(x) (scaled, default) or 1

with h0 = target x passive RMS (or the ``profile``, m), C_100 the activity that
cancels all local friction at resonance, ``clamp`` bounds on C / C_100 (the default
keeps u = 1 - C/C_100 in [U_MIN_ONLINE, U_MAX]), ``clamp_abs`` bounds on C, and C = 0
in the inactive band. The stepper's kernel updates m after every step (EMA of h^2) and
C after every K-th step (forward Euler of step K dt, ``[adaptation] update_every``;
:meth:`Adaptation.update_steps`). The discretisation, why it has no bias, the error of
K > 1, and the averaging number that predicts where the rule holds its target:
docs/numerics.md (section 10, online adaptation).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from timesim.timedomain.step_kernels import AdaptCoeffs
from timesim.model import Model
from timesim.config.specs import U_MIN_ONLINE, AdaptationSpec

# "auto" update interval: K dt = UPDATE_FRACTION x the shortest time of the loop, the
# running mean's tau_avg or the restoring time u tau_a at the smallest net friction the
# default clamp allows (docs/numerics.md, 10. Online adaptation)
UPDATE_FRACTION = 0.01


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

    def update_steps(self, dt: float) -> int:
        """K, steps between updates of C at step ``dt`` (s): ``update_every``, or for
        "auto" floor(UPDATE_FRACTION min(tau_avg, U_MIN_ONLINE tau_a) / dt), at least 1."""
        k = self.spec.update_every
        if k != "auto":
            return int(k)
        shortest = min(self.spec.tau_avg, U_MIN_ONLINE * self.spec.tau_a)
        return max(1, int(UPDATE_FRACTION * shortest / dt))

    def coeffs(self, dt: float, *, frozen: bool = False, every: int | None = None
               ) -> AdaptCoeffs:
        """Kernel coefficients for step ``dt``, C updated every ``every`` steps (default
        :meth:`update_steps`) with the rate of K dt; ``frozen``: m tracked, C held."""
        a = -math.expm1(-dt / self.spec.tau_avg)
        K = self.update_steps(dt) if every is None else int(every)
        if frozen:
            return AdaptCoeffs(a, np.zeros_like(self.rate), 1.0 / self.h0 ** 2, self.lo,
                               self.hi, 0)
        return AdaptCoeffs(a, (K * dt) * self.rate, 1.0 / self.h0 ** 2, self.lo, self.hi, K)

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
