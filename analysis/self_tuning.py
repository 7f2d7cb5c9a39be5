"""Spectral self-tuning per noise colour and target: residual history (with the
convergence verdict), eigenvalues before and after, net friction and RMS after
(experiment self_tuning)."""
from __future__ import annotations

import json

import numpy as np
import matplotlib.pyplot as plt

from ._common import TWO_PI, figure_main, read, save, title


def plot(result, out_dir):
    """Draw the self-tuning figure of ``result`` into ``out_dir``."""
    d = read(result)
    labels = json.loads(d["attrs"]["labels"])
    status = json.loads(d["attrs"]["status"])
    conv = np.atleast_1d(d["converged"]).astype(bool)
    x_mm = d["x"] * 1e3
    tol = float(d["tol"])
    fig, ax = plt.subplots(2, 3, figsize=(16, 8.5))

    a = ax[0, 0]
    for i, h in enumerate(np.atleast_2d(d["residual_history"])):
        h = h[np.isfinite(h)]
        short = status[i].split(": ")[1] if status[i].startswith("stalled: ") else status[i]
        verdict = "converged" if conv[i] else f"NOT converged: {short[:40]}"
        a.semilogy(np.arange(h.size), h, label=f"{labels[i]} ({verdict})")
    a.axhline(tol, color="k", lw=0.8, ls=":", label=f"tol = {tol:g}")
    a.set_xlabel("iteration")
    a.set_ylabel("max |1 − <h²>/h0²| (1)")
    a.set_title("residual history")
    a.legend(fontsize=6.5)

    a = ax[0, 1]
    before = np.atleast_2d(d["poles_before"])[0]
    before = before[np.isfinite(before)]
    a.plot(before.imag / TWO_PI, before.real, "o", ms=5, mfc="none", color="0.6",
           label="before (starting model)")
    for i, lam in enumerate(np.atleast_2d(d["poles_after"])):
        lam = lam[np.isfinite(lam)]
        a.plot(lam.imag / TWO_PI, lam.real, ".", ms=2.5, label=f"after: {labels[i]}")
    a.set_xscale("log")
    a.set_yscale("symlog", linthresh=0.1)
    a.set_xlabel("Im λ / 2π (Hz)")
    a.set_ylabel("Re λ (1/s)")
    a.set_title("oscillating eigenvalues")
    a.legend(fontsize=6.5)

    a = ax[0, 2]
    for i, u in enumerate(np.atleast_2d(d["net_friction_res"])):
        a.plot(x_mm, u, label=labels[i], lw=1)
    a.axhline(1, color="k", lw=0.5, ls=":")
    a.axhline(0, color="k", lw=0.5)
    a.set_yscale("symlog", linthresh=1e-3)  # u < 0 (C > C_100) is possible
    a.set_xlabel("x (mm)")
    a.set_ylabel("Ξ_net(x, ω_res(x)) (1)")
    a.set_title("net friction on the resonance line, after")
    a.legend(fontsize=6.5)

    a = ax[1, 0]
    ratio = np.atleast_2d(d["rms_height"]) / np.atleast_2d(d["h0"])
    for i, r in enumerate(ratio):
        a.plot(x_mm, r, label=labels[i], lw=1)
    a.axhline(1, color="k", lw=0.5, ls=":")
    a.set_xlabel("x (mm)")
    a.set_ylabel("achieved RMS / target h0 (1)")
    a.set_title("RMS height relative to the target")
    a.legend(fontsize=6.5)

    a = ax[1, 1]
    for i, xi in enumerate(np.atleast_2d(d["net_friction_x0"])):
        a.plot(d["xi_w_over_w_res"], xi, label=labels[i], lw=1)
    a.axhline(0, color="k", lw=0.5)
    a.set_xlabel("ω / ω_res(x0) (1)")
    a.set_ylabel("Ξ_net(x0, ω) (1)")
    a.set_title(f"net friction at x0 = {float(d['x0']) * 1e3:.1f} mm, after")
    a.legend(fontsize=6.5)

    a = ax[1, 2]
    for i, C in enumerate(np.atleast_2d(d["C"])):
        a.plot(x_mm, C, label=labels[i], lw=1)
    a.set_yscale("symlog", linthresh=1e-4)
    a.set_xlabel("x (mm)")
    a.set_ylabel("C(x) (1)")
    a.set_title("tuned activity")
    a.legend(fontsize=6.5)
    n_conv = int(conv.sum())
    fig.suptitle(title(d, f"{d['attrs'].get('title', 'self-tuning')}: {n_conv} of "
                          f"{conv.size} cases converged"))
    fig.tight_layout()
    return save(fig, out_dir, d["attrs"].get("experiment", "self_tuning"))


main = figure_main(plot)

if __name__ == "__main__":
    raise SystemExit(main())
