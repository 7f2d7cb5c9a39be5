"""Spectral self-tuning: find C(x) with <h(x)^2> = h0(x)^2 at every active point.

The fixed point is that of the plain rule C <- C + D C_100 (1 - <h^2>/h0^2) with <h^2>
from the frequency-domain solver. The iteration: a damped step on the effective friction
v = u + s (u = Xi_net(x, w_res), s a re-fitted offset) far from the target, then
inexact Newton-Krylov on F = log(<h^2>/h0^2) in z = log v with exact Jacobian-vector
products; at a stall, one exact-Jacobian block step, then the plain rule (the
relaxation) from the best iterate. Every accepted iterate is stable; the result is the
best iterate seen. Algorithm, its constants and the measured floors and failures:
docs/numerics.md (section 7, spectral self-tuning).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from timesim.model.activity import cancelling_activity
from timesim.solvers.freqdomain import (mean_square_height, mean_square_jvp,
                                        resonance_net_friction)
from timesim.solvers.poles import resonance_poles
from timesim.model import Model
from timesim.model.noise import NoiseSpectrum
from timesim.config.specs import U_MAX, TuningSpec


@dataclass(frozen=True)
class TuningResult:
    """What :func:`self_tune` returns: the best model found, its <h^2>, the target and the
    history."""
    model: Model                 # the model with the best C found (the final one if converged)
    h0: np.ndarray               # m, target RMS height per BM point
    mean_square: np.ndarray      # m^2, <h^2> of that model
    residual: float              # its max |1 - <h^2>/h0^2| over active points
    residual_history: np.ndarray  # per iteration (the last need not be the best)
    iterations: int
    converged: bool
    status: str                  # "converged" | "max_iter" | "stalled: ..."
    max_growth_rate: float       # 1/s, over the final oscillating modes
    newton_steps: int            # iterations that were Newton-Krylov steps
    relaxation_steps: int        # iterations that were steps of the plain rule (_Relaxation)
    worst: str                   # the worst points: "x = .. mm (1 - <h^2>/h0^2 = ..), .."
    floor: float                 # max |1 - <h^2>/h0^2| the last accepted exact-Jacobian
    #                              step's linear model left on its block (NaN: none taken)


def passive_mean_square(model: Model, spectrum: NoiseSpectrum, tol: float = 1e-4) -> np.ndarray:
    """<h^2> (m^2) of the same mechanics with C = 0."""
    return mean_square_height(model.with_activity(np.zeros_like(model.C)), spectrum,
                              tol=tol).value


def _evaluate(model: Model, spectrum, tol, previous):
    """(poles, MeanSquare) of a candidate iterate, or None if it is unstable."""
    from timesim.solvers.eigen import stability_fast

    fast = stability_fast(model)
    if not fast.stable:
        return None
    poles, _ = resonance_poles(model, previous=previous, extended=fast.extended)
    if np.any(poles.real >= 0):
        return None
    return poles, mean_square_height(model, spectrum, tol=tol, poles=poles)


V_MIN = 1e-6          # floor of the effective friction u + offset (below: "stalled")
NEWTON_BELOW = 0.3    # residual below which Newton-Krylov steps take over
NEWTON_KRYLOV = 20    # at most this many Jacobian-vector products per Newton step
NEWTON_BACKTRACK = 6  # step fractions tried: 1, 1/2, .., 1/32
Z_STEP = 1.2         # a Newton step lowers log u by at most this (u by ~3.3x)
Z_EPS = 1e-4          # log-u increment of the finite difference dC/dlog u
BLOCK_HALF_WIDTH = 10  # exact-Jacobian step at a stall: each missing point +- this many
BLOCK_MAX = 120       # columns at most (one Jacobian-vector product each)
BLOCK_RCOND = 1e-2    # singular values below this x the largest are left alone
MU_MIN = 0.05         # Levenberg shift after a failed Newton step (x4 per failure)
NO_PROGRESS = 10      # stop when the residual (once below NEWTON_BELOW) has not
NO_PROGRESS_GAIN = 0.02  # fallen by this fraction below its best in NO_PROGRESS iterations


def _activity_at(model, u):
    """C = C_100f with f = 1 - u per point (Xi_net(x, w_res) = u, self-consistent)."""
    return cancelling_activity(model.K, model.xi, model.terms, model.x, 1.0 - u)[0]


def _friction_offset(u, R):
    """Per-point offset s >= 0 of the effective friction v = u + s, from the law
    <h^2> ~ 1 / (u + s) fitted through the passive state (u = 1) and the current one
    (u, R = <h^2> / <h^2>_passive): s = (1 - R u) / (R - 1). s is the part of a mode's
    damping that local activity does not cancel (the fluid coupling spreads each
    mode over neighbours whose Xi_net differs from its own at the coupled mode's
    frequency); with s > 0 the iteration may ask for u < 0 (C > C_100), which the
    stability guard then accepts only if no mode grows. Points that the activity
    has barely moved (R < 2) get s = 0; s is capped at 1 (the passive friction)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (1.0 - R * u) / (R - 1.0)
    return np.where(R >= 2.0, np.clip(np.nan_to_num(s), 0.0, 1.0), 0.0)


