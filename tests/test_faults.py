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
