"""Command line (timesim.cli): JSON keys and values, overrides, errors, HDF5 output, runs/.

Commands run in-process through ``main([...])`` on small grids (N <= 60); two
tests run the installed entry point in a subprocess for the exit status and the
absence of a traceback. Values are checked against the library API directly.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import timesim
from timesim.cli.main import main
from timesim.config.loader import load_config
from timesim.solvers.eigen import modes, stability
from timesim.solvers.freqdomain import mean_square_height, tone_response
from timesim.files.results import read_result
from timesim.model import design
from timesim.model.noise import noise_spectrum

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs"
QUICK = str(RUNS / "quickstart.toml")
from timesim.constants import TWO_PI

MODES_KEYS = {"command", "method", "N", "n_states", "n_localized", "n_extended", "extended_hz",
              "extended_growth_rate", "w_res_last_hz", "x_last_m", "w_res_last_note",
              "max_growth_rate", "least_damped_hz", "least_damped_localized", "stable",
              "n_unstable", "n_unstable_extended", "n_unstable_localized"}
SPECTRUM_KEYS = {"command", "N", "x_m", "rms_height_m", "rms_rel_error", "w_res_hz", "C", "tol",
                 "n_evaluations", "noise_color", "noise_level", "stable", "max_growth_rate",
                 "criterion_unstable", "criterion_n_points"}
TUNE_KEYS = {"command", "N", "iterations", "residual", "converged", "status", "max_growth_rate",
             "tol", "max_iter", "target", "C_min", "C_min_x_m", "C_max", "C_max_x_m", "x_m", "C",
             "h0_m", "rms_height_m", "residual_history"}
TONE_KEYS = {"command", "N", "freq_hz", "level_db_spl", "x_m", "amplitude_m", "phase_rad",
             "peak_x_m", "peak_amplitude_m", "place_x_m"}


def run(capsys, *argv):
    """(exit status, parsed JSON or None, stdout, stderr) of ``timesim argv``."""
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    data = json.loads(out) if "--json" in argv and out.strip() else None
    return status, data, out, err


def quick_model(*overrides):
    return design(load_config(QUICK, overrides=list(overrides)))


# --------------------------------------------------------------------------- modes

def test_modes_json_matches_the_dense_api(capsys):
    status, d, _, err = run(capsys, "modes", QUICK, "--set", "model.N=40", "--json")
    assert status == 0 and err == ""
    assert MODES_KEYS <= set(d) and d["command"] == "modes" and d["method"] == "dense"
    m = quick_model("model.N=40")
    md = modes(m)
    s = stability(md)
    assert d["N"] == 40 and d["n_states"] == 2 + 4 * 39   # zero derivative: 2 states/point
    assert d["n_localized"] == md.localized.size and d["n_extended"] == md.extended.size > 0
    assert d["n_localized"] + d["n_extended"] == md.oscillating.size
    ext = np.array(d["extended_hz"])
    assert ext.size == d["n_extended"] == len(d["extended_growth_rate"])
    assert np.all(np.diff(ext) > 0) and np.all(ext <= d["w_res_last_hz"])
    np.testing.assert_allclose(ext, md.extended.imag / TWO_PI, rtol=1e-12)
    np.testing.assert_allclose(d["extended_growth_rate"], md.extended.real, rtol=1e-12)
    assert d["w_res_last_hz"] == pytest.approx(m.w_res[-1] / TWO_PI, rel=1e-14)
    assert d["x_last_m"] == pytest.approx(m.x[-1]) and "x_{N-1}" in d["w_res_last_note"]
    assert d["max_growth_rate"] == pytest.approx(s.max_growth, rel=1e-12)
    assert d["stable"] is True and d["max_growth_rate"] < 0 and d["n_unstable"] == 0


def test_modes_fast_agrees_and_omits_n_localized(capsys):
    _, dense, _, _ = run(capsys, "modes", QUICK, "--set", "model.N=40", "--json")
    status, d, _, _ = run(capsys, "modes", QUICK, "--set", "model.N=40", "--fast", "--json")
    assert status == 0 and MODES_KEYS <= set(d) and d["method"] == "fast"
    assert d["n_localized"] is None and "not available with --fast" in d["n_localized_note"]
    assert d["n_localized_found"] > 0 and d["extended_re_cover"] > 0
    assert d["n_extended"] == dense["n_extended"]
    np.testing.assert_allclose(d["extended_hz"], dense["extended_hz"], rtol=1e-7)
    assert d["max_growth_rate"] == pytest.approx(dense["max_growth_rate"], rel=1e-6)
    assert d["stable"] == dense["stable"]


def test_modes_unstable_case_reports_growing_extended_modes(capsys):
    status, d, _, _ = run(capsys, "modes", RUNS / "exponential_c99.toml",
                          "--set", "model.N=40", "--json")
    assert status == 0 and d["stable"] is False
    assert d["max_growth_rate"] > 0 and d["n_unstable_extended"] > 0
    assert max(d["extended_growth_rate"]) > 0


def test_modes_out_writes_eigenvalues_shapes_units_and_config(capsys, tmp_path):
    out = tmp_path / "not" / "yet" / "modes.h5"      # --out makes missing folders
    status, _, text, err = run(capsys, "modes", QUICK, "--set", "model.N=30", "--vectors",
                               "--out", out)
    assert status == 0 and "stable" in text and str(out) in err
    r = read_result(out)
    m = quick_model("model.N=30")
    assert r.attrs["kind"] == "modes" and r.attrs["timesim_version"] == timesim.__version__
    assert r.units["eigenvalues"] == "1/s" and r.units["x"] == "m" and r.units["shapes"] == "1"
    assert r.units["w_res_last"] == "rad/s" and r.units["peak_x"] == "m"
    assert r["eigenvalues"].size == 2 + 4 * 29 and r["eigenvalues"].dtype.kind == "c"
    np.testing.assert_array_equal(r["x"], m.x)
    assert r["shapes"].shape == (r["oscillating"].size, 29)
    np.testing.assert_allclose(np.abs(r["shapes"]).max(axis=1), 1.0, rtol=1e-12)
    again = load_config(text=r.config)   # the override is part of the stored config
    assert again.model.N == 30 and again.kernel == m.kernel
    assert load_config(text=r.config_resolved).activity == m.activity


def test_vectors_need_the_dense_route(capsys):
    with pytest.raises(SystemExit) as e:
        main(["modes", QUICK, "--fast", "--vectors"])
    assert e.value.code == 2
    assert "--vectors" in capsys.readouterr().err


# --------------------------------------------------------------------------- overrides, errors

def test_set_overrides_are_applied_in_order(capsys):
    _, d, _, _ = run(capsys, "modes", QUICK, "--set", "model.N=50", "--set", "model.N=24",
                     "--set", "kernel.alpha2=3.0", "--json")
    assert d["N"] == 24 and d["n_states"] == 2 + 4 * 23
    ref = modes(quick_model("model.N=24", "kernel.alpha2=3.0"))
    np.testing.assert_allclose(d["extended_hz"], ref.extended.imag / TWO_PI, rtol=1e-12)


@pytest.mark.parametrize("argv, field", [
    (["--set", "model.N=3"], "ModelParams.N = 3"),
    (["--set", "kernel.alpha1=-1.0"], "KernelSpec.alpha1 = -1.0"),
    (["--set", "activity.f=2.0"], "ActivitySpec.f = 2.0"),
    (["--set", "model.foo=1"], "[model] unknown key 'foo'"),
    (["--set", "N=3"], "expected section.key=value"),
])
def test_bad_config_exits_2_and_names_the_field(capsys, argv, field):
    status, _, out, err = run(capsys, "modes", QUICK, *argv, "--json")
    assert status == 2 and out == ""
    assert err.startswith("timesim: error: ") and field in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_bad_config_file_in_a_subprocess(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[kernel]\ntype = "exponential"\nalpha = -2.0\n')
    p = subprocess.run([sys.executable, "-m", "timesim.cli", "modes", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.strip() == "timesim: error: KernelSpec.alpha = -2.0: must be > 0"
    p = subprocess.run([sys.executable, "-m", "timesim.cli", "tone", str(tmp_path / "no.toml"),
                        "--freq", "100"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stderr.startswith("timesim: error: ")
    assert "no.toml" in p.stderr and "Traceback" not in p.stderr


def test_version_and_light_import():
    p = subprocess.run([sys.executable, "-m", "timesim.cli", "--version"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == f"timesim {timesim.__version__}"
    code = ("import sys, timesim; assert 'numba' not in sys.modules, 'numba imported'; "
            "assert 'timesim.model' not in sys.modules; "
            "from timesim.config import load_config; assert timesim.load_config is load_config; "
            "assert callable(timesim.design) and timesim.modes is timesim.solvers.eigen.modes")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


# --------------------------------------------------------------------------- spectrum

def test_spectrum_json_matches_the_api_and_writes_units(capsys, tmp_path):
    out = tmp_path / "s.h5"
    status, d, _, _ = run(capsys, "spectrum", QUICK, "--set", "model.N=30", "--set",
                          "activity.f=0.9", "--tol", "1e-4", "--json", "--out", out)
    assert status == 0 and SPECTRUM_KEYS <= set(d)
    cfg = load_config(QUICK, overrides=["model.N=30", "activity.f=0.9"])
    m = design(cfg)
    ms = mean_square_height(m, noise_spectrum(cfg.noise), tol=1e-4)
    rms = np.array(d["rms_height_m"])
    assert rms.size == 29 == len(d["x_m"]) == len(d["w_res_hz"]) == len(d["rms_rel_error"])
    np.testing.assert_allclose(rms, np.sqrt(ms.value), rtol=1e-12)
    assert np.all(rms > 0) and np.all(rms < 1e-5)     # nm-scale for 1e-3 Pa s^1/2
    assert max(d["rms_rel_error"]) <= 0.5 * 1e-4
    np.testing.assert_allclose(d["w_res_hz"], m.w_res / TWO_PI, rtol=1e-14)
    assert d["stable"] is True and d["criterion_unstable"] is False and d["max_growth_rate"] < 0
    r = read_result(out)
    assert r.units["rms_height"] == "m" and r.units["mean_square"] == "m^2"
    assert r.units["rel_error"] == "1" and r.units["criterion_w_worst"] == "rad/s"
    np.testing.assert_allclose(r["mean_square"], ms.value, rtol=1e-12)
    assert load_config(text=r.config).activity.f == 0.9 and r.attrs["kind"] == "spectrum"


def test_spectrum_of_an_unstable_model_is_a_clean_error(capsys):
    status, _, out, err = run(capsys, "spectrum", RUNS / "exponential_c99.toml",
                              "--set", "model.N=30", "--json")
    assert status == 2 and out == ""
    assert err.startswith("timesim: error: the model is unstable: max growth rate ")
    assert "1/s" in err and "criterion predicts unstable" in err and err.count("\n") == 1


def test_spectrum_human_table(capsys):
    status, _, out, _ = run(capsys, "spectrum", QUICK, "--set", "model.N=30",
                            "--set", "activity.f=0.5")
    assert status == 0 and "rms h (m)" in out and "white" in out


# --------------------------------------------------------------------------- tone

def test_tone_json_profile_and_level(capsys, tmp_path):
    args = ("tone", QUICK, "--set", "model.N=60", "--set", 'activity.type="none"',
            "--freq", "1000")
    status, d, _, _ = run(capsys, *args, "--json")
    assert status == 0 and TONE_KEYS <= set(d) and d["freq_hz"] == 1000.0
    m = quick_model("model.N=60", 'activity.type="none"')
    t = tone_response(m, 1000.0)
    np.testing.assert_allclose(d["amplitude_m"], t.amplitude, rtol=1e-12)
    np.testing.assert_allclose(d["phase_rad"], t.phase, rtol=1e-12)
    assert d["peak_amplitude_m"] == max(d["amplitude_m"])
    assert abs(d["peak_x_m"] - d["place_x_m"]) < 0.1 * m.params.L
    out = tmp_path / "t.h5"
    _, d20, _, _ = run(capsys, *args, "--level", "20", "--json", "--out", out)
    np.testing.assert_allclose(d20["amplitude_m"], 10 * np.array(d["amplitude_m"]), rtol=1e-12)
    r = read_result(out)
    assert r.units["amplitude"] == "m" and r.units["phase"] == "rad" and r["level"] == 20.0


def test_tone_rejects_a_bad_frequency(capsys):
    status, _, _, err = run(capsys, "tone", QUICK, "--set", "model.N=20", "--freq", "-5")
    assert status == 2 and err.startswith("timesim: error: freq_hz = -5.0")


# --------------------------------------------------------------------------- tune

def test_tune_reports_progress_and_writes_a_reusable_profile(capsys, tmp_path):
    out = tmp_path / "tune.h5"
    status, d, _, err = run(capsys, "tune", QUICK, "--set", "model.N=30", "--set",
                            "activity.f=0.5", "--set", "tuning.target=2.0",
                            "--set", "tuning.max_iter=1", "--json", "--out", out)
    assert TUNE_KEYS <= set(d) and d["iterations"] == 1 and d["max_iter"] == 1
    assert status == (0 if d["converged"] else 1)
    assert d["status"] in ("converged", "max_iter") or d["status"].startswith("stalled")
    assert "tune: iteration" in err
    C = np.array(d["C"])
    assert C.size == 29 and d["C_min"] == C.min() and d["C_max"] == C.max()
    assert d["C_min_x_m"] == d["x_m"][int(C.argmin())]
    assert len(d["residual_history"]) >= 1 and d["residual"] == d["residual_history"][-1]
    r = read_result(out)
    assert r.units["C"] == "1" and r.units["h0"] == "m" and r.units["mean_square"] == "m^2"
    assert r.units["residual_history"] == "1" and r.units["max_growth_rate"] == "1/s"
    assert d["max_growth_rate"] < 0 and r["max_growth_rate"] == d["max_growth_rate"]
    np.testing.assert_allclose(r["C"], C, rtol=1e-15)
    np.testing.assert_allclose(np.sqrt(r["mean_square"]), d["rms_height_m"], rtol=1e-12)
    # the tuned C(x) is an activity profile for the next command
    status, d2, _, _ = run(capsys, "modes", QUICK, "--set", "model.N=30",
                           "--set", 'activity.type="profile"', "--set", f'activity.path="{out}"',
                           "--json")
    assert status == 0 and d2["N"] == 30


def test_tune_at_the_passive_target_converges_at_once(capsys):
    status, d, _, err = run(capsys, "tune", QUICK, "--set", "model.N=20", "--set",
                            'activity.type="none"', "--set", "tuning.target=1.0",
                            "--quiet", "--json")
    assert status == 0 and d["converged"] is True and d["status"] == "converged"
    assert d["iterations"] == 0 and d["residual"] <= d["tol"] and err == ""
    np.testing.assert_allclose(d["rms_height_m"], d["h0_m"], rtol=1e-12)


# --------------------------------------------------------------------------- runs/

CONFIGS = sorted(RUNS.glob("*.toml"))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_every_run_config_validates_and_is_documented(path):
    cfg = load_config(path)
    assert cfg.model.N >= 4
    assert path.read_text().startswith("# "), "document the case at the top of the file"


def test_quickstart_is_the_small_default_job():
    assert {p.name for p in CONFIGS} >= {"quickstart.toml"}
    cfg = load_config(QUICK)
    assert cfg.model.N == 200 and cfg.kernel.type == "zero_derivative"
    assert (cfg.kernel.alpha1, cfg.kernel.alpha2) == (1.0, 2.0)
    assert cfg.activity.type == "cancel" and cfg.activity.f == 0.99


def test_ci_runs_the_readme_first_commands_on_a_small_time_domain_job():
    """.ci/run executes the README's first two commands as written (install + the small
    default job; the test command), and that job is a short, small time-domain run."""
    block = (ROOT / "README.md").read_text().split("```bash\n", 1)[1].split("```", 1)[0]
    install_job, tests = block.strip().splitlines()
    install, job = install_job.split(" && ")
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    for command in (install, job, tests):
        assert any(line.strip() == command or line.strip().startswith(command + " ")
                   for line in ci), command
    argv = job.split()
    assert argv[:2] == ["timesim", "run"]
    cfg = load_config(ROOT / argv[2])
    assert cfg.model.N <= 200 and cfg.simulation.duration <= 2.0