def _z_frame(model, ms, h0, idx, offset):
    """(v, Q, F) of the Newton variables z = log v, v = u + s (u the local net friction,
    s the offset of :func:`_friction_offset`, frozen during a step): v on every point,
    Q = dC/dz (a finite difference of C_100f, which is local) and F = log(<h^2>/h0^2)
    on the points ``idx``."""
    v = resonance_net_friction(model) + offset
    Q = (_activity_at(model, v * np.exp(Z_EPS) - offset) - model.C)[idx] / Z_EPS
    return v, Q, np.log(ms.value[idx] / h0[idx] ** 2)


def _clip_step(v, offset, idx, dz):
    """dz with log v falling by at most Z_STEP and u rising to at most U_MAX."""
    top = np.log((U_MAX + offset[idx]) / np.maximum(v[idx], 1e-300))
    return np.clip(dz, -Z_STEP, top)


def _offset(model, ms, passive):
    """(u, s): the local net friction at resonance and the offset of the effective
    friction v = u + s (:func:`_friction_offset`), with v kept >= V_MIN."""
    u = resonance_net_friction(model)
    return u, np.maximum(_friction_offset(u, ms.value / passive), V_MIN - u)


def _newton_step(model, spectrum, ms, h0, active, eta, mu, offset):
    """(v, dz): inexact Newton step dz in z = log v on the active points for
    F = log(<h^2>/h0^2) = 0 (:func:`_z_frame`); in z the resonance law is linear
    (F ~ -z), so the linear model holds over much larger steps than in C.
    GMRES on (J_C Q - mu I) dz = -F with exact products J_C v
    (:func:`mean_square_jvp`). ``mu`` > 0 (Levenberg style) bends the step toward the
    near-local one, dz ~ F / mu, where J barely sees a point."""
    from scipy.sparse.linalg import LinearOperator, gmres

    idx = np.flatnonzero(active)
    v, Q, F = _z_frame(model, ms, h0, idx, offset)

    def matvec(x):
        dC = np.zeros(model.x.size)
        dC[idx] = Q * np.ravel(x)
        return mean_square_jvp(model, spectrum, ms, dC)[idx] / ms.value[idx] - mu * x

    op = LinearOperator((idx.size, idx.size), matvec=matvec, dtype=float)
    dz, _ = gmres(op, -F, rtol=eta, atol=0.0, restart=NEWTON_KRYLOV, maxiter=1)
    return v, _clip_step(v, offset, idx, dz)


