"""Physical properties of the spectral experiment kinds (Exps. 2, 4-8, 10 of docs/experiments.md),
each checked on a small variant of its runs/experiments file against theory or an
independent route."""
from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

import timesim
from timesim.experiments import load_experiment, run_experiment

ROOT = Path(__file__).resolve().parents[1] / "runs" / "experiments"
from timesim.constants import TWO_PI


def run(tmp_path, name, *sets, quick=True):
    """Run runs/experiments/NAME.toml with ``sets`` and return (datasets, attrs, summary)."""
    exp = load_experiment(ROOT / f"{name}.toml", quick=quick, overrides=list(sets))
    out = tmp_path / f"{name}.h5"
    summary = run_experiment(exp, out)
    with h5py.File(out) as f:
        data = {k: f[k][()] for k in f if k not in ("config", "config_resolved")}
        attrs = dict(f.attrs)
    return data, attrs, summary, exp


def test_all_eigenvalues_counts_and_trace(tmp_path):
    """3N - 1 eigenvalues: N oscillating pairs (N - 1 BM segments and the OW) and N - 1
    non-oscillating ones, one per kernel state; their sum is trace J (an identity of the
    matrix, independent of the eigen solver); each real eigenvalue lies near a kernel
    decay rate -r: the local feedback shifts it by ~f xi = 99 1/s, <= 5 % of r >= 2100 1/s."""
    from timesim.solvers.statespace import jacobian

    d, _, s, exp = run(tmp_path, "all_eigenvalues", "model.N=40")
    N = 40
    assert s["n_states"] == 3 * N - 1
    assert s["n_oscillating"] == s["n_conjugate"] == N
    assert s["n_real"] == N - 1
    J = jacobian(timesim.design(exp.config))[0]
    lam = d["eigenvalues"]
    assert abs(lam.sum().real - np.trace(J)) <= 1e-9 * np.abs(lam).sum()
    assert abs(lam.sum().imag) <= 1e-9 * np.abs(lam).sum()
    rates = np.sort(d["kernel_rates"].ravel())
    np.testing.assert_allclose(np.sort(-d["real_eigenvalues"]), rates, rtol=0.05)


def _tuned_file(tmp_path, overrides):
    """An HDF5 file whose C is C_50 (stands in for a self-tuned profile)."""
    from timesim.model.activity import cancelling_activity

    m = timesim.design(load_experiment(ROOT / "tone_profiles.toml", overrides=overrides).config)
    C, _ = cancelling_activity(m.K, m.xi, m.terms, m.x, 0.5)
    p = tmp_path / "tuned.h5"
    with h5py.File(p, "w") as f:
        f["C"] = C
    return p


def test_tone_profiles_places_and_bands(tmp_path):
    """Passive peak at the place w_res_pas(x) = 2 pi f, basal of it by at most a few
    resonance widths delta = xi / (2 k w) (where |K - w^2| = xi w) plus the grid; the
    band at the 2000 Hz place amplifies the 2000 Hz tone an order of magnitude more
    than the band off resonance (which the tones cross below its local resonance);
    both bands leave the 300 Hz peak within 5 %; C_50 everywhere amplifies both tones."""
    tuned = _tuned_file(tmp_path, ["model.N=400"])
    d, attrs, s, exp = run(tmp_path, "tone_profiles", "model.N=400",
                           f"experiment.tuned_path='{tuned}'", quick=False)
    p = exp.config.model
    dx = p.L / p.N
    x = d["x"]
    for j, fr in enumerate(d["freqs"]):
        w = TWO_PI * fr
        place = math.log(p.w0 / w) / p.k
        assert d["place_x"][j] == pytest.approx(place, rel=1e-12)
        delta = p.xi / (2 * p.k * w)
        peak = x[d["amplitude"][0, j].argmax()]
        assert place - 3 * delta - 2 * dx <= peak <= place + dx, (fr, peak, place)
    gain = d["peak_gain"]                       # (cases, freqs): 2000 Hz, 300 Hz
    # the at-place band raises the 2000 Hz peak by over 10x what the off band does
    assert gain[2, 0] - 1 > 10 * abs(gain[1, 0] - 1) and abs(gain[1, 0] - 1) < 0.05
    assert abs(gain[1, 1] - 1) < 0.05 and abs(gain[2, 1] - 1) < 0.05
    assert np.all(gain[3] > 1.05)
    assert json.loads(attrs["labels"])[1].startswith("friction reduced off resonance")
    assert np.all(d["max_growth_rate"] < 0)


