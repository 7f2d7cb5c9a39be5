"""Phase-diagram kinds (timesim.experiments.stability) on small grids: the fast-path verdict
stored per point against the dense eigen solver, the Xi_net curves against the C_100f
identity Xi_net(x, w_res) = 1 - f, the OW factor, and option errors."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from timesim.config.loader import load_config
from timesim.solvers.eigen import modes, stability, stability_fast
from timesim.experiments import load_experiment, run_experiment
from timesim.model import design

SMALL = """
[experiment]
kind = "{kind}"
families = ["zero_derivative", "exponential"]
f = [0.5, 0.99]
alpha1 = "0.5,1,2"
alpha2 = "0.5,1,2"
alpha = "0.5:2:3:log"
curve_n_freq = 50
selected = [{{kernel = "zero_derivative", alpha1 = 1.0, alpha2 = 2.0, f = 0.99}},
            {{kernel = "exponential", alpha = 1.5, f = 0.5}}]
{extra}
[model]
N = 40
[activity]
type = "cancel"
"""


def _run(tmp_path, kind="phase_diagram", extra=""):
    p = tmp_path / "e.toml"
    p.write_text(SMALL.format(kind=kind, extra=extra))
    out = tmp_path / "r.h5"
    run_experiment(load_experiment(p), out)
    with h5py.File(out) as f:
        return {k: f[k][()] for k in f if k not in ("config", "config_resolved")}, \
            dict(f.attrs)


def _model(family, alphas, f, xi_ow=500.0):
    kern = "\n".join(f"{k} = {v!r}" for k, v in alphas.items())
    return design(load_config(text=f'[model]\nN = 40\nxi_ow = {xi_ow!r}\n[kernel]\n'
                              f'type = "{family}"\n{kern}\n[activity]\ntype = "cancel"\n'
                              f'f = {f!r}\n'))


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("phase"))


def test_verdicts_match_dense_eigenvalues(result):
    """Every stored verdict equals the dense decomposition's: stable flag, the largest
    growth rate of the extended modes (the fast path finds all of them), and the
    count of unstable extended modes."""
    d, _ = result
    cases = [("zero_derivative", {"alpha1": a1, "alpha2": a2}, (i, j, k))
             for i, _ in enumerate(d["f"]) for j, a1 in enumerate(d["zero_derivative_alpha1"])
             for k, a2 in enumerate(d["zero_derivative_alpha2"])]
    cases += [("exponential", {"alpha": a}, (i, j))
              for i, _ in enumerate(d["f"]) for j, a in enumerate(d["exponential_alpha"])]
    n_stable = 0
    for fam, alphas, idx in cases:
        if len(set(alphas.values())) < len(alphas):    # alpha1 = alpha2: no kernel
            assert np.isnan(d[f"{fam}_stable"][idx])
            continue
        md = modes(_model(fam, {k: float(v) for k, v in alphas.items()}, float(d["f"][idx[0]])))
        s = stability(md)
        assert d[f"{fam}_stable"][idx] == float(s.stable)
        n_stable += s.stable
        ext = md.extended.real
        assert d[f"{fam}_max_extended_growth"][idx] == pytest.approx(ext.max(), rel=1e-7,
                                                                      abs=1e-9)
        assert d[f"{fam}_n_unstable_extended"][idx] == np.count_nonzero(ext >= 0)
    assert 0 < n_stable < len(cases)   # the grid shows both phases


def test_two_rate_kernels_are_symmetric(result):
    """Swapping alpha1 and alpha2 multiplies the zero-derivative kernel by the constant
    -(r1/r2)^2, which C_100f absorbs: the model and so its verdict are unchanged. On
    the diagonal the kernel vanishes and no model exists (NaN)."""
    d, _ = result
    for k in ("stable", "max_growth_rate", "criterion_n_points"):
        v = d[f"zero_derivative_{k}"]
        assert np.isnan(np.diagonal(v, axis1=1, axis2=2)).all()
        np.testing.assert_allclose(v, np.swapaxes(v, 1, 2), rtol=1e-6, atol=1e-9)


def test_net_friction_curves(result):
    """Xi_net(x0, w_res(x0)) = 1 - f for C_100f; Xi_net -> 1 (passive) far above
    resonance; the stored verdicts of the selected points are those of the model."""
    d, attrs = result
    sel = json.loads(attrs["selected"])
    np.testing.assert_allclose(d["curve_at_resonance"], 1 - d["selected_f"], atol=1e-9)
    assert d["curve_net_friction"].shape == (2, 50)
    assert abs(d["curve_x0"] - 0.025) <= 0.035 / 40 / 2 + 1e-12
    for s, stable in zip(sel, d["selected_stable"]):
        alphas = {k: s[k] for k in ("alpha1", "alpha2", "alpha") if k in s}
        assert stable == float(stability_fast(_model(s["kernel"], alphas, s["f"])).stable)


def test_ow_friction_raises_xi_ow(tmp_path):
    """The ow_friction kind multiplies xi_ow: its stored eigenvalues are those of models
    built with xi_ow = 500 1/s (baseline) and 100 x 500 1/s."""
    d, attrs = _run(tmp_path, "ow_friction")
    assert attrs["xi_ow"] == pytest.approx(5e4) and attrs["xi_ow_base"] == 500.0
    for key, xi_ow in (("eig_base", 500.0), ("eig_raised", 5e4)):
        ref = stability_fast(_model("zero_derivative", {"alpha1": 1.0, "alpha2": 2.0}, 0.99,
                                    xi_ow=xi_ow))
        got = d[key][0]
        np.testing.assert_allclose(got[np.isfinite(got)],
                                   np.concatenate([ref.extended, ref.localized]), rtol=1e-9)


@pytest.mark.parametrize("extra, match", [
    ('families = ["cubic"]', r"experiment.families = \['cubic'\]"),
    ('x0_m = 0.05', r"experiment.x0_m = 0.05: must be inside the BM"),
    ('selected = [{kernel = "exponential", alpha1 = 1.0, f = 0.9}]', r"needs exactly the keys"),
    ('alpha = "0:1:3:log"', r"log axis needs start and stop > 0"),
    ('workers = -1', r"experiment.workers = -1"),
])
def test_bad_options(tmp_path, extra, match):
    text = SMALL.format(kind="phase_diagram", extra="")
    key = extra.split(" =")[0]
    lines = [ln for ln in text.splitlines() if not ln.startswith(key + " =")
             and not (key == "selected" and ln.startswith("            {"))]
    p = tmp_path / "e.toml"
    p.write_text("\n".join(lines).replace("[model]", extra + "\n[model]"))
    with pytest.raises(ValueError, match=match):
        run_experiment(load_experiment(p), tmp_path / "r.h5")
    assert not (tmp_path / "r.h5").exists()
