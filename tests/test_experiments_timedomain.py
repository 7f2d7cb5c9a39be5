"""Time-domain experiments (Exps. 11-16): physical properties of the quick variants.

Each quick variant of runs/experiments/td1*.toml is run once (module fixture) and
checked against a property with a tolerance fixed in advance:

* tuning (11-14): at every active point the steady-state <h^2> after the burn-in is
  within N_SIGMA = 4 standard errors of h0^2, with the run's batch-means standard error
  corrected for correlated batches (AR(1): x sqrt((1 + r1)/(1 - r1)), r1 the batch
  means' lag-1 autocorrelation, which timesim info also reports);
* inactive band (12): C is exactly 0 in the band at every recorded time;
* unstable growth (15): the run is stopped by the blow-up detector as unstable, and each
  measured growth rate is within N_SIGMA errors of the eigenvalue's (discrete) rate;
* cochleagram (16): for each tone burst the place of the largest mean square (second
  half of the burst) is the place of the spectral steady-state peak (transfer function at
  the warped frequency, computed here independently) within one grid spacing, and the
  places move toward the base as the frequency rises.
"""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from timesim.experiments import Options, load_experiment, run_experiment

ROOT = Path(__file__).resolve().parents[1]
EXP = ROOT / "runs" / "experiments"
N_SIGMA = 4.0


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """Result file of each td experiment's quick variant, computed on first use."""
    folder = tmp_path_factory.mktemp("td")
    done = {}

    def get(name: str) -> Path:
        if name not in done:
            out = folder / f"{name}.h5"
            run_experiment(load_experiment(EXP / f"{name}.toml", quick=True), out)
            done[name] = out
        return done[name]

    return get


def _read(path):
    with h5py.File(path) as f:
        d = {k: f[k][()] for k in f if hasattr(f[k], "shape")}
        d["attrs"] = dict(f.attrs)
    return d


TUNING = ["td11_online_tuning", "td12_inactive_band", "td13_stiffness_noise",
          "td14_coloured_noise"]


@pytest.mark.parametrize("name", TUNING)
def test_tuning_steady_state_rms_at_target(quick, name):
    d = _read(quick(name))
    act = d["active"].astype(bool)
    for i in range(int(d["attrs"]["n_cases"])):
        assert d["attrs"][f"case{i}_status"] == "completed"
        h02 = d[f"h0_{i}"][act] ** 2
        rel = d[f"mean_square_{i}"][act] / h02 - 1
        tol = N_SIGMA * d[f"mean_square_stderr_ar1_{i}"][act] / h02
        assert np.all(np.isfinite(tol))
        worst = int(np.argmax(np.abs(rel) / tol))
        assert np.all(np.abs(rel) <= tol), (
            f"case {d['attrs'][f'case{i}_label']}: <h^2>/h0^2 - 1 = {rel[worst]:.3g} at "
            f"x = {d['x'][act][worst]:.4g} m, tolerance {tol[worst]:.3g}")


def test_online_tuning_hold_starts_at_the_fixed_point_and_counts_clamp_time(quick):
    """The ``hold`` case's first record is C* itself; every case's clamp_time is the
    share of records after the burn-in with u = 1 - C/C_100 at the default clamp
    (u <= 1e-3 or >= 4), recounted here from the recorded C(x, t) (one member)."""
    d = _read(quick("td11_online_tuning"))
    a = d["attrs"]
    n = int(a["n_cases"])
    starts = [a[f"case{i}_start"] for i in range(n)]
    assert starts.count("spectral fixed point") == 1 and starts[0] == "config's C"
    i = starts.index("spectral fixed point")
    assert a[f"case{i}_label"].startswith("hold-")
    assert np.array_equal(d[f"C_xt_{i}"][0], d[f"C_ref_{i}"])
    assert not np.array_equal(d[f"C_xt_0"][0], d[f"C_ref_0"])
    for i in range(n):
        late = d[f"t_{i}"] >= a[f"case{i}_burn_in"]
        u = 1 - d[f"C_xt_{i}"][late] / d[f"C_100_{i}"]
        at = (u <= 1e-3 * (1 + 1e-9)) | (u >= 4 * (1 - 1e-9))
        assert np.array_equal(d[f"clamp_time_{i}"], at.mean(axis=0))
        assert np.all(np.isfinite(d[f"averaging_number_{i}"]))


