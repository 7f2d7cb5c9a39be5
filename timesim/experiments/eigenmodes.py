"""Spectral experiment kinds on the eigenmodes.

* ``mode_structure``: extended and localized modes of one model, with shapes;
* ``all_eigenvalues`` (Exp. 2): every eigenvalue of J, the non-oscillating ones too;
* ``extended_vs_n`` (Exp. 7): extended-mode count vs N, eigenvalue structure at
  several N, localized modes vs the uncoupled ones as N and f change;
* ``kernel_variants`` (Exp. 8): eigen verdict and analytic criterion per kernel;
* ``variant_modes`` (Exp. 10): standard vs Talmadge passive terms, eigenvalues and
  extended mode shapes;
* ``modes``: the dense modes with shapes of one model, as ``timesim modes --vectors``
  writes them (any family; BM and TM shapes for Neely-Kim).

Only existing solvers are called (timesim.solvers); this module
chooses parameters and packs results.
"""
from __future__ import annotations

import json
import tomllib

import numpy as np

from timesim.experiments import ExperimentResult
from timesim.experiments import Options

from timesim.constants import TWO_PI
DENSE_MAX_STATES = 1200  # dense eigenvalues up to this size of J, the fast path above


# --------------------------------------------------------------------------- helpers

def variant_config(config, **sections):
    """``config`` with whole keys replaced: ``variant_config(c, kernel={...},
    activity={"f": 0.5})`` merges each dict into that section (validated anew)."""
    from timesim.config.loader import dump_toml, load_config

    data = tomllib.loads(config.text)
    for name, table in sections.items():
        data.setdefault(name, {})
        if name == "kernel" and "type" in table:
            data[name] = {}          # a new kernel type: drop the old type's keys
        data[name].update(table)
    return load_config(text=dump_toml(data))


def pad(arrays, fill=np.nan) -> np.ndarray:
    """Stack 1-D arrays of different lengths into (n, max_len), padded with ``fill``."""
    arrays = [np.asarray(a) for a in arrays]
    width = max((a.size for a in arrays), default=0)
    dtype = np.result_type(*arrays) if arrays else float
    out = np.full((len(arrays), width), fill, dtype=dtype)
    for i, a in enumerate(arrays):
        out[i, :a.size] = a
    return out


def _n_states(model) -> int:
    from timesim.solvers.statespace import layout
    return layout(model).n_states


def _verdict(model):
    """(stable, max_growth, extended eigenvalues, method): dense eigenvalues when J is
    small; otherwise the fast path (every extended mode) plus the O(N) pole search for
    the localized modes, which the fast path alone only samples near its probes."""
    from timesim.solvers.eigen import modes, stability, stability_fast
    from timesim.solvers.poles import resonance_poles

    if _n_states(model) <= DENSE_MAX_STATES:
        md = modes(model)
        s = stability(md)
        return s.stable, s.max_growth, md.extended, "dense"
    s = stability_fast(model)
    poles, complete = resonance_poles(model, extended=s.extended)
    growth = max(s.max_growth, float(poles.real.max()))
    method = "fast + pole search" + ("" if complete else " (incomplete: < N modes found)")
    return s.stable and growth < 0, growth, s.extended, method


# --------------------------------------------------------------------------- Exp. 2

def all_eigenvalues(config, options: Options, progress) -> ExperimentResult:
    """All eigenvalues of the dense J (3N-1 for one exponential), split into
    oscillating (Im > 0), their conjugates and the non-oscillating (real) ones, with
    the uncoupled blocks' eigenvalues and the kernel decay rates for comparison."""
    from timesim.solvers.eigen import modes, stability, uncoupled_eigenvalues
    from timesim.model import design

    options.check_done()
    model = design(config)
    progress(0, 2)
    md = modes(model)
    s = stability(md)
    unc = uncoupled_eigenvalues(model)
    progress(1, 2)
    lam = md.eigenvalues
    real = np.abs(lam.imag) <= 1e-9 * np.abs(lam)
    lam_real = np.sort(lam[real].real)
    unc_all = unc.eigenvalues.ravel()
    unc_real = np.sort(unc_all[np.abs(unc_all.imag) <= 1e-9 * np.abs(unc_all)].real)
    progress(2, 2)
    datasets = {
        "x": (model.x, "m", "BM positions"),
        "w_res": (model.w_res, "rad/s", "resonance with activity"),
        "eigenvalues": (lam, "1/s", "all eigenvalues of J"),
        "extended": (md.extended, "1/s", "extended modes"),
        "localized": (md.localized, "1/s", "localized modes"),
        "real_eigenvalues": (lam_real, "1/s", "non-oscillating eigenvalues (Im = 0), sorted"),
        "uncoupled": (unc_all, "1/s", "all eigenvalues of the uncoupled local blocks"),
        "uncoupled_real": (unc_real, "1/s", "real eigenvalues of the uncoupled blocks"),
        "kernel_rates": (model.terms.r, "1/s", "kernel decay rates r_j(x), (m, N-1)"),
        "w_res_last": (model.w_res_last, "rad/s", "localized/extended split"),
    }
    summary = {"N": model.N, "n_states": int(lam.size),
               "n_oscillating": int(md.oscillating.size),
               "n_conjugate": int(np.count_nonzero(lam.imag < 0)),
               "n_real": int(lam_real.size), "n_extended": int(md.extended.size),
               "n_localized": int(md.localized.size),
               "real_min": float(lam_real.min()) if lam_real.size else None,
               "real_max": float(lam_real.max()) if lam_real.size else None,
               "max_growth_rate": s.max_growth, "stable": s.stable}
    return ExperimentResult(datasets, {"stable": s.stable}, summary)


