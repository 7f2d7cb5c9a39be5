"""Online adaptation vs the spectral fixed point: how the gap closes with tau_a, tau_avg.

Target: h0 = the RMS height of the model with C = C_100f (f = ``--f``), computed by the
spectral solver, so that the spectral self-tuning fixed point is known exactly:
C* = C_100f (for the derivative kernel C_100 = 1, so C* = f at every point;
``--check-tune`` also runs timesim.solvers.tuning.self_tune with this profile to confirm it).
Each online run starts from C = 0 with the scaled rule, lasts ``--periods`` x tau_a,
and is averaged over its second half and over the members. Reported per setting:

* ``C gap``: mean over x of <C>/C* - 1, and its RMS over x (how far single points
  wander; at coarse N neighbouring points trade activity along soft directions);
* ``h2 gap``: mean over x of <h^2>/h0^2 - 1 (the quantity the rule regulates), with the
  batch-means standard error of the mean over x.

``--update-every`` sets [adaptation] update_every (steps between updates of C; default
"auto"; a comma list runs each setting with each value).

    python benchmarks/adaptation_gap.py [--N 100] [--f 0.9] [--settings 1:0.1,4:0.4,...]

Measured results: docs/benchmarks.md (Online adaptation vs the spectral fixed point).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from timesim.config.loader import load_config
from timesim.solvers.freqdomain import mean_square_height
from timesim.model import design
from timesim.model.noise import noise_spectrum
from timesim.timedomain.adaptation import design_adaptation
from timesim.timedomain.run import run


def main():
    """Parse the options, compute the target and print one row per setting."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--f", type=float, default=0.9)
    ap.add_argument("--kernel", default='type = "derivative"')
    ap.add_argument("--dt", type=float, default=2e-5)
    ap.add_argument("--members", type=int, default=2)
    ap.add_argument("--periods", type=float, default=8.0, help="run length in units of tau_a")
    ap.add_argument("--settings", default="1:0.1,4:0.1,4:0.4,16:0.4,16:1.6",
                    help="comma list tau_a:tau_avg (s)")
    ap.add_argument("--update-every", default="auto", help='comma list: "auto" or integers')
    ap.add_argument("--check-tune", action="store_true")
    args = ap.parse_args()
    head = f"[model]\nN = {args.N}\n[kernel]\n{args.kernel}\n"
    ref_cfg = load_config(text=head + f'[activity]\ntype = "cancel"\nf = {args.f}\n')
    ref = design(ref_cfg)
    h0 = np.sqrt(mean_square_height(ref, noise_spectrum(ref_cfg.noise), tol=1e-6).value)
    Cs = ref.C
    prof = "[" + ", ".join(repr(float(v)) for v in h0) + "]"
    print(f"N = {args.N}, kernel {args.kernel!r}, target = RMS at C_100f, f = {args.f}, "
          f"dt = {args.dt:g} s, M = {args.members}")
    if args.check_tune:
        from timesim.solvers.tuning import self_tune
        tcfg = load_config(text=head + f"[tuning]\nprofile = {prof}\ntol = 1e-4\n")
        t = self_tune(design(tcfg), tcfg.tuning, noise_spectrum(tcfg.noise))
        print(f"self_tune from C = 0: {t.status}, max |C/C* - 1| = "
              f"{np.abs(t.model.C / Cs - 1).max():.2e}")
    print(f"{'tau_a':>6} {'tau_avg':>7} {'K':>5} {'model s':>8} {'wall s':>7} "
          f"{'C gap mean':>11} {'C gap rms':>10} {'h2 gap mean':>12} {'+-':>7}")
    every = [v if v == "auto" else int(v) for v in args.update_every.split(",")]
    for item, K in ((i, k) for i in args.settings.split(",") for k in every):
        tau_a, tau_avg = map(float, item.split(":"))
        dur = args.periods * tau_a
        ktext = '"auto"' if K == "auto" else K
        text = (head + f"[adaptation]\nenabled = true\nprofile = {prof}\ntau_a = {tau_a}\n"
                f"tau_avg = {tau_avg}\nupdate_every = {ktext}\n"
                f"[simulation]\ndt = {args.dt}\nduration = {dur}\n"
                f"burn_in = {dur / 2}\nensemble = {args.members}\n[output]\n"
                f"record_every = {max(tau_avg / 2, args.dt)}\nbatch = {max(dur / 40, 0.5)}\n")
        t0 = time.perf_counter()
        cfg = load_config(text=text)
        res = run(cfg, None, progress=False)
        k = design_adaptation(design(cfg), cfg.adaptation, h0=h0).update_steps(args.dt)
        wall = time.perf_counter() - t0
        late = res.series["adapt_t"] > dur / 2
        gap = res.series["C"][late].mean(axis=(0, 2)) / Cs - 1
        h2 = res.mean_square / h0 ** 2 - 1
        se = np.sqrt(np.mean((res.mean_square_stderr / h0 ** 2) ** 2) / h2.size)
        print(f"{tau_a:6g} {tau_avg:7g} {k:5d} {dur:8g} {wall:7.1f} {gap.mean():+11.4f} "
              f"{np.sqrt(np.mean(gap ** 2)):10.4f} {h2.mean():+12.4f} {se:7.4f}")


if __name__ == "__main__":
    main()
