"""Sweeps (timesim.commands.sweep): grid parsing and validation, per-point results against the
library called directly, resume after an interruption and after SIGKILL of the
client, and a LocalCluster of 2 workers, one of them killed mid-sweep."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import timesim.commands.sweep as sw
from timesim.cli.main import main
from timesim.config.loader import load_config
from timesim.solvers.eigen import modes, stability
from timesim.solvers.freqdomain import tone_response
from timesim.model import design

ROOT = Path(__file__).resolve().parents[1]
QUICK = str(ROOT / "runs" / "quickstart.toml")
SMALL = ["model.N=40"]
# dense modes at N = 150: ~0.2-0.5 s per point, long enough to kill something mid-sweep
SLOWER = ["model.N=150"]
GRID = ["kernel.alpha1=0.5,3", "activity.f=0.5:0.9:3"]


# --------------------------------------------------------------------------- grid

@pytest.mark.parametrize("spec, values", [
    ("kernel.alpha1=0.1:10:3:log", (0.1, 1.0, 10.0)),
    ("kernel.alpha1=1:2:3", (1.0, 1.5, 2.0)),
    ("model.N=20:40:3:lin", (20, 30, 40)),            # integer endpoints and step: ints
    ("kernel.alpha2=0.5, 1, 2", (0.5, 1, 2)),
    ("activity.resonance=passive,self_consistent", ("passive", "self_consistent")),
])
def test_axis_values(spec, values):
    a = sw.parse_axis(spec)
    assert a.key == spec.split("=")[0]
    assert a.values == pytest.approx(values) if not isinstance(values[0], str) \
        else a.values == values
    if spec.startswith("model.N"):
        assert all(isinstance(v, int) for v in a.values)


@pytest.mark.parametrize("spec, match", [
    ("kernel.alpha1", r"expected KEY=SPEC with SPEC a:b:n\[:log\|lin\]"),
    ("alpha1=1,2", r"key 'alpha1' must be section.key"),
    ("kernel.alpha1=", r"no values"),
    ("kernel.alpha1=1:2", r"'1:2' is not of the form a:b:n"),
    ("kernel.alpha1=x:2:3", r"start 'x' is not a number"),
    ("kernel.alpha1=1:2:1", r"count '1' must be an integer >= 2"),
    ("kernel.alpha1=1:2:2.5", r"count '2.5' must be an integer >= 2"),
    ("kernel.alpha1=1:2:3:cubic", r"scale 'cubic': allowed 'log' or 'lin'"),
    ("kernel.alpha1=0:2:3:log", r"log axis needs start and stop > 0"),
    ("kernel.alpha1=2:2:3", r"start and stop are equal"),
    ("kernel.alpha1=1,,2", r"empty value"),
    ("kernel.alpha1=1,2,1", r"repeats a value"),
    ("kernel.alpha1=inf:2:3", r"must be finite"),
])
def test_bad_axis(spec, match):
    with pytest.raises(ValueError, match=match):
        sw.parse_axis(spec)


@pytest.mark.parametrize("grid, match", [
    (["kernel.alpah1=1,2"], r"--grid point kernel.alpah1=1: \[kernel\] unknown key "
                            r"'alpah1'; allowed keys: .*alpha1"),
    (["model.N=2,40"], r"--grid point model.N=2: .*N"),
    (["nosuch.key=1,2"], r"unknown config section \[nosuch\]"),
    (["kernel.alpha1=1,2", "kernel.alpha1=3,4"], r"the same key on two axes"),
])
def test_bad_grid_fails_before_anything(tmp_path, grid, match, capsys):
    out = tmp_path / "s.h5"
    args = ["sweep", "modes", QUICK, "--out", str(out), "--workers", "0"]
    for g in grid:
        args += ["--grid", g]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "timesim: error: --grid" in err and "Traceback" not in err
    with pytest.raises(ValueError, match=match):
        sw.sweep("modes", QUICK, grid, out, workers=0, progress=False)
    assert not out.exists()


@pytest.mark.parametrize("command, extra, match", [
    ("spectrum", ["--fast"], r"--fast is not an option of spectrum"),
    ("tone", [], r"--freq is required"),
    ("spectrum", ["--tol", "2"], r"--tol 2.0: must be in"),
])
def test_bad_command_options(tmp_path, command, extra, match, capsys):
    out = tmp_path / "s.h5"
    assert main(["sweep", command, QUICK, "--grid", "activity.f=0.5,0.9", "--out", str(out),
                 "--workers", "0", *extra]) == 2
    assert match.split(":")[0].replace("\\", "") in capsys.readouterr().err
    assert not out.exists()


def test_other_sweep_in_file_refused(tmp_path):
    out = tmp_path / "s.h5"
    sw.sweep("tone", QUICK, ["activity.f=0.5,0.9"], out, options={"freq": 1000.0},
             sets=SMALL, workers=0, progress=False)
    for kw, what in ((dict(options={"freq": 2000.0}), "options"),
                     (dict(options={"freq": 1000.0}, axes=["activity.f=0.5,0.8"]), "axes")):
        axes = kw.pop("axes", ["activity.f=0.5,0.9"])
        with pytest.raises(ValueError, match=f"holds another sweep \\({what}"):
            sw.sweep("tone", QUICK, axes, out, sets=SMALL, workers=0, progress=False, **kw)
    with pytest.raises(ValueError, match="another config"):
        sw.sweep("tone", QUICK, ["activity.f=0.5,0.9"], out, options={"freq": 1000.0},
                 sets=["model.N=41"], workers=0, progress=False)


# --------------------------------------------------------------------------- results

def _point_config(values, extra=SMALL):
    sets = [f"kernel.alpha1={values[0]!r}", f"activity.f={values[1]!r}"]
    return load_config(QUICK, overrides=[*extra, *sets])


def test_serial_sweep_file_and_json(tmp_path, capsys):
    """The file's per-point and stacked data equal the library called directly (tone
    response; dense modes), and --json lists every point with its values."""
    out = tmp_path / "s.h5"
    assert main(["sweep", "tone", QUICK, "--set", "model.N=40", "--grid", GRID[0],
                 "--grid", GRID[1], "--freq", "1500", "--out", str(out), "--workers", "0",
                 "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["shape"] == [2, 3] and js["n_computed"] == 6 and js["n_skipped"] == 0
    assert [p["index"] for p in js["points"]] == [[i, j] for i in range(2) for j in range(3)]
    d = sw.read_sweep(out)
    assert d["attrs"]["complete"] and d["done"].all() and (d["status"] == 0).all()
    assert [k for k, _ in d["axes"]] == ["kernel.alpha1", "activity.f"]
    np.testing.assert_allclose(d["axes"][1][1], [0.5, 0.7, 0.9])
    amp = d["stacked"]["amplitude"]
    assert amp.shape == (2, 3, 39)
    with h5py.File(out) as f:
        assert f["stacked/amplitude"].attrs["units"] == "m"
        assert f["points/000004/amplitude"].attrs["units"] == "m"
    for p in js["points"]:
        i, j = p["index"]
        values = (p["values"]["kernel.alpha1"], p["values"]["activity.f"])
        ref = tone_response(design(_point_config(values)), 1500.0)
        np.testing.assert_allclose(amp[i, j], ref.amplitude, rtol=1e-12)
        assert p["summary"]["peak_amplitude_m"] == pytest.approx(ref.amplitude.max(),
                                                                 rel=1e-12)


def test_error_points_are_stored_with_their_status(tmp_path):
    """spectrum refuses unstable models (exit status 2): such points are stored as done
    with status 2 and the message; the stable ones carry data, NaN elsewhere."""
    out = tmp_path / "s.h5"
    rep = sw.sweep("spectrum", str(ROOT / "runs" / "exponential_c99.toml"),
                   ["activity.f=0.3,0.99"], out, sets=SMALL,
                   options={"tol": 1e-3}, workers=0, progress=False)
    assert rep.n_computed == 2 and not rep.failed
    d = sw.read_sweep(out)
    assert d["status"].tolist() == [0, 2]
    assert "unstable" in d["points"][(1,)]["attrs"]["error"]
    rms = d["stacked"]["rms_height"]
    assert np.isfinite(rms[0]).all() and np.isnan(rms[1]).all()


def test_resume_skips_stored_points(tmp_path, monkeypatch):
    """Interrupted after 2 of 6 points (KeyboardInterrupt in the 3rd), a rerun computes
    exactly the 4 others, and the result equals an uninterrupted sweep."""
    calls = []
    real = sw.command_point

    def counting(command, options, text):
        calls.append(text)
        if len(calls) == 3 and interrupt:
            raise KeyboardInterrupt
        return real(command, options, text)

    monkeypatch.setattr(sw, "command_point", counting)
    out = tmp_path / "s.h5"
    interrupt = True
    kw = dict(options={"freq": 800.0}, sets=SMALL, workers=0, progress=False)
    with pytest.raises(KeyboardInterrupt):
        sw.sweep("tone", QUICK, GRID, out, **kw)
    assert sw.read_sweep(out)["done"].sum() == 2
    interrupt = False
    calls.clear()
    rep = sw.sweep("tone", QUICK, GRID, out, **kw)
    assert len(calls) == 4 and rep.n_computed == 4 and rep.n_skipped == 2
    calls.clear()
    rep = sw.sweep("tone", QUICK, GRID, out, **kw)
    assert len(calls) == 0 and rep.n_skipped == 6
    ref = tmp_path / "ref.h5"
    sw.sweep("tone", QUICK, GRID, ref, **kw)
    np.testing.assert_array_equal(sw.read_sweep(out)["stacked"]["amplitude"],
                                  sw.read_sweep(ref)["stacked"]["amplitude"])


def _n_done(path):
    try:
        with h5py.File(path, "r") as f:
            return int(f.attrs["n_done"])
    except (OSError, KeyError):
        return 0


def test_client_killed_mid_sweep_resumes(tmp_path):
    """SIGKILL of a real `timesim sweep` process once a point is stored: the file
    stays readable with the stored points, and a rerun computes only the missing ones."""
    out = tmp_path / "s.h5"
    grid = ["kernel.alpha1=0.5,1.5", "activity.f=0.5,0.9"]
    cmd = [sys.executable, "-m", "timesim.cli", "sweep", "modes", QUICK, "--set",
           SLOWER[0], "--grid", grid[0], "--grid", grid[1], "--out", str(out),
           "--workers", "0"]
    env = os.environ | {"PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        t0 = time.monotonic()
        while _n_done(out) < 1 and proc.poll() is None and time.monotonic() - t0 < 60:
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    k = _n_done(out)
    assert 1 <= k < 4, f"the kill came too late ({k} of 4 points stored)"
    before = sw.read_sweep(out)
    rep = sw.sweep("modes", QUICK, grid, out, sets=SLOWER, workers=0, progress=False)
    assert rep.n_skipped == k and rep.n_computed == 4 - k
    d = sw.read_sweep(out)
    assert d["attrs"]["complete"]
    runs = {p["attrs"]["sweep_run"] for idx, p in d["points"].items()
            if idx in before["points"]}
    assert len(runs) == 1 and runs.isdisjoint(
        {p["attrs"]["sweep_run"] for idx, p in d["points"].items()
         if idx not in before["points"]})
    for idx, p in d["points"].items():
        a1, f = (v[i] for (_, v), i in zip(d["axes"], idx))
        s = stability(modes(design(_point_config((float(a1), float(f)), SLOWER))))
        assert p["summary"]["max_growth_rate"] == pytest.approx(s.max_growth, rel=1e-9)


# --------------------------------------------------------------------------- dask

@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client

    cluster = sw.local_cluster(2)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_local_cluster_workers(client):
    info = client.run(lambda: (os.environ.get("OPENBLAS_NUM_THREADS"), os.getpid()))
    assert len(info) == 2
    assert all(v[0] == "1" for v in info.values())
    assert len({v[1] for v in info.values()} | {os.getpid()}) == 3


def test_worker_killed_mid_sweep(client, tmp_path):
    """SIGKILL of a worker process while it computes a point: the sweep still stores
    every point, each equal to the serial (in-process) sweep of the same grid."""
    grid = ["kernel.alpha1=0.5,1.5,3.5", "activity.f=0.5,0.9"]
    out, ref = tmp_path / "s.h5", tmp_path / "ref.h5"
    pids = client.run(os.getpid)
    result = {}
    th = threading.Thread(target=lambda: result.update(rep=sw.sweep(
        "modes", QUICK, grid, out, sets=SLOWER, client=client, progress=False)))
    th.start()
    killed = None
    t0 = time.monotonic()
    while killed is None and th.is_alive() and time.monotonic() - t0 < 60:
        busy = [w for w, tasks in client.processing().items()
                if tasks and w in pids and _n_done(out) >= 1]
        if busy:
            killed = busy[0]
            os.kill(pids[killed], signal.SIGKILL)
        time.sleep(0.01)
    th.join(120)
    assert killed is not None, "no worker was busy mid-sweep"
    rep = result["rep"]
    assert not rep.failed and rep.n_computed == 6
    assert killed not in client.run(os.getpid)   # the nanny started a new worker
    sw.sweep("modes", QUICK, grid, ref, sets=SLOWER, workers=0, progress=False)
    got, want = sw.read_sweep(out), sw.read_sweep(ref)
    assert got["attrs"]["complete"] and (got["status"] == 0).all()
    np.testing.assert_allclose(got["stacked"]["max_growth_rate"],
                               want["stacked"]["max_growth_rate"], rtol=1e-9)
    for idx, p in want["points"].items():
        for name in ("extended", "localized"):
            np.testing.assert_allclose(got["points"][idx]["datasets"][name],
                                       p["datasets"][name], rtol=1e-9)


def test_running_scheduler_by_address(client, tmp_path, capsys):
    """--scheduler ADDRESS: the CLI connects to a running scheduler (the fixture's)."""
    out = tmp_path / "s.h5"
    assert main(["sweep", "tone", QUICK, "--set", "model.N=40", "--grid", GRID[1],
                 "--freq", "700", "--scheduler", client.scheduler.address, "--out",
                 str(out), "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["n_computed"] == 3
    pids = {p["attrs"]["pid"] for p in sw.read_sweep(out)["points"].values()}
    assert os.getpid() not in pids
    for p in js["points"]:
        cfg = load_config(QUICK, overrides=[*SMALL, f"activity.f={p['values']['activity.f']!r}"])
        ref = tone_response(design(cfg), 700.0)
        assert p["summary"]["peak_amplitude_m"] == pytest.approx(ref.amplitude.max(),
                                                                 rel=1e-12)


def test_run_points_equal_direct_runs(tmp_path):
    """sweep run: each point's statistics equal timesim.run.run on the same config
    (same seeds, so bit-identical)."""
    from timesim.timedomain.run import run

    out = tmp_path / "s.h5"
    sets = ["model.N=20", "simulation.duration=0.04", "simulation.burn_in=0.0",
            "simulation.ensemble=2", "checkpoint.every=0.02", "output.record_every=0.01"]
    path = str(ROOT / "runs" / "run_white.toml")
    rep = sw.sweep("run", path, ["simulation.seed=3,4"], out, sets=sets, workers=0,
                   progress=False)
    assert rep.n_computed == 2
    d = sw.read_sweep(out)
    for i, seed in enumerate((3, 4)):
        res = run(load_config(path, overrides=[*sets, f"simulation.seed={seed}"]), None,
                  progress=False)
        np.testing.assert_array_equal(d["stacked"]["mean_square"][i], res.mean_square)
        assert d["points"][(i,)]["summary"]["status"] == "completed"
    assert not np.array_equal(*d["stacked"]["mean_square"])