# --------------------------------------------------------------------------- Exp. 7

def localized_deviation(model, lam_osc):
    """(localized modes, |Re lam - Re lam_u| (1/s)) for each localized mode and the
    uncoupled resonant eigenvalue lam_u nearest in Im."""
    from timesim.solvers.eigen import uncoupled_eigenvalues

    loc = lam_osc[lam_osc.imag > model.w_res_last]
    unc = uncoupled_eigenvalues(model).resonant
    unc = unc[np.argsort(unc.imag)]
    j = np.clip(np.searchsorted(unc.imag, loc.imag), 1, unc.size - 1)
    j = np.where(np.abs(unc[j - 1].imag - loc.imag) < np.abs(unc[j].imag - loc.imag), j - 1, j)
    return loc, np.abs(loc.real - unc[j].real)


def extended_vs_n(config, options: Options, progress) -> ExperimentResult:
    """Extended-mode count vs N (fast path; dense cross-check at small N) for each f;
    localized modes' deviation from the uncoupled ones vs N and f; all oscillating
    eigenvalues (pole search) at the structure sizes for the config's f."""
    from timesim.solvers.eigen import (local_growth, modes, stability_fast,
                                       uncoupled_eigenvalues)
    from timesim.solvers.poles import resonance_poles
    from timesim.model import design

    n_sweep = options.take("n_sweep", [20, 30, 50, 100, 200, 300, 500, 1000], kind=int,
                           lo=4, hi=20000)
    n_structure = options.take("n_structure", [30, 100, 300, 1000, 4000], kind=int,
                               lo=4, hi=20000)
    f_values = options.take("f_values", [0.01, 0.5, 0.99], lo=0.0, hi=1.5)
    dense_max_n = options.take("dense_max_n", 300, kind=int, lo=0, hi=2000)
    options.check_done()
    f_config = config.activity.f
    total = len(n_sweep) * len(f_values) + len(n_structure)
    done = 0
    n_ext = np.zeros((len(f_values), len(n_sweep)), int)
    n_ext_dense = np.full((len(f_values), len(n_sweep)), -1, int)
    dev_median = np.full((len(f_values), len(n_sweep)), np.nan)
    dev_p90 = np.full((len(f_values), len(n_sweep)), np.nan)
    unc_rate = np.full((len(f_values), len(n_sweep)), np.nan)
    complete = np.zeros((len(f_values), len(n_sweep)), bool)
    for i, f in enumerate(f_values):
        for j, n in enumerate(n_sweep):
            m = design(variant_config(config, model={"N": n}, activity={"f": f}))
            fast = stability_fast(m)
            n_ext[i, j] = fast.n_extended
            if n <= dense_max_n:
                n_ext_dense[i, j] = modes(m).extended.size
            lam, complete[i, j] = resonance_poles(m, extended=fast.extended)
            _, dev = localized_deviation(m, lam)
            dev_median[i, j], dev_p90[i, j] = np.median(dev), np.quantile(dev, 0.9)
            unc_rate[i, j] = np.median(np.abs(local_growth(m)))
            done += 1
            progress(done, total)
    structure, unc, splits, struct_complete = [], [], [], []
    for n in n_structure:
        m = design(variant_config(config, model={"N": n}))
        lam, ok = resonance_poles(m)
        structure.append(lam)
        unc.append(np.sort_complex(uncoupled_eigenvalues(m).resonant))
        splits.append(m.w_res_last)
        struct_complete.append(ok)
        done += 1
        progress(done, total)
    datasets = {
        "n_sweep": (np.array(n_sweep), "1", "grid sizes N of the count sweep"),
        "f_values": (np.array(f_values, float), "1", "fraction of friction cancelled"),
        "n_extended": (n_ext, "1", "extended modes (fast path), (n_f, n_N)"),
        "n_extended_dense": (n_ext_dense, "1", "same from dense eig; -1 where not run"),
        "localized_dev_median": (dev_median, "1/s", "median over localized modes of "
                                 "|Re lam - Re lam_unc|, lam_unc the uncoupled resonant "
                                 "eigenvalue nearest in Im, (n_f, n_N)"),
        "localized_dev_p90": (dev_p90, "1/s", "90th percentile of the same"),
        "uncoupled_decay": (unc_rate, "1/s", "median local decay rate |Im Z(w_res)| / "
                            "(2 w_res), (1 - f) xi / 2 for C_100f"),
        "poles_complete": (complete, "", "all N oscillating modes found, (n_f, n_N)"),
        "n_structure": (np.array(n_structure), "1", "grid sizes of the structure panels"),
        "structure": (pad(structure, np.nan + 0j), "1/s",
                      "oscillating eigenvalues per structure N (NaN-padded)"),
        "structure_uncoupled": (pad(unc, np.nan + 0j), "1/s",
                                "uncoupled resonant eigenvalues per structure N"),
        "structure_w_res_last": (np.array(splits), "rad/s", "split per structure N"),
        "structure_complete": (np.array(struct_complete), "", "all N modes found"),
        "f_structure": (f_config, "1", "f of the structure panels"),
    }
    summary = {"n_sweep": list(n_sweep), "f_values": list(f_values),
               "n_extended": n_ext.tolist(), "n_extended_dense": n_ext_dense.tolist(),
               "localized_dev_median_per_s": dev_median.tolist(),
               "n_structure": list(n_structure),
               "structure_n_oscillating": [int(s.size) for s in structure],
               "structure_complete": [bool(c) for c in struct_complete]}
    return ExperimentResult(datasets, {}, summary)


