"""Run layer: statistics against the spectral solver, bookkeeping, blow-up, files, CLI.

Statistical checks start from a state drawn from the exact stationary covariance of the
stepped chain (``start = "stationary"``, dense, small N), so there is no transient and
no burn-in (the passive cochlea's slowest extended mode decays at only ~0.1 1/s). Their
tolerance is 4 batch-means standard errors; the batches are checked to be long enough
(lag-1 autocorrelation of the batch means < 0.3), otherwise the error would be too small.
"""
import argparse
import json

import h5py
import numpy as np
import pytest

from timesim.files import runfile
from timesim.files.jsonable import jsonable as _jsonable
from timesim.config.loader import load_config
from timesim.solvers.freqdomain import mean_square_height
from timesim.model import design
from timesim.model.noise import noise_spectrum
from timesim.cli.main import cmd_info, cmd_resume, cmd_run
from timesim.timedomain.run import info, resume, run

STABLE = ('[kernel]\ntype = "zero_derivative"\nalpha1 = 1.0\nalpha2 = 2.0\n'
          '[activity]\ntype = "cancel"\nf = 0.5\n')


@pytest.mark.parametrize("color", ["white", "pink"])
def test_mean_square_matches_the_spectral_solver(color, tmp_path):
    """N = 30, M = 4 members, 4 s from the stationary distribution, batches of 0.4 s
    (40 batch samples per point): the ensemble <h_n^2> at every point is within 4
    standard errors of (1/2pi) int S |H|^2 dw (t with 39 dof: P(|z| > 4) ~ 3e-4 per
    point, < 1% over the 29 correlated points; measured max 2.6 SE). The batch length
    matters: this model's slowest mode decays at 0.12 1/s, and with 0.05 s batches the
    batch means are correlated (lag-1 up to 0.7) and the error is underestimated by 40%
    (measured); from 0.4 s on the lag-1 correlation is <= 0.3, checked here with the
    estimate's own scatter (1/sqrt(40) ~ 0.16) as margin. The relative SE is ~3.5%, so a
    factor-2 slip in the noise level or a lost filter gain is caught at > 20 SE."""
    cfg = load_config(text=f'[model]\nN = 30\n{STABLE}[noise]\ncolor = "{color}"\n'
                           '[simulation]\nduration = 4.0\nensemble = 4\nstart = "stationary"\n'
                           'seed = 5\n[output]\nbatch = 0.4\n')
    out = tmp_path / "r.h5"
    res = run(cfg, out, progress=False)
    assert res.status == "completed" and res.n_batches == 10
    ref = mean_square_height(design(cfg), noise_spectrum(cfg.noise)).value
    z = (res.mean_square - ref) / res.mean_square_stderr
    assert np.abs(z).max() < 4, z
    d = info(out)
    assert d["batch_lag1_autocorr_max"] < 0.3 + 0.16
    assert np.allclose(d["rms_height_m"], np.sqrt(res.mean_square), rtol=1e-14)
    assert np.allclose(d["rms_height_stderr_m"], res.rms_height_stderr, rtol=1e-14)


def test_burn_in_batches_and_stderr_from_the_traces():
    """Everything the statistics report, recomputed from h recorded after every step:
    burn-in steps discarded, batch means per member, overall mean (partial last batch
    included), standard error std(b)/sqrt(n_b M) over full batches (1e-12: summation order)."""
    cfg = load_config(text=f'[model]\nN = 12\n{STABLE}[simulation]\nduration = 0.0105\n'
                           'burn_in = 0.002\nensemble = 3\n[output]\nbatch = 0.001\n'
                           'record_every = 1e-5\ntraces = "all"\n')
    res = run(cfg, None, progress=False)
    h = res.series["trace_h"]
    assert h.shape == (1050, 11, 3) and np.isclose(res.series["trace_t"][0], 1e-5)
    post = h[200:]                                   # steps 201 .. 1050
    b = post[:800].reshape(8, 100, 11, 3).__pow__(2).mean(axis=1)
    assert np.allclose(res.series["batch_mean_square"], b, rtol=1e-12)
    assert np.allclose(res.series["batch_t"], 0.002 + 0.001 * np.arange(1, 9))
    assert np.allclose(res.mean_square, (post ** 2).mean(axis=0).mean(axis=1), rtol=1e-12)
    k = b.shape[0] * 3                               # samples: (batch, member) pairs
    se = np.moveaxis(b, 2, 1).reshape(k, 11).std(axis=0, ddof=1) / np.sqrt(k)
    assert np.allclose(res.mean_square_stderr, se, rtol=1e-10)
    assert res.n_batches == 8 and res.C.shape == (11, 3)


