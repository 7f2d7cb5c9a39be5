"""Check 3 of :mod:`timesim.validation.suite`: pure-tone steady state vs the transfer
function at the warped frequency (method and tolerances: :mod:`timesim.validation.suite`,
docs/validation.md)."""
from __future__ import annotations

import math

import numpy as np

from timesim.constants import P_REF, TWO_PI
from timesim.validation.common import U_ROUND, worst_point_check

def check_tone(model, co, chain, freq_hz, level_db, ramp_s, budget, progress):
    """Check 3: [amplitude profile, phase profile] of a ``freq_hz`` tone at ``level_db``
    dB SPL, ramped on over ``ramp_s`` s, from rest."""
    from timesim.solvers.freqdomain import transfer_function
    from timesim.timedomain.inputs import ramp
    from timesim.solvers.statespace import jacobian
    from timesim.timedomain.stepper import init_state, run_segment, warped_frequency

    dt = co.dt
    N = model.N
    amp = math.sqrt(2) * P_REF * 10 ** (level_db / 20)
    w = TWO_PI * freq_hz
    wa = float(warped_frequency(w, dt))
    H = transfer_function(model, wa).h[0]
    H_raw = transfer_function(model, w).h[0]
    ref = amp * H
    # full steady-state vector (scaled) and modal expansion of the onset error
    J, b, _ = jacobian(model)
    T = chain.T[:chain.n_cochlea]
    Js, bs = J * (T[None, :] / T[:, None]), b / T
    Hx = np.linalg.solve(1j * wa * np.eye(Js.shape[0]) - Js, bs) * amp
    mu, V, Vi = chain.eig
    k_r = int(math.ceil(ramp_s / dt))
    e = Vi @ (-Hx.real)                                     # e_0 = -X_ss(0)
    bt = Vi @ chain.B
    kk = np.arange(k_r + 1)
    r = ramp(kk * dt, ramp_s)
    dP = (r - 1.0) * np.cos(w * kk * dt)                    # input deviation samples / amp
    for k in range(k_r):
        e = mu * e + bt * (dt * amp * 0.5 * (dP[k] + dP[k + 1]))
    hrow = chain.h
    Vh = np.abs(V[hrow, :]) * T[hrow][:, None]              # (N-1, n)
    n_win = max(200, int(math.ceil(4 * TWO_PI / (w * dt))))
    cap = max(k_r + 2 * n_win, int(budget["tone"] / N))
    # rounding: first-order per-step bound, accumulated over the memory of the chain
    eps_A = chain.A.shape[0] * U_ROUND * np.linalg.norm(chain.A)

    def bounds(k_w):
        return Vh @ (np.abs(e) * np.abs(mu) ** (k_w - k_r))

    target = 1e-6 * np.abs(ref).max()
    k_w = k_r + n_win
    while bounds(k_w).max() > target and k_w < cap:
        k_w = min(cap, 2 * k_w)
    n_steps = k_w + n_win
    memory = min(n_steps, 1.0 / max(1.0 - np.abs(mu).max(), 1e-300))
    k = np.arange(n_steps + 1)
    P = amp * ramp(k * dt, ramp_s) * np.cos(w * k * dt)
    st = init_state(co)
    st, _ = run_segment(co, st, pressure=P[:k_w + 1])
    st, out = run_segment(co, st, pressure=P[k_w:], record_every=1)
    t = out.trace_step * dt
    h = out.trace[:, :, 0]
    Phi = np.column_stack([np.cos(w * t), np.sin(w * t)])
    pinv = np.linalg.pinv(Phi)
    coef = pinv @ h                                          # (2, N-1)
    meas = coef[0] - 1j * coef[1]
    rows = np.abs(pinv).sum(axis=1)
    trans = math.hypot(*rows) * bounds(k_w)
    rnd = np.full(ref.size, math.hypot(*rows) * eps_A * memory * np.abs(ref).max())
    tol = trans + rnd
    x = model.x
    dev_raw = np.abs(amp * H_raw - ref).max() / np.abs(ref).max()
    note = (f"from rest, ramp {ramp_s * 1e3:.3g} ms, window {n_win} steps ending at "
            f"{n_steps * dt:.4g} s; expected H at the warped frequency "
            f"{wa / TWO_PI:.6g} Hz (bilinear, exact for the scheme); transient bound "
            f"<= {trans.max() / np.abs(ref).max():.2g}, rounding <= "
            f"{rnd.max() / np.abs(ref).max():.2g} of the peak; H at the unwarped "
            f"frequency differs by {dev_raw:.3g} of the peak")
    peak = int(np.argmax(np.abs(ref)))
    c_amp = worst_point_check(f"tone {freq_hz:.6g} Hz: amplitude profile", np.abs(meas), np.abs(ref), tol,
                   "m", note, x, report_at=peak)
    good = tol < 0.5 * np.abs(ref)
    ph_tol = np.arcsin(np.minimum(1.0, tol[good] / np.abs(ref[good])))
    dph = np.angle(meas[good] / ref[good])
    c_ph = worst_point_check(f"tone {freq_hz:.6g} Hz: phase profile", np.angle(ref[good]) + dph,
                  np.angle(ref[good]), ph_tol, "rad",
                  f"{good.sum()} points where the amplitude exceeds twice its tolerance",
                  x[good], report_at=int(np.argmax(np.abs(ref[good]))))
    progress(f"tone {freq_hz:.5g} Hz done")
    return [c_amp, c_ph]