def test_rms_vs_activity_equals_reduced_friction(tmp_path):
    """Derivative kernel: C_100f = f, and uniform C is the passive model with friction
    xi (1 - C) (an independent route through model.xi); the curve rises monotonically,
    and C at x0 alone raises the RMS there less than C everywhere."""
    from timesim.solvers.freqdomain import mean_square_height
    from timesim.model.noise import noise_spectrum

    d, _, s, exp = run(tmp_path, "rms_vs_activity", "model.N=60",
                       "experiment.f_values=[0.0, 0.5, 0.9, 0.99]")
    f = d["f_values"]
    np.testing.assert_allclose(d["C_x0"], f, rtol=1e-12)
    assert np.all(np.diff(d["rms_uniform"]) > 0)
    assert np.all(np.diff(d["rms_local"]) > 0)
    assert np.all(d["rms_local"][1:] < d["rms_uniform"][1:])
    n0 = int(np.abs(d["x"] - d["x0"]).argmin())
    for k in (1, 3):
        cfg = timesim.load_config(text=exp.config.text,
                                  overrides=[f"model.xi={100.0 * (1 - f[k])}"])
        ref = mean_square_height(timesim.design(cfg), noise_spectrum(cfg.noise), tol=1e-6)
        # both to quadrature tol 1e-4 in <h^2>: RMS within ~1e-4
        assert d["rms_uniform"][k] == pytest.approx(math.sqrt(ref.value[n0]), rel=2e-4)


def test_self_tuning_reports_convergence_honestly(tmp_path):
    """Converged cases meet the tolerance at every point, stay stable and lower the
    residual; a run stopped early says so (converged false, status max_iter)."""
    d, attrs, s, _ = run(tmp_path, "self_tuning",
                         "experiment.cases=[{color = \"white\", target = 1.05}]")
    assert s["converged"] == [True] and attrs["n_converged"] == 1
    ratio = d["rms_height"] ** 2 / d["h0"] ** 2
    assert np.max(np.abs(1 - ratio)) <= float(d["tol"])
    hist = d["residual_history"][0]
    hist = hist[np.isfinite(hist)]
    assert hist[-1] < hist[0] and hist.size == d["iterations"][0] + 1
    after = d["poles_after"][0]
    assert np.all(after[np.isfinite(after)].real < 0)
    d2, attrs2, s2, _ = run(tmp_path, "self_tuning", "tuning.max_iter=1", "tuning.tol=1e-6",
                            "experiment.cases=[{color = \"blue\", target = 1.05}]")
    assert s2["converged"] == [False] and s2["status"] == ["max_iter"]
    assert attrs2["n_converged"] == 0 and d2["residual"][0] > float(d2["tol"])


def test_extended_count_matches_dense_and_saturates(tmp_path):
    """Fast-path extended counts equal dense ones; the count grows with N and the
    growth slows (the apex resonance w_res_last, which bounds the extended band,
    converges as N grows); every structure N has all N oscillating modes."""
    d, _, s, _ = run(tmp_path, "extended_vs_n", "experiment.n_sweep=[20, 40, 80, 120]",
                     "experiment.dense_max_n=120", "experiment.n_structure=[30]",
                     "experiment.f_values=[0.5, 0.99]")
    n_ext, dense = d["n_extended"], d["n_extended_dense"]
    np.testing.assert_array_equal(n_ext, dense)
    steps = np.diff(n_ext, axis=1)
    assert np.all(steps >= 0) and np.all(steps[:, -1] <= steps[:, 0])
    assert d["structure_complete"].all()
    lam = d["structure"][0]
    assert np.count_nonzero(np.isfinite(lam)) == 30


def test_kernel_variants_criterion_agrees(tmp_path):
    """The analytic criterion predicts the extended-mode verdict of the eigenvalues for
    the single kernels; in the piecewise kernels it flags exactly the half using the
    exponential kernel (alpha = 2, whose Xi_net < 0 below resonance)."""
    d, attrs, s, exp = run(tmp_path, "kernel_variants", "model.N=60")
    labels = json.loads(attrs["labels"])
    crit = d["criterion_unstable"]
    single = [i for i, lab in enumerate(labels) if not lab.startswith("piecewise")]
    for i in single:
        assert (d["n_unstable_extended"][i] > 0) == crit[i].any(), labels[i]
    assert d["stable"][labels.index("zero derivative (1, 2)")]
    apex = d["x"] >= 0.5 * exp.config.model.L
    i = labels.index("piecewise: zero derivative | exponential 2")
    np.testing.assert_array_equal(crit[i], apex)
    j = labels.index("piecewise: exponential 2 | zero derivative")
    np.testing.assert_array_equal(crit[j], ~apex)


def test_talmadge_lowers_the_extended_band(tmp_path):
    """Talmadge's w1 < 0 lowers the apex resonance, the upper edge of the extended
    band, so fewer modes are extended; xi(x) = xi + gamma1 exp(-k x)."""
    d, _, s, exp = run(tmp_path, "talmadge_modes")
    p = exp.config.model
    std, tal = d["w_res_last"]
    assert tal < std
    assert s["n_extended"][1] < s["n_extended"][0]
    np.testing.assert_allclose(d["xi"][1], p.xi + p.gamma1 * np.exp(-p.k * d["x"]),
                               rtol=1e-12)
    for k in range(2):
        ext = d["extended"][k]
        assert np.all(ext[np.isfinite(ext)].imag <= d["w_res_last"][k])
