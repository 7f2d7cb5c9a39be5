"""Shared drawing of the online-tuning results (Exps. 11-14): cases and profiles."""
from __future__ import annotations

import textwrap

import numpy as np


def cases(d: dict) -> list[dict]:
    """Per case i, its datasets ``<name>_<i>`` (without the suffix) and ``case<i>_`` attrs."""
    out = []
    for i in range(int(d["attrs"]["n_cases"])):
        c = {k[: -len(f"_{i}")]: v for k, v in d.items() if k.endswith(f"_{i}")}
        c |= {k[len(f"case{i}_"):]: v for k, v in d["attrs"].items()
              if k.startswith(f"case{i}_")}
        out.append(c)
    return out


def running_median(y, k: int):
    """Median of y over a centred window of k points (shorter at the ends)."""
    h = k // 2
    return np.array([np.median(y[max(0, j - h): j + h + 1]) for j in range(y.size)])


def settled(c: dict) -> bool:
    """True for a ``settle`` case (started at another case's time-averaged C)."""
    return str(c.get("start", "")).startswith("time-averaged C")


def case_name(c: dict) -> str:
    """'τa = 10 s', or for a settle case 'τa = 100 s, from the first run's average'."""
    name = f"τa = {float(c['tau_a']):g} s"
    return name + ", from the first run's average" if settled(c) else name


def band_shading(ax, d):
    """Shade the inactive band (where ``active`` is False) on an x (mm) axis."""
    off = ~np.asarray(d["active"], bool)
    if off.any():
        x = d["x"][off] * 1e3
        ax.axvspan(x.min(), x.max(), color="0.85", zorder=0, label="inactive band")


def profile_panel(ax, d, c, color="C0", label=""):
    """<h^2>/h0^2 - 1 (time domain, with N_SIGMA x AR(1)-corrected error bars) and the
    spectral <h^2> at the time-averaged online C."""
    x = d["x"] * 1e3
    h02 = c["h0"] ** 2
    y, e = c["mean_square"] / h02, 4 * c["mean_square_stderr_ar1"] / h02
    ax.fill_between(x, y - e, y + e, color=color, alpha=0.2, lw=0)
    ax.plot(x, y, ".", ms=2.5, color=color,
            label=f"time domain {label} (band: ±4 s.e., AR(1)-corrected)".replace("  ", " "))
    ax.plot(x, c["ms_at_C_mean"] / h02, "-", lw=0.9, color=color, alpha=0.6,
            label=f"spectral at time-averaged C {label}".rstrip())
    ax.axhline(1.0, color="k", lw=0.6, ls=":")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("<h²> / h0² (1)")


def rms_panel(ax, d, c, color="C0", label="", references=True):
    """RMS height profiles: time domain and (``references``) target h0, passive and
    spectral fixed point if computed (the same for a case's settle run, so drawn once)."""
    x = d["x"] * 1e3
    ax.semilogy(x, np.sqrt(c["mean_square"]), ".", ms=3, color=color,
                label=f"time domain {label}".rstrip())
    if not references:
        return
    ax.semilogy(x, c["h0"], "-", lw=1.0, color=color, alpha=0.7, label=f"target h0 {label}".rstrip())
    if np.isfinite(c["ref_mean_square"]).any():      # NaN: spectral tuning not run
        ax.semilogy(x, np.sqrt(c["ref_mean_square"]), "--", lw=0.8, color=color,
                    label=f"spectral fixed point {label}".rstrip())
    ax.semilogy(x, c["passive_rms"], ":", lw=0.8, color=color, label=f"passive {label}".rstrip())
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("RMS height (m)")


def c_panel(ax, d, c, color="C0", label="", references=True):
    """Time-averaged online C/C_100 (band: ±1 std over time) vs (``references``) the
    spectral fixed point, if computed."""
    x = d["x"] * 1e3
    s = c["C_100"]
    with np.errstate(invalid="ignore", divide="ignore"):
        m, sd, ref = c["C_mean"] / s, c["C_std"] / np.abs(s), c["C_ref"] / s
    ax.plot(x, m, "-", lw=1.0, color=color, label=f"online, time average {label}".rstrip())
    ax.fill_between(x, m - sd, m + sd, color=color, alpha=0.2, lw=0)
    if references and np.isfinite(ref).any():
        ax.plot(x, ref, "--", lw=0.9, color="k" if not label else color,
                label=f"spectral fixed point {label}".rstrip())
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("C / C_100 (1)")


def case_figure(d, styles, name):
    """Three panels (RMS vs target, <h^2>/h0^2, C vs the spectral fixed point), one
    line per case; ``styles`` gives (color, label) per case; returns the figure."""
    import matplotlib.pyplot as plt

    from ._common import title

    cs = cases(d)
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.5))
    for c, (col, lab) in zip(cs, styles(cs)):
        rms_panel(ax[0], d, c, color=col, label=lab, references=not settled(c))
        profile_panel(ax[1], d, c, color=col, label=lab)
        c_panel(ax[2], d, c, color=col, label=lab, references=not settled(c))
    ax[0].set_title("RMS height")
    ax[1].set_title("<h²>/h0²")
    ax[2].set_title("C / C_100: online vs spectral fixed point")
    for a in ax:
        a.legend(fontsize=6)
    status = [c["ref_status"] for c in cs]
    status = status[0] if len(set(status)) == 1 else "; ".join(
        f"{lab}: {st}" for st, (_, lab) in zip(status, styles(cs)))
    text = title(d, d["attrs"].get("title", name)) + f"; spectral: {status}"
    fig.suptitle("\n".join(textwrap.wrap(text, 170)), fontsize=10)
    fig.tight_layout()
    return fig
