"""Stepper speed: ns per member-segment-step, members one at a time vs in lockstep.

A "segment-step" is one point advanced by one step; figures are per member. For each
N and ensemble size M, in ONE process and in alternating rounds (best of ``--repeat``
rounds of process CPU time, time.process_time, so that other processes sharing the
cores inflate them less):

* ``one-at-a-time``: the per-member kernel (timedomain/step_kernels.py), forced;
* ``lockstep``: the lockstep kernel (timedomain/lockstep.py), forced;
* ``adapt``: the path run_segment chooses, with online adaptation ([adaptation] defaults:
  C every K = 10 steps at dt = 10 us), and its ratio to the same path without;
* ``2 threads``: wall seconds per simulated second per realisation of the chosen path
  on 2 numba threads (stepping only; and with the noise draw, which runs outside the
  kernel on one thread), best of the rounds.

The load average is printed before and after. ``--asm`` prints instead, for the lane
loops of the lockstep kernel, the count of each double-precision AVX instruction in the
generated assembly (numba's inspect_asm), packed (``pd``, ymm) and scalar (``sd``).

    python benchmarks/stepper_speed.py [--N 1000,4000] [--members 1,8,16] [--steps 2000]
    python benchmarks/stepper_speed.py --asm

Measured results: docs/benchmarks.md (Time-domain stepper).
"""
from __future__ import annotations

import argparse
import collections
import os
import re
import time

import numpy as np

from timesim.config.loader import load_config
from timesim.config.specs import AdaptationSpec
from timesim.model import design
from timesim.timedomain import stepper
from timesim.timedomain.adaptation import design_adaptation
from timesim.timedomain.stepper import (design_stepper, init_state, member_generators,
                                        run_segment, white_noise)

SIGMA = 1e-3  # Pa s^1/2


def case(N, kernel, dt, M, steps):
    """(co, state, noise W, adaptation coefficients) of a C_99 model with N points."""
    m = design(load_config(text=f"[model]\nN = {N}\n[kernel]\n{kernel}\n"
                                '[activity]\ntype = "cancel"\nf = 0.99\n'))
    co = design_stepper(m, dt)
    W = white_noise(member_generators(0, M), steps, SIGMA, dt)
    st, _ = run_segment(co, init_state(co, n_members=M), noise=W)   # leave the zero state
    ad = design_adaptation(m, AdaptationSpec(enabled=True), h0=np.full(N - 1, 1e-8),
                           C_100=m.C / 0.99)
    return co, st._replace(msq=ad.initial_msq(M)), W, ad.coeffs(dt)


def job(co, st, W, adapt=None, path=None, threads=1, draw=None):
    """One timed call: ``path`` "member" / "lockstep" forces a kernel (None: the
    default choice); ``draw`` (generators) adds drawing the noise."""
    def run():
        saved = stepper.LOCKSTEP_MIN_MEMBERS
        if path is not None:
            stepper.LOCKSTEP_MIN_MEMBERS = 10 ** 9 if path == "member" else 1
        try:
            if draw is not None:
                white_noise(draw, W.shape[0], SIGMA, co.dt)
            run_segment(co, st, noise=W, adapt=adapt, threads=threads)
        finally:
            stepper.LOCKSTEP_MIN_MEMBERS = saved
    return run


def rounds(jobs, repeat, clock):
    """Best ``clock`` time of each job over ``repeat`` alternating rounds (one warm-up)."""
    best = {k: np.inf for k in jobs}
    for r in range(repeat + 1):
        for k, f in jobs.items():
            t = clock()
            f()
            if r:
                best[k] = min(best[k], clock() - t)
    return best


def assembly():
    """Print the AVX double-precision instruction counts of the lockstep lane loops."""
    from timesim.timedomain import lockstep as ls
    from timesim.timedomain.step_kernels import AdaptCoeffs, shape_token

    S, W, N = 4, ls.LANES, 10
    P = np.ones(N * (S * S + 4 * S + 8))
    rec = np.zeros(2 * (N + 2) * (S + 9) * W)
    u, xs, one = np.zeros(2 * W), np.zeros(S * W), np.ones(N)
    t, lanes = shape_token(S), shape_token(W)
    ad = AdaptCoeffs(0.1, one, one, one, one, 1, 0)
    calls = {"_forward": (P, rec, u, 0, 2, N, t, lanes, W),
             "_backward": (P, rec, u, xs, ad, 0, 2, N, t, lanes, W),
             "_factor": (P, rec, 0, 2, N, t, lanes, W),
             "_c_update": (one, one, one, one, rec, 0, 2, N, t, lanes, W)}
    for name, a in calls.items():
        f = getattr(ls, name)
        f(*a)
        asm = f.inspect_asm(f.signatures[-1])
        count = collections.Counter()
        for line in asm.splitlines():
            tok = line.split()
            if tok and re.fullmatch(r"v\w+(pd|sd)", tok[0]):
                count[tok[0] + (" ymm" if "ymm" in line else "")] += 1
        print(f"{name}: " + ", ".join(f"{k} {v}" for k, v in sorted(count.items(),
                                                                    key=lambda kv: -kv[1])))


def main():
    """Parse the options and print one row per (N, M)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--N", default="1000,4000")
    ap.add_argument("--members", default="1,8,16")
    ap.add_argument("--dt", type=float, default=1e-5)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--kernel", default='type = "zero_derivative"\nalpha1 = 5\nalpha2 = 10')
    ap.add_argument("--asm", action="store_true")
    args = ap.parse_args()
    if args.asm:
        return assembly()
    load0 = os.getloadavg()
    print(f"dt = {args.dt:g} s, {args.steps} steps per timing, kernel {args.kernel!r}, "
          f"lockstep from M = {stepper.LOCKSTEP_MIN_MEMBERS}, load average {load0[0]:.2f} "
          f"{load0[1]:.2f} {load0[2]:.2f}")
    print(f"{'N':>5} {'M':>3} {'one-at-a-time':>14} {'lockstep':>9} {'ratio':>6} "
          f"{'adapt':>7} {'ratio':>6} | {'2 threads: s/s':>14} {'+ noise':>8}")
    for N in map(int, args.N.split(",")):
        for M in map(int, args.members.split(",")):
            co, st, W, ad = case(N, args.kernel, args.dt, M, args.steps)
            gens = member_generators(1, M)
            cpu = rounds({"member": job(co, st, W, path="member"),
                          "lockstep": job(co, st, W, path="lockstep"),
                          "fixed": job(co, st, W), "adapt": job(co, st, W, ad)},
                         args.repeat, time.process_time)
            wall = rounds({"two": job(co, st, W, threads=2),
                           "two+noise": job(co, st, W, threads=2, draw=gens)},
                          args.repeat, time.perf_counter)
            ns = {k: v / (args.steps * N * M) * 1e9 for k, v in cpu.items()}
            sim = args.steps * args.dt
            print(f"{N:5d} {M:3d} {ns['member']:14.2f} {ns['lockstep']:9.2f} "
                  f"{ns['member'] / ns['lockstep']:6.2f} {ns['adapt']:7.2f} "
                  f"{ns['adapt'] / ns['fixed']:6.2f} | {wall['two'] / M / sim:14.3f} "
                  f"{wall['two+noise'] / M / sim:8.3f}", flush=True)
    load1 = os.getloadavg()
    print(f"load average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")


if __name__ == "__main__":
    main()
