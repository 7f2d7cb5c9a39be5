"""Convention scan of the Neely-Kim model: isolated low-frequency eigenvalues per set.

    python -m timesim.experiments.neely_kim_scan [--gamma 0.85] [--N 250 500 1000] [--sets ...]
        [--signs ...] [--fluids ...] [--areas ...] [--boundary N ...] [--bracket LO HI]

For every parameter set and every combination of the open conventions
(fluid_coupling b | unit, stapes_sign reciprocal | as_printed, stapes_area
as_written | one; the area option is skipped where A_s = W H makes it moot), it
separates the isolated eigenvalues from the two lines by convergence in N:

* candidates: oscillating eigenvalues lambda of the middle N (dense) with
  0 < Im lambda <= w_res_last and -Re lambda <= w_res_last (low-frequency,
  not overdamped);
* isolated: its nearest eigenvalue at the coarse N is within 5 % of the local
  spacing there, its nearest at the fine N (shift-invert at lambda, the O(N)
  sparse route) within 2 % of the spacing there, and the change does not grow
  with N (|lam_fine - lam_mid| <= |lam_mid - lam_coarse|; measured ratios of
  isolated modes are 0.25 to 0.6: second order in the interior, slower where the
  boundary rows dominate). Eigenvalues of a line move by a sizeable fraction of
  their spacing (measured 0.1 to 0.5) when N doubles.

Prints one table row per combination: passive (gamma = 0) and active stability
at the coarse / middle N, and the isolated eigenvalues as f (Hz) / -Re (1/s)
at the finest N. ``--boundary N ...`` also bisects the gamma stability boundary
of each set (default conventions) in ``--bracket`` (0.3 1.5) to 2e-3 at those N. Nothing is
fitted or tuned.
"""
from __future__ import annotations

import argparse
import itertools
import sys

import numpy as np
import scipy.linalg as sla

from timesim.config.loader import load_config
from timesim.solvers.eigen import ShiftInvert
from timesim.model import design
from timesim.solvers.mode_analysis import stability_boundary
from timesim.solvers.statespace import jacobian

from timesim.constants import TWO_PI
SETS = ("1986", "elliott2007", "erratum2011")


def build(params, N, gamma, fluid, sign, area):
    """The Neely-Kim model of one parameter set and convention choice."""
    text = (f'[model]\nfamily = "neely_kim"\nparams = "{params}"\nN = {N}\ngamma = {gamma}\n'
            f'fluid_coupling = "{fluid}"\nstapes_sign = "{sign}"\nstapes_area = "{area}"\n')
    return design(load_config(text=text))


def spacing(lam, values):
    """Distance from each of ``values`` to its nearest *other* element of ``lam``."""
    d = np.abs(values[:, None] - lam[None, :])
    d[d == 0] = np.inf
    return d.min(axis=1)


def isolated(models, gamma):
    """(isolated eigenvalues at the finest N, passive max Re, active max Re per dense N)."""
    coarse, mid, fine = models
    lam_c = sla.eigvals(jacobian(coarse)[0], check_finite=False)
    lam_m = sla.eigvals(jacobian(mid)[0], check_finite=False)
    wl = mid.w_res_last
    osc = lam_m[(lam_m.imag > 1e-6 * np.abs(lam_m)) & (lam_m.imag <= wl) & (-lam_m.real <= wl)]
    d_c = np.abs(osc[:, None] - lam_c[None, :]).min(axis=1)
    ok = d_c <= 0.05 * spacing(lam_m, osc)
    si = ShiftInvert(fine)
    found = []
    for lam, dc in zip(osc[ok], d_c[ok]):
        near = si.nearest(lam, 3)
        d_f = abs(near[0] - lam)
        s_f = np.abs(near[1:] - near[0]).min()
        if d_f <= 0.02 * s_f and d_f <= dc:
            found.append(near[0])
    found = np.array(sorted(found, key=lambda v: v.imag))
    return found, float(lam_c.real.max()), float(lam_m.real.max())


