"""Faults while writing a run file: a full disk stops the run cleanly, never reports
success on damaged data, and the run resumes bit-identically once space is freed."""
import shutil
import subprocess
import sys
from collections import namedtuple
from pathlib import Path

import pytest

from timesim.config.loader import load_config
from timesim.files import runfile
from timesim.files.runfile import DiskFullError
from timesim.timedomain.run import info, resume, run

from test_resume import BASE, assert_same_run

Usage = namedtuple("Usage", "total used free")


def config():
    return load_config(text=BASE.format(N=24, duration=0.3, every=0.05))


def test_full_disk_stops_the_run_at_its_last_checkpoint_and_resume_is_bit_identical(
        tmp_path, monkeypatch):
    """The disk 'fills' at the 4th space check (create, then the checkpoints): the run
    raises DiskFullError naming the file, the file says "failed" with that cause at its
    last good checkpoint, and after space comes back a resume ends bit-identical to an
    uninterrupted run."""
    ref = tmp_path / "ref.h5"
    run(config(), ref, progress=False)
    calls = [0]
    real = shutil.disk_usage

    def filling(path):
        calls[0] += 1
        u = real(path)
        return Usage(u.total, u.used, u.free if calls[0] < 4 else 1 << 20)

    monkeypatch.setattr(runfile.shutil, "disk_usage", filling)
    out = tmp_path / "full.h5"
    with pytest.raises(DiskFullError, match=r"full\.h5: no space for the next write"):
        run(config(), out, progress=False)
    d = info(out)
    assert d["status"] == "failed" and "no space" in d["message"]
    assert 0 < d["model_time_s"] < 0.3
    monkeypatch.setattr(runfile.shutil, "disk_usage", real)
    done = resume(out, progress=False)
    assert done.status == "completed"
    assert_same_run(ref, out)


def test_full_disk_at_creation_leaves_no_file(tmp_path, monkeypatch):
    monkeypatch.setattr(runfile.shutil, "disk_usage", lambda p: Usage(1 << 30, 1 << 30, 0))
    with pytest.raises(DiskFullError, match="no space"):
        run(config(), tmp_path / "none.h5", progress=False)
    assert not list(tmp_path.iterdir())


def _tmpfs(path: Path, size: str) -> bool:
    path.mkdir()
    ok = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                        capture_output=True).returncode == 0
    return ok


def test_a_real_full_file_system_is_reported_not_completed(tmp_path):
    """`timesim run` into a 12 MiB tmpfs with traces that need more: a clear error with
    the file's name, exit status 2, no 'completed' (needs root and tmpfs)."""
    mnt = tmp_path / "tiny"
    if not _tmpfs(mnt, "12m"):
        pytest.skip("cannot mount a tmpfs here")
    try:
        cfg = Path(__file__).resolve().parents[1] / "runs" / "run_white.toml"
        p = subprocess.run([sys.executable, "-m", "timesim.cli", "run", str(cfg), "--out",
                            str(mnt / "r.h5"), "--quiet", "--set", "simulation.duration=20",
                            "--set", "output.record_every=0.001", "--set",
                            "output.traces = [0.01, 0.015, 0.02, 0.025, 0.03]"],
                           capture_output=True, text=True, timeout=600)
        assert p.returncode == 2, (p.returncode, p.stdout, p.stderr[-2000:])
        assert "r.h5: no space for the next write" in p.stderr
        assert "completed" not in p.stdout and "Traceback" not in p.stderr
        assert info(mnt / "r.h5")["status"] == "failed"
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


# --------------------------------------------------------------------------- damaged files

