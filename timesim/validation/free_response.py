"""Check 2 of :mod:`timesim.validation.suite`: free response from eigenvectors vs the
discrete rates (method and tolerances: :mod:`timesim.validation.suite`, docs/validation.md)."""
from __future__ import annotations

import numpy as np

from timesim.constants import TWO_PI
from timesim.validation.common import N_SIGMA, U_ROUND, Check, skipped_check

MAX_DECAY = 10.0  # e-folds of the fitted mode, at most, in a free-response fit


def check_free_response(model, co, chain, budget, progress):
    """Check 2: frequency and decay-rate checks for up to three localized and three
    extended modes, each started on Re(v) of its eigenvector."""
    from timesim.solvers.statespace import jacobian
    from timesim.timedomain.stepper import discrete_rate, init_state, run_segment

    dt = co.dt
    J, _, _ = jacobian(model)
    T = chain.T
    Js = J * (T[None, :] / T[:, None])
    lam, V = np.linalg.eig(Js)
    Vi = np.linalg.inv(V)
    s_cond = 1.0 / (np.linalg.norm(V, axis=0) * np.linalg.norm(Vi, axis=1))
    n = lam.size
    hrow = chain.h
    eps_J = n * U_ROUND * np.linalg.norm(Js)
    eps_A = n * U_ROUND * np.linalg.norm(chain.A)
    osc = np.flatnonzero(lam.imag > 0)
    osc = osc[np.argsort(lam[osc].imag)]
    wl = model.w_res_last
    ext = osc[lam[osc].imag <= wl]
    loc = osc[lam[osc].imag > wl]
    pick = []
    L = model.params.L
    for frac in (0.2, 0.5, 0.8):
        if loc.size:
            w = np.interp(frac * L, model.x, model.w_res)
            j = loc[np.argmin(np.abs(lam[loc].imag - w))]
            if all(j != q[1] for q in pick):
                pick.append(("localized", j))
    if ext.size:
        slow = ext[np.argsort(-lam[ext].real)]
        for j in list(slow[:2]) + [ext[-1]]:
            if all(j != p[1] for p in pick):
                pick.append(("extended", j))
    checks = []
    N = model.N
    for kind, j in pick:
        lj = lam[j]
        ld = complex(discrete_rate(lj, dt))
        period = TWO_PI / max(ld.imag, 1e-300)
        n_steps = int(np.clip(40 * period / dt, 2000, max(2000, budget["mode"] / N)))
        # a strongly damped mode (Q ~ 1, Neely-Kim) must not sink toward the rounding
        # floor within the fit: at most MAX_DECAY e-folds, so that other modes, excited
        # at ~1e-16 by rounding, stay below ~1e-16 e^10 = 2e-12 of it
        n_steps = max(100, min(n_steps, int(MAX_DECAY / (-ld.real * dt))))
        rec = max(1, n_steps // 400)
        n_steps = rec * (n_steps // rec)
        v = V[:, j] / V[hrow, j][np.argmax(np.abs(V[hrow, j]))]
        st = init_state(co, X0=T * v.real)
        st, out = run_segment(co, st, n_steps=n_steps, record_every=rec)
        h = out.trace[:, :, 0]                                   # (n_rec, N-1)
        t = out.trace_step * dt
        vh = T[hrow] * v[hrow]
        Phi = np.column_stack([vh.real, -vh.imag])
        coef, *_ = np.linalg.lstsq(Phi, h.T, rcond=None)
        a = coef[0] + 1j * coef[1]
        z = a * np.exp(-ld * t)                                  # 1 if the rate is ld
        y = np.log(z)
        tt = np.concatenate([[0.0], t])
        yy = np.concatenate([[0.0], y])                          # a(0) = 1 exactly
        G = np.column_stack([np.ones_like(tt), tt])
        fit, *_ = np.linalg.lstsq(G, np.column_stack([yy.real, yy.imag]), rcond=None)
        resid = np.column_stack([yy.real, yy.imag]) - G @ fit
        sxx = np.sum((tt - tt.mean()) ** 2)
        se = np.sqrt(np.sum(resid ** 2, axis=0) / max(tt.size - 2, 1) / sxx)
        d_lam = fit[1, 0] + 1j * fit[1, 1]
        meas = ld + d_lam
        # eigenvalue error bounds (first order): LAPACK eig of J, and the step's rounding
        deriv = abs(1.0 / (1.0 - (0.5 * dt * lj) ** 2))
        mu = (1 + 0.5 * dt * lj) / (1 - 0.5 * dt * lj)
        e_ref = eps_J / s_cond[j] * deriv
        e_step = eps_A / s_cond[j] / (abs(mu) * dt)
        f_c, f_d = lj.imag / TWO_PI, ld.imag / TWO_PI
        base = (f"{kind}, {n_steps * dt:.3g} s from Re(v); continuous lambda = "
                f"{lj.real:.6g} + {lj.imag:.8g}i 1/s")
        tol_f = (N_SIGMA * se[1] + e_ref + e_step) / TWO_PI
        checks.append(Check(
            f"free response: {kind} mode {f_c:.5g} Hz, frequency",
            meas.imag / TWO_PI, f_d, tol_f, bool(abs(d_lam.imag) / TWO_PI <= tol_f),
            f"{base}; warp of the scheme: f_d/f - 1 = {f_d / f_c - 1:.3g} (measured vs "
            f"continuous {meas.imag / lj.imag - 1:.3g}); condition s = {s_cond[j]:.2g}", "Hz"))
        tol_g = N_SIGMA * se[0] + e_ref + e_step
        checks.append(Check(
            f"free response: {kind} mode {f_c:.5g} Hz, decay rate",
            -meas.real, -ld.real, tol_g, bool(abs(d_lam.real) <= tol_g),
            f"{base}; warp: gamma_d/gamma - 1 = {ld.real / lj.real - 1:.3g} (measured vs "
            f"continuous {meas.real / lj.real - 1:.3g})", "1/s"))
        progress(f"free response {kind} {f_c:.4g} Hz done")
    if not pick:
        checks.append(skipped_check("free response", "no oscillating modes found"))
    return checks