# --------------------------------------------------------------------------- Exp. 8

def _kernel_table(v, i):
    if not isinstance(v.get("kernel"), dict) or not isinstance(v.get("label"), str):
        raise ValueError(f"experiment.variants[{i}] = {v!r}: needs label (string) and "
                         "kernel (a kernel table); optional f (number)")
    extra = set(v) - {"label", "kernel", "f"}
    if extra:
        raise ValueError(f"experiment.variants[{i}]: unknown key {sorted(extra)[0]!r}; "
                         "allowed: f, kernel, label")
    return v


def kernel_variants(config, options: Options, progress) -> ExperimentResult:
    """Per kernel variant (``variants``: label, kernel table, optional f): the eigen
    verdict (dense for small J, fast path otherwise), the analytic criterion per
    point, and Xi_net(x0, w) for 0 < w < 1.5 w_res(x0)."""
    from timesim.solvers.freqdomain import net_friction_map, stability_criterion
    from timesim.model import design

    default = [{"label": "zero derivative (1, 2)",
                "kernel": {"type": "zero_derivative", "alpha1": 1.0, "alpha2": 2.0}}]
    variants = options.take("variants", default, kind=dict)
    x0_mm = options.take("x0_mm", 25.0, lo=0.0, hi=1e3)
    n_w = options.take("n_freq", 400, kind=int, lo=10, hi=100000)
    options.check_done()
    configs = [variant_config(config, kernel=v["kernel"],
                              activity={"f": v.get("f", config.activity.f)})
               for i, v in enumerate(_kernel_table(v, i) for i, v in enumerate(variants))]
    rows = {k: [] for k in ("stable", "max_growth", "method", "n_ext", "n_ext_unstable",
                            "crit", "crit_any", "xi_curve", "ext", "C")}
    x = w_axis = None
    for i, cfg in enumerate(configs):
        m = design(cfg)
        x = m.x
        stable, growth, ext, method = _verdict(m)
        crit, _ = stability_criterion(m)
        n0 = int(np.abs(m.x - 1e-3 * x0_mm).argmin())
        u = np.linspace(0, 1.5, n_w + 1)[1:]
        w_axis = u
        xi = net_friction_map(m, u * m.w_res[n0])[:, n0]
        for key, val in (("stable", stable), ("max_growth", growth), ("method", method),
                         ("n_ext", ext.size), ("n_ext_unstable", int(np.sum(ext.real >= 0))),
                         ("crit", crit), ("crit_any", bool(crit.any())), ("xi_curve", xi),
                         ("ext", ext), ("C", m.C)):
            rows[key].append(val)
        progress(i + 1, len(configs))
    labels = [v["label"] for v in variants]
    datasets = {
        "x": (x, "m", "BM positions"),
        "stable": (np.array(rows["stable"]), "", "eigen verdict per variant"),
        "max_growth_rate": (np.array(rows["max_growth"]), "1/s", "max Re lambda found"),
        "n_unstable_extended": (np.array(rows["n_ext_unstable"]), "1",
                                "extended modes with Re lambda >= 0"),
        "criterion_unstable": (np.array(rows["crit"]), "",
                               "analytic criterion per point: Im Z < 0 below w_res, (n, N-1)"),
        "extended": (pad(rows["ext"], np.nan + 0j), "1/s", "extended modes per variant"),
        "C": (np.array(rows["C"]), "1", "C(x) per variant"),
        "xi_w_over_w_res": (w_axis, "1", "w / w_res(x0) of the Xi_net curves"),
        "net_friction_x0": (np.array(rows["xi_curve"]), "1", "Xi_net(x0, w) per variant"),
        "x0": (1e-3 * x0_mm, "m", "position of the Xi_net curves"),
    }
    summary = {"labels": labels, "method": rows["method"], "stable": rows["stable"],
               "max_growth_rate": rows["max_growth"],
               "n_unstable_extended": rows["n_ext_unstable"],
               "criterion_unstable": rows["crit_any"],
               "criterion_n_points": [int(c.sum()) for c in rows["crit"]],
               "criterion_agrees_extended": [(n > 0) == c for n, c in
                                             zip(rows["n_ext_unstable"], rows["crit_any"])]}
    return ExperimentResult(datasets, {"labels": json.dumps(labels)}, summary)