@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A completed run file (several checkpoints) and its uninterrupted twin."""
    d = tmp_path_factory.mktemp("damaged")
    run(config(), d / "ref.h5", progress=False)
    return d


def _copy(finished, tmp_path, name="c.h5"):
    p = tmp_path / name
    shutil.copyfile(finished / "ref.h5", p)
    return p


def _edit(path, edit):
    import h5py
    with h5py.File(path, "r+") as f:
        edit(f)


def _active(f):
    return f[f"checkpoint/slot{int(f['checkpoint/active'][()])}"]


@pytest.mark.parametrize("damage", ["nan_in_state", "step_counter", "rng_state"])
def test_a_damaged_checkpoint_falls_back_to_the_previous_one(finished, tmp_path, damage):
    """A NaN in the state, a changed step counter or RNG state in the latest checkpoint:
    info names the damage and reads the previous checkpoint; resume continues from it and
    ends bit-identical to the uninterrupted run."""
    import numpy as np

    p = _copy(finished, tmp_path)

    def edit(f):
        sg = _active(f)
        if damage == "nan_in_state":
            X = sg["X"][()]
            X[3, 1, 0] = np.nan
            sg["X"][...] = X
        elif damage == "step_counter":
            sg["step"][...] = int(sg["step"][()]) - 7
        else:
            r = sg["rng"][()]
            r[0, 0] ^= 1
            sg["rng"][...] = r

    _edit(p, edit)
    d = info(p)
    assert "is damaged (its data do not match its integrity record)" in d["damaged"]
    assert d["model_time_s"] < info(finished / "ref.h5")["model_time_s"]
    with pytest.warns(UserWarning, match="using the previous checkpoint"):
        done = resume(p, progress=False)
    assert done.status == "completed" and not info(p)["damaged"]
    assert_same_run(finished / "ref.h5", p)


def test_both_checkpoints_damaged_is_refused(finished, tmp_path):
    p = _copy(finished, tmp_path)

    def edit(f):
        for k in (0, 1):
            sg = f[f"checkpoint/slot{k}"]
            sg["n_sum"][...] = int(sg["n_sum"][()]) + 1
    _edit(p, edit)
    for call in (info, resume):
        with pytest.raises(ValueError, match="both checkpoints are damaged"):
            call(p)


@pytest.mark.parametrize("damage, fragment", [
    (lambda f: f["checkpoint/active"].__setitem__(..., 5), "checkpoint/active = 5: must be 0 or 1"),
    (lambda f: f.__delitem__("static/x"), "damaged run file"),
    (lambda f: f.__delitem__(_active(f).name), "damaged run file"),
    (lambda f: f.__delitem__("config"), "damaged run file"),
    (lambda f: f.__delitem__("series"), "damaged run file"),
])
def test_a_damaged_run_file_gets_a_clear_error(finished, tmp_path, damage, fragment):
    """info and resume of a file with a part deleted, or an impossible slot index."""
    p = _copy(finished, tmp_path)
    _edit(p, damage)
    for argv in (["info", str(p)], ["resume", str(p), "--quiet"]):
        r = subprocess.run([sys.executable, "-m", "timesim.cli", *argv], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 2 and fragment in r.stderr, (argv, r.stderr)
        assert "Traceback" not in r.stderr


@pytest.mark.parametrize("size", [0, 1000, 20_000, 100_000, -1000])
def test_a_truncated_or_foreign_file_is_refused_quickly(finished, tmp_path, size):
    """Truncated at several sizes (-1000: 1000 bytes short), or empty: info and resume end
    within seconds with a message naming the file (an SWMR open of such a file hangs)."""
    import os

    p = _copy(finished, tmp_path)
    full = os.path.getsize(p)
    os.truncate(p, size if size >= 0 else full + size)
    for argv in (["info", str(p)], ["resume", str(p), "--quiet"]):
        r = subprocess.run([sys.executable, "-m", "timesim.cli", *argv], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2, (argv, r.stderr)
        want = "empty file (0 bytes)" if size == 0 else "truncated ("
        assert str(p) in r.stderr and want in r.stderr, r.stderr


def test_the_previous_checkpoint_deleted_info_reads_resume_refuses(finished, tmp_path):
    """Only the older slot gone: the latest checkpoint is intact and readable; a resume
    (which would write that slot next) is refused by name."""
    p = _copy(finished, tmp_path)

    def edit(f):
        del f[f"checkpoint/slot{1 - int(f['checkpoint/active'][()])}"]
    _edit(p, edit)
    assert info(p)["status"] == "completed"
    with pytest.raises(ValueError, match=r"damaged run file \(no checkpoint/slot"):
        resume(p, until=0.4, progress=False)


def test_a_foreign_file_as_run_or_profile_is_refused_by_name(tmp_path):
    from timesim.model import design

    p = tmp_path / "notes.h5"
    p.write_text("not hdf5")
    with pytest.raises(ValueError, match="notes.h5: not an HDF5 file"):
        info(p)
    with pytest.raises(ValueError, match=r"ActivitySpec.path = .*notes.h5.*not an HDF5 file"):
        design(load_config(text=f'[model]\nN = 20\n[activity]\ntype = "profile"\n'
                                f'path = "{p}"\n'))


def test_two_runs_started_together_on_one_new_path(tmp_path):
    """Concurrent writers: of two `timesim run` started at once on the same new path,
    one completes and the other is refused by name; the file is the winner's, whole."""
    from timesim.timedomain.run import info

    cfg = Path(__file__).resolve().parents[1] / "runs" / "run_white.toml"
    out = tmp_path / "shared.h5"
    argv = [sys.executable, "-m", "timesim.cli", "run", str(cfg), "--out", str(out),
            "--quiet", "--set", "model.N=30", "--set", "simulation.duration=1"]
    procs = [subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    results = [(p.wait(timeout=600), p.stderr.read()) for p in procs]
    codes = sorted(rc for rc, _ in results)
    assert codes == [0, 2], results
    loser = next(err for rc, err in results if rc == 2)
    assert "shared.h5" in loser and ("exists" in loser or "meanwhile" in loser
                                     or "being written by process" in loser), loser
    d = info(out)
    assert d["status"] == "completed" and d["model_time_s"] == pytest.approx(1.0)
    assert not list(tmp_path.glob(".*.tmp"))