def scan(gamma, Ns, sets=SETS, signs=("reciprocal", "as_printed"), fluids=("b", "unit"),
         areas_wanted=("as_written", "one")):
    """Every set x convention row: passive and active growth, isolated eigenvalues."""
    rows = []
    for params in sets:
        base = build(params, Ns[0], gamma, "b", "reciprocal", "as_written").params
        areas = ("as_written", "one") if abs(base.A_s - base.W * base.H) > 1e-12 * base.A_s \
            else ("as_written",)
        areas = [a for a in areas if a in areas_wanted]
        for fluid, sign, area in itertools.product(fluids, signs, areas):
            models = [build(params, N, gamma, fluid, sign, area) for N in Ns]
            passive = models[0].with_activity(np.zeros(models[0].x.size))
            p_growth = float(sla.eigvals(jacobian(passive)[0]).real.max())
            iso, g_c, g_m = isolated(models, gamma)
            rows.append((params, fluid, sign, area, p_growth, g_c, g_m, iso,
                         models[1].w_res_last))
            print_row(rows[-1], Ns)
            sys.stdout.flush()
    return rows


def print_row(r, Ns):
    """One table row of :func:`scan` on stdout."""
    params, fluid, sign, area, p_growth, g_c, g_m, iso, wl = r
    modes = ", ".join(f"{v.imag / TWO_PI:.1f}/{-v.real:.3g}" for v in iso) or "none"
    print(f"{params:12s} {fluid:5s} {sign:10s} {area:10s} "
          f"{'stable' if p_growth < 0 else 'GROWS':7s} "
          f"{'stable' if g_c < 0 else 'grows':6s} {'stable' if g_m < 0 else 'grows':6s} "
          f"{wl / TWO_PI:6.1f} {len(iso):3d}  {modes}")


def main(argv=None):
    """``python -m timesim.experiments.neely_kim_scan`` (see the module doc)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gamma", type=float, default=0.85)
    ap.add_argument("--N", type=int, nargs=3, default=[250, 500, 1000])
    ap.add_argument("--sets", nargs="+", default=list(SETS), choices=SETS)
    ap.add_argument("--signs", nargs="+", default=["reciprocal", "as_printed"],
                    choices=["reciprocal", "as_printed"])
    ap.add_argument("--fluids", nargs="*", default=["b", "unit"], choices=["b", "unit"])
    ap.add_argument("--areas", nargs="+", default=["as_written", "one"],
                    choices=["as_written", "one"])
    ap.add_argument("--boundary", type=int, nargs="*", default=[], metavar="N")
    ap.add_argument("--bracket", type=float, nargs=2, default=[0.3, 1.5])
    a = ap.parse_args(argv)
    Ns = sorted(a.N)
    print(f"gamma = {a.gamma}; N = {Ns}; isolated eigenvalues listed as f (Hz) / -Re (1/s) "
          f"at N = {Ns[2]}, region 0 < Im <= w_res_last, -Re <= w_res_last")
    print(f"{'params':12s} {'fluid':5s} {'stapes':10s} {'area':10s} {'passive':7s} "
          f"{'N=' + str(Ns[0]):6s} {'N=' + str(Ns[1]):6s} {'wl Hz':>6s} {'#':>3s}  isolated")
    if a.fluids:
        scan(a.gamma, Ns, a.sets, a.signs, a.fluids, a.areas)
    if a.boundary:
        print("\ngamma stability boundary (default conventions), bisection to 2e-3:")
        for params in a.sets:
            for N in a.boundary:
                lo, hi = stability_boundary(build(params, N, 0.0, "b", "reciprocal",
                                                  "as_written"), lo=a.bracket[0],
                                            hi=a.bracket[1], tol=2e-3)
                print(f"{params:12s} N = {N:5d}: stable at {lo:.4f}, grows at {hi:.4f}")
                sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