def _block_newton_step(model, spectrum, ms, h0, active, offset, tol):
    """(v, dz, floor, n): Newton step with the EXACT Jacobian (one product per column)
    on the block of the n active points that miss the target by more than ``tol``,
    widened by BLOCK_HALF_WIDTH neighbours each (the worst first, at most BLOCK_MAX);
    the rest keep their z. dz is the least-squares solution of J_bb dz = -F_b with
    singular values below BLOCK_RCOND x the largest dropped: directions that C
    barely moves (two points sharing one resonance peak, module notes) are left
    alone. ``floor`` is the max |1 - <h^2>/h0^2| on the block that the linear model
    predicts after the step: what is left in those directions."""
    idx = np.flatnonzero(active)
    v, Q, F = _z_frame(model, ms, h0, idx, offset)
    miss = np.abs(np.expm1(F))
    cols = np.zeros(idx.size, bool)
    for k in np.argsort(-miss)[:np.count_nonzero(miss > tol)]:
        cols[max(k - BLOCK_HALF_WIDTH, 0):k + BLOCK_HALF_WIDTH + 1] = True
        if cols.sum() >= BLOCK_MAX:
            break
    cols = np.flatnonzero(cols)
    V = np.zeros((model.x.size, cols.size))
    V[idx[cols], np.arange(cols.size)] = Q[cols]
    J = mean_square_jvp(model, spectrum, ms, V)[idx[cols]] / ms.value[idx[cols], None]
    d = np.linalg.lstsq(J, -F[cols], rcond=BLOCK_RCOND)[0]
    dz = np.zeros(idx.size)
    dz[cols] = d
    floor = float(np.max(np.abs(np.expm1(F[cols] + J @ d))))
    return v, _clip_step(v, offset, idx, dz), floor, cols.size


