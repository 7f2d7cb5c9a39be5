"""Online adaptation of C(x): the update rule in the kernel, its options, the run layer.

Exact checks first (closed form with h = 0, a per-step NumPy reference, the EMA
recomputed from recorded traces), then one statistical check of the feedback: the
adapted run holds <h^2> at the target and C near the spectral fixed point.
"""
import math
from functools import lru_cache

import numpy as np
import pytest

from timesim.timedomain.adaptation import cancelling_scale, design_adaptation
from timesim.config.loader import load_config
from timesim.solvers.freqdomain import mean_square_height
from timesim.model import design
from timesim.model.noise import noise_spectrum
from timesim.config.specs import AdaptationSpec, NoiseSpec
from timesim.timedomain.run import run
from timesim.timedomain.stepper import (design_stepper, init_state, member_generators, run_segment,
                             white_noise)

KERNEL = '[kernel]\ntype = "zero_derivative"\nalpha1 = 1.0\nalpha2 = 2.0\n'


@lru_cache(maxsize=None)
def model(N=20, inactive=False):
    band = "inactive = [0.45, 0.55]\n" if inactive else ""
    return design(load_config(text=f'[model]\nN = {N}\n{KERNEL}[activity]\ntype = "none"\n'
                                   f'{band}'))


def silent_run(m, spec, n_steps, dt=1e-5, h0=1e-8, M=1):
    """No input, X = 0: h stays exactly 0, so only the rule itself acts."""
    ad = design_adaptation(m, spec, h0=np.full(m.x.size, h0))
    co = design_stepper(m, dt)
    st = init_state(co, n_members=M)._replace(msq=ad.initial_msq(M))
    st, _ = run_segment(co, st, n_steps=n_steps, adapt=ad.coeffs(dt))
    assert not st.X.any()
    return ad, st


@pytest.mark.parametrize("scaled, K", [(True, 1), (False, 1), (True, 5)])
def test_rule_with_zero_height_matches_its_closed_form(scaled, K):
    """h = 0: m_k = m_0 (1 - a)^k = h0^2 exp(-k dt/tau_avg) exactly, and with C updated
    after every K-th step C = sum over the updates j K of rate K dt (1 - m_{jK}/h0^2).
    The sum is checked to rounding (1e-12); the continuous solution
    C(t) = rate (t - tau_avg (1 - exp(-t/tau_avg))) within K dt/tau_avg relative: the
    right Riemann sum of the increasing 1 - m/h0^2 over steps of K dt exceeds the
    integral by at most K dt (1 - exp(-t/tau_avg)), 2.3 K dt/tau_avg of it here."""
    dt, n, tau_avg, tau_a = 1e-5, 3000, 0.01, 5.0
    m = model()
    spec = AdaptationSpec(enabled=True, tau_a=tau_a, tau_avg=tau_avg, scaled=scaled,
                          clamp=None, update_every=K)   # the rule alone (unscaled: C passes C_100 at the apex)
    ad, st = silent_run(m, spec, n, dt)
    assert ad.update_steps(dt) == K
    k = np.arange(1, n + 1)
    decay = np.exp(-k * dt / tau_avg)
    assert np.allclose(st.msq[:, 0], 1e-16 * decay[-1], rtol=1e-10)
    rate = (cancelling_scale(m) if scaled else np.ones(m.x.size)) / tau_a
    C_sum = rate * K * dt * (1 - decay[K - 1::K]).sum()
    assert np.allclose(st.C[:, 0], C_sum, rtol=1e-12)
    t = n * dt
    C_cont = rate * (t - tau_avg * (1 - math.exp(-t / tau_avg)))
    assert np.abs(st.C[:, 0] / C_cont - 1).max() < K * dt / tau_avg


