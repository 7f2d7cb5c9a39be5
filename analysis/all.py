"""Build every figure: ``python -m analysis.all [runs/experiments] [--quick]
[--results out/experiments] [--out figures] [--rerun] [--only NAME ...]``.

For each experiment file, runs the command ``timesim experiment`` when its result is
missing (or with ``--rerun``), then draws its figure with ``analysis/<figure>.py``
from the result file. Figures of quick results go to ``<out>/quick/``.
"""
from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import time
import tomllib
from pathlib import Path


def experiment_files(folder: Path) -> list[Path]:
    """The experiment files (*.toml) of ``folder``, sorted by name."""
    return sorted(Path(folder).glob("*.toml"))


def build(path: Path, *, quick: bool, results: Path, out: Path, rerun: bool) -> list[Path]:
    """Run (if needed) and draw one experiment; returns the figure files."""
    table = tomllib.loads(path.read_text()).get("experiment", {})
    result = Path(results) / f"{path.stem}{'.quick' if quick else ''}.h5"
    if rerun or not result.exists():
        t0 = time.perf_counter()
        cmd = ["timesim", "experiment", str(path), "--out", str(result)] + \
            (["--quick"] if quick else [])
        subprocess.run(cmd, check=True)
        print(f"{path.stem}: computed in {time.perf_counter() - t0:.1f} s -> {result}",
              file=sys.stderr)
    figure = importlib.import_module(f"analysis.{table.get('figure', path.stem)}")
    return figure.plot(result, out / "quick" if quick else out)


def main(argv=None) -> int:
    """Parse the options, build the selected experiments and print the figure paths."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", nargs="?", type=Path, default=Path("runs/experiments"))
    ap.add_argument("--quick", action="store_true", help="the quick variants (as CI)")
    ap.add_argument("--results", type=Path, default=Path("out/experiments"))
    ap.add_argument("--out", type=Path, default=Path("figures"))
    ap.add_argument("--rerun", action="store_true", help="recompute existing results")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="only these experiments")
    args = ap.parse_args(argv)
    files = experiment_files(args.folder)
    if args.only:
        missing = set(args.only) - {p.stem for p in files}
        if missing:
            ap.error(f"--only: no experiment {sorted(missing)[0]!r} in {args.folder}")
        files = [p for p in files if p.stem in args.only]
    if not files:
        ap.error(f"no experiment files (*.toml) in {args.folder}")
    for path in files:
        for fig in build(path, quick=args.quick, results=args.results, out=args.out,
                         rerun=args.rerun):
            print(fig)
    return 0


if __name__ == "__main__":
    sys.exit(main())
