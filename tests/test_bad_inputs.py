"""Bad inputs and unsafe outputs get a clear error and lose nothing.

Table-driven: each row is the command line, the exit status and a fragment the
one-line message (stderr) must contain. ``{out}`` is an existing result file,
``{dir}`` a directory.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from timesim.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
QUICK = str(ROOT / "runs" / "quickstart.toml")
WHITE = str(ROOT / "runs" / "run_white.toml")
SMALL = ["--set", "model.N=30"]
SHORT = ["--set", "model.N=30", "--set", "simulation.ensemble=1", "--set",
         "simulation.burn_in=0.0", "--set", "simulation.duration=0.01", "--quiet"]

CASES = [
    # an existing --out is never replaced without --force (checked before any work)
    (["modes", QUICK, *SMALL, "--out", "{out}"], 2, "exists; use --force to replace it"),
    (["spectrum", QUICK, *SMALL, "--out", "{out}"], 2, "exists; use --force to replace it"),
    (["tone", QUICK, *SMALL, "--freq", "1000", "--out", "{out}"], 2, "exists; use --force"),
    (["modes", QUICK, *SMALL, "--out", "{dir}"], 2, "is a directory; name a file"),
    # tone arguments: finite, in range
    (["tone", QUICK, *SMALL, "--freq", "1000", "--level", "nan"], 2, "--level nan: must be in"),
    (["tone", QUICK, *SMALL, "--freq", "1000", "--level", "1e6"], 2,
     "--level 1000000.0: must be in [-100, 200] dB SPL"),
    (["tone", QUICK, *SMALL, "--freq", "0"], 2, "freq_hz = 0.0: must be > 0"),
    # a time-domain schedule that the steps cannot keep is refused before any work
    (["run", WHITE, *SHORT, "--set", "simulation.duration=0.010005", "--out", "{new}"], 2,
     "SimulationSpec.duration = 0.010005 s: not a whole number of steps of dt = 1e-05 s"),
    (["run", WHITE, *SHORT, "--set", "output.batch=0.5", "--out", "{new}"], 2,
     "OutputSpec.batch = 0.5 s: longer than the run after its burn-in (0.01 s)"),
    (["run", WHITE, *SHORT, "--set", 'input.type="tone"', "--set", "input.freq_hz=60000",
      "--out", "{new}"], 2, "InputSpec.freq_hz = 60000 Hz: at or above the Nyquist frequency"),
    (["tone", QUICK, *SMALL, "--freq", "inf"], 2, "freq_hz = inf: must be > 0"),
    # jobs larger than the machine: refused up front with the estimate and the limit
    (["modes", QUICK, "--set", "model.N=10000000"], 2,
     "the model design at N = 10000000 needs ~447 GiB of memory (estimate)"),
    (["modes", QUICK, "--fast", "--set", "model.N=10000000"], 2, "reduce model.N"),
    (["spectrum", QUICK, "--set", "model.N=10000000"], 2, "reduce model.N"),
    (["run", WHITE, "--set", "model.N=10000000", "--out", "{new}"], 2, "reduce model.N"),
    (["run", WHITE, *SHORT, "--set", "simulation.ensemble=64", "--set", "output.traces='all'",
      "--set", "output.record_every=1e-5", "--set", "simulation.duration=1000",
      "--out", "{new}"], 2, "new.h5: the run would write ~"),
    # files that are not what they should be: named, with the cause
    (["modes", "{binary}"], 2, "binary.toml: not a TOML text file (byte"),
    (["run", WHITE, *SHORT, "--set", 'input.type="wav"', "--set", 'input.path="{empty_wav}"',
      "--out", "{new}"], 2, "empty.wav': holds 0 sample(s)"),
    (["run", WHITE, *SHORT, "--set", 'input.type="wav"', "--set", 'input.path="{nan_wav}"',
      "--out", "{new}"], 2, "nan.wav': 1000 sample(s) are NaN or infinite, the first at sample 1"),
    (["modes", QUICK, *SMALL, "--set", 'activity.type="profile"', "--set",
      'activity.path="{nan_profile}"'], 2, "C holds 29 non-finite value(s), first C[0] = nan"),
    # keys that do not apply to the chosen type
    (["run", WHITE, *SHORT, "--set", "input.click_s=0.001", "--out", "{new}"], 2,
     "[input] click_s = 0.001: does not apply to type = 'noise'"),
    (["modes", QUICK, *SMALL, "--set", 'activity.type="none"', "--set",
      'activity.path="{nan_profile}"'], 2, "[activity] path = "),
    (["spectrum", QUICK, *SMALL, "--set", "noise.f_lo_hz=10"], 2,
     "[noise] f_lo_hz = 10: does not apply to color = 'white'"),
]


@pytest.fixture
def files(tmp_path):
    out = tmp_path / "old.h5"
    out.write_bytes(b"a file that must survive")
    d = tmp_path / "folder"
    d.mkdir()
    import h5py
    import numpy as np
    from scipy.io import wavfile
    (tmp_path / "binary.toml").write_bytes(bytes(range(128, 256)) * 3)
    wavfile.write(tmp_path / "empty.wav", 48000, np.zeros(0, np.float32))
    wavfile.write(tmp_path / "nan.wav", 48000, np.array([0.1, np.nan] * 1000, np.float32))
    with h5py.File(tmp_path / "nan_profile.h5", "w") as f:
        f["C"] = np.full(29, np.nan)
    return {"out": str(out), "dir": str(d), "new": str(tmp_path / "new.h5"),
            **{k: str(tmp_path / n) for k, n in (("binary", "binary.toml"),
                                                  ("empty_wav", "empty.wav"),
                                                  ("nan_wav", "nan.wav"),
                                                  ("nan_profile", "nan_profile.h5"))}}


@pytest.mark.parametrize("argv, status, fragment", CASES, ids=[" ".join(c[0][:1] + c[0][3:])
                                                               for c in CASES])
def test_bad_input_is_refused_by_name(capsys, files, argv, status, fragment):
    argv = [a.format(**files) for a in argv]
    assert main(argv) == status
    err = capsys.readouterr().err
    assert err.startswith("timesim: error: ") and fragment in err, err
    assert Path(files["out"]).read_bytes() == b"a file that must survive"
    assert not Path(files["new"]).exists()


@pytest.mark.parametrize("setting, fragment", [
    ("output.record_every=0.0000155", "OutputSpec.record_every = 1.55e-05 s is not a whole "
     "number of steps of dt = 1e-05 s: using 2 steps = 2e-05 s"),
    ("checkpoint.every=0.001", "CheckpointSpec.every = 0.001 s is 100 step(s): writing "
     "checkpoints (the full state each time) will dominate the run time"),
])
def test_a_schedule_rounded_or_costly_is_warned_once(tmp_path, setting, fragment):
    """Warned once, as one line on stderr (``timesim: warning: ...``); the run goes on."""
    argv = ["run", WHITE, *SHORT, "--set", setting, "--out", str(tmp_path / "w.h5")]
    p = subprocess.run([sys.executable, "-m", "timesim.cli", *argv], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stderr.count("timesim: warning: ") == 1 and fragment in p.stderr, p.stderr


def test_force_replaces_a_result_file(capsys, files):
    assert main(["modes", QUICK, *SMALL, "--out", files["out"], "--force", "--json"]) == 0
    from timesim.files.results import read_result
    assert read_result(files["out"]).attrs["kind"] == "modes"


def test_a_tone_above_every_place_has_no_place(capsys):
    assert main(["tone", QUICK, *SMALL, "--freq", "50000", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["place_x_m"] is None


def test_a_closed_pipe_ends_quietly():
    """``timesim ... --json | head``: the reader is gone before the output comes; no
    traceback, the SIGPIPE status."""
    p = subprocess.Popen([sys.executable, "-m", "timesim.cli", "modes", QUICK, *SMALL,
                          "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 128 + signal.SIGPIPE
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_a_live_run_file_is_never_replaced(tmp_path):
    """While ``timesim run`` writes a file, neither ``run --force`` nor ``modes --out
    --force`` may replace it; the running job completes undisturbed."""
    run_file = tmp_path / "live.h5"
    cmd = [sys.executable, "-m", "timesim.cli"]
    writer = subprocess.Popen(cmd + ["run", str(ROOT / "runs" / "run_white.toml"), "--out",
                                     str(run_file), "--quiet", "--set", "simulation.duration=60",
                                     "--set", "checkpoint.every=0.05"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 240
        while not run_file.exists() and time.time() < deadline and writer.poll() is None:
            time.sleep(0.2)
        assert run_file.exists(), writer.stderr.read().decode()
        for argv in (["run", str(ROOT / "runs" / "run_white.toml"), "--out", str(run_file),
                      "--force", "--quiet"],
                     ["modes", QUICK, *SMALL, "--out", str(run_file), "--force"]):
            p = subprocess.run(cmd + argv, capture_output=True, text=True, timeout=240)
            assert p.returncode == 2, (argv, p.stderr)
            assert f"is being written by process {writer.pid}" in p.stderr, p.stderr
            assert writer.poll() is None
    finally:
        writer.send_signal(signal.SIGTERM)
        writer.wait(timeout=60)
    from timesim.timedomain.run import info
    assert info(run_file)["status"] == "interrupted"
    assert os.path.getsize(run_file) > 0


def test_progress_without_a_terminal_is_plain_lines(tmp_path):
    """Without a terminal, a sweep's progress is plain lines (no carriage-return bar),
    its final line printed once."""
    p = subprocess.run([sys.executable, "-m", "timesim.cli", "sweep", "modes", QUICK, *SMALL,
                        "--grid", "activity.f=0.5,0.9", "--workers", "0", "--out",
                        str(tmp_path / "s.h5")], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "\r" not in p.stderr
    assert p.stderr.count("sweep modes: 2 / 2 points, wall ") == 1, p.stderr


def test_a_machine_too_small_refuses_dense_modes_and_a_run(capsys, tmp_path, monkeypatch):
    """With memory for the design only: the dense eigenproblem and the time-domain run
    are refused by name, with their estimates, before they allocate."""
    import timesim.resources as resources
    from timesim.config.loader import load_config
    from timesim.model.family import design_memory

    cfg = load_config(QUICK, overrides=["model.N=600"])   # dense: 2398 states, ~180 MiB
    monkeypatch.setattr(resources, "available_memory", lambda: design_memory(cfg) + 2 ** 20)
    assert main(["modes", QUICK, "--set", "model.N=600"]) == 2
    assert "dense eigenvalues of 2398 states needs ~" in capsys.readouterr().err
    assert main(["run", WHITE, *SHORT, "--set", "model.N=600", "--out",
                 str(tmp_path / "r.h5")]) == 2
    assert "the time-domain run (N = 600, 1 members) needs ~" in capsys.readouterr().err
    assert not (tmp_path / "r.h5").exists()


def test_resume_until_nan_is_refused(capsys, tmp_path):
    out = str(tmp_path / "r.h5")
    assert main(["run", WHITE, *SHORT, "--out", out]) == 0
    assert main(["resume", out, "--until", "nan", "--quiet"]) == 2
    assert "--until nan: must be a finite model time" in capsys.readouterr().err


def test_type_switched_by_set_drops_the_files_other_keys_with_one_warning():
    """``--set activity.type=none`` on a config written for 'cancel' works: the file's f
    and resonance no longer apply and are dropped with one warning."""
    p = subprocess.run([sys.executable, "-m", "timesim.cli", "modes", QUICK, *SMALL, "--set",
                        'activity.type="none"', "--json"], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stderr.count("timesim: warning: ") == 1, p.stderr
    assert ("[activity] f, resonance of the config file do not apply to type = 'none'"
            in p.stderr), p.stderr


def test_a_scheduler_that_does_not_answer_leaves_no_file(tmp_path):
    out = tmp_path / "sweep.h5"
    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}
    p = subprocess.run([sys.executable, "-m", "timesim.cli", "sweep", "modes", QUICK,
                        "--grid", "model.N=20,30", "--out", str(out), "--scheduler",
                        "tcp://127.0.0.1:9"], capture_output=True, text=True, timeout=120,
                       env=env)
    assert p.returncode == 2, p.stderr
    assert "--scheduler 'tcp://127.0.0.1:9': cannot connect" in p.stderr, p.stderr
    assert not list(tmp_path.iterdir())


def test_two_result_writers_on_one_new_path(tmp_path):
    """Two `modes --out` started together on the same new path: both pass the check
    before their work, one writes the file, the other is refused by name at the end."""
    out = tmp_path / "m.h5"
    argv = [sys.executable, "-m", "timesim.cli", "modes", QUICK, "--set", "model.N=150",
            "--out", str(out)]
    procs = [subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    assert sorted(rc for rc, _ in results) == [0, 2], results
    loser = next(err for rc, err in results if rc == 2)
    assert "m.h5" in loser and ("meanwhile" in loser or "exists" in loser), loser
    from timesim.files.results import read_result
    assert read_result(out).attrs["kind"] == "modes"
    assert not list(tmp_path.glob(".*.tmp"))
