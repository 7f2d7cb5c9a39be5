"""Online self-tuning under coloured noise (experiment coloured_noise_tuning): per
colour, RMS profile vs target, <h^2>/h0^2 and C against the spectral fixed point."""
from __future__ import annotations

from ._common import figure_main, read, save
from ._tuning import case_figure, case_name, settled

COLORS = {"white": ("0.3", "0.6"), "pink": ("C3", "C1"), "blue": ("C0", "C9")}  # main, settle


def plot(result, out_dir):
    """Draw the coloured-noise figure of ``result`` into ``out_dir``."""
    d = read(result)
    fig = case_figure(d, lambda cs: [
        (COLORS[c["color"]][settled(c)] if c["color"] in COLORS else f"C{i}",
         f"{c['color']}, {case_name(c)}") for i, c in enumerate(cs)], "coloured noise")
    return save(fig, out_dir, d["attrs"].get("experiment", "coloured_noise"))


main = figure_main(plot)

if __name__ == "__main__":
    raise SystemExit(main())
