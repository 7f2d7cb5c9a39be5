"""Shared plumbing of the figure scripts: reading results, saving figures, a CLI.

A figure script ``analysis/<name>.py`` defines ``plot(result: Path, out_dir: Path)
-> list[Path]`` that reads only the HDF5 result (never recomputes physics) and
ends with ``main = figure_main(plot)`` so that
``python -m analysis.<name> RESULT.h5 --out figures/`` works on its own.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from timesim.constants import TWO_PI  # noqa: F401 (the figure scripts take it from here)
from timesim.files.results import read_result


def read(result) -> dict:
    """All root datasets of a result file (:func:`timesim.files.results.read_result`)
    as numpy arrays or text, plus ``attrs`` (root attributes) and ``units``."""
    r = read_result(result)
    out = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in r.data.items()}
    return out | {"config": r.config, "config_resolved": r.config_resolved,
                  "attrs": r.attrs, "units": r.units}


def title(data: dict, what: str) -> str:
    """Figure title: ``what``, the grid size N and a quick-variant mark."""
    a = data["attrs"]
    n = f", N = {a['N']}" if "N" in a else ""
    quick = " (quick variant)" if a.get("quick") else ""
    return f"{what}{n}{quick}"


def save(fig, out_dir, name: str) -> list[Path]:
    """Write ``fig`` as out_dir/name.png and .pdf; close it; return the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{name}.png", out_dir / f"{name}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=150 if p.suffix == ".png" else None, bbox_inches="tight")
    plt.close(fig)
    return paths


def figure_main(plot):
    """A ``main(argv)`` for a figure script: ``RESULT.h5 [--out DIR]``."""

    def main(argv=None) -> int:
        ap = argparse.ArgumentParser(description=plot.__doc__)
        ap.add_argument("result", type=Path, help="HDF5 result of timesim experiment")
        ap.add_argument("--out", type=Path, default=Path("figures"), help="output folder")
        args = ap.parse_args(argv)
        for p in plot(args.result, args.out):
            print(p)
        return 0

    return main
