"""Start-up cost of the commands at N = 1000: process CPU time (user + sys, from
``getrusage(RUSAGE_CHILDREN)``) of each command run as a subprocess, for this tree and,
with ``--before PATH``, for another checkout of the package in the same run (rounds
alternate between the trees; best of ``--repeat``; one warm-up round fills the JIT
caches first).

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python benchmarks/startup.py \
        --before /path/to/other/checkout

Rows: the floor every command pays once it touches a jitted function (Python, NumPy,
numba, h5py and numba's first cached call), ``import timesim`` with the design of the
N = 1000 model, ``timesim --version``, ``run`` of 0.01 model-s (1000 steps, ~0.015 s of
stepping), ``modes --fast`` and ``spectrum`` (their solvers included).
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
N = 1000

FLOOR = """
import numpy, numba, h5py
@numba.njit(cache=True)
def f(x):
    return x + 1.0
f(1.0)
"""
DESIGN = f"""
import timesim
from timesim.config.loader import load_config
from timesim.model import design
design(load_config("runs/run_white.toml", ["model.N={N}"]))
"""


def commands(out: Path, floor_dir: Path) -> dict:
    """Row label -> argv (run in the tree's root with that tree on PYTHONPATH)."""
    cli = [sys.executable, "-m", "timesim.cli"]
    return {
        "floor: python + numpy + numba + h5py + first cached jit call":
            [sys.executable, str(floor_dir / "floor.py")],
        f"import timesim + design (N = {N})": [sys.executable, "-c", DESIGN],
        "timesim --version": cli + ["--version"],
        f"run, 0.01 model-s (N = {N}, white noise)":
            cli + ["run", "runs/run_white.toml", "--set", f"model.N={N}",
                   "--set", "simulation.duration=0.01", "--set", "simulation.burn_in=0",
                   "--set", "simulation.ensemble=1", "--set", "checkpoint.every=0.01",
                   "--set", "output.record_every=0.01", "--out", str(out / "r.h5"),
                   "--force", "--quiet"],
        f"modes --fast (N = {N})": cli + ["modes", "runs/zero_derivative_c99.toml", "--fast"],
        f"spectrum (N = {N})": cli + ["spectrum", "runs/zero_derivative_c99.toml"],
    }


def cpu_of(argv, tree: Path) -> float:
    """CPU seconds (user + sys) of one subprocess run of ``argv`` in ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(argv, cwd=tree, env=env, stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise RuntimeError(f"{argv} in {tree}: exit {r.returncode}\n{r.stderr[-2000:]}")
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--before", type=Path, help="another checkout (its root) to compare with")
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args(argv)
    trees = {"after": ROOT} if a.before is None else {"before": a.before.resolve(),
                                                      "after": ROOT}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "floor.py").write_text(FLOOR)
        cmds = commands(tmp, tmp)
        best = {(t, k): float("inf") for t in trees for k in cmds}
        load0 = os.getloadavg()
        for rnd in range(a.repeat + 1):               # round 0 warms the JIT caches
            for label, argv_ in cmds.items():
                for t, tree in trees.items():
                    c = cpu_of(argv_, tree)
                    if rnd > 0:
                        best[t, label] = min(best[t, label], c)
        load1 = os.getloadavg()
    print(f"load average {load0[0]:.2f} at start, {load1[0]:.2f} at end; "
          f"CPU s, best of {a.repeat}")
    head = " | ".join(trees)
    print(f"| command | {head} |" + (" ratio |" if len(trees) == 2 else ""))
    print("|---|" + "---|" * len(trees) + ("---|" if len(trees) == 2 else ""))
    for label in cmds:
        vals = [best[t, label] for t in trees]
        row = " | ".join(f"{v:.2f}" for v in vals)
        ratio = f" {vals[0] / vals[1]:.2f} |" if len(vals) == 2 else ""
        print(f"| {label} | {row} |{ratio}")


if __name__ == "__main__":
    main()
