"""Online self-tuning with an inactive band (experiment inactive_band_tuning): the
mean-square profile against the target, C (zero in the band) and C(x, t)."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from ._common import figure_main, read, save, title
from ._tuning import band_shading, case_name, cases, profile_panel, rms_panel


def plot(result, out_dir):
    """Draw the inactive-band figure of ``result`` into ``out_dir``."""
    d = read(result)
    cs = cases(d)
    c = cs[0]
    x = d["x"] * 1e3
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.5))
    for i, ci in enumerate(cs):       # the run from C = 0, then any settle run
        rms_panel(ax[0], d, ci, color=f"C{i}", label=case_name(ci) if len(cs) > 1 else "",
                  references=i == 0)
        profile_panel(ax[1], d, ci, color=f"C{i}",
                      label=case_name(ci) if len(cs) > 1 else "")
    band_shading(ax[0], d)
    ax[0].set_title("RMS height")
    ax[0].legend(fontsize=6)
    band_shading(ax[1], d)
    ax[1].set_title("<h²>/h0²: time domain vs spectral at the time-averaged C")
    ax[1].legend(fontsize=6)
    a = ax[2]
    # the runs one after the other: each settle run starts where the previous one ended
    starts = np.cumsum([0.0] + [float(ci["model_time_s"]) for ci in cs[:-1]])
    t = np.concatenate([ci["t"] + t0 for ci, t0 in zip(cs, starts)])
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.vstack([ci["C_xt"] for ci in cs]) / c["C_100"][None]
    mesh = a.pcolormesh(x, t, u, shading="auto", cmap="viridis", rasterized=True)
    for ci, t0 in zip(cs[1:], starts[1:]):
        a.axhline(t0, color="w", lw=0.8, ls="--")
    a.set_xlabel("x (mm)")
    a.set_ylabel("model time t (s)")
    a.set_title("C(x, t) / C_100(x), 0 in the band: " +
                ", then ".join(f"τa = {float(ci['tau_a']):g} s" for ci in cs), fontsize=9)
    fig.colorbar(mesh, ax=a, label="C / C_100 (1)")
    fig.suptitle(title(d, d["attrs"].get("title", "inactive band")) +
                 f"; spectral: {c['ref_status']}", fontsize=10)
    fig.tight_layout()
    return save(fig, out_dir, d["attrs"].get("experiment", "inactive_band"))


main = figure_main(plot)

if __name__ == "__main__":
    raise SystemExit(main())