def test_file_layout_units_and_memory_run_agree(tmp_path):
    """The run file carries config text, versions, units on every dataset, chunked +
    gzip-compressed series (traces chunked, uncompressed by default), traces at the
    nearest BM points (float32 on request), and the same numbers as an in-memory run
    (bit-identical)."""
    text = (f'[model]\nN = 20\n{STABLE}[simulation]\nduration = 0.05\nensemble = 2\n'
            '[checkpoint]\nevery = 0.01\n[output]\ntraces = [0.0101, 0.02]\n'
            'record_every = 1e-4\nfloat32 = true\n')
    cfg = load_config(text=text)
    p = tmp_path / "run.h5"
    res = run(cfg, p, progress=False)
    mem = run(cfg, None, progress=False)
    assert np.array_equal(res.state.X, mem.state.X)
    assert np.array_equal(res.mean_square, mem.mean_square)
    with h5py.File(p, "r") as f:
        assert f["config"][()].decode() == cfg.text
        assert f.attrs["kind"] == "run" and "timesim_version" in f.attrs
        x = f["static/trace_x"][...]
        dx = 3.5e-2 / 20
        assert np.allclose(x, [6 * dx, 11 * dx]) and list(f["static/trace_index"]) == [6, 11]
        ds = f["series/trace_h"]      # traces: chunked, uncompressed ("auto")
        assert ds.dtype == np.float32 and ds.compression is None and ds.chunks is not None
        assert f["series/batch_mean_square"].compression == "gzip"
        assert ds.shape == (500, 2, 2) and ds.attrs["units"] == "m"
        for g in ("static", "series", "checkpoint/slot0"):
            for name, obj in f[g].items():
                assert "units" in obj.attrs, (g, name)
        assert f["status"][()] == b"completed" and f["C"].shape == (19,)
    tr = runfile.read_run(p)["series"]["trace_h"]
    assert np.array_equal(tr, mem.series["trace_h"].astype(np.float32))
    d = info(p)
    for key in ("status", "model_time_s", "x_m", "rms_height_m", "rms_height_stderr_m", "C"):
        assert key in d
    assert d["model_time_s"] == pytest.approx(0.05) and d["C"].shape == (19,)
    json.dumps(_jsonable(d), allow_nan=False)
    with pytest.raises(ValueError, match="exists"):
        run(cfg, p, progress=False)


def test_blow_up_is_caught_with_time_position_and_cause(tmp_path):
    """Exponential kernel (alpha = 1) at f = 1.3, N = 20: extended modes grow at up to
    4.4 1/s (dense eigenvalues). The run stops with status "unstable", names the time,
    the position, an unstable extended mode and the analytic criterion (Im g~ < 0 below
    resonance for this kernel), keeps the data before the offending chunk (finite
    state, readable file) and refuses to resume."""
    cfg = load_config(text='[model]\nN = 20\n[kernel]\ntype = "exponential"\nalpha = 1.0\n'
                           '[activity]\ntype = "cancel"\nf = 1.3\n[simulation]\n'
                           'duration = 10.0\n[checkpoint]\nevery = 0.1\n')
    p = tmp_path / "bad.h5"
    res = run(cfg, p, progress=False)
    assert res.status == "unstable", res.message
    assert "blow-up at t = " in res.message and " mm (member 0)" in res.message
    assert "unstable extended mode" in res.message and "analytic criterion" in res.message
    assert 0.5 < res.model_time_s < 10.0 and np.isfinite(res.state.X).all()
    d = info(p)
    assert d["status"] == "unstable" and d["model_time_s"] == pytest.approx(res.model_time_s)
    with pytest.raises(ValueError, match="unstable"):
        cmd_resume(argparse.Namespace(file=str(p), until=None, quiet=True))
    # a stable model and a tiny threshold: the message says the model is stable
    cfg2 = load_config(text=f'[model]\nN = 12\n{STABLE}[simulation]\nduration = 0.1\n'
                            'max_height = 1e-12\n')
    res2 = run(cfg2, None, progress=False)
    assert res2.status == "unstable" and "is stable" in res2.message
    assert "raise [simulation] max_height" in res2.message


