"""Online self-tuning with noisy stiffness (experiment stiffness_noise_tuning): for each
stiffness seed, the mean-square profile against the target and the spectral <h^2> at
the time-averaged C, and the tuned C against the spectral fixed point."""
from __future__ import annotations

from ._common import figure_main, read, save
from ._tuning import case_figure, case_name


def plot(result, out_dir):
    """Draw the stiffness-noise figure of ``result`` into ``out_dir``."""
    d = read(result)
    fig = case_figure(d, lambda cs: [(f"C{i}", f"seed {c['seed']}, {case_name(c)}")
                                     for i, c in enumerate(cs)], "stiffness noise")
    return save(fig, out_dir, d["attrs"].get("experiment", "stiffness_noise"))


main = figure_main(plot)

if __name__ == "__main__":
    raise SystemExit(main())