# --------------------------------------------------------------------------- Exp. 10

def variant_modes(config, options: Options, progress) -> ExperimentResult:
    """Dense modes with shapes of the config's model for each passive variant in
    ``variants`` (default standard and talmadge): eigenvalues, the ``n_shapes``
    lowest extended mode shapes, w_res_pas(x) and xi(x)."""
    from timesim.solvers.eigen import modes, stability
    from timesim.model import design

    names = options.take("variants", ["standard", "talmadge"], kind=str)
    n_shapes = options.take("n_shapes", 4, kind=int, lo=0, hi=100)
    options.check_done()
    cfgs = [variant_config(config, model={"variant": v}) for v in names]
    out = {k: [] for k in ("lam", "ext", "loc", "shapes", "w_pas", "xi", "w_res", "C",
                           "split", "growth", "stable")}
    x = None
    for i, cfg in enumerate(cfgs):
        m = design(cfg)
        x = m.x
        md = modes(m, vectors=True)
        s = stability(md)
        k = min(n_shapes, md.extended.size)
        shapes = np.full((n_shapes, m.x.size), np.nan + 0j)
        shapes[:k] = md.shapes[:k]
        for key, val in (("lam", md.eigenvalues), ("ext", md.extended),
                         ("loc", md.localized), ("shapes", shapes), ("w_pas", m.w_pas),
                         ("xi", m.xi), ("w_res", m.w_res), ("C", m.C),
                         ("split", m.w_res_last), ("growth", s.max_growth),
                         ("stable", s.stable)):
            out[key].append(val)
        progress(i + 1, len(cfgs))
    datasets = {
        "x": (x, "m", "BM positions"),
        "eigenvalues": (pad(out["lam"], np.nan + 0j), "1/s", "all eigenvalues per variant"),
        "extended": (pad(out["ext"], np.nan + 0j), "1/s", "extended modes per variant"),
        "localized": (pad(out["loc"], np.nan + 0j), "1/s", "localized modes per variant"),
        "extended_shapes": (np.array(out["shapes"]), "1", "h of the lowest extended "
                            "modes, max |h| = 1, (n_variants, n_shapes, N-1)"),
        "w_pas": (np.array(out["w_pas"]), "rad/s", "passive resonance per variant"),
        "xi": (np.array(out["xi"]), "1/s", "local friction per variant"),
        "w_res": (np.array(out["w_res"]), "rad/s", "resonance with activity"),
        "C": (np.array(out["C"]), "1", "C(x) per variant"),
        "w_res_last": (np.array(out["split"]), "rad/s", "split per variant"),
        "max_growth_rate": (np.array(out["growth"]), "1/s", "per variant"),
    }
    summary = {"variants": names, "n_extended": [int(e.size) for e in out["ext"]],
               "extended_hz": [(e.imag / TWO_PI).tolist() for e in out["ext"]],
               "max_growth_rate": out["growth"], "stable": out["stable"]}
    return ExperimentResult(datasets, {"labels": json.dumps(names)}, summary)


