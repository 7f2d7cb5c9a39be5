"""``timesim paper``'s service: compute a figure's data file unless it exists (or
``force``), then draw the figure from that file and read its headline values."""
from __future__ import annotations

import time
from pathlib import Path

from timesim.paper import CONFIGS, FIGURES, check_ids

DEFAULT_OUT = Path("out/paper")


def stem(out, fig: str, quick: bool) -> Path:
    """``out/<fig>`` (``out/<fig>.quick`` for the quick variant): the files' common stem."""
    return Path(out) / f"{fig}{'.quick' if quick else ''}"


def build_figure(fig: str, *, quick: bool = False, force: bool = False,
                 out=DEFAULT_OUT, configs=CONFIGS, progress: bool = True) -> dict:
    """Build one figure (see :func:`build_figures`); its summary: files, whether the
    data were computed now, the data's compute time ``wall_s`` (s), the headline."""
    from timesim.experiments import load_experiment, run_experiment
    from timesim.files.results import read_result, resolved_config_text

    exp = load_experiment(Path(configs) / f"{fig}.toml", quick=quick)
    base = stem(out, fig, quick)
    data = Path(f"{base}.h5")
    computed = force or not data.exists()
    if computed:
        bar = None
        if progress:
            from timesim.timedomain.progress import CountProgress
            bar = CountProgress(f"paper {fig}", "steps")
        try:
            run_experiment(exp, data, progress=bar.set if bar else None)
        finally:
            if bar is not None:
                bar.close()
    result = read_result(data)
    if result.attrs.get("experiment") != fig or bool(result.attrs.get("quick")) != quick:
        raise ValueError(f"{data}: not the {'quick ' if quick else ''}data file of figure "
                         f"{fig!r}; --force replaces it")
    t0 = time.perf_counter()
    files = FIGURES[fig].function("draw")(result, base)
    return {"data": str(data), "figures": [str(p) for p in files], "computed": computed,
            "quick": quick, "wall_s": float(result.attrs["wall_s"]),
            "draw_s": time.perf_counter() - t0,
            "config_changed": result.config_resolved != resolved_config_text(exp.config)
            } | FIGURES[fig].function("headline")(result)


def build_figures(ids=(), *, quick: bool = False, force: bool = False, out=DEFAULT_OUT,
                  configs=CONFIGS, progress: bool = True) -> dict:
    """Build the figures ``ids`` (all when empty) into ``out``: per figure
    ``<fig>.h5`` from ``configs/<fig>.toml`` (computed only when missing or with
    ``force``), ``<fig>.png`` and ``<fig>.pdf``; ``quick``: the files' small-N
    variants, as ``<fig>.quick.*``. Returns {figure id: summary}; ``config_changed``
    marks a data file computed from another config than the current one."""
    return {fig: build_figure(fig, quick=quick, force=force, out=out, configs=configs,
                              progress=progress) for fig in check_ids(ids)}