def test_inactive_band_stays_exactly_zero(quick):
    d = _read(quick("td12_inactive_band"))
    band = ~d["active"].astype(bool)
    x, L = d["x"], 0.035
    assert np.array_equal(band, (x > 0.45 * L) & (x < 0.55 * L)) and band.sum() >= 5
    for i in range(int(d["attrs"]["n_cases"])):     # the run from C = 0 and its settle run
        C = d[f"C_xt_{i}"]
        assert C.shape[0] > 10
        assert np.all(C[:, band] == 0.0)
        assert np.all(d[f"C_mean_{i}"][band] == 0.0)
        assert np.all(d[f"C_mean_{i}"][~band] != 0.0)      # and the rest did adapt


@pytest.mark.parametrize("name", ["td12_inactive_band", "td13_stiffness_noise",
                                  "td14_coloured_noise"])
def test_settle_runs_start_at_the_first_runs_average(quick, name):
    """Each case from C = 0 is followed by its ``settle`` run, whose first record is the
    first run's time-averaged C and whose tau_a is the settle one (the quick variants
    set it, twice the config's)."""
    d = _read(quick(name))
    a = d["attrs"]
    n = int(a["n_cases"])
    assert n >= 2 and n % 2 == 0
    for i in range(0, n, 2):
        assert a[f"case{i}_start"] == "config's C"
        assert a[f"case{i + 1}_start"] == f"time-averaged C of {a[f'case{i}_label']}"
        assert a[f"case{i + 1}_label"].startswith(f"settle-{a[f'case{i}_label']}-")
        assert a[f"case{i + 1}_tau_a"] == 2 * a[f"case{i}_tau_a"]
        # equal up to the rounding of a mean of values at the clamp (clipped back into it)
        np.testing.assert_allclose(d[f"C_xt_{i + 1}"][0], d[f"C_mean_{i}"], rtol=1e-13, atol=0)
        assert np.array_equal(d[f"h0_{i + 1}"], d[f"h0_{i}"])


def test_unstable_growth_caught_and_rate_matches_eigenvalue(quick):
    d = _read(quick("td15_unstable_growth"))
    a = d["attrs"]
    assert a["run_status"] == "unstable"
    assert "blow-up" in a["run_message"] and "unstable extended mode" in a["run_message"]
    exp, mea, err = d["expected"], d["measured"], d["error_re"]
    assert exp.size >= 1 and exp[0].real > 0
    assert np.all(d["growing_extended"])
    # the two-halves spread can fall to roundoff (1e-12 1/s), below the accuracy of
    # the eigenvalues themselves (~1e-12..1e-10 relative to |lambda|, see
    # test_tuning's 1e-9 bound), so the error bar has that floor
    bar = N_SIGMA * err + 1e-10 * np.abs(exp)
    assert np.all(np.abs(mea.real - exp.real) <= bar), np.abs(mea.real - exp.real) / bar
    # the blow-up came from growth: the last recorded RMS is far above the first minimum
    rms = d["rms_over_x"]
    assert rms[-1] > 1e3 * rms.min()


