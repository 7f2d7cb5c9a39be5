"""Online self-tuning from C = 0 (experiment online_tuning): C(x, t) as a space-time
image, the time-averaged C against the spectral fixed point, the RMS profile against
the target, the (tau_a, tau_avg) settings compared, and, per point of every case, the
time at the clamp and <h^2>/h0^2 against the averaging number T_r / tau_h."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from ._common import figure_main, read, save, title
from ._tuning import c_panel, cases, rms_panel, running_median

SMOOTH_DIVISOR = 40  # running-median window: N / 40 points (25 at N = 1000)


def plot(result, out_dir):
    """Draw the online-tuning figure of ``result`` into ``out_dir``."""
    d = read(result)
    cs = cases(d)
    c0 = cs[0]
    x = d["x"] * 1e3
    fig, ax = plt.subplots(2, 3, figsize=(17, 8.5))

    a = ax[0, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = c0["C_xt"] / c0["C_100"][None]
    mesh = a.pcolormesh(x, c0["t"], u, shading="auto", cmap="viridis", rasterized=True)
    a.axhline(float(c0["burn_in"]), color="w", lw=0.8, ls="--", label="end of burn-in")
    a.set_xlabel("x (mm)")
    a.set_ylabel("model time t (s)")
    a.set_title(f"C(x, t) / C_100(x), {c0['label']}")
    a.legend(fontsize=7, loc="lower right")
    fig.colorbar(mesh, ax=a, label="C / C_100 (1)")

    c_panel(ax[0, 1], d, c0)
    ax[0, 1].set_title("time-averaged online C vs spectral fixed point")
    ax[0, 1].legend(fontsize=7)

    rms_panel(ax[0, 2], d, c0)
    ax[0, 2].set_title("RMS height: time domain vs target")
    ax[0, 2].legend(fontsize=7)

    a = ax[1, 0]
    k = max(3, x.size // SMOOTH_DIVISOR)
    for i, c in enumerate(cs):
        a.plot(x, running_median(c["mean_square"] / c["h0"] ** 2, k), "-", lw=1.0,
               color=f"C{i}", label=_label(c))
    a.axhline(1.0, color="k", lw=0.6, ls=":")
    a.set_xlabel("x (mm)")
    a.set_ylabel("<h²> / h0² (1)")
    a.set_title(f"time-domain <h²>/h0² per case, running median over {k} points")
    a.legend(fontsize=6)

    for a, key, ylabel, name in ((ax[1, 1], "clamp_time", "time at the clamp (1)",
                                  "time at the clamp"),
                                 (ax[1, 2], "mean_square", "<h²> / h0² (1)",
                                  "mean square relative to target")):
        for i, c in enumerate(cs):
            y = c[key] if key == "clamp_time" else c["mean_square"] / c["h0"] ** 2
            a.semilogx(c["averaging_number"], y, ".", ms=2.5, color=f"C{i}", label=_label(c))
        a.set_xlabel("averaging number T_r / τ_h at the time-averaged C (1)")
        a.set_ylabel(ylabel)
        a.set_title(f"{name} per point vs averaging number")
        a.legend(fontsize=6, markerscale=3)
    ax[1, 2].axhline(1.0, color="k", lw=0.6, ls=":")
    fig.suptitle(title(d, d["attrs"].get("title", "online self-tuning")) +
                 f"; spectral: {c0['ref_status']}", fontsize=10)
    fig.tight_layout()
    return save(fig, out_dir, d["attrs"].get("experiment", "online_tuning"))


def _label(c) -> str:
    start = " from C*" if c.get("start") == "spectral fixed point" else ""
    return f"τa={c['tau_a']:g} s, τavg={c['tau_avg']:g} s{start}"


main = figure_main(plot)

if __name__ == "__main__":
    raise SystemExit(main())