def test_cli_handlers_and_progress(tmp_path):
    """cmd_run / cmd_info / cmd_resume return (summary, text, exit status) like cli.py's
    handlers; --until extends a completed run; a progress callable sees the model time."""
    cfgfile = tmp_path / "c.toml"
    cfgfile.write_text(f'[model]\nN = 12\n{STABLE}[simulation]\nduration = 0.02\n'
                       '[output]\nbatch = 0.005\n')
    out = tmp_path / "o.h5"
    args = argparse.Namespace(config=str(cfgfile), set=["simulation.ensemble=2"],
                              out=str(out), force=False, quiet=True, json=True)
    summary, human, code = cmd_run(args)
    assert code == 0 and summary["status"] == "completed" and "status" in human
    json.dumps(_jsonable(summary), allow_nan=False)
    d, human, code = cmd_info(argparse.Namespace(file=str(out), json=False))
    assert code == 0 and d["n_members"] == 2 and "rms h" in human
    summary, _, code = cmd_resume(argparse.Namespace(file=str(out), until=0.03, quiet=True))
    assert code == 0 and summary["model_time_s"] == pytest.approx(0.03)
    assert info(out)["n_batches"] == 6
    seen = []
    run(load_config(str(cfgfile)), None, progress=lambda t, end, wall: seen.append((t, end)))
    assert seen[-1] == (pytest.approx(0.02), pytest.approx(0.02))


def test_extending_with_until_equals_a_longer_run(tmp_path):
    """resume --until T of a completed run = one run to T (batch length fixed by config)."""
    base = (f'[model]\nN = 12\n{STABLE}[simulation]\nensemble = 2\nseed = 4\n'
            '[noise]\ncolor = "pink"\n[output]\nbatch = 0.004\n')
    p = tmp_path / "a.h5"
    run(load_config(text=base.replace("seed = 4\n", "seed = 4\nduration = 0.02\n")), p,
        progress=False)
    ext = resume(p, until=0.05, progress=False)
    one = run(load_config(text=base.replace("seed = 4\n", "seed = 4\nduration = 0.05\n")),
              None, progress=False)
    assert np.array_equal(ext.state.X, one.state.X)
    assert np.array_equal(ext.mean_square, one.mean_square)
    a = runfile.read_run(p)["series"]["batch_mean_square"]
    assert np.array_equal(a, one.series["batch_mean_square"])


def test_a_run_from_a_profile_file_resumes_without_that_file(tmp_path, monkeypatch):
    """[activity] path (relative to the working directory): resume and info take the
    run file's C0 instead, so moving the profile file or resuming from another folder
    still ends bit-identical to one uninterrupted run."""
    (tmp_path / "a").mkdir()
    monkeypatch.chdir(tmp_path / "a")
    C = design(load_config(text=f'[model]\nN = 12\n{STABLE}')).C
    with h5py.File("prof.h5", "w") as f:
        f["C"] = C
    base = (f'[model]\nN = 12\n{STABLE.split("[activity]")[0]}[activity]\ntype = "profile"\n'
            'path = "prof.h5"\n[simulation]\nensemble = 2\nseed = 4\n[noise]\ncolor = "pink"\n'
            '[adaptation]\nenabled = true\ntau_a = 1.0\n[output]\nbatch = 0.004\n'
            'record_every = 0.002\n')
    run(load_config(text=base.replace("seed = 4\n", "seed = 4\nduration = 0.02\n")),
        tmp_path / "r.h5", progress=False)
    one = run(load_config(text=base.replace("seed = 4\n", "seed = 4\nduration = 0.05\n")),
              None, progress=False)
    monkeypatch.chdir(tmp_path)                       # prof.h5 is not in this folder
    ext = resume(tmp_path / "r.h5", until=0.05, progress=False)
    assert np.array_equal(ext.state.X, one.state.X) and np.array_equal(ext.C, one.C)
    assert np.array_equal(ext.mean_square, one.mean_square)
    assert np.isfinite(info(tmp_path / "r.h5")["averaging_number"]).all()


