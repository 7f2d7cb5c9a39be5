"""``timesim paper --quick``: every figure's data file holds what its panels show
(recomputed here from the stored eigenvalues, the split and the config, or with the
dense eigenvalues of J), the JSON keys, redraw without recompute, ``--force``, and
the unknown-id error."""
from __future__ import annotations

import hashlib
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

from timesim.cli.main import main
from timesim.config.loader import load_config
from timesim.constants import TWO_PI
from timesim.files.results import read_result
from timesim.model import design
from timesim.paper import FIGURES
from timesim.paper.build import build_figures
from timesim.solvers.statespace import jacobian

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "runs" / "paper"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(output folder, JSON summary) of ``timesim paper --quick --json``, all figures."""
    out = tmp_path_factory.mktemp("paper")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["paper", "--quick", "--json", "--out", str(out)]) == 0
    return out, json.loads(buf.getvalue())


def data(built, fig):
    return read_result(built[0] / f"{fig}.quick.h5")


def dense_oscillating(result, *overrides):
    """Oscillating eigenvalues (Im > 0) of the dense J of the file's config with
    ``overrides`` (``section.key=value``) applied, and that model."""
    m = design(load_config(text=result.config_resolved, overrides=overrides))
    lam = sla.eigvals(jacobian(m)[0])
    return lam[lam.imag > 0], m


def test_every_figure_is_built_with_its_files(built):
    out, s = built
    assert list(s) == list(FIGURES)
    for fig, v in s.items():
        assert v["computed"] and v["quick"] and not v["config_changed"]
        assert Path(v["data"]) == out / f"{fig}.quick.h5"
        assert sorted(Path(p).name for p in v["figures"]) == [f"{fig}.quick.pdf",
                                                              f"{fig}.quick.png"]
        assert all(Path(p).stat().st_size > 5000 for p in v["figures"])


def test_json_keys(built):
    s = built[1]
    assert {"n_extended", "n_localized", "extended_hz", "extended_growth_rate",
            "lowest_extended_place_m", "max_growth_rate"} <= set(s["fig2"])
    assert {"extended_hz", "extended_growth_rate", "w_res_pas_L_hz"} <= set(s["talmadge"])
    pairs = s["a2"]["extended_count"]
    assert all(isinstance(p, list) and len(p) == 2 for p in pairs)


def test_fig2_classes_shapes_and_place(built):
    r = data(built, "fig2")
    s = built[1]["fig2"]
    lam, m = dense_oscillating(r)
    split = float(r["w_res_last"])
    assert split == pytest.approx(m.w_res[-1], rel=1e-12)
    ext = np.sort_complex(lam[lam.imag <= split])
    assert s["n_extended"] == ext.size == r["extended"].size
    assert s["n_localized"] == lam.size - ext.size == r["localized"].size
    assert lam.size == m.N                       # N - 1 BM segments and the OW
    ext = ext[np.argsort(ext.imag)]
    np.testing.assert_allclose(np.array(s["extended_hz"]), ext.imag / TWO_PI, rtol=1e-7)
    np.testing.assert_allclose(np.array(s["extended_growth_rate"]), ext.real, atol=1e-6)
    assert s["max_growth_rate"] == pytest.approx(lam.real.max(), abs=1e-6)
    p = load_config(text=r.config_resolved).model
    assert s["lowest_extended_place_m"] == pytest.approx(
        math.log(p.w0 / ext[0].imag) / p.k, rel=1e-9)
    assert s["lowest_extended_place_m"] > p.L    # resonant only past the end
    assert r["uncoupled"].size == m.N - 1        # one oscillating root per segment
    # panel B: two lowest extended modes, then the localized ones nearest 1 and 10 kHz
    shown = np.atleast_1d(r["shape_eigenvalues"])
    np.testing.assert_allclose(shown[:2], ext[:2], rtol=1e-7)
    loc = lam[lam.imag > split]
    for target, got in zip((1000.0, 10000.0), shown[2:]):
        best = loc[np.abs(loc.imag / TWO_PI - target).argmin()]
        assert got == pytest.approx(best, rel=1e-7)
    assert np.allclose(np.abs(r["shapes"]).max(axis=1), 1.0)
    assert r["net_friction"].shape == (r["map_freq"].size, m.N - 1)


def test_a1_counts(built):
    r = data(built, "a1")
    s = built[1]["a1"]
    n = int(r.attrs["N"])
    assert s["n_eigenvalues"] == 3 * n - 1 and s["n_oscillating"] == n
    assert s["n_real"] == n - 1 and s["real_max"] < 0
    lam = np.atleast_1d(r["eigenvalues"])
    J = jacobian(design(load_config(text=r.config_resolved)))[0]
    assert lam.sum().real == pytest.approx(np.trace(J), rel=1e-8)


def test_a2_counts_are_the_dense_counts(built):
    r = data(built, "a2")
    pairs = built[1]["a2"]["extended_count"]
    assert [p[0] for p in pairs] == [10, 20, 30, 50]
    for n, count in pairs:
        lam, m = dense_oscillating(r, f"model.N={n}")
        assert count == np.count_nonzero(lam.imag <= m.w_res_last), n
    # the N = 30 panel shows as many extended modes as the count at N = 30
    row = np.atleast_2d(r["structure"])[0]
    row = row[np.isfinite(row)]
    assert np.count_nonzero(row.imag <= float(r["structure_w_res_last"][0])) == \
        dict(map(tuple, pairs))[30]
    assert r.config_resolved.count('type = "exponential"') == 1


@pytest.mark.parametrize("fig, cases", [("a3", [(40, 0.99), (120, 0.99)]),
                                        ("a4", [(60, 0.01), (60, 0.5), (60, 0.99)])])
def test_localized_vs_uncoupled(built, fig, cases):
    r = data(built, fig)
    s = built[1][fig]["cases"]
    assert [(c["N"], c["f"]) for c in s] == cases
    xi = load_config(text=r.config_resolved).model.xi
    for i, (n, f) in enumerate(cases):
        lam = np.atleast_2d(r["oscillating"])[i]
        lam = lam[np.isfinite(lam)]
        unc = np.atleast_2d(r["uncoupled"])[i]
        unc = unc[np.isfinite(unc)]
        ref, m = dense_oscillating(r, f"model.N={n}", f"activity.f={f}")
        assert lam.size == ref.size == n and unc.size == n - 1 and s[i]["complete"]
        # every stored eigenvalue (pole search or dense) is an eigenvalue of J
        dist = np.abs(lam[:, None] - ref[None, :]).min(axis=1)
        assert np.all(dist <= 1e-6 * np.abs(lam)), dist.max()
        split = float(r["w_res_last"][i])
        assert s[i]["n_extended"] == np.count_nonzero(ref.imag <= split)
        loc = lam[lam.imag > split]
        near = unc[np.abs(loc.imag[:, None] - unc.imag[None, :]).argmin(axis=1)]
        assert s[i]["localized_dev_median_per_s"] == pytest.approx(
            np.median(np.abs(loc.real - near.real)), rel=1e-9)
        assert float(r["uncoupled_decay"][i]) == pytest.approx((1 - f) * xi / 2, rel=1e-6)
    if fig == "a3":
        assert [c["route"] for c in s] == ["dense", "pole search"]


def test_talmadge(built):
    r = data(built, "talmadge")
    s = built[1]["talmadge"]
    names = json.loads(r.attrs["labels"])
    assert names == ["talmadge", "standard"]
    counts = []
    for i, name in enumerate(names):
        lam, m = dense_oscillating(r, f'model.variant="{name}"')
        split = float(r["w_res_last"][i])
        counts.append(int(np.count_nonzero(lam.imag <= split)))
    assert s["n_extended"] == counts[0] and s["standard_n_extended"] == counts[1]
    assert counts[0] < counts[1]
    p = load_config(text=r.config_resolved).model
    # w_res_pas one grid step beyond the last point x_{N-1} = L - dx
    w_last = r["w_pas"][:, -1]
    step = math.exp(-p.k * p.L / p.N)
    assert s["w_res_pas_L_hz"] == pytest.approx(((w_last[0] - p.w1) * step + p.w1)
                                                / TWO_PI, rel=1e-9)
    assert s["standard_w_res_pas_L_hz"] == pytest.approx(w_last[1] * step / TWO_PI,
                                                         rel=1e-9)


def test_neely_kim_classes(built):
    r = data(built, "neely_kim")
    s = built[1]["neely_kim"]
    osc = np.atleast_1d(r["oscillating"])
    split = float(r["w_res_last"])
    n_ext = int(r["n_extended"])
    assert s["n_extended"] == n_ext == np.count_nonzero(osc.imag <= split)
    assert s["lowest_localized_hz"] == pytest.approx(osc[n_ext].imag / TWO_PI)
    assert osc[n_ext].imag > split
    assert r["shapes"].shape == r["tm_shapes"].shape == (osc.size, int(r.attrs["N"]) - 1)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_redraw_does_not_recompute_and_force_does(tmp_path):
    first = build_figures(["a1"], quick=True, out=tmp_path, progress=False)["a1"]
    h5 = Path(first["data"])
    before = (h5.stat().st_mtime_ns, h5.stat().st_ino, _digest(h5))
    png = Path(first["figures"][0])
    png.unlink()
    again = build_figures(["a1"], quick=True, out=tmp_path, progress=False)["a1"]
    assert not again["computed"] and png.exists()
    assert (h5.stat().st_mtime_ns, h5.stat().st_ino, _digest(h5)) == before
    assert again["wall_s"] == first["wall_s"]
    forced = build_figures(["a1"], quick=True, force=True, out=tmp_path,
                           progress=False)["a1"]
    assert forced["computed"]
    assert h5.stat().st_ino != before[1] and _digest(h5) != before[2]


def test_a_changed_config_is_reported(tmp_path):
    configs = tmp_path / "configs"
    configs.mkdir()
    shutil.copy(CONFIGS / "a1.toml", configs)
    out = tmp_path / "out"
    build_figures(["a1"], quick=True, out=out, configs=configs, progress=False)
    text = (configs / "a1.toml").read_text().replace('quick = ["model.N=150"]',
                                                     'quick = ["model.N=60"]')
    (configs / "a1.toml").write_text(text)
    s = build_figures(["a1"], quick=True, out=out, configs=configs, progress=False)["a1"]
    assert s["config_changed"] and not s["computed"] and s["n_oscillating"] == 150


def test_unknown_figure_is_refused(tmp_path, capsys):
    assert main(["paper", "fig2", "nope", "--quick", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown figure 'nope'" in err and all(f in err for f in FIGURES)
    assert not any(tmp_path.iterdir())
