"""Spectral self-tuning: find C(x) with <h(x)^2> = h0(x)^2 at every active point.

The fixed point is that of  C <- C + step S (1 - <h^2>/h0^2)  (MODEL.md), with
<h^2> from the frequency-domain solver (infinite time-scale separation). A
uniform S is useless (|C_100| spans four decades and changes sign with the
kernel), so the update is a damped Newton step on the local net friction
u(x) = Xi_net(x, w_res), using the near-local law <h^2> ~ 1/u of a sharp
resonance:

    u <- u (<h^2> / h0^2)^step,    C <- C_100f with f = 1 - u  (self-consistent w_res).

(For that law this is the rule above with S = u C_100 h0^2/<h^2>.) A stability
guard rejects any update that would make an oscillating mode grow (fast eigen
path) or a net friction non-positive, and halves the step until it is safe.
Points in the inactive band keep C = 0 and are left out of the residual.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .activity import cancelling_activity
from .freqdomain import local_half_width, mean_square_height
from .model import Model
from .noise import NoiseSpectrum, noise_spectrum


@dataclass(frozen=True)
class TuningResult:
    model: Model                 # the model with the final C
    h0: np.ndarray               # m, target RMS height per BM point
    mean_square: np.ndarray      # m^2, final <h^2>
    residual: float              # max |1 - <h^2>/h0^2| over active points
    residual_history: np.ndarray
    iterations: int
    converged: bool
    status: str                  # "converged" | "max_iter" | "stalled: ..."


def _net_friction_at_resonance(model: Model) -> np.ndarray:
    return 2.0 * local_half_width(model) / model.xi


def passive_mean_square(model: Model, spectrum: NoiseSpectrum, tol: float) -> np.ndarray:
    """<h^2> (m^2) of the same mechanics with C = 0."""
    return mean_square_height(model.with_activity(np.zeros_like(model.C)), spectrum,
                              tol=tol).value


def self_tune(model: Model, *, spectrum: NoiseSpectrum | None = None, quad_tol: float = 1e-4,
              progress=None) -> TuningResult:
    """Iterate to the self-tuned C(x) for ``model.config.tuning`` (from the current C)."""
    from .eigen import stability_fast

    spec = model.config.tuning
    spectrum = spectrum or noise_spectrum(model.config.noise)
    if spec.profile is not None:
        h0 = np.array(spec.profile, float)
        if h0.shape != model.x.shape:
            raise ValueError(f"TuningSpec.profile: has {h0.size} values; need N - 1 = "
                             f"{model.x.size}")
    else:
        h0 = spec.target * np.sqrt(passive_mean_square(model, spectrum, quad_tol))
    band = model.config.activity.inactive
    L = model.config.model.L
    active = np.ones(model.x.size, bool) if band is None else \
        ~((model.x > band[0] * L) & (model.x < band[1] * L))
    history = []
    status = "max_iter"
    ms = mean_square_height(model, spectrum, tol=quad_tol).value
    for it in range(1, spec.max_iter + 1):
        ratio = ms / h0 ** 2
        residual = float(np.max(np.abs(1 - ratio[active])))
        history.append(residual)
        if progress:
            progress(it - 1, residual)
        if residual <= spec.tol:
            status = "converged"
            it -= 1
            break
        u = _net_friction_at_resonance(model)
        step = spec.step
        while True:
            u_new = np.where(active, u * ratio ** step, 1.0)
            if np.all(u_new > 0):
                C, _ = cancelling_activity(model.K, model.xi, model.terms, model.x, 1 - u_new)
                trial = model.with_activity(np.where(active, C, 0.0))
                if stability_fast(trial).stable:
                    try:
                        ms_new = mean_square_height(trial, spectrum, tol=quad_tol).value
                        break
                    except (ValueError, RuntimeError):
                        pass
            step /= 2
            if step < 1e-3 * spec.step:
                status = (f"stalled: every update toward the target at iteration {it} makes "
                          "the model unstable (extended or localized modes grow)")
                break
        if status.startswith("stalled"):
            break
        model, ms = trial, ms_new
    else:
        ratio = ms / h0 ** 2
        history.append(float(np.max(np.abs(1 - ratio[active]))))
        it = spec.max_iter
    residual = history[-1]
    return TuningResult(model, h0, ms, residual, np.array(history), it,
                        status == "converged", status)
