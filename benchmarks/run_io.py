"""Cost of the run layer over the bare stepper: chunking, statistics, writing, checkpoints.

For one model (N = 1000 by default, exponential kernel alpha = 10, C_90, white noise,
one core) it times, in process CPU time (best of ``--repeat``, so that other load on
the machine inflates it less):

* ``bare``: the stepper alone, run_segment on white noise in chunks of 2048 steps;
* ``run`` variants through timesim.timedomain.run.run writing an HDF5 run file: no traces;
  traces of all points every 1e-4 s (float32); traces + checkpoints every 0.05 s;
  online adaptation (C and m recorded every 0.01 s);

and prints wall seconds per model second, the ratio to ``bare`` and the share of the
loop's wall time spent in the writer (``io``, measured inside the run).

    python benchmarks/run_io.py [--N 1000] [--duration 0.5] [--members 1]

Measured results: docs/benchmarks.md (Run layer and writing).
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from timesim.config.loader import load_config
from timesim.model import design
from timesim.timedomain.run import run
from timesim.timedomain.stepper import (design_stepper, init_state, member_generators,
                                        run_segment, white_noise)


def bare(cfg, repeat):
    """Best process CPU time (s) of stepping ``cfg`` with run_segment alone."""
    m = design(cfg)
    co = design_stepper(m, cfg.simulation.dt)
    M = cfg.simulation.ensemble
    n = int(round(cfg.simulation.duration / cfg.simulation.dt))
    best = np.inf
    for _ in range(repeat):
        st = init_state(co, n_members=M)
        g = member_generators(0, M)
        t = time.process_time()
        k = 0
        while k < n:
            c = min(2048, n - k)
            st, _ = run_segment(co, st, noise=white_noise(g, c, 1e-3, co.dt))
            k += c
        best = min(best, time.process_time() - t)
    return best


def timed_run(cfg, repeat):
    """Best process CPU time of run() minus that of designing the run (model, stepper,
    input: timesim.timedomain.plan.RunPlan), i.e. the chunk loop with its writes and
    checkpoints; the writer's share of the loop; the file size."""
    from timesim.timedomain.run import RunPlan

    best, io = np.inf, 0.0
    with tempfile.TemporaryDirectory() as d:
        for i in range(repeat):
            t = time.process_time()
            RunPlan(cfg).prepare()
            t_design = time.process_time() - t
            t = time.process_time()
            res = run(cfg, os.path.join(d, f"r{i}.h5"), progress=False)
            w = time.process_time() - t - t_design
            if w < best:
                best, io = w, res.io_fraction
            size = os.path.getsize(os.path.join(d, f"r{i}.h5"))
    return best, io, size


def main():
    """Parse the options and print one row per variant."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--N", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--members", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    base = (f"[model]\nN = {args.N}\n[kernel]\ntype = \"exponential\"\nalpha = 10.0\n"
            "[activity]\ntype = \"cancel\"\nf = 0.9\n"
            f"[simulation]\nduration = {args.duration}\nensemble = {args.members}\n"
            "max_height = 1.0\n")
    variants = {
        "no traces, checkpoint 1 s": "[checkpoint]\nevery = 1.0\n",
        "traces all/1e-4 s f32 (auto)": "[output]\ntraces = \"all\"\nrecord_every = 1e-4\n"
                                        "float32 = true\n",
        "traces all, gzip": "[output]\ntraces = \"all\"\nrecord_every = 1e-4\n"
                            "float32 = true\ncompression = \"gzip\"\n",
        "traces all, lzf": "[output]\ntraces = \"all\"\nrecord_every = 1e-4\n"
                           "float32 = true\ncompression = \"lzf\"\n",
        "10 traces every step": "[output]\ntraces = [0.003, 0.006, 0.009, 0.012, 0.015, "
                                "0.018, 0.021, 0.024, 0.027, 0.03]\nrecord_every = 1e-5\n",
        "10 traces every step, gzip": "[output]\ntraces = [0.003, 0.006, 0.009, 0.012, "
                                      "0.015, 0.018, 0.021, 0.024, 0.027, 0.03]\n"
                                      "record_every = 1e-5\ncompression = \"gzip\"\n",
        "traces + checkpoint 0.05 s": "[output]\ntraces = \"all\"\nrecord_every = 1e-4\n"
                                      "float32 = true\n[checkpoint]\nevery = 0.05\n",
        "adaptation, record 0.01 s": "[adaptation]\nenabled = true\nprofile = "
                                     f"[{', '.join(['1e-7'] * (args.N - 1))}]\n"
                                     "[output]\nrecord_every = 0.01\n",
    }
    cfg0 = load_config(text=base)
    t_bare = bare(cfg0, args.repeat)
    print(f"N = {args.N}, M = {args.members}, dt = {cfg0.simulation.dt:g} s, "
          f"{args.duration} model-s per run, load average {os.getloadavg()[0]:.2f}")
    print(f"{'variant':<30} {'wall s / model s':>17} {'x bare':>7} {'io share':>9} {'file MB':>8}")
    print(f"{'bare stepper':<30} {t_bare / args.duration:17.3f} {1.0:7.3f} {'':>9} {'':>8}")
    for name, extra in variants.items():
        cfg = load_config(text=base + extra)
        w, io, size = timed_run(cfg, args.repeat)
        print(f"{name:<30} {w / args.duration:17.3f} {w / t_bare:7.3f} {100 * io:8.2f}% "
              f"{size / 1e6:8.2f}")


if __name__ == "__main__":
    main()
