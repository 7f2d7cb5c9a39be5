"""Cost of a sweep commit (copy + append + atomic rename) as the file grows.

    python benchmarks/sweep_commit.py [--points 600] [--n 1000]

Fills a sweep file point by point with datasets shaped like ``modes --fast`` at
N = n (x, w_res, C, peak_x per BM point, ~200 eigenvalues) and prints the commit
time and the file size every 100 points, next to the per-point compute time it
has to stay below (about 1 s for the fast eigen path at N = 1000). Measured
results: docs/benchmarks.md (Sweep commits).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import timesim.commands.sweep as sw


def main(argv=None) -> int:
    """Fill a sweep file in a temporary folder, printing commit times as it grows."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=600)
    ap.add_argument("--n", type=int, default=1000)
    args = ap.parse_args(argv)
    axes = [sw.parse_axis(f"kernel.alpha1=0.1:10:{args.points}:log")]
    base, points = sw.build_points("runs/quickstart.toml", axes, [f"model.N={args.n}"])
    rng = np.random.default_rng(0)
    m = args.n - 1
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.h5"
        store = sw.SweepFile.open(path, command="modes", options={"fast": True}, base=base,
                                  axes=axes, n_points=len(points))
        print(f"{'points':>7} {'file MB':>8} {'commit ms':>10}")
        for p in points:
            data = {k: (rng.random(m), "1", k) for k in ("x", "w_res", "C", "peak_x")}
            data["eigenvalues"] = (rng.random(200) + 1j * rng.random(200), "1/s", "ev")
            r = sw.PointResult({"command": "modes", "stable": True}, 0, data)
            t0 = time.perf_counter()
            store.commit([(p, r)], "bench")
            dt = time.perf_counter() - t0
            if (p.flat + 1) % 100 == 0 or p.flat == 0:
                print(f"{p.flat + 1:7d} {path.stat().st_size / 1e6:8.2f} {dt * 1e3:10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
