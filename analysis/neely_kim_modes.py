"""Figure of Neely-Kim eigenmodes from ``timesim modes CONFIG --vectors --out F.h5``.

    python analysis/neely_kim_modes.py F.h5 [--compare G.h5 ...] [--out fig.png]

Reads only those HDF5 files. Panels: (a) eigenvalues, damping -Re lambda against
Im lambda / 2 pi on log axes, the split w_res_last, isolated low-frequency
eigenvalues marked; (b, c) BM and TM shapes of the two lowest isolated (extended)
modes; (d, e) BM and TM shapes of two localized modes of similar frequency from
the two lines (the lowest-damped localized mode nearest --f-loc Hz, default the
geometric middle of the localized band, and the mode within 10 % in frequency
whose damping differs most from it).

Isolated: with ``--compare`` files of the same model at other N, an oscillating
eigenvalue below w_res_last is isolated when each other file has an eigenvalue
within 1e-3 |lambda| (converged in N; the lines' eigenvalues move by about their
spacing, ~1e-2, when N doubles). Without, the single-file proxy is an extended mode
whose BM participation ratio exceeds 0.05 (the lines' modes have PR < 0.03 at
N >= 250); the legend says which rule was used.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from timesim.constants import TWO_PI
from timesim.files.results import read_result
CONVERGED_RTOL = 1e-3
PR_PROXY = 0.05


def _read(path):
    data = read_result(path).data
    need = ("oscillating", "n_extended", "w_res_last", "x", "shapes", "tm_shapes",
            "participation")
    missing = [k for k in need if k not in data]
    if missing:
        raise SystemExit(f"{path}: no dataset {missing[0]!r}; write it with "
                         "`timesim modes CONFIG --vectors --out F.h5` (family neely_kim)")
    return {k: data[k] for k in need}


def isolated_mask(d, others) -> tuple[np.ndarray, str]:
    """(mask over d's oscillating modes, legend text) of the isolated extended modes: by
    convergence across the ``others`` files, else by the participation-ratio proxy."""
    osc = d["oscillating"]
    low = np.arange(osc.size) < int(d["n_extended"])
    if others:
        ok = low.copy()
        for o in others:
            dist = np.abs(osc[:, None] - o["oscillating"][None, :]).min(axis=1)
            ok &= dist <= CONVERGED_RTOL * np.abs(osc)
        return ok, f"isolated: converged to {CONVERGED_RTOL:g} across {len(others) + 1} N"
    return low & (d["participation"] > PR_PROXY), f"isolated (proxy): extended, PR > {PR_PROXY}"


def localized_pair(d, f_loc=None):
    """Indices of two localized modes near ``f_loc`` Hz (default: the band's geometric
    middle): the least damped, and the one whose damping differs most from it."""
    osc = d["oscillating"]
    loc = np.arange(int(d["n_extended"]), osc.size)
    if loc.size < 2:
        return []
    f = osc[loc].imag / TWO_PI
    target = f_loc or float(np.sqrt(f.min() * f.max()))
    near = loc[np.abs(np.log(f / target)) <= np.log(1.1)]
    if near.size < 2:
        near = loc[np.argsort(np.abs(np.log(f / target)))[:2]]
    first = near[np.argmax(osc[near].real)]
    second = near[np.argmax(np.abs(osc[near].real - osc[first].real))]
    return [int(first), int(second)]


def plot(d, others, out, f_loc=None):
    """Draw the five panels of the module doc into the image file ``out``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    osc = d["oscillating"]
    iso, rule = isolated_mask(d, others)
    x_mm = d["x"] * 1e3
    fig = plt.figure(figsize=(11, 8.5), constrained_layout=True)
    gs = fig.add_gridspec(3, 2)
    ax = fig.add_subplot(gs[0, :])
    ax.loglog(osc.imag / TWO_PI, -osc.real, ".", ms=3, color="0.5", label="eigenvalues")
    ax.loglog(osc[iso].imag / TWO_PI, -osc[iso].real, "o", mfc="none", color="C3",
              label=rule)
    ax.axvline(float(d["w_res_last"]) / TWO_PI, color="C0", lw=0.8,
               label="w_res of the apical element (split)")
    ax.set_xlabel("Im lambda / 2 pi (Hz)")
    ax.set_ylabel("-Re lambda (1/s)")
    ax.legend(fontsize=8)
    ax.set_title("(a) eigenvalues")
    ext = list(np.flatnonzero(iso)[:2])
    groups = [("extended", ext), ("localized", localized_pair(d, f_loc))]
    for row, (kind, idx) in enumerate(groups, start=1):
        for col, (name, lab) in enumerate((("shapes", "BM xi_b"), ("tm_shapes", "TM xi_t"))):
            a = fig.add_subplot(gs[row, col])
            for j, i in enumerate(idx):
                v = d[name][i]
                a.plot(x_mm, np.abs(v), color=f"C{j}",
                       label=f"{osc[i].imag / TWO_PI:.4g} Hz, Re {osc[i].real:.3g} 1/s")
                a.plot(x_mm, v.real, color=f"C{j}", lw=0.6, ls="--")
            a.set_title(f"({'bcde'[2 * (row - 1) + col]}) {lab}, {kind} modes "
                        "(|.| solid, Re dashed; BM max 1)")
            a.set_xlabel("x (mm)")
            if idx:
                a.legend(fontsize=7)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None):
    """Parse the options, draw the figure and report the file on stderr."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("result", type=Path)
    ap.add_argument("--compare", type=Path, nargs="*", default=[],
                    help="modes files of the same model at other N (convergence test)")
    ap.add_argument("--out", type=Path, default=Path("out/neely_kim_modes.png"))
    ap.add_argument("--f-loc", type=float, default=None, help="frequency (Hz) of the pair")
    a = ap.parse_args(argv)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    plot(_read(a.result), [_read(p) for p in a.compare], a.out, a.f_loc)
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