def test_update_interval_auto_and_validation():
    """"auto": K = floor(0.01 min(tau_avg, U_MIN_ONLINE tau_a) / dt), at least 1 (10 at
    the defaults and dt = 10 us); any other value is refused by name."""
    m = model()
    h0 = np.full(m.x.size, 1e-8)
    assert design_adaptation(m, AdaptationSpec(enabled=True), h0=h0).update_steps(1e-5) == 10
    fast = design_adaptation(m, AdaptationSpec(enabled=True, tau_a=1e-3), h0=h0)
    assert fast.update_steps(1e-5) == 1
    assert design_adaptation(m, AdaptationSpec(enabled=True, tau_a=100.0, tau_avg=0.05),
                             h0=h0).update_steps(1e-5) == 50
    for bad in (0, -3, 2.5, "every", True):
        with pytest.raises(ValueError, match="update_every"):
            AdaptationSpec(enabled=True, update_every=bad)
    with pytest.raises(ValueError, match="update_every"):
        load_config(text="[adaptation]\nenabled = true\nupdate_every = 0\n")
    assert load_config(text="[adaptation]\nupdate_every = 1\n").adaptation.update_every == 1


def test_clamp_freeze_inactive_and_m_init():
    """clamp bounds C/C_100, clamp_abs bounds C, the inactive band stays at 0, m_init =
    "zero" pushes C from the first step; freeze (rate 0) holds C while m keeps decaying.
    (C_100 < 0 for this zero-derivative kernel: the scaled rule moves C negative.)"""
    m = model(inactive=True)
    C100 = cancelling_scale(m)
    spec = AdaptationSpec(enabled=True, tau_a=1e-3, tau_avg=1.0, clamp=(0.0, 0.5),
                          m_init="zero")
    ad, st = silent_run(m, spec, 400)
    L = m.params.L
    band = (m.x > 0.45 * L) & (m.x < 0.55 * L)
    assert band.any() and np.all(st.C[band] == 0) and np.all(ad.rate[band] == 0)
    assert np.allclose(st.C[~band, 0], 0.5 * C100[~band], rtol=1e-15)   # reached the clamp
    spec2 = AdaptationSpec(enabled=True, tau_a=1e-3, tau_avg=1.0, clamp_abs=(-1.0, 0.01),
                           clamp=None, m_init="zero")
    _, st2 = silent_run(m, spec2, 400)       # m = 0: C_k = k dt C_100 / tau_a, clipped
    expect = np.clip(400 * 1e-5 * C100[~band] / 1e-3, -1.0, 0.01)
    assert np.allclose(st2.C[~band, 0], expect, rtol=1e-12) and st2.C.min() == -1.0
    # frozen coefficients: C held, m tracked
    co = design_stepper(m, 1e-5)
    st3, _ = run_segment(co, st, n_steps=50, adapt=ad.coeffs(1e-5, frozen=True))
    assert np.array_equal(st3.C, st.C) and np.all(st3.msq == 0)
    with pytest.raises(ValueError, match="empty range of C"):
        design_adaptation(m, AdaptationSpec(enabled=True, clamp=(0.0, 0.5),
                                            clamp_abs=(1.0, 2.0)),   # C/C_100 in [0, .5]: C <= 0
                          h0=np.ones(m.x.size))


def test_default_clamp_keeps_net_friction_positive():
    """Default [adaptation]: C/C_100 is held in [1 - U_MAX, 1 - U_MIN_ONLINE], so a rule
    pushed hard (m = 0 far below h0^2) stops at u = 1 - C/C_100 = 1e-3 instead of
    crossing to negative net friction; [-inf, inf] removes the clamp (it then crosses).
    Both ends checked: a huge h pushes the other way, to u = 4."""
    from timesim.config.specs import U_MAX, U_MIN_ONLINE

    m = model()
    C100 = cancelling_scale(m)
    spec = load_config(text="[adaptation]\nenabled = true\ntau_a = 1e-3\nm_init = \"zero\"").adaptation
    assert spec.clamp == (1 - U_MAX, 1 - U_MIN_ONLINE) == (-3.0, 0.999)
    _, st = silent_run(m, spec, 400)           # unclamped: C/C_100 would reach 4
    assert np.allclose(st.C[:, 0] / C100, 1 - U_MIN_ONLINE, rtol=1e-15)
    free = load_config(text="[adaptation]\nenabled = true\ntau_a = 1e-3\nm_init = \"zero\"\n"
                            "clamp = [-inf, inf]").adaptation
    _, st = silent_run(m, free, 400)
    assert np.allclose(st.C[:, 0] / C100, 4.0, rtol=1e-12)
    ad = design_adaptation(m, spec, h0=np.full(m.x.size, 1e-8))
    co = design_stepper(m, 1e-5)
    st = init_state(co)._replace(msq=np.full((m.x.size, 1), 1.0))   # m >> h0^2
    st, _ = run_segment(co, st, n_steps=400, adapt=ad.coeffs(1e-5))
    assert np.allclose(st.C[:, 0] / C100, 1 - U_MAX, rtol=1e-15)


