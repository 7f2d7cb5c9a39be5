"""Small copies of figures for the gallery of docs/experiments.md: ``python -m analysis.gallery
figures/ docs/gallery/ NAME [NAME ...] [--width 1100]`` writes docs/gallery/NAME.png,
resized to ``width`` pixels and reduced to a 256-colour palette (a few tens of kB)."""
from __future__ import annotations

import argparse
from pathlib import Path

from PIL import Image


def shrink(src: Path, dst: Path, width: int) -> Path:
    """Write ``src`` resized to ``width`` pixels (aspect kept), 256 colours, as ``dst``."""
    img = Image.open(src).convert("RGB")
    h = round(img.height * width / img.width)
    small = img.resize((width, h), Image.LANCZOS)
    small = small.quantize(colors=256, method=Image.Quantize.FASTOCTREE)
    dst.parent.mkdir(parents=True, exist_ok=True)
    small.save(dst, optimize=True)
    return dst


def main(argv=None) -> int:
    """Shrink each named figure and print the written file and its size."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("figures", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("names", nargs="+")
    ap.add_argument("--width", type=int, default=1100)
    args = ap.parse_args(argv)
    for name in args.names:
        dst = shrink(args.figures / f"{name}.png", args.out / f"{name}.png", args.width)
        print(dst, f"{dst.stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
