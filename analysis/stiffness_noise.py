"""Online self-tuning with noisy stiffness (experiment stiffness_noise_tuning): per
stiffness seed (and its settle run), <h^2>/h0^2 along x as a running median, its
distribution over the points (time domain and the spectral <h^2> at the time-averaged
C), and the RMS profile of the last case against target and passive."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from ._common import figure_main, read, save, title
from ._tuning import case_name, cases, rms_panel, running_median, settled

SMOOTH_MM = 1.0     # running-median window (mm)


def _cdf(ax, y, **kw):
    """Empirical distribution function of the finite values of y."""
    y = np.sort(y[np.isfinite(y)])
    ax.plot(y, np.arange(1, y.size + 1) / y.size, **kw)


def plot(result, out_dir):
    """Draw the stiffness-noise figure of ``result`` into ``out_dir``."""
    d = read(result)
    cs = cases(d)
    x = d["x"] * 1e3
    k = max(3, int(round(SMOOTH_MM / (x[1] - x[0]))))
    seeds = sorted({int(c["seed"]) for c in cs})
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.5))
    for c in cs:
        color = f"C{seeds.index(int(c['seed']))}"
        ls = "-" if settled(c) else "--"
        lab = f"seed {c['seed']}, {case_name(c)}"
        ratio = c["mean_square"] / c["h0"] ** 2
        ax[0].plot(x, running_median(ratio, k), ls, lw=1.0, color=color, label=lab)
        _cdf(ax[1], ratio, ls=ls, lw=1.0, color=color, label=lab)
        _cdf(ax[1], c["ms_at_C_mean"] / c["h0"] ** 2, ls=":", lw=0.8, color=color)
    ax[0].axhline(1.0, color="k", lw=0.6, ls=":")
    ax[0].set_xlabel("x (mm)")
    ax[0].set_ylabel("<h²> / h0² (1)")
    ax[0].set_title(f"time-domain <h²>/h0², running median over {SMOOTH_MM:g} mm ({k} points)")
    ax[1].axvline(1.0, color="k", lw=0.6, ls=":")
    ax[1].set_xlabel("<h²> / h0² (1)")
    ax[1].set_ylabel("fraction of the points (1)")
    ax[1].plot([], [], "k:", lw=0.8, label="dotted: spectral at the time-averaged C")
    ax[1].set_xlim(0.0, 1.5)
    ax[1].set_title("distribution over the points")
    c = cs[-1]
    rms_panel(ax[2], d, c, label=f"seed {c['seed']}, {case_name(c)}")
    ax[2].set_title("RMS height")
    for a, where in zip(ax, ("lower right", "upper left", "lower right")):
        a.legend(fontsize=6, loc=where)
    fig.suptitle(title(d, d["attrs"].get("title", "stiffness noise")) +
                 f"; spectral: {cs[0]['ref_status']}", fontsize=10)
    fig.tight_layout()
    return save(fig, out_dir, d["attrs"].get("experiment", "stiffness_noise"))


main = figure_main(plot)

if __name__ == "__main__":
    raise SystemExit(main())
