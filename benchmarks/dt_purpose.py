"""Which dt each purpose needs: the same time-domain job at several dt, compared with its
spectral answer and with the smallest dt (same seeds).

Purposes (``--purpose``, any of):

* ``adapt``: the hold case of Exp. 11 (runs/experiments/td11_online_tuning.toml: 5x
  target, tau_a = 100 s, tau_avg = 0.5 s, started at the spectral fixed point C*): the
  median of <h^2>/h0^2 over the adapted points, the share of records at the clamp and
  C/C*, each with its error;
* ``tone``: a pure tone's steady amplitude and phase at its place against
  ``tone_response`` at the tone's frequency and at the warped frequency
  (2/dt) tan(w dt/2), the frequency the stepped tone really excites;
* ``msq``: the mean-square profile from a stationary start against the spectral
  ``mean_square_height``, as z-scores (AR(1)-corrected batch-means errors).

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python benchmarks/dt_purpose.py \
        --purpose adapt tone msq --json /tmp/dt.json

C* (``self_tune``, minutes at N = 1000) is cached in ``--cache``.
"""
from __future__ import annotations

import argparse
import json
import os
import time
import tomllib
from pathlib import Path

import numpy as np

from timesim.config.loader import dump_toml, load_config
from timesim.constants import TWO_PI
from timesim.model import design
from timesim.model.noise import noise_spectrum
from timesim.solvers.freqdomain import mean_square_height, tone_response
from timesim.timedomain.adaptation import at_clamp
from timesim.timedomain.plan import RunPlan
from timesim.timedomain.run import run
from timesim.timedomain.statistics import ar1_stderr, batch_lag1
from timesim.timedomain.stepper import warped_frequency

ROOT = Path(__file__).resolve().parent.parent
TD11 = ROOT / "runs" / "experiments" / "td11_online_tuning.toml"


def td11_config(sets=()):
    """Exp. 11's config without its [experiment] table, with ``sets`` applied."""
    data = tomllib.loads(TD11.read_text())
    data.pop("experiment")
    return load_config(text=dump_toml(data), overrides=list(sets))


def fixed_point(cache: Path, N: int) -> np.ndarray:
    """C* of Exp. 11 (spectral self-tuning), computed once and cached in ``cache``."""
    if cache.exists():
        return np.load(cache)["C"]
    from timesim.solvers.tuning import self_tune

    cfg = td11_config([f"model.N={N}"])
    t0 = time.process_time()
    t = self_tune(design(cfg), cfg.tuning, noise_spectrum(cfg.noise))
    print(f"self_tune: {t.status}, {t.iterations} iterations, residual {t.residual:.3g}, "
          f"{time.process_time() - t0:.0f} s CPU", flush=True)
    np.savez(cache, C=t.model.C)
    return t.model.C


def adapt_case(dt, a, C_star):
    """One hold run of Exp. 11 at ``dt``; summary numbers with their errors."""
    sets = [f"model.N={a.N}", f"simulation.dt={dt!r}", "adaptation.tau_a=100.0",
            "adaptation.tau_avg=0.5", f"simulation.duration={a.duration!r}",
            f"simulation.burn_in={a.burn_in!r}", f"simulation.seed={a.seed}",
            "checkpoint.every=1000.0", 'activity.type="profile"',
            f"activity.profile={[float(v) for v in C_star]!r}"]
    cfg = td11_config(sets)
    t0 = time.process_time()
    res = run(cfg, None, progress=False)
    cpu = time.process_time() - t0
    se = res.series
    ad = RunPlan(cfg).prepare().adapt
    ok = ad.active
    r = res.mean_square[ok] / ad.h0[ok] ** 2
    r1 = batch_lag1(se["batch_mean_square"])
    err = ar1_stderr(res.mean_square_stderr, r1)[ok] / ad.h0[ok] ** 2
    late = se["adapt_t"] >= a.burn_in
    C_late = se["C"][late]                             # (n_rec, N-1, M)
    n_pts = C_late.shape[1]
    clamped = at_clamp(np.moveaxis(C_late, 1, 0).reshape(n_pts, -1), ad.lo, ad.hi)
    C_mean = C_late.mean(axis=(0, 2))
    gap = C_mean[ok] / C_star[ok] - 1
    spread = C_late.std(axis=(0, 2))[ok] / np.abs(C_star[ok])
    return {"dt": dt, "status": res.status, "cpu_s": cpu, "model_time_s": res.model_time_s,
            "ms_over_h0sq": r, "ms_over_h0sq_err": err,
            "ms_over_h0sq_median": float(np.median(r)),
            "ms_rel_err_median": float(np.median(err)),
            "clamp_time_mean": float(clamped[ok].mean()),
            "clamp_time_points": int((clamped[ok].mean(axis=1) > 0).sum()),
            "C_gap": gap, "C_gap_mean": float(gap.mean()),
            "C_gap_rms": float(np.sqrt(np.mean(gap ** 2))),
            "C_spread_median": float(np.median(spread))}