def test_cochleagram_peak_place_follows_the_tones(quick):
    from timesim.config.loader import load_config
    from timesim.solvers.freqdomain import transfer_function
    from timesim.model import design
    from timesim.timedomain.stepper import warped_frequency

    exp = load_experiment(EXP / "td16_cochleagram.toml", quick=True)
    d = _read(quick("td16_cochleagram"))
    freqs = exp.table["freqs_hz"]
    dt = exp.config.simulation.dt
    x = d["x"]
    dx = x[1] - x[0]
    inst = d["inst_freq"]
    active = design(exp.config)
    passive = design(load_config(text=exp.config.text, overrides=['activity.type="none"']))
    for key, model in (("td_passive", passive), ("td_active", active)):
        places = []
        for f in freqs:
            frames = np.flatnonzero(np.isclose(inst, f, rtol=1e-9))
            frames = frames[frames.size // 2:]
            measured = x[np.argmax(d[key][frames].mean(axis=0))]
            H = transfer_function(model, warped_frequency(np.array([2 * np.pi * f]), dt)).h
            expected = x[np.argmax(np.abs(H[0]))]
            assert abs(measured - expected) <= dx + 1e-12, (key, f, measured, expected)
            places.append(measured)
        order = np.argsort(freqs)
        assert np.all(np.diff(np.array(places)[order]) < 0), (key, places)


def test_run_files_are_reused_and_resumed(tmp_path):
    """timed_run: a completed file is reused as is; an interrupted one is resumed to the
    end (statistics as an uninterrupted run)."""
    from timesim.config.loader import load_config
    from timesim.experiments.runfiles import timed_run
    from timesim.timedomain.run import run

    text = ('[model]\nN = 30\n[simulation]\ndt = 5e-5\nduration = 0.2\nseed = 3\n'
            '[checkpoint]\nevery = 0.05\n[output]\nbatch = 0.05\n')
    cfg = load_config(text=text)
    first = timed_run(cfg, tmp_path, "a")
    path = Path(first["path"])
    mtime = path.stat().st_mtime_ns
    again = timed_run(cfg, tmp_path, "a")
    assert path.stat().st_mtime_ns == mtime
    assert np.array_equal(again["checkpoint"]["mean_square"], first["checkpoint"]["mean_square"])

    def stop(t, end, wall):
        if t >= 0.1:
            raise KeyboardInterrupt

    other = tmp_path / "b"
    other.mkdir()
    with pytest.raises(KeyboardInterrupt):
        run(cfg, other / Path(first["path"]).name, progress=stop)
    resumed = timed_run(cfg, other, "a")
    assert resumed["checkpoint"]["status"] == "completed"
    assert np.array_equal(resumed["checkpoint"]["mean_square"],
                          first["checkpoint"]["mean_square"])


@pytest.mark.parametrize("kind, table, match", [
    ("online_tuning", {"settings": [[1.0]]}, r"settings\[0\] = \[1.0\]"),
    ("online_tuning", {"reference_f": 2.0}, r"reference_f = 2.0: must be"),
    ("online_tuning", {"hold": [[10.0, -1.0]]}, r"hold\[0\] = \[10.0, -1.0\]"),
    ("online_tuning", {"hold": [[10.0, 0.5]], "hold_duration": 5.0, "hold_burn_in": 5.0},
     r"hold_burn_in = 5.0: must be < hold_duration = 5.0"),
    ("online_tuning", {"hold_duration": 0.0}, r"hold_duration = 0.0: must be finite"),
    ("inactive_band_tuning", {"spectral_tune": 1}, r"spectral_tune = 1: expected bool"),
    ("inactive_band_tuning", {"settle": [100.0]}, r"settle = \[100.0\]: expected \[tau_a"),
    ("coloured_noise_tuning", {"settle": [[100.0, 0.5]]}, r"settle = \[\[100.0, 0.5\]\]"),
    ("stiffness_noise_tuning", {"settle": [100.0, 0.5], "settle_duration": 5.0,
                                "settle_burn_in": 6.0},
     r"settle_burn_in = 6.0: must be < settle_duration = 5.0"),
    ("stiffness_noise_tuning", {"seeds": [-1]}, r"seeds = \[-1\]"),
    ("cochleagram", {"sound": "noise"}, r"sound = 'noise'"),
    ("unstable_growth", {"delays": 0}, r"delays = 0"),
])
def test_bad_options_name_the_field(kind, table, match):
    from timesim.config.loader import load_config
    from timesim.experiments import kind_function

    cfg = load_config(text='[model]\nN = 20\n[adaptation]\nenabled = true\n'
                           '[stiffness]\nnoise = 0.01\n[output]\ntraces = "all"\n')
    with pytest.raises(ValueError, match=match):
        kind_function(kind)(cfg, Options(table), lambda *a: None)
