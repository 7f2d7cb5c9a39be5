"""HDF5 result files (timesim.files.results): units, config text, version, compression,
round trip."""
import h5py
import numpy as np
import pytest

import timesim
from timesim.config.loader import load_config
from timesim.files.results import (CHUNK_MIN_SIZE, read_result, resolved_config_text, write_dataset,
                        write_result)
from timesim.model import design

SECTIONS = ("model", "kernel", "activity", "stiffness", "noise", "tuning")


def test_round_trip_keeps_values_units_config_and_version(tmp_path):
    rng = np.random.default_rng(0)
    big = rng.standard_normal((3, CHUNK_MIN_SIZE))
    z = rng.standard_normal(7) + 1j * rng.standard_normal(7)
    cfg = load_config(text="[model]\nN = 12\n", overrides=["kernel.alpha=2.0"])
    path = write_result(tmp_path / "r.h5", "demo", cfg.text, {
        "x": (np.arange(5.0), "m", "positions"),
        "lam": (z, "1/s"),
        "flag": (np.array([True, False]), ""),
        "rate": (-0.5, "1/s"),
        "big": (big, "m^2"),
    }, attrs={"status": "ok", "converged": True, "missing": None, "n": 3},
        config_resolved=resolved_config_text(cfg))
    r = read_result(path)
    np.testing.assert_array_equal(r["x"], np.arange(5.0))
    np.testing.assert_array_equal(r["lam"], z)
    assert r["lam"].dtype.kind == "c" and r["flag"].dtype == bool
    assert r["rate"] == -0.5 and r["big"].shape == big.shape
    np.testing.assert_array_equal(r["big"], big)
    assert r.units == {"x": "m", "lam": "1/s", "flag": "", "rate": "1/s", "big": "m^2"}
    assert r.attrs["kind"] == "demo" and r.attrs["timesim_version"] == timesim.__version__
    assert r.attrs["status"] == "ok" and r.attrs["converged"] is True
    assert r.attrs["missing"] == "none" and r.attrs["n"] == 3
    # the stored texts rebuild the same configuration
    assert r.config == cfg.text
    for text in (r.config, r.config_resolved):
        again = load_config(text=text)
        assert all(getattr(again, s) == getattr(cfg, s) for s in SECTIONS)
    with h5py.File(path, "r") as f:
        assert f["big"].compression == "gzip" and f["big"].chunks is not None
        assert f["x"].compression is None and f["x"].chunks is None
        assert f["x"].attrs["description"] == "positions"


def test_resolved_text_lists_defaults():
    cfg = load_config(text='[kernel]\ntype = "piecewise"\nbase = {type = "exponential"}\n'
                           'apex = {type = "zero_derivative", alpha1 = 1.0, alpha2 = 2.0}\n'
                           '[activity]\ntype = "cancel"\ninactive = [0.4, 0.6]')
    text = resolved_config_text(cfg)
    assert "xi_ow = 500.0" in text and "split = 0.5" in text and "alpha = 1.0" in text
    again = load_config(text=text)
    assert all(getattr(again, s) == getattr(cfg, s) for s in SECTIONS)


def test_bad_arguments_are_refused(tmp_path):
    with h5py.File(tmp_path / "a.h5", "w") as f:
        with pytest.raises(ValueError, match="units must be a string"):
            write_dataset(f, "x", [1.0], None)
        with pytest.raises(ValueError, match="only numeric"):
            write_dataset(f, "s", np.array(["a"]), "1")
    with pytest.raises(ValueError, match="needs \\(data, units\\)"):
        write_result(tmp_path / "b.h5", "demo", "", {"x": (np.zeros(2),)})


def test_dataset_C_is_an_activity_profile(tmp_path):
    """A result's C dataset feeds [activity] type = "profile", path = ... (model.py)."""
    cfg = load_config(text='[model]\nN = 20\n[activity]\ntype = "cancel"\nf = 0.5')
    base = design(cfg)
    write_result(tmp_path / "c.h5", "demo", cfg.text, {"C": (base.C, "1")})
    m = design(load_config(text=f'[model]\nN = 20\n[activity]\ntype = "profile"\n'
                                f'path = "{tmp_path / "c.h5"}"'))
    np.testing.assert_array_equal(m.C, base.C)