def test_initial_C_outside_the_clamp_is_refused_and_info_reports_the_clamp(tmp_path):
    """A run never clips its starting C silently: C_100 (u = 0) is outside the default
    clamp and is refused by name; a run whose C reaches the clamp says so in info."""
    base = f'[model]\nN = 12\n{KERNEL}[simulation]\nduration = 0.004\n'
    with pytest.raises(ValueError, match=r"\[adaptation\] clamp .* initial C is outside"):
        run(load_config(text=base + '[activity]\ntype = "cancel"\nf = 1.0\n'
                        '[adaptation]\nenabled = true\nprofile = [' + ", ".join(["1e-9"] * 11)
                        + ']\n'), None, progress=False)
    from timesim.timedomain.run import info
    text = (base + '[adaptation]\nenabled = true\nm_init = "zero"\ntau_a = 1e-3\nprofile = ['
            + ", ".join(["1e-6"] * 11) + ']\n[output]\nrecord_every = 1e-3\n')
    res = run(load_config(text=text), tmp_path / "r.h5", progress=False)
    d = info(tmp_path / "r.h5")
    assert res.n_at_clamp == 11
    assert d["n_at_clamp"] == 11 and d["x_at_clamp_m"].size == 11
    assert np.allclose(d["C_over_C100"], 0.999, rtol=1e-12)


def test_kernel_update_equals_a_per_step_numpy_reference():
    """With noise, M = 2 members: the in-kernel update (one call, 300 steps) equals
    stepping one step at a time with the plain stepper and applying the rule in NumPy
    after each step. Same IEEE operations in the same order: bit-identical."""
    m = model()
    dt, n, M = 1e-5, 300, 2
    spec = AdaptationSpec(enabled=True, tau_a=0.01, tau_avg=1e-3, clamp=(-0.2, 0.3))
    h0 = np.full(m.x.size, 2e-9)
    ad = design_adaptation(m, spec, h0=h0)
    c = ad.coeffs(dt)
    co = design_stepper(m, dt)
    W = white_noise(member_generators(9, M), n, 1e-3, dt)
    st0 = init_state(co, n_members=M)._replace(msq=ad.initial_msq(M))
    fast, _ = run_segment(co, st0, noise=W, adapt=c)
    st = st0._replace(msq=None)
    msq, C = st0.msq.copy(), st0.C.copy()
    for k in range(n):
        st, _ = run_segment(co, st._replace(C=C), noise=W[k:k + 1])
        h = st.X[1:, co.kernel.ih, :]
        msq = msq + c.a * (h * h - msq)
        C = np.minimum(np.maximum(C + c.rate[:, None] * (1.0 - msq * c.inv_h0sq[:, None]),
                                  c.lo[:, None]), c.hi[:, None])
    assert np.array_equal(fast.X, st.X) and np.array_equal(fast.msq, msq)
    assert np.array_equal(fast.C, C) and np.abs(C).max() > 0


def test_run_records_C_and_m_and_freezes():
    """Run layer: C(x, t) and m(x, t) recorded every record_every from t = 0; m equals the
    EMA of h^2 recomputed from the traces of every step (1e-12: same recursion, NumPy
    vs kernel order); after freeze_after, C is constant while m moves."""
    text = (f'[model]\nN = 12\n{KERNEL}[adaptation]\nenabled = true\nprofile = '
            f'[{", ".join(["1e-9"] * 11)}]\ntau_a = 0.05\ntau_avg = 0.002\n'
            'freeze_after = 0.01\n[simulation]\nduration = 0.02\nensemble = 2\n'
            '[output]\nrecord_every = 1e-5\ntraces = "all"\n')
    cfg = load_config(text=text)
    res = run(cfg, None, progress=False)
    s = res.series
    assert s["adapt_t"][0] == 0 and s["C"].shape == (2001, 11, 2)
    assert np.allclose(np.diff(s["adapt_t"]), 1e-5)
    a = -math.expm1(-1e-5 / 0.002)
    m = np.full((11, 2), 1e-18)
    for h in s["trace_h"]:
        m = m + a * (h * h - m)
    assert np.allclose(s["msq"][-1], m, rtol=1e-12)
    frozen = s["adapt_t"] >= 0.01 - 1e-12
    assert np.all(s["C"][frozen] == s["C"][frozen][0])
    assert not np.all(s["C"][~frozen] == s["C"][0]) and not np.all(s["msq"][frozen] ==
                                                                   s["msq"][frozen][0])


