"""Experiment kind ``uncoupled_comparison``: the oscillating eigenvalues of J beside the
uncoupled oscillators' roots, for every (N, f) of ``n_values`` x ``f_values``.

Per case the eigenvalues come from the dense J when it has at most
``dense_max_states`` states, else from the O(N) pole search (the fast path for the
extended modes, Newton for the localized ones; ``complete`` false when fewer than N
modes were found). Each localized mode is paired with the uncoupled resonant root
nearest in Im; the distance of their growth rates (1/s) measures how far the fluid
coupling moves it.
"""
from __future__ import annotations

import time

import numpy as np

from timesim.experiments import ExperimentResult, Options
from timesim.experiments.eigenmodes import localized_deviation, pad, variant_config


def _oscillating(model, dense_max_states: int):
    """(oscillating eigenvalues by Im (1/s), complete, route)."""
    from timesim.solvers.eigen import modes, stability_fast
    from timesim.solvers.poles import resonance_poles
    from timesim.solvers.statespace import layout

    if layout(model).n_states <= dense_max_states:
        return modes(model).oscillating, True, "dense"
    lam, complete = resonance_poles(model, extended=stability_fast(model).extended)
    return lam[np.argsort(lam.imag)], bool(complete), "pole search"


def uncoupled_comparison(config, options: Options, progress) -> ExperimentResult:
    """Oscillating eigenvalues, uncoupled resonant roots, the split w_res_last and the
    localized modes' growth-rate distance from their uncoupled roots per (N, f)."""
    from timesim.model import design
    from timesim.solvers.eigen import local_growth, uncoupled_eigenvalues

    n_values = options.take("n_values", [300, 1000], kind=int, lo=4, hi=20000)
    f_values = options.take("f_values", [config.activity.f], lo=0.0, hi=1.5)
    dense_max = options.take("dense_max_states", 1200, kind=int, lo=0, hi=100000)
    options.check_done()
    cases = [(n, f) for n in n_values for f in f_values]
    rows = {k: [] for k in ("lam", "unc", "split", "complete", "route", "median", "p90",
                            "decay", "n_ext", "wall")}
    for i, (n, f) in enumerate(cases):
        t0 = time.perf_counter()
        m = design(variant_config(config, model={"N": n}, activity={"f": f}))
        lam, complete, route = _oscillating(m, dense_max)
        unc = uncoupled_eigenvalues(m).resonant
        _, dev = localized_deviation(m, lam)
        for key, val in (("lam", lam), ("unc", unc[np.argsort(unc.imag)]),
                         ("split", m.w_res_last), ("complete", complete), ("route", route),
                         ("median", np.median(dev)), ("p90", np.quantile(dev, 0.9)),
                         ("decay", np.median(np.abs(local_growth(m)))),
                         ("n_ext", int(np.count_nonzero(lam.imag <= m.w_res_last))),
                         ("wall", time.perf_counter() - t0)):
            rows[key].append(val)
        progress(i + 1, len(cases))
    datasets = {
        "case_N": (np.array([c[0] for c in cases]), "1", "grid size N per case"),
        "case_f": (np.array([c[1] for c in cases], float), "1", "f of C_100f per case"),
        "oscillating": (pad(rows["lam"], np.nan + 0j), "1/s",
                        "oscillating eigenvalues (Im > 0) by Im per case, NaN-padded"),
        "uncoupled": (pad(rows["unc"], np.nan + 0j), "1/s",
                      "uncoupled resonant root of each BM point by Im per case, NaN-padded"),
        "w_res_last": (np.array(rows["split"]), "rad/s", "localized/extended split per case"),
        "complete": (np.array(rows["complete"]), "", "all N oscillating modes found"),
        "localized_dev_median": (np.array(rows["median"]), "1/s",
                                 "median over localized modes of |Re lam - Re lam_unc|"),
        "localized_dev_p90": (np.array(rows["p90"]), "1/s", "90th percentile of the same"),
        "uncoupled_decay": (np.array(rows["decay"]), "1/s",
                            "median local decay rate |Im Z(w_res)| / (2 w_res)"),
        "case_wall_s": (np.array(rows["wall"]), "s", "wall time per case"),
    }
    summary = {"case_N": [c[0] for c in cases], "case_f": [c[1] for c in cases],
               "route": rows["route"], "complete": rows["complete"],
               "n_extended": rows["n_ext"],
               "n_oscillating": [int(lam.size) for lam in rows["lam"]],
               "localized_dev_median_per_s": rows["median"], "case_wall_s": rows["wall"]}
    return ExperimentResult(datasets, {"routes": ",".join(rows["route"])}, summary)