def self_tune(model: Model, spec: TuningSpec, spectrum: NoiseSpectrum, *,
              quad_tol: float = 1e-4, progress=None) -> TuningResult:
    """Iterate to the self-tuned C(x) for ``spec`` under the noise ``spectrum``, from
    the model's C. ``progress(iteration, residual)`` is called once per iteration."""
    if model.fixed_activity:
        raise ValueError(f"self_tune: [model] family = {model.family!r} has a fixed "
                         "activity; nothing to tune")
    if spec.profile is not None:
        h0 = np.array(spec.profile, float)
        if h0.shape != model.x.shape:
            raise ValueError(f"TuningSpec.profile: has {h0.size} values; need N - 1 = "
                             f"{model.x.size}")
    passive = passive_mean_square(model, spectrum, quad_tol)
    if spec.profile is None:
        h0 = spec.target * np.sqrt(passive)
    active = model.active_mask()
    first = _evaluate(model, spectrum, quad_tol, None)
    if first is None:
        raise ValueError("self_tune: the starting model is unstable; start from a stable C")
    poles, ms = first
    history, status, it, n_newton = [], "max_iter", 0, 0
    steps, last_g, eta, mu = np.full(model.x.size, spec.step), None, 0.3, 0.0
    best, gained = None, 0
    relax = _Relaxation(spec)
    block_from, floor = None, np.nan  # the last exact-Jacobian step: from which best, floor
    while True:
        ratio = np.where(active, ms.value / h0 ** 2, 1.0)
        residual = float(np.max(np.abs(1 - ratio[active])))
        history.append(residual)
        if progress:
            progress(it, residual)
        if best is None or residual < best[0]:
            if best is None or residual < (1 - NO_PROGRESS_GAIN) * best[0]:
                gained = it
            best = (residual, model, poles, ms)
        if residual <= spec.tol:
            status = "converged"
            break
        if relax.goal is not None and residual < relax.goal:
            relax.goal, gained = None, it        # past the stall: back to the steps below
        if it - relax.done == spec.max_iter:
            break
        found, why, counted = None, None, False
        stalled = relax.goal is None and best[0] < NEWTON_BELOW and \
            it - gained >= NO_PROGRESS
        if stalled and block_from is not best:
            block_from = best          # once per best iterate: an exact-Jacobian step
            _, model, poles, ms = best
            offset = _offset(model, ms, passive)[1]
            v, dz, predicted, _ = _block_newton_step(model, spectrum, ms, h0, active,
                                                     offset, spec.tol)
            found = _try_newton(model, spectrum, quad_tol, poles, ms, h0, active, offset,
                                v, dz)
            if found is not None:
                it, n_newton, floor = it + 1, n_newton + 1, predicted
                model, (poles, ms) = found
                continue
        if stalled:
            why = (f"stalled: no progress: the residual has not fallen below "
                   f"{1 - NO_PROGRESS_GAIN:g} x {best[0]:.3g} in {NO_PROGRESS} iterations")
        elif relax.goal is None:
            u, offset = _offset(model, ms, passive)
            stuck = active & (u + offset <= V_MIN * (1 + 1e-9)) & (ratio < 1 - spec.tol)
            if stuck.any():
                status = (f"stalled: target unreachable at {stuck.sum()} point(s) (first x = "
                          f"{model.x[stuck][0]:.4g} m): the effective net friction is ~0 "
                          f"there and <h^2>/h0^2 is only {ratio[stuck].min():.3g}; the fluid "
                          "coupling damps these modes (typical of coarse grids)")
                break
            it, counted = it + 1, True
            if residual < NEWTON_BELOW:
                found = _try_newton(model, spectrum, quad_tol, poles, ms, h0, active, offset,
                                    *_newton_step(model, spectrum, ms, h0, active, eta, mu,
                                                  offset))
                if found is not None:
                    n_newton += 1
                    model, (poles, ms) = found
                    new = float(np.max(np.abs(1 - ms.value[active] / h0[active] ** 2)))
                    eta = float(np.clip(0.9 * (new / residual) ** 2, 0.05, 0.3))
                    mu = mu / 2 if mu > MU_MIN else 0.0
                    continue
                mu = max(4 * mu, MU_MIN)
            g = np.log(ratio)
            if last_g is not None:  # damp points whose residual grew (slow local divergence)
                grew = (np.abs(g) > 1.02 * np.abs(last_g)) & (np.sign(g) == np.sign(last_g))
                steps = np.where(grew, 0.7 * steps, np.minimum(steps / 0.9, spec.step))
                steps = np.maximum(steps, spec.step / 64)
            last_g = g
            found = _fixed_point_step(model, spectrum, quad_tol, poles, active, u, offset,
                                      steps * g)
            if found is None:
                why = (f"stalled: every update toward the target at iteration {it} makes "
                       "the model unstable (an oscillating mode grows)")
        if found is None:
            if relax.goal is None:
                if relax.left == 0:
                    status = why + relax.note()
                    break
                relax.start((1 - NO_PROGRESS_GAIN) * best[0], why)
                _, model, poles, ms = best        # relax from the best iterate
                ratio = np.where(active, ms.value / h0 ** 2, 1.0)
            if relax.left == 0:
                status = relax.why + relax.note()
                break
            found = relax.step(model, ratio, active, spectrum, quad_tol, poles)
            it += 0 if counted else 1
            if found is None:
                status = ("stalled: every relaxation step makes the model unstable"
                          + relax.note())
                break
        model, (poles, ms) = found
    residual, model, poles, ms = best
    if status != "converged" and floor > spec.tol:
        status += (f"; the last exact-Jacobian step's linear model left {floor:.3g} in "
                   f"directions that C barely moves (singular values below "
                   f"{BLOCK_RCOND:g} x the largest, e.g. two points sharing one resonance)")
    return TuningResult(model, h0, ms.value, residual, np.array(history), it,
                        status == "converged", status, float(poles.real.max()), n_newton,
                        relax.done, _worst_points(model, ms.value / h0 ** 2, active), floor)