def modes_with_shapes(config, options: Options, progress) -> ExperimentResult:
    """The datasets and summary of ``timesim modes CONFIG --vectors`` (dense, with
    shapes) as an experiment result; no options."""
    from timesim.commands.modes import compute_modes

    options.check_done()
    progress(0, 1)
    o = compute_modes(config, vectors=True)
    progress(1, 1)
    return ExperimentResult(o.datasets, dict(o.attrs), o.summary)


def _nearest(values: np.ndarray, targets) -> np.ndarray:
    """Index of the entry of ``values`` nearest to each target."""
    return np.array([int(np.abs(values - t).argmin()) for t in targets], dtype=int)


def mode_structure(config, options: Options, progress) -> ExperimentResult:
    """All eigenvalues (dense), the uncoupled ones, selected mode shapes and the
    net-friction map Xi_net(x, w) with the resonance line (paper Figs. 2-3).

    Options: ``localized_hz`` (list, Hz) picks the localized modes nearest these
    frequencies; ``n_extended`` the lowest extended modes shown; ``map_f_min_hz``,
    ``map_f_max_hz``, ``map_n_freq`` the log-spaced frequency grid of the map.
    """
    from timesim.solvers.eigen import modes, stability, uncoupled_eigenvalues
    from timesim.solvers.freqdomain import net_friction_map
    from timesim.model import design

    localized_hz = options.take("localized_hz", [1000.0, 10000.0], lo=1.0, hi=1e6)
    n_extended = options.take("n_extended", 2, kind=int, lo=0, hi=100)
    f_lo = options.take("map_f_min_hz", 20.0, lo=1e-3, hi=1e6)
    f_hi = options.take("map_f_max_hz", 25000.0, lo=1e-3, hi=1e6)
    n_freq = options.take("map_n_freq", 400, kind=int, lo=2, hi=100000)
    options.check_done()
    if not f_lo < f_hi:
        raise ValueError(f"experiment.map_f_min_hz = {f_lo} must be below "
                         f"experiment.map_f_max_hz = {f_hi}")
    model = design(config)
    progress(0, 3)
    md = modes(model, vectors=True)
    s = stability(md)
    progress(1, 3)
    n_ext = md.extended.size
    loc_pick = n_ext + _nearest(md.localized.imag / TWO_PI, localized_hz) \
        if md.localized.size else np.zeros(0, int)
    ext_pick = np.arange(min(n_extended, n_ext))
    pick = np.concatenate([ext_pick, loc_pick]).astype(int)
    unc = uncoupled_eigenvalues(model)
    progress(2, 3)
    f_map = np.geomspace(f_lo, f_hi, n_freq)
    xi_net = net_friction_map(model, TWO_PI * f_map)
    progress(3, 3)
    datasets = {
        "x": (model.x, "m", "BM positions x_1..x_{N-1}"),
        "eigenvalues": (md.eigenvalues, "1/s", "all eigenvalues of J"),
        "extended": (md.extended, "1/s", "extended modes, 0 < Im <= w_res_last, by Im"),
        "localized": (md.localized, "1/s", "localized modes, Im > w_res_last, by Im"),
        "uncoupled": (unc.oscillating, "1/s", "oscillating eigenvalues of the uncoupled "
                      "local blocks (no fluid coupling)"),
        "w_res": (model.w_res, "rad/s", "resonance with activity, Re Z(x, w_res) = 0"),
        "w_res_last": (model.w_res_last, "rad/s", "localized/extended split"),
        "shape_eigenvalues": (md.oscillating[pick], "1/s", "eigenvalues of the shapes"),
        "shape_extended": (pick < n_ext, "", "True where the shape is an extended mode"),
        "shapes": (md.shapes[pick], "1", "h-part of the eigenvector, max |h| = 1, "
                   "(n_shapes, N-1)"),
        "map_freq": (f_map, "Hz", "frequency axis of the net-friction map"),
        "net_friction": (xi_net, "1", "Xi_net(x, w) = Im Z / (xi w), (n_freq, N-1)"),
        "max_growth_rate": (s.max_growth, "1/s", "max Re lambda over oscillating modes"),
    }
    summary = {"N": model.N, "n_localized": int(md.localized.size), "n_extended": int(n_ext),
               "max_growth_rate": s.max_growth, "stable": s.stable,
               "shape_hz": md.oscillating[pick].imag / TWO_PI}
    return ExperimentResult(datasets, {"stable": s.stable}, summary)