def test_adapted_run_holds_the_target_and_reaches_the_fixed_point():
    """Feedback check. Target h0 = the RMS height of the same model with C = C_90
    (derivative kernel, C_100 = 1), so the spectral fixed point is C* = 0.9 exactly
    (self_tune's fixed point for this h0). From C = 0, tau_a = 2 s, tau_avg = 0.2 s
    (>> the 0.1 s correlation time of h^2 at f = 0.9), 20 s, statistics over the last
    10 s: <h^2>/h0^2 at every point within 4 batch-means standard errors (measured max
    1.9 SE, SE ~ 6%); mean C within 10% of C* (measured -2.2%). Without adaptation
    <h^2>/h0^2 would be 0.1 .. 0.4 (tens of SE off). dt = 2e-5: the mean square the rule
    sees is exact at any dt (stepper.py); N = 40: the coarsest grid at which h^2 still
    depends clearly on the local C (at N = 20, C_90 raises the basal RMS by only 2%)."""
    N, dt = 40, 2e-5
    kern = '[kernel]\ntype = "derivative"\n'
    ref = design(load_config(text=f'[model]\nN = {N}\n{kern}[activity]\ntype = "cancel"\n'
                                  'f = 0.9\n'))
    assert np.allclose(ref.C, 0.9)
    h0 = np.sqrt(mean_square_height(ref, noise_spectrum(NoiseSpec()), tol=1e-6).value)
    prof = "[" + ", ".join(repr(float(v)) for v in h0) + "]"
    cfg = load_config(text=f'[model]\nN = {N}\n{kern}[adaptation]\nenabled = true\n'
                           f'profile = {prof}\ntau_a = 2.0\ntau_avg = 0.2\n'
                           f'[simulation]\ndt = {dt}\nduration = 20.0\nburn_in = 10.0\n'
                           'ensemble = 2\nseed = 1\n[output]\nrecord_every = 0.2\n'
                           'batch = 0.5\n')
    res = run(cfg, None, progress=False)
    z = (res.mean_square / h0 ** 2 - 1) / (res.mean_square_stderr / h0 ** 2)
    assert np.abs(z).max() < 4, z
    late = res.series["adapt_t"] > 10.0
    assert abs(res.series["C"][late].mean() / 0.9 - 1) < 0.1


def test_bad_adaptation_config_is_named():
    for text, msg in [
        ("[adaptation]\ntau_a = 0", r"AdaptationSpec\.tau_a = 0: must be > 0"),
        ("[adaptation]\nclamp = [1, 0]", r"AdaptationSpec\.clamp = \[1, 0\]: must be increasing"),
        ("[adaptation]\nclamp = [0.5]", r"AdaptationSpec\.clamp = \[0\.5\]: must be \[low, high\]"),
        ("[adaptation]\nclamp = [nan, 1]", r"AdaptationSpec\.clamp = \[nan, 1\]: must be \[low, high\] of real"),
        ("[adaptation]\nfreeze_after = -1", r"AdaptationSpec\.freeze_after = -1"),
        ('[adaptation]\nm_init = "half"', r"AdaptationSpec\.m_init = 'half'"),
        ("[adaptation]\nenabled = 1", r"AdaptationSpec\.enabled = 1: must be true or false"),
        ("[adaptation]\nprofile = [1e-9, -1e-9]", r"AdaptationSpec\.profile\[1\]"),
    ]:
        with pytest.raises(ValueError, match=msg):
            load_config(text=text)
    m = model()
    with pytest.raises(ValueError, match=r"AdaptationSpec\.profile: has 2 values"):
        design_adaptation(m, AdaptationSpec(enabled=True, profile=(1e-9, 1e-9)))


