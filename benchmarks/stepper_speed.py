"""Stepper speed: ns per segment-step at N = 1000 for ensembles of M members (one core).

A "segment-step" is one point advanced by one step; the lockstep figure is per point
and step for all M members together, the per-member figure divides it by M. Wall
seconds per simulated second per realisation = (kernel + noise draw) per member / (steps
dt); the noise draw (numpy PCG64, outside the kernel) is also shown separately.
Timings are the best of ``--repeat`` runs of process CPU time (time.process_time), so
that other processes sharing the cores inflate them less; the load average is printed.

    python benchmarks/stepper_speed.py [--N 1000] [--dt 1e-5] [--members 1,2,4,8]

Measured results (of the fuller benchmarks/timedomain_speed.py): docs/benchmarks.md
(Time-domain stepper).
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from timesim.config.loader import load_config
from timesim.model import design
from timesim.timedomain.stepper import (design_stepper, init_state, member_generators, run_segment,
                             white_noise)


def best_of(f, repeat):
    """Best process CPU time (s) of ``f()`` over ``repeat`` calls, after one warm-up call."""
    f()
    best = np.inf
    for _ in range(repeat):
        t = time.process_time()
        f()
        best = min(best, time.process_time() - t)
    return best


def main():
    """Parse the options and print one row per ensemble size."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--N", type=int, default=1000)
    ap.add_argument("--dt", type=float, default=1e-5)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--members", default="1,2,4,8")
    ap.add_argument("--kernel", default='type = "exponential"\nalpha = 10')
    args = ap.parse_args()
    m = design(load_config(text=f'[model]\nN = {args.N}\n[kernel]\n{args.kernel}\n'
                                '[activity]\ntype = "cancel"\nf = 0.9\n'))
    co = design_stepper(m, args.dt)
    print(f"N = {args.N}, s = {co.per_point} states per point, dt = {args.dt:g} s, "
          f"{args.steps} steps per timing, load average {os.getloadavg()[0]:.2f}")
    print(f"{'M':>3} {'ns/seg-step (lockstep)':>24} {'ns/seg-step/member':>20} "
          f"{'noise ns/step/member':>21} {'wall s per sim s per realisation':>33}")
    for M in map(int, args.members.split(",")):
        st = init_state(co, n_members=M)
        gens = member_generators(0, M)
        W = white_noise(gens, args.steps, 1e-3, args.dt)
        st, _ = run_segment(co, st, noise=W)   # leave the zero state
        t_run = best_of(lambda: run_segment(co, st, noise=W), args.repeat)
        t_noise = best_of(lambda: white_noise(gens, args.steps, 1e-3, args.dt), args.repeat)
        lock = t_run / args.steps / args.N * 1e9
        per = lock / M
        wall = (t_run + t_noise) / M / (args.steps * args.dt)
        print(f"{M:3d} {lock:24.2f} {per:20.2f} {t_noise / args.steps / M * 1e9:21.1f} "
              f"{wall:33.2f}")


if __name__ == "__main__":
    main()
