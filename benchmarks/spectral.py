"""Spectral solvers at N = 1000: dense vs fast stability, and the <h^2> profile.

Each task runs in its own process and prints wall time (JIT caches warmed first, on
a smaller model) and, from a second traced run, peak memory (tracemalloc: every
numpy array; LAPACK's own workspace is not included); ratios compare tasks
measured in this same run.
Usage: python benchmarks/spectral.py [--N 1000] [--lyapunov]
(--lyapunov adds the exact covariance by Bartels-Stewart to measure the
quadrature's achieved error; it takes minutes at N = 1000.)
Measured results: docs/benchmarks.md (Spectral solvers).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import tracemalloc
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

KERNELS = {
    "exponential": 'type = "exponential"\nalpha = 1.0',
    "zero_derivative": 'type = "zero_derivative"\nalpha1 = 1.0\nalpha2 = 2.0',
}


def _model(N, kernel, activity='type = "cancel"\nf = 0.99'):
    from timesim.config.loader import load_config
    from timesim.model import design
    return design(load_config(text=f"[model]\nN = {N}\n[kernel]\n{KERNELS[kernel]}\n"
                                   f"[activity]\n{activity}\n"))


def _task(name, N, kernel, activity, queue):
    from timesim.solvers.eigen import modes, stability, stability_fast
    from timesim.solvers.freqdomain import mean_square_height
    from timesim.config.specs import NoiseSpec
    from timesim.model.noise import noise_spectrum

    m = _model(N, kernel, activity)     # the configs have no [noise]: the default spectrum
    # warm the JIT caches on a small model so compile (or cache-load) time is not
    # measured; above DENSE_POLES_MAX_STATES states, so that <h^2> takes the same
    # pole-search route as at N = 1000
    small = _model(40 if name != "mean_square" else 500, kernel, activity)
    if name == "fast":
        stability_fast(small)
    elif name == "mean_square" and stability_fast(small).stable:
        mean_square_height(small, noise_spectrum(NoiseSpec()))

    def work():
        if name == "dense":
            s = stability(modes(m))
            return {"stable": s.stable, "max_growth": s.max_growth}
        if name == "fast":
            s = stability_fast(m)
            return {"stable": s.stable, "max_growth": s.max_growth}
        if name == "mean_square":
            ms = mean_square_height(m, noise_spectrum(NoiseSpec()), tol=1e-4)
            return {"rel_error_estimate": float(ms.rel_error.max()),
                    "n_evaluations": ms.n_evaluations}
        import numpy as np
        import scipy.linalg as sla
        from timesim.solvers.statespace import jacobian, layout, state_scaling
        J, b, _ = jacobian(m)
        T = state_scaling(m)
        P = sla.solve_continuous_lyapunov(J / T[:, None] * T[None, :],
                                          -np.outer(b / T, b / T) * NoiseSpec().level ** 2)
        h = layout(m).h
        ref = np.diag(P)[h] * T[h] ** 2
        ms = mean_square_height(m, noise_spectrum(NoiseSpec()), tol=1e-4)
        return {"achieved_rel_error": float(np.max(np.abs(ms.value / ref - 1)))}

    # timed without tracing (tracemalloc slows every allocation), then run again
    # traced for the peak memory
    t = time.perf_counter()
    out = work()
    out["seconds"] = time.perf_counter() - t
    if name != "lyapunov":
        tracemalloc.start()  # numpy's array allocations are traced
        work()
        out["peak_mb"] = tracemalloc.get_traced_memory()[1] / 2 ** 20
    queue.put(out)


def run(name, N, kernel, activity='type = "cancel"\nf = 0.99'):
    """Task ``name`` ("dense", "fast", "mean_square", "lyapunov") in a fresh process; its
    result dict (seconds, peak_mb, ...)."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_task, args=(name, N, kernel, activity, q))
    p.start()
    out = q.get()
    p.join()
    return out


def main():
    """Parse the options, run every task and print the rows and all numbers as JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=1000)
    ap.add_argument("--lyapunov", action="store_true")
    a = ap.parse_args()
    rows = {}
    for kernel in KERNELS:
        d = run("dense", a.N, kernel)
        f = run("fast", a.N, kernel)
        rows[kernel] = {"dense": d, "fast": f, "speedup": d["seconds"] / f["seconds"],
                        "same_verdict": d["stable"] == f["stable"]}
        print(f"{kernel:16s} dense {d['seconds']:7.2f} s ({d['peak_mb']:6.0f} MB)  fast "
              f"{f['seconds']:6.2f} s ({f['peak_mb']:5.0f} MB)  speed-up "
              f"{rows[kernel]['speedup']:5.1f}x  same verdict: {rows[kernel]['same_verdict']}",
              flush=True)
    for act, label in (('type = "none"', "passive"), ('type = "cancel"\nf = 0.99', "C_99")):
        ms = run("mean_square", a.N, "zero_derivative", act)
        rows[f"mean_square_{label}"] = ms
        print(f"<h^2> zero_derivative {label:8s} {ms['seconds']:6.2f} s ({ms['peak_mb']:5.0f} MB)"
              f"  {ms['n_evaluations']} solves, rel. error estimate "
              f"{ms['rel_error_estimate']:.1e}", flush=True)
        if a.lyapunov:
            ly = run("lyapunov", a.N, "zero_derivative", act)
            rows[f"lyapunov_{label}"] = ly
            print(f"   achieved error vs Lyapunov: {ly['achieved_rel_error']:.1e}", flush=True)
    print(json.dumps(rows, indent=1, default=float))


if __name__ == "__main__":
    main()