@pytest.mark.parametrize("scaled", [True, False])
def test_averaging_number_of_the_derivative_kernel_is_analytic(scaled):
    """Derivative kernel: C_100 = 1 and C_100f leaves net friction u = 1 - f exactly, so
    T_r / tau_h = xi u^2 tau_a (scaled or not, since C_100 = 1); the inactive band is NaN."""
    from timesim.timedomain.adaptation import averaging_number

    f, tau_a = 0.97, 40.0
    text = (f'[model]\nN = 30\n[kernel]\ntype = "derivative"\n[activity]\ntype = "cancel"\n'
            f'f = {f}\ninactive = [0.45, 0.55]\n[adaptation]\nenabled = true\n'
            f'tau_a = {tau_a}\nscaled = {str(scaled).lower()}\n')
    cfg = load_config(text=text)
    m = design(cfg)
    ad = design_adaptation(m, cfg.adaptation, h0=np.ones(m.x.size))
    got = averaging_number(m, ad)
    xi = m.params.xi
    assert np.all(np.isnan(got[~ad.active])) and (~ad.active).sum() >= 2
    assert np.allclose(got[ad.active], xi * (1 - f) ** 2 * tau_a, rtol=1e-9)


def test_info_reports_the_averaging_number_of_a_run(tmp_path, monkeypatch):
    """timesim info of an adaptive run: the averaging number at the mean recorded C after
    the burn-in. tau_a = 1e6 s keeps C at C_100f (derivative kernel, u = 1 - f) to
    ~1e-8 relative over the run, so it is xi u^2 tau_a; NaN in the inactive band."""
    import argparse

    from timesim.cli.main import cmd_info
    from timesim.timedomain.run import info

    f, tau_a = 0.97, 1e6
    text = (f'[model]\nN = 30\n[kernel]\ntype = "derivative"\n[activity]\ntype = "cancel"\n'
            f'f = {f}\ninactive = [0.45, 0.55]\n[adaptation]\nenabled = true\n'
            f'tau_a = {tau_a}\n[simulation]\nduration = 0.02\nburn_in = 0.01\n'
            '[output]\nrecord_every = 0.002\n')
    run(load_config(text=text), tmp_path / "r.h5", progress=False)
    d = info(tmp_path / "r.h5")
    A, xi = d["averaging_number"], load_config(text=text).model.xi
    band = np.isnan(A)
    assert d["averaging_C_records"] == 6 and 2 <= band.sum() <= 6
    assert np.allclose(A[~band], xi * (1 - f) ** 2 * tau_a, rtol=1e-6)
    human = cmd_info(argparse.Namespace(file=str(tmp_path / "r.h5"), json=False))[1]
    assert f"median {xi * (1 - f) ** 2 * tau_a:.3g}" in human and \
        f"< 1 at 0 of {(~band).sum()} points" in human
    # a mean C that cannot be designed (e.g. no resonance left) is reported, info goes on
    from timesim.model.box import BoxModel

    def refuse(self, C):
        raise ValueError("no resonance (Re Z = 0) found")
    monkeypatch.setattr(BoxModel, "with_activity", refuse)
    d = info(tmp_path / "r.h5")
    assert "averaging_number" not in d and "no resonance" in d["averaging_number_error"]
    assert d["status"] == "completed"


def test_averaging_number_scales_with_the_rule_rate():
    """Zero-derivative kernel (C_100 != 1): the unscaled rule moves u by 1/(C_100 tau_a)
    per unit error instead of 1/tau_a, so its number is |C_100| times the scaled one."""
    from timesim.timedomain.adaptation import averaging_number

    m = model(N=30).with_activity(0.5 * cancelling_scale(model(N=30)))
    h0 = np.ones(m.x.size)
    a = design_adaptation(m, AdaptationSpec(enabled=True, tau_a=7.0), h0=h0)
    b = design_adaptation(m, AdaptationSpec(enabled=True, tau_a=7.0, scaled=False), h0=h0)
    ratio = averaging_number(m, b) / averaging_number(m, a)
    assert np.allclose(ratio, np.abs(cancelling_scale(m)), rtol=1e-12)