def test_schedule_errors_are_named(tmp_path):
    with pytest.raises(ValueError, match=r"OutputSpec\.record_every = 1e-06 s: shorter than"):
        run(load_config(text=f'[model]\nN = 12\n{STABLE}[output]\nrecord_every = 1e-6\n'),
            None, progress=False)
    with pytest.raises(ValueError, match=r"OutputSpec\.traces\[0\] = 0\.5: outside the BM"):
        run(load_config(text=f'[model]\nN = 12\n{STABLE}[output]\ntraces = [0.5]\n'),
            None, progress=False)
    with pytest.raises(ValueError, match="unstable .* no stationary distribution"):
        run(load_config(text='[model]\nN = 12\n[activity]\ntype = "cancel"\nf = 0.99\n'
                             '[simulation]\nstart = "stationary"\nmax_height = 1.0\n'),
            None, progress=False)


def test_ctrl_c_commits_an_interrupted_checkpoint(tmp_path):
    """SIGINT (Ctrl-C) during an in-process run: the chunk in progress completes, the
    file is closed with status "interrupted" and resuming it ends bit-identical to an
    uninterrupted run (the signal is raised from the progress callback)."""
    import os
    import signal

    text = (f'[model]\nN = 12\n{STABLE}[noise]\ncolor = "blue"\n[simulation]\n'
            'duration = 0.1\nensemble = 2\n[output]\nbatch = 0.01\n')
    cfg = load_config(text=text)
    sent = []
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN when started as a background job

    def progress(t, end, wall):
        if t > 0.03 and not sent:
            sent.append(t)
            os.kill(os.getpid(), signal.SIGINT)

    p = tmp_path / "i.h5"
    res = run(cfg, p, progress=progress)
    assert res.status == "interrupted" and "SIGINT" in res.message
    assert 0.03 < res.model_time_s < 0.1
    assert cmd_info(argparse.Namespace(file=str(p), json=False))[0]["status"] == "interrupted"
    done = resume(p, progress=False)
    one = run(cfg, None, progress=False)
    assert done.status == "completed" and np.array_equal(done.state.X, one.state.X)
    assert np.array_equal(done.mean_square, one.mean_square)
    assert signal.getsignal(signal.SIGINT) is before   # the run restored the handler


def test_threads_setting_changes_no_number(monkeypatch, tmp_path):
    """[simulation] threads = 1 and 2 give bit-identical runs (traces at two points,
    adaptation on, M = 3), also when the threaded run is stopped half-way and resumed
    from its file; PARALLEL_MIN_WORK = 0 so that these small chunks do use the
    threads. The kernel-level check is in test_stepper.py."""
    import numba

    from timesim.timedomain import stepper

    if numba.get_num_threads() < 2:
        pytest.skip("needs NUMBA_NUM_THREADS >= 2")
    monkeypatch.setattr(stepper, "PARALLEL_MIN_WORK", 0)
    res = []
    for threads in (1, 2):
        cfg = load_config(text=f'[model]\nN = 12\n{STABLE}[simulation]\nduration = 0.01\n'
                               f'ensemble = 3\nthreads = {threads}\n[adaptation]\n'
                               'enabled = true\ntarget = 1.2\ntau_a = 0.01\n'
                               '[checkpoint]\nevery = 0.002\n'
                               '[output]\nrecord_every = 1e-4\ntraces = [0.01, 0.02]\n')
        res.append(run(cfg, None, progress=False))
    a, b = res
    assert a.status == b.status == "completed"
    assert np.array_equal(a.state.X, b.state.X) and np.array_equal(a.C, b.C)
    for k in ("trace_h", "C", "msq", "batch_mean_square"):
        assert np.array_equal(a.series[k], b.series[k]), k
    half = tmp_path / "half.h5"                       # threads = 2 (cfg), stop at 0.006 s
    run(load_config(text=cfg.text, overrides=["simulation.duration=0.006"]), half,
        progress=False)
    c = resume(half, until=0.01, progress=False)
    assert np.array_equal(c.state.X, a.state.X) and np.array_equal(c.C, a.C)
    assert np.array_equal(c.state.msq, a.state.msq)


