"""Stepper accuracy vs dt, measured exactly (no statistics).

For each model (exponential kernel, C_100f from activity "cancel") and dt:

* ``var exact``: max over BM points of |<h_n^2>_dt / <h_n^2> - 1|, where <h_n^2>_dt
  is the stationary variance of the stepped chain X' = A X + B_w W (A, B_w built by
  stepping unit vectors through the kernel, discrete Lyapunov equation) and <h_n^2>
  the continuous one (continuous Lyapunov equation of timesim.solvers.statespace.jacobian),
  both in the rescaled state of state_scaling. This is the default noise path.
* ``var samples``: the same when white noise is fed as pressure *samples* through the
  deterministic-input path (u_k = (P_k + P_{k+1})/2, P_k iid of variance sigma^2/dt):
  shown for contrast, it is second order in dt.
* ``freq`` / ``decay``: max relative error of the frequency and the decay rate of the
  localized modes (Im lam > w_res(x_{N-1})) in the stepped chain, lam_d = log(mu)/dt
  with mu = (1 + h lam)/(1 - h lam) the eigenvalues of A (exact: A is the Cayley
  transform of J, see tests/test_stepper.py).

Unstable models (max Re lam > 0) have no stationary variance and are reported as such.

    python benchmarks/stepper_accuracy.py            # N = 200, full table (~3 min)
    python benchmarks/stepper_accuracy.py --N 400 --models 10:0.9

Measured results: docs/benchmarks.md (Stepper accuracy).
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.linalg as sla

from timesim.config.loader import load_config
from timesim.model import design
from timesim.solvers.statespace import jacobian, layout, state_scaling
from timesim.timedomain.stepper import design_stepper, discrete_rate, transition_matrices

SIGMA = 1e-3
DTS = (1e-6, 2e-6, 5e-6, 1e-5, 2e-5, 5e-5)
MODELS = ("1:0.5", "2:0.5", "2:0.9", "5:0.5", "5:0.9", "5:0.99", "10:0.5", "10:0.9",
          "10:0.98", "10:0.99", "10:0.99:xi_ow=5e4", "5:0.99:xi_ow=5e4")
TOL = 5e-3


def build(N, spec):
    """The model of ``spec`` = "alpha:f[:model.key=value ...]" at N points."""
    parts = spec.split(":")
    alpha, f = float(parts[0]), float(parts[1])
    extra = "\n".join(parts[2:])
    text = (f"[model]\nN = {N}\n{extra}\n[kernel]\ntype = \"exponential\"\nalpha = {alpha}\n"
            f"[activity]\ntype = \"cancel\"\nf = {f}\n")
    return design(load_config(text=text))


def smith_doubling(A, Q, max_iter=80):
    """Independent discrete Lyapunov solver: P = sum_k A^k Q A^kT by repeated squaring."""
    P, Ak = Q.copy(), A.copy()
    for _ in range(max_iter):
        inc = Ak @ P @ Ak.T
        P = P + inc
        Ak = Ak @ Ak
        if np.abs(inc).max() <= 1e-17 * np.abs(P).max():
            break
    return P


def run_model(N, spec, dts, check_doubling, samples=True):
    """Print and return the rows (dt, var exact, var samples, freq, decay) of one model;
    None if it is unstable."""
    m = build(N, spec)
    lay = layout(m)
    J, b, _ = jacobian(m)
    T = state_scaling(m)
    Js, bs = J * (T[None, :] / T[:, None]), b / T
    lam = np.linalg.eigvals(Js)
    if lam.real.max() >= 0:
        print(f"{spec:>20}  unstable: max Re lam = {lam.real.max():+.3g} 1/s at "
              f"|Im lam| = {abs(lam[np.argmax(lam.real)].imag):.4g} rad/s: no stationary state")
        return None
    loc = lam[lam.imag > m.w_res_last]
    Q = SIGMA ** 2 * np.outer(bs, bs)
    Pc = sla.solve_continuous_lyapunov(Js, -Q)
    hc = np.diag(Pc)[lay.h] * T[lay.h] ** 2
    resid = np.abs(Js @ Pc + Pc @ Js.T + Q).max() / np.abs(Q).max()
    print(f"{spec:>20}  slowest decay {-lam.real.max():.3g} 1/s, least damped localized "
          f"mode {-loc.real.max():.3g} 1/s, continuous Lyapunov residual {resid:.1e}")
    rows = []
    n = Js.shape[0]
    for dt in dts:
        co = design_stepper(m, dt)
        A, Bw = transition_matrices(co)
        As, Bs = A * (T[None, :] / T[:, None]), Bw / T
        Pd = sla.solve_discrete_lyapunov(As, SIGMA ** 2 * dt * np.outer(Bs, Bs))
        e_exact = np.abs(np.diag(Pd)[lay.h] * T[lay.h] ** 2 / hc - 1).max()
        if check_doubling:
            Ps = smith_doubling(As, SIGMA ** 2 * dt * np.outer(Bs, Bs))
            e_dbl = np.abs(np.diag(Ps)[lay.h] * T[lay.h] ** 2 / hc - 1).max()
        e_samp = np.nan
        if samples:
            Aa = np.zeros((n + 1, n + 1))
            Aa[:n, :n], Aa[:n, n] = As, dt * Bs / 2
            Ba = np.append(dt * Bs / 2, 1.0)
            Pa = sla.solve_discrete_lyapunov(Aa, SIGMA ** 2 / dt * np.outer(Ba, Ba))
            e_samp = np.abs(np.diag(Pa)[:n][lay.h] * T[lay.h] ** 2 / hc - 1).max()
        ld = discrete_rate(loc, dt)
        e_freq = np.abs(ld.imag / loc.imag - 1).max()
        e_decay = np.abs(ld.real / loc.real - 1).max()
        rows.append((dt, e_exact, e_samp, e_freq, e_decay))
        extra = f"  (Smith doubling: {e_dbl:.1e})" if check_doubling else ""
        print(f"{'':>20}  dt {dt:7.1e}  var exact {e_exact:8.1e}  var samples {e_samp:8.1e}  "
              f"freq {e_freq:8.1e}  decay {e_decay:8.1e}{extra}")
    rows = np.array(rows)
    ok = rows[:, 1] <= TOL
    largest = rows[ok, 0].max() if ok.any() else None
    s_ok = rows[:, 2] <= TOL
    samp = rows[s_ok, 0].max() if s_ok.any() else None
    print(f"{'':>20}  largest tested dt with every <h_n^2> within 0.5%: increments "
          f"{'%.0e (all tested)' % largest if ok.all() else largest}"
          + ("" if not samples else
             f", samples {'%.0e' % samp if samp is not None else '< %.0e' % dts[0]}"))
    return rows


def main():
    """Parse the options and print the table of every model."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--N", type=int, default=200)
    ap.add_argument("--models", default=",".join(MODELS),
                    help="comma list alpha:f[:model.key=value]")
    ap.add_argument("--dts", default=",".join(map(str, DTS)))
    ap.add_argument("--no-samples", action="store_true",
                    help="skip the (contrast) sampled-noise path")
    ap.add_argument("--doubling", action="store_true",
                    help="also solve each discrete Lyapunov equation by Smith doubling")
    args = ap.parse_args()
    dts = [float(v) for v in args.dts.split(",")]
    t0 = time.perf_counter()
    print(f"N = {args.N}, sigma = {SIGMA} Pa s^1/2, exponential kernel, C_100f (self-consistent)")
    for spec in args.models.split(","):
        run_model(args.N, spec, dts, args.doubling, not args.no_samples)
    print(f"wall {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
