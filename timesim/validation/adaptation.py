"""Check 4 of :mod:`timesim.validation.suite`: the online adaptation's steady state vs the
spectral self-tuning fixed point (method and tolerances: :mod:`timesim.validation.suite`)."""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from timesim.validation.common import N_SIGMA, Check, Chain, check_rng, skipped_check, where_text, worst_point_check

def check_adaptation(model, cfg, spectrum, seed, quick, budget, progress):
    """Check 4: [Check] of the online rule held at the spectral fixed point C_50 (white
    noise ``spectrum``), or a skipped check when the model at C_50 is unstable."""
    try:
        from timesim.timedomain.adaptation import design_adaptation
        from timesim.config.specs import AdaptationSpec
    except ImportError as e:  # pragma: no cover - module missing
        return [skipped_check("adaptation steady state", f"timesim.timedomain.adaptation unavailable ({e})")]
    from timesim.model.activity import cancelling_activity
    from timesim.solvers.freqdomain import mean_square_height
    from timesim.timedomain.stepper import design_stepper, init_state, member_generators, run_segment, white_noise
    from timesim.solvers.tuning import self_tune

    C50, _ = cancelling_activity(model.K, model.xi, model.terms, model.x, 0.5)
    mref = model.with_activity(C50)
    co = design_stepper(mref, cfg.simulation.dt)
    chain = Chain(mref, co, sigma=spectrum.sigma)
    if chain.max_multiplier() >= 1:
        return [skipped_check("adaptation steady state", "the model at C_50 is unstable")]
    tol_q = 1e-4 if quick else 1e-5
    ms = mean_square_height(mref, spectrum, tol=tol_q)
    h0 = np.sqrt(ms.value)
    # certify: C_50 is the fixed point of the spectral self-tuning for the profile h0
    tspec = replace(cfg.tuning, profile=tuple(h0), tol=max(2 * ms.rel_error.max(), 1e-12))
    tuned = self_tune(mref, tspec, spectrum, quad_tol=tol_q)
    tau = chain.tau_int()
    dt = co.dt
    k_avg, k_a = (10, 5) if quick else (20, 10)
    tau_avg = k_avg * float(tau.max())
    tau_a = k_a * tau_avg
    # clamp C / C_100 to [1 - U_MAX, 0.9], i.e. the net friction u = 1 - C/C_100 to
    # [0.1, U_MAX] (config.specs.U_MAX): on coarse grids <h^2> at the apex-most points hardly
    # depends on their own C, so C random-walks there and would reach u < 0 (unstable)
    from timesim.solvers.tuning import U_MAX
    spec = AdaptationSpec(enabled=True, profile=tuple(h0), tau_a=tau_a, tau_avg=tau_avg,
                          scaled=cfg.adaptation.scaled, clamp=(1.0 - U_MAX, 0.9))
    ad = design_adaptation(mref, spec, h0=h0)
    M = budget["members"]
    N = model.N
    n_burn = int(round(tau_a / dt))
    n_snap = 8
    n_stat = max(int(budget["adapt"] / (N * M)) - n_burn, 2 * n_burn)
    chunk = max(1, n_stat // n_snap)
    n_stat = chunk * n_snap
    gens = member_generators(seed + 7, M)
    X0, _ = chain.draw(check_rng(seed + 7, 10_000), M)
    st = init_state(co, n_members=M, X0=X0, C=mref.C)
    st = st._replace(msq=ad.initial_msq(M))
    kc = ad.coeffs(dt)
    sigma = spectrum.sigma
    t_run = time.perf_counter()
    done = 0
    while done < n_burn:
        n = min(2 ** 16, n_burn - done)
        st, out = run_segment(co, st, noise=white_noise(gens, n, sigma, dt), adapt=kc)
        done += n
    st = st._replace(h2_sum=np.zeros_like(st.h2_sum), n_sum=0)
    Csum = np.zeros_like(st.C)
    snaps = []
    for s in range(n_snap):
        left = chunk
        while left:
            n = min(2 ** 14, left)
            st, out = run_segment(co, st, noise=white_noise(gens, n, sigma, dt), adapt=kc)
            Csum += st.C * n
            left -= n
        snaps.append(st.C.copy())
        if not out.finite:
            return [Check("adaptation steady state", math.nan, 1.0, math.nan, False,
                          "the online run blew up")]
    wall = time.perf_counter() - t_run
    progress(f"adaptation: {M} members x {(n_burn + n_stat) * dt:.3g} s stepped in {wall:.1f} s")
    Cm = Csum / n_stat                                      # (N-1, M) time mean per member
    Cbar = Cm.mean(axis=1)

    def F(C):
        return mean_square_height(mref.with_activity(C), spectrum, tol=tol_q)

    try:
        Fbar = F(Cbar)
        Fm = np.array([F(Cm[:, m]).value for m in range(M)])
        Fs = np.array([[F(S[:, m]).value for m in range(M)] for S in snaps[1::2]])
    except ValueError as e:      # an unstable C profile: the adiabatic picture fails
        return [Check("adaptation steady state: spectral <h^2>(C_mean) / h0^2", math.nan,
                      1.0, math.nan, False, f"a mean or snapshot C(x) of the online run is "
                      f"unstable for the spectral solver ({e})")]
    S_all = np.stack(snaps)
    at_clamp = np.any(np.isclose(S_all, ad.lo[None, :, None], rtol=1e-12, atol=0)
                      | np.isclose(S_all, ad.hi[None, :, None], rtol=1e-12, atol=0), axis=(0, 2))
    h02 = h0 ** 2
    se = Fm.std(axis=0, ddof=1) / math.sqrt(M) / h02
    jensen = np.abs(Fs.mean(axis=(0, 1)) - Fm.mean(axis=0)) / h02
    q = (Fbar.rel_error * Fbar.value + ms.rel_error * ms.value) / h02
    tol = N_SIGMA * se + jensen + q
    act = ad.active
    with np.errstate(divide="ignore", invalid="ignore"):
        dC = np.where(act, Cbar / mref.C - 1, 0.0)
    td = st.mean_square().mean(axis=1) / h02 - 1
    note = (f"online rule (scaled = {spec.scaled}) started at C_ref = C_50 with m = h0^2 "
            f"and a stationary draw, target profile h0 = sqrt(<h^2>_spectral(C_50)), for "
            f"which C_50 is the spectral fixed point (self_tune: {tuned.status}, "
            f"{tuned.iterations} iterations); tau_avg = {tau_avg:.3g} s ({k_avg} tau_int), "
            f"tau_a = {tau_a:.3g} s; burn-in {n_burn * dt:.3g} s, statistics "
            f"{n_stat * dt:.3g} s x {M} members; tolerance: 4 stderr over members + Jensen "
            f"gap (spectral <h^2> at snapshots of C(t) vs at the member means) + quadrature; "
            f"C_mean/C_ref - 1 in {dC[act].min():.3g}..{dC[act].max():.3g} (not a check: "
            f"<h^2> depends weakly on C on coarse grids, so C wanders); C clamped to "
            f"u = 1 - C/C_100 in [0.1, {U_MAX:g}], at the clamp in a snapshot at "
            f"{int(at_clamp.sum())} point(s){where_text(model.x, at_clamp)}; time-domain "
            f"<h^2>/h0^2 - 1 in {td[act].min():.3g}..{td[act].max():.3g}")
    c1 = worst_point_check("adaptation steady state: spectral <h^2>(C_mean) / h0^2",
                Fbar.value[act] / h02[act], np.ones(act.sum()), tol[act], "1", note,
                model.x[act], C_mean=Cbar[act], C_ref=mref.C[act])
    return [c1]