def tone_case(dt, a):
    """Steady tone at ``dt``: amplitude and phase at its place, fitted over the last
    ``a.tone_fit`` s, against ``tone_response`` at f and at the warped frequency."""
    out = []
    for f in a.tone_hz:
        text = (f'[model]\nN = {a.N}\n[kernel]\ntype = "zero_derivative"\nalpha1 = 1.0\n'
                f'alpha2 = 2.0\n[activity]\ntype = "cancel"\nf = {a.tone_f}\n'
                f'[input]\ntype = "tone"\nfreq_hz = {f}\nlevel_db_spl = 60\nramp_s = {a.tone_ramp!r}\n'
                f'[simulation]\ndt = {dt!r}\nduration = {a.tone_duration!r}\n'
                f'[checkpoint]\nevery = 1000.0\n')
        cfg = load_config(text=text)
        model = design(cfg)
        ref = tone_response(model, f, 60.0)
        n = int(np.argmax(ref.amplitude))
        cfg = load_config(text=text, overrides=[f"output.traces=[{float(model.x[n])!r}]",
                                                f"output.record_every={dt!r}"])
        res = run(cfg, None, progress=False)
        t, h = res.series["trace_t"], res.series["trace_h"][:, 0, 0]
        w = TWO_PI * f
        coef = {}
        for name, sel in (("last", t >= t[-1] - a.tone_fit),
                          ("before", (t >= t[-1] - 2 * a.tone_fit) & (t < t[-1] - a.tone_fit))):
            basis = np.column_stack([np.cos(w * t[sel]), -np.sin(w * t[sel])])
            c = np.linalg.lstsq(basis, h[sel], rcond=None)[0]
            coef[name] = c[0] + 1j * c[1]
        z = coef["last"]
        warped = tone_response(model, float(warped_frequency(w, dt)) / TWO_PI, 60.0)
        out.append({"dt": dt, "freq_hz": f, "x_mm": float(model.x[n] * 1e3),
                    "amp_vs_tone": float(abs(z) / ref.amplitude[n] - 1),
                    "phase_vs_tone_rad": float(np.angle(z * np.exp(-1j * ref.phase[n]))),
                    "amp_vs_warped": float(abs(z) / warped.amplitude[n] - 1),
                    "phase_vs_warped_rad": float(np.angle(z * np.exp(-1j * warped.phase[n]))),
                    "settling": float(abs(coef["last"] - coef["before"]) / abs(z))})
    return out


