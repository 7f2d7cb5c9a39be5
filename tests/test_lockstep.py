"""Lockstep kernel (timesim.timedomain.lockstep) against the per-member kernel, and the
update of C every K steps against every step.

The lockstep kernel does per member the operations of the per-member kernel in the same
order, so every comparison between them is bit for bit. One state size (zero-derivative
kernel, s = 4) and N = 30 keep the compilations few.
"""
from functools import lru_cache

import numpy as np
import pytest

from timesim.config.loader import load_config
from timesim.config.specs import AdaptationSpec
from timesim.model import design
from timesim.timedomain import stepper
from timesim.timedomain.adaptation import design_adaptation
from timesim.timedomain.lockstep import LANES
from timesim.timedomain.stepper import (design_stepper, init_state, member_generators,
                                        run_segment, white_noise)

from conftest import KERNELS

SIGMA = 1e-3  # Pa s^1/2


@lru_cache(maxsize=None)
def case():
    m = design(load_config(text=f'[model]\nN = 30\n[kernel]\n{KERNELS["zero_derivative"]}\n'
                                '[activity]\ntype = "cancel"\nf = 0.9\n'))
    return m, design_stepper(m, 5e-6)


def adaptation(m, K, **kw):
    spec = AdaptationSpec(enabled=True, tau_a=0.01, tau_avg=1e-3, update_every=K, **kw)
    return design_adaptation(m, spec, h0=np.full(m.x.size, 2e-9))


def segments(co, st, W, ad, splits, threads=1, points=None):
    """Run the noise W in calls ending at the steps ``splits`` (global indices)."""
    outs = []
    k = 0
    for stop in splits:
        st, out = run_segment(co, st, noise=W[k:stop], record_every=3, trace_points=points,
                              adapt=ad, threads=threads)
        outs.append(out.trace)
        k = stop
    return st, np.concatenate(outs)


@pytest.mark.parametrize("M", [6, 2 * LANES - 3])
@pytest.mark.parametrize("K", [None, 1, 3])
def test_lockstep_equals_per_member(monkeypatch, M, K):
    """Members with their own C and noise: lockstep (one thread and, when there are two
    blocks, two threads) and the per-member kernel give the same X, h^2 sums, traces,
    and with adaptation (C every K steps; calls split at steps that are not multiples
    of K) the same C and m, bit for bit. Padding lanes change nothing."""
    import numba

    m, co = case()
    Nm = m.x.size
    rng = np.random.default_rng(2)
    C = m.C[:, None] * (1 + 0.1 * rng.standard_normal((Nm, M)))
    W = white_noise(member_generators(3, M), 200, SIGMA, co.dt)
    st0 = init_state(co, n_members=M, C=C)
    ad = None
    if K is not None:
        ad = adaptation(m, K).coeffs(co.dt)
        st0 = st0._replace(msq=np.full((Nm, M), 3e-18))
    pts = np.array([0, 11, Nm - 1])
    monkeypatch.setattr(stepper, "LOCKSTEP_MIN_MEMBERS", 10 ** 9)
    ref, tr = segments(co, st0, W, ad, (7, 200), points=pts)
    monkeypatch.setattr(stepper, "LOCKSTEP_MIN_MEMBERS", 1)
    monkeypatch.setattr(stepper, "PARALLEL_MIN_WORK", 0)
    runs = [segments(co, st0, W, ad, (7, 200), points=pts),
            segments(co, st0, W, ad, (100, 131, 200), points=pts)]
    if M > LANES and numba.get_num_threads() >= 2:
        runs.append(segments(co, st0, W, ad, (7, 200), threads=2, points=pts))
    if K is not None:
        assert not np.array_equal(ref.C, C)                     # the rule moved C
    for new, trn in runs:
        assert np.array_equal(new.X, ref.X) and np.array_equal(new.h2_sum, ref.h2_sum)
        assert np.array_equal(trn, tr) and np.array_equal(new.C, ref.C)
        if K is not None:
            assert np.array_equal(new.msq, ref.msq)


@pytest.mark.parametrize("M", [2, 6])
def test_frozen_adaptation_is_the_fixed_C_stepper(M):
    """Frozen coefficients (C held, m tracked) step exactly as without adaptation, on
    both kernels (M = 2: per member, 6: lockstep), while m follows h^2."""
    m, co = case()
    Nm = m.x.size
    W = white_noise(member_generators(4, M), 150, SIGMA, co.dt)
    st = init_state(co, n_members=M)
    plain, _ = run_segment(co, st, noise=W)
    frozen = adaptation(m, 1).coeffs(co.dt, frozen=True)
    held, _ = run_segment(co, st._replace(msq=np.zeros((Nm, M))), noise=W, adapt=frozen)
    assert frozen.every == 0
    assert np.array_equal(held.X, plain.X) and np.array_equal(held.C, st.C)
    assert np.array_equal(held.h2_sum, plain.h2_sum) and held.msq.min() > 0


def test_update_every_K_steps_stays_within_one_interval_of_every_step():
    """Same noise, C updated after every step (K = 1) or every K = 8 steps. Over one
    interval the K-rule's change of C differs from the sum of the K per-step changes by
    at most K max|dC| (dC: one per-step change of the K = 1 run), and the drift of m
    inside an interval adds at most as much again; the loop restores, so the
    difference does not grow. Bound: max |C_K - C_1| <= 2 K max|dC| at every K-th
    step, over 40 tau_avg with C moving by far more than the bound."""
    m, co = case()
    K, n, M = 8, 4000, 2
    W = white_noise(member_generators(5, M), n, SIGMA, co.dt)
    st0 = init_state(co, n_members=M)._replace(msq=np.full((m.x.size, M), 4e-18))
    runs = {}
    for k in (1, K):
        ad = adaptation(m, k).coeffs(co.dt)
        st, Cs = st0, [st0.C]
        for i in range(0, n, 1 if k == 1 else K):
            st, _ = run_segment(co, st, noise=W[i:i + (1 if k == 1 else K)], adapt=ad)
            Cs.append(st.C)
        runs[k] = np.array(Cs)
    C1, CK = runs[1], runs[K]
    dC = np.abs(np.diff(C1, axis=0)).max()
    gap = np.abs(C1[::K] - CK).max()
    assert np.abs(C1[-1] - C1[0]).max() > 20 * K * dC         # C moved far
    assert 0 < gap <= 2 * K * dC
