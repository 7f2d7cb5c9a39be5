"""Experiments: the framework's errors, and every runs/experiments/ file's quick
variant run end to end through the CLI and drawn by its figure script."""
from __future__ import annotations

import importlib
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from timesim.cli.main import main
from timesim.experiments import KINDS, load_experiment

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted((ROOT / "runs" / "experiments").glob("*.toml"))


def test_every_kind_has_an_experiment_file():
    """In runs/experiments/ or among the paper's figures (runs/paper/)."""
    paper = sorted((ROOT / "runs" / "paper").glob("*.toml"))
    used = {load_experiment(p).kind for p in FILES + paper}
    assert set(KINDS) <= used, f"kinds without a runs/experiments file: {set(KINDS) - used}"


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_quick_variant_runs_and_draws(path, tmp_path, capsys):
    out = tmp_path / f"{path.stem}.h5"
    assert main(["experiment", str(path), "--quick", "--out", str(out)]) == 0
    capsys.readouterr()
    exp = load_experiment(path, quick=True)
    with h5py.File(out) as f:
        assert f.attrs["kind"] == "experiment"
        assert f.attrs["experiment_kind"] == exp.kind
        assert bool(f.attrs["quick"])
    figure = importlib.import_module(f"analysis.{exp.figure}")
    paths = figure.plot(out, tmp_path / "fig")
    pngs = [p for p in paths if p.suffix == ".png"]
    assert pngs and all(p.stat().st_size > 10_000 for p in pngs)


def _write(tmp_path, experiment: str, rest: str = "[model]\nN = 20\n") -> Path:
    p = tmp_path / "e.toml"
    p.write_text(f"[experiment]\n{experiment}\n{rest}")
    return p


@pytest.mark.parametrize("table, match", [
    ('kind = "nope"', r"experiment.kind = 'nope'; allowed: .*mode_structure"),
    ('kind = "mode_structure"\nquick = "model.N=5"', r"experiment.quick = 'model.N=5'"),
    ('kind = "mode_structure"\ntitle = 3', r"experiment.title = 3: expected a string"),
])
def test_bad_experiment_table(tmp_path, table, match):
    with pytest.raises(ValueError, match=match):
        load_experiment(_write(tmp_path, table))


def test_missing_table_and_bad_model_section(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text("[model]\nN = 20\n")
    with pytest.raises(ValueError, match=r"no \[experiment\] table"):
        load_experiment(p)
    with pytest.raises(ValueError, match="N"):
        load_experiment(_write(tmp_path, 'kind = "mode_structure"', "[model]\nN = 2\n"))


@pytest.mark.parametrize("option, match", [
    ("n_extended = -1", r"experiment.n_extended = -1: must be finite and in \[0, 100\]"),
    ("n_extended = 1.5", r"experiment.n_extended = 1.5: expected int"),
    ("map_n_fre = 10", r"unknown key 'map_n_fre'.*map_n_freq"),
    ("map_f_min_hz = 100.0\nmap_f_max_hz = 50.0", r"map_f_min_hz = 100.0 must be below"),
])
def test_bad_option_fails_before_computing(tmp_path, option, match, capsys):
    p = _write(tmp_path, f'kind = "mode_structure"\n{option}')
    assert main(["experiment", str(p), "--out", str(tmp_path / "r.h5")]) == 2
    assert f"timesim: error: " in capsys.readouterr().err
    with pytest.raises(ValueError, match=match):
        from timesim.experiments import run_experiment
        run_experiment(load_experiment(p), tmp_path / "r.h5")
    assert not (tmp_path / "r.h5").exists()


def test_mode_structure_picks_and_shapes(tmp_path):
    """The picked localized modes are those nearest the requested frequencies, and each
    shape peaks where the mode's frequency meets the local resonance (docs/model.md: a
    localized mode peaks where w_res_pas(x) = Im lambda), within a few grid spacings."""
    p = _write(tmp_path, 'kind = "mode_structure"\nlocalized_hz = [500.0, 3000.0]\n'
               'map_n_freq = 8', "[model]\nN = 120\n[activity]\ntype = \"cancel\"\nf = 0.5\n")
    out = tmp_path / "r.h5"
    assert main(["experiment", str(p), "--out", str(out), "--json"]) == 0
    with h5py.File(out) as f:
        loc = f["localized"][()]
        lam = f["shape_eigenvalues"][()]
        ext = f["shape_extended"][()]
        shapes = f["shapes"][()]
        x = f["x"][()]
        w_res = f["w_res"][()]
        assert f["net_friction"].shape == (8, x.size)
    assert ext.tolist() == [True, True, False, False]
    for target, l in zip([500.0, 3000.0], lam[2:]):
        best = loc[np.abs(loc.imag / (2 * math.pi) - target).argmin()]
        assert l == best
    dx = x[1] - x[0]
    for l, h in zip(lam[2:], shapes[2:]):
        x_res = np.interp(-l.imag, -w_res, x)   # w_res decreases along x
        assert abs(x[np.abs(h).argmax()] - x_res) < 6 * dx