def _fixed_point_step(model, spectrum, quad_tol, poles, active, u, offset, dz):
    """(model, (poles, MeanSquare)) after the far-phase step v <- v exp(dz) (at most a
    factor 10, u <= U_MAX), halved until the model is stable, or None."""
    scale = 1.0
    while scale >= 1e-3:
        # at most a factor 10 per iteration; u > 1 (C adding friction) is allowed,
        # since near the apex the neighbours' activity alone can exceed the target
        v_new = (u + offset) * np.clip(np.exp(scale * dz), 0.1, 10.0)
        u_new = np.minimum(v_new - offset, U_MAX)
        try:
            trial = model.with_activity(np.where(active, _activity_at(model, u_new), 0.0))
            found = _evaluate(trial, spectrum, quad_tol, poles)
        except (ValueError, RuntimeError):
            found = None
        if found is not None:
            return trial, found
        scale /= 2
    return None


class _Relaxation:
    """The plain rule, C <- C + D C_100 (1 - <h^2>/h0^2) (scaled by the
    passive C_100, as the online rule), taken from the best iterate when the steps
    above stall, until the residual falls below ``goal``. It follows the adaptation's
    own dynamics, whose miss may grow for a while: so it can cross a fold of the local
    map that steps along the local derivative cannot (blue noise 5x, module notes).
    D halves whenever a step would make the model unstable."""

    def __init__(self, spec):
        self.D, self.D_min, self.left = spec.relax_step, spec.relax_step / 1024, \
            spec.relax_iter
        self.done, self.goal, self.last_goal, self.why, self.C_100 = 0, None, None, None, None

    def start(self, goal: float, why: str):
        self.goal, self.last_goal, self.why = goal, goal, why

    def step(self, model, ratio, active, spectrum, quad_tol, poles):
        """(model, (poles, MeanSquare)) one stable step later, or None."""
        if self.C_100 is None:
            self.C_100 = _activity_at(model, np.zeros(model.x.size))
        while self.D >= self.D_min:
            C = np.where(active, model.C + self.D * self.C_100 * (1 - ratio), 0.0)
            try:
                trial = model.with_activity(C)
                found = _evaluate(trial, spectrum, quad_tol, poles)
            except (ValueError, RuntimeError):
                found = None
            if found is not None:
                self.left, self.done = self.left - 1, self.done + 1
                return trial, found
            self.D /= 2
        return None

    def note(self) -> str:
        if not self.done:
            return ""
        return (f"; then {self.done} relaxation steps (C += D C_100 (1 - <h^2>/h0^2), "
                f"D = {self.D:g}) did not get below {self.last_goal:.3g}")


def _worst_points(model, ratio, active, k=3):
    """'x = .. mm (1 - <h^2>/h0^2), ..' for the k worst active points."""
    idx = np.flatnonzero(active)
    worst = idx[np.argsort(-np.abs(1 - ratio[idx]))[:k]]
    return ", ".join(f"x = {1e3 * model.x[n]:.3g} mm ({1 - ratio[n]:+.2e})" for n in worst)


def _try_newton(model, spectrum, quad_tol, poles, ms, h0, active, offset, v, dz):
    """(model, (poles, MeanSquare)) after the Newton step dz in z = log v (on the active
    points) with backtracking (t = 1, 1/2, .. 1/32) that is stable and lowers ||F||_2
    (sufficient decrease), or None (the caller then takes a fixed-point step)."""
    norm = np.linalg.norm(np.log(ms.value[active] / h0[active] ** 2))
    t = 1.0
    for _ in range(NEWTON_BACKTRACK):
        z = np.log(np.maximum(v, 1e-300))
        z[active] += t * dz
        try:
            C = _activity_at(model, np.exp(z) - offset)
            trial = model.with_activity(np.where(active, C, 0.0))
            found = _evaluate(trial, spectrum, quad_tol, poles)
        except (ValueError, RuntimeError):
            found = None
        if found is not None and np.linalg.norm(np.log(
                found[1].value[active] / h0[active] ** 2)) < (1 - 1e-4 * t) * norm:
            return trial, found
        t /= 2
    return None