def msq_case(dt, a):
    """Mean-square profile from a stationary start at ``dt`` vs the spectral one."""
    text = (f'[model]\nN = {a.msq_N}\n[kernel]\ntype = "zero_derivative"\nalpha1 = 1.0\n'
            f'alpha2 = 2.0\n[activity]\ntype = "cancel"\nf = 0.5\n[noise]\ncolor = "white"\n'
            f'[simulation]\ndt = {dt!r}\nduration = {a.msq_duration!r}\nensemble = 2\n'
            f'start = "stationary"\nseed = {a.seed}\n[output]\nbatch = 0.5\n'
            f'[checkpoint]\nevery = 1000.0\n')
    cfg = load_config(text=text)
    ref = mean_square_height(design(cfg), noise_spectrum(cfg.noise)).value
    t0 = time.process_time()
    res = run(cfg, None, progress=False)
    cpu = time.process_time() - t0
    r1 = batch_lag1(res.series["batch_mean_square"])
    err = ar1_stderr(res.mean_square_stderr, r1)
    z = (res.mean_square - ref) / err
    return {"dt": dt, "cpu_s": cpu, "z_abs_max": float(np.abs(z).max()),
            "z_rms": float(np.sqrt(np.mean(z ** 2))), "z_mean": float(z.mean()),
            "rel_err_median": float(np.median(err / ref)),
            "bias_mean": float(np.mean(res.mean_square / ref - 1)),
            "lag1_max": float(np.nanmax(r1))}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--purpose", nargs="+", default=["adapt", "tone", "msq"],
                   choices=["adapt", "tone", "msq"])
    p.add_argument("--dts", type=float, nargs="+", default=[1e-5, 2e-5, 5e-5, 1e-4])
    p.add_argument("--N", type=int, default=1000)
    p.add_argument("--duration", type=float, default=100.0, help="adapt: model s")
    p.add_argument("--burn-in", type=float, default=20.0, help="adapt: model s")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--tone-hz", type=float, nargs="+", default=[1000.0, 4000.0])
    p.add_argument("--tone-f", type=float, default=0.5, help="tone: C_100f activity")
    p.add_argument("--tone-ramp", type=float, default=0.02, help="tone: onset ramp, s")
    p.add_argument("--tone-duration", type=float, default=0.6)
    p.add_argument("--tone-fit", type=float, default=0.2)
    p.add_argument("--msq-N", type=int, default=400)
    p.add_argument("--msq-duration", type=float, default=40.0)
    p.add_argument("--cache", type=Path, default=Path("/tmp/td11_fixed_point.npz"))
    p.add_argument("--json", type=Path)
    a = p.parse_args(argv)
    print(f"load average at start: {os.getloadavg()}", flush=True)
    out = {"args": {k: str(v) for k, v in vars(a).items()}}
    if "tone" in a.purpose:
        out["tone"] = [c for dt in a.dts for c in tone_case(dt, a)]
        for c in out["tone"]:
            print("tone", {k: round(v, 5) if isinstance(v, float) else v for k, v in c.items()},
                  flush=True)
    if "msq" in a.purpose:
        out["msq"] = [msq_case(dt, a) for dt in a.dts]
        for c in out["msq"]:
            print("msq", c, flush=True)
    if "adapt" in a.purpose:
        C_star = fixed_point(a.cache, a.N)
        cases = []
        for dt in a.dts:
            c = adapt_case(dt, a, C_star)
            cases.append(c)
            print("adapt", {k: v for k, v in c.items() if not isinstance(v, np.ndarray)},
                  flush=True)
        ref = cases[0]
        for c in cases:
            dz = (c["ms_over_h0sq"] - ref["ms_over_h0sq"]) / np.hypot(
                c["ms_over_h0sq_err"], ref["ms_over_h0sq_err"])
            c["z_vs_first_median_abs"] = float(np.median(np.abs(dz)))
            c["z_vs_first_frac_over_2"] = float(np.mean(np.abs(dz) > 2))
            c["C_vs_first_rms"] = float(np.sqrt(np.mean(
                ((1 + c["C_gap"]) / (1 + ref["C_gap"]) - 1) ** 2)))
            print("adapt vs first dt", c["dt"], c["z_vs_first_median_abs"],
                  c["z_vs_first_frac_over_2"], c["C_vs_first_rms"], flush=True)
        out["adapt"] = [{k: v for k, v in c.items() if not isinstance(v, np.ndarray)}
                        for c in cases]
    print(f"load average at end: {os.getloadavg()}", flush=True)
    if a.json:
        a.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