@pytest.mark.parametrize("kernel, color", [("zero_derivative", "white"),
                                           ("zero_derivative", "pink"),
                                           ("zero_derivative", "blue"),
                                           ("exponential", "white")])
def test_threshold_scale_is_the_largest_passive_rms(kernel, color):
    """The automatic threshold's scale (one log-grid transfer sweep, no pole search) is
    the largest spectral passive RMS height within 10 %: the threshold is 1e4 times it,
    and a 10 % error moves the detection of an exponential blow-up by only
    ln(1.1) / growth rate. The run's threshold is blowup_factor times that scale."""
    from timesim.timedomain.plan import RunPlan, passive_response_scale

    kern = ('[kernel]\ntype = "zero_derivative"\nalpha1 = 1.0\nalpha2 = 2.0\n'
            if kernel == "zero_derivative" else '[kernel]\ntype = "exponential"\nalpha = 10.0\n')
    cfg = load_config(text=f'[model]\nN = 200\n{kern}[activity]\ntype = "cancel"\nf = 0.5\n'
                           f'[noise]\ncolor = "{color}"\n[simulation]\nduration = 0.01\n')
    model = design(cfg)
    spectrum = noise_spectrum(cfg.noise)
    passive = model.with_activity(np.zeros_like(model.C))
    exact = np.sqrt(mean_square_height(passive, spectrum).value).max()
    scale = passive_response_scale(model, spectrum, 0.0)
    assert abs(scale / exact - 1) < 0.1, (scale, exact)
    plan = RunPlan(cfg).prepare()
    assert plan.threshold == pytest.approx(cfg.simulation.blowup_factor * scale, rel=1e-12)
    assert plan.passive is None                       # no adaptation: no spectral RMS


def test_threshold_scale_of_a_tone_is_its_peak_passive_response():
    """Deterministic input: the scale is peak pressure x max_w,n |H_passive|, here
    checked against tone responses on 4000 frequencies from 20 Hz to 40 kHz (a
    different grid and route: the peak of |H| must be found within 10 %)."""
    from timesim.solvers.freqdomain import tone_response
    from timesim.timedomain.plan import passive_response_scale

    cfg = load_config(text=f'[model]\nN = 200\n{STABLE}')
    model = design(cfg)
    passive = model.with_activity(np.zeros_like(model.C))
    peak = max(tone_response(passive, f, 0.0).amplitude.max()
               for f in np.geomspace(20.0, 4e4, 4000))
    scale = passive_response_scale(model, None, np.sqrt(2) * 20e-6)
    assert abs(scale / peak - 1) < 0.1, (scale, peak)


def test_run_progress_without_a_terminal_prints_its_size_first_and_final_line_once(tmp_path):
    """Without a terminal: the job's size (memory, file) first, the final line once."""
    import subprocess
    import sys
    from pathlib import Path

    cfg = Path(__file__).resolve().parents[1] / "runs" / "run_white.toml"
    p = subprocess.run([sys.executable, "-m", "timesim.cli", "run", str(cfg), "--out",
                        str(tmp_path / "r.h5"), "--set", "model.N=30", "--set",
                        "simulation.duration=0.6"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("timesim run: ")]
    assert "N = 30, 4 member(s), 60000 steps" in lines[0] and "memory ~" in lines[0]
    assert "file +" in lines[0]
    assert sum("t = 0.6 / 0.6 model-s" in ln for ln in lines) == 1, p.stderr
    assert "\r" not in p.stderr
