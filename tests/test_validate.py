"""timesim validate: the quick validation passes, and its statistical machinery is exact.

The quick run (N = 40, ~25 s) is what CI relies on: every check must pass (all
tolerances come from error estimates; the seeds are fixed, so the run is
deterministic). The other tests check the pieces the tolerances rest on against
slow, obvious references: the Hann kernel, the geometric sums, the Welch
expectation (frequency grid vs the lag-window sum of the chain's exact
autocovariance) and the segment cross-covariances (closed form vs brute force).
"""
import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from timesim.validation import suite as V
from timesim.cli.main import main as cli_main
from timesim.validation import noise as VN
from timesim.config.loader import load_config
from timesim.model import design
from timesim.model.noise import noise_spectrum
from timesim.solvers.statespace import jacobian
from timesim.timedomain.stepper import design_stepper

RUNS = Path(__file__).resolve().parent.parent / "runs"


@pytest.fixture(scope="module")
def quick_checks():
    return V.validate(RUNS / "quickstart.toml", quick=True)


def test_quick_validation_passes(quick_checks):
    """Every quick check passes, none is skipped (the quickstart model is stable and the
    adaptation module exists), and all five kinds of check ran."""
    failed = [repr(c.as_dict(details=False)) for c in quick_checks if not c.passed]
    assert not failed, "\n".join(failed)
    assert not [c.name for c in quick_checks if c.skipped]
    names = " | ".join(c.name for c in quick_checks)
    for kind in ("free response", "mean square", "tone", "adaptation", "PSD"):
        assert kind in names
    assert "white noise" in names and "pink noise" in names
    for c in quick_checks:
        assert np.isfinite(c.tolerance) and c.tolerance > 0, c.name


def test_table_and_json(quick_checks):
    from timesim.cli import format as fmt
    from timesim.files.jsonable import jsonable
    summary = {"quick": True, "N": 40, "dt_s": 1e-5, "wall_s": 12.0,
               "checks": [c.as_dict() for c in quick_checks]}
    text = fmt.validate(summary)
    assert text.splitlines()[0] == "timesim validate (quick): N = 40, dt = 1e-05 s, 12 s wall"
    assert f"{len(quick_checks)} passed, 0 failed, 0 skipped" in text
    s = json.dumps(jsonable([c.as_dict() for c in quick_checks]), allow_nan=False)
    back = json.loads(s)
    assert all(d["status"] == "pass" for d in back)
    keys = {"name", "measured", "expected", "tolerance", "passed", "note", "unit"}
    assert all(keys <= set(d) for d in back)


def test_unstable_model_skips_stationary_checks():
    """An unstable model (exponential kernel, C_99: growing extended modes) has no
    stationary or steady state: those checks are skipped with the reason, the free
    response (growth included) still runs and passes."""
    cfg = load_config(RUNS / "exponential_c99.toml", overrides=["model.N=20"])
    checks = V.validate(cfg, quick=True, n_points=20)
    skipped = [c for c in checks if c.skipped]
    assert {c.name for c in skipped} >= {"mean square", "PSD", "tone"}
    assert all("unstable" in c.note for c in skipped if c.name != "adaptation steady state")
    free = [c for c in checks if c.name.startswith("free response")]
    assert free and all(c.passed for c in free)


# --------------------------------------------------------------------------- pieces

def test_hann_kernel_closed_forms():
    L = 64
    t = np.arange(L)
    w = np.sin(np.pi * t / L) ** 2           # periodic Hann (scipy 'hann', sym=False)
    nu = np.array([0.0, 0.3, 1.0, 2.5, 7.0, 20.25])
    direct = (w[None, :] * np.exp(-2j * np.pi * nu[:, None] * t[None, :] / L)).sum(axis=1)
    assert np.allclose(VN._hann_dtft(nu, L), direct, rtol=1e-12, atol=1e-12 * L)
    z = np.array([0.99 * np.exp(0.3j), 0.5 - 0.2j, 0.999999 * np.exp(2j * np.pi * 3 / L)])
    direct = (w[None, :] * z[:, None] ** t[None, :]).sum(axis=1)
    assert np.allclose(VN._hann_z(z, L), direct, rtol=1e-10)


def test_geometric_weight_sum():
    K = 37
    q = np.array([0.3, 0.999 * np.exp(0.01j), 1 - 1e-6, 0.9999999, 1e-3 + 0.2j])
    m = np.arange(K - 1)
    direct = ((K - 1 - m)[None, :] * q[:, None] ** m[None, :]).sum(axis=1)
    assert np.allclose(VN._G_sum(q, K), direct, rtol=1e-9)


@lru_cache(maxsize=None)
def _small():
    cfg = load_config(RUNS / "quickstart.toml", overrides=["model.N=16"])
    m = design(cfg)
    co = design_stepper(m, 1e-5)
    sp = noise_spectrum(cfg.noise)
    return m, co, sp, V.Chain(m, co, sigma=sp.sigma)


def _autocov(chain, j, n):
    mu = chain.eig[0]
    a = chain.modal_weights([j])[0]
    return np.real(np.exp(np.outer(np.arange(n), np.log(mu.astype(complex)))) @ a)


def test_chain_modal_autocovariance_and_tau():
    """R(0) of the modal expansion is the stationary variance; R(k) matches A^k P."""
    m, co, sp, ch = _small()
    R = _autocov(ch, 5, 4)
    P = ch.P
    h = ch.h[5]
    Ak = np.eye(P.shape[0])
    for k in range(4):
        assert R[k] == pytest.approx((Ak @ P)[h, h] * ch.T[h] ** 2, rel=1e-8)
        Ak = ch.A @ Ak
    assert np.all(ch.tau_int() > 0)


def test_welch_expectation_matches_lag_window_sum():
    """E[Welch] from the frequency grid (S |H|^2 of the spectral solver, warped) equals
    norm * sum_u R(|u|) rho_w(u) e^{-i w u} with the chain's exact autocovariance R: two
    independent routes (the theorem that the chain's spectrum is the warped continuous
    one). Also the segment cross-covariance: closed form vs brute-force double sum."""
    m, co, sp, ch = _small()
    L, dt = 400, co.dt
    idx = np.array([5])
    b0 = int(round(m.w_res[5] / (2 * np.pi) * L * dt))     # the bin of the local resonance
    bands = [[np.arange(b0 - 1, b0 + 2)]]
    lam = np.linalg.eigvals(jacobian(m)[0])
    (E, var, err), = VN._psd_expectation(m, sp, ch, idx, bands, L, 6, 1, lam)[0]
    t = np.arange(L)
    w = np.sin(np.pi * t / L) ** 2
    R = _autocov(ch, 5, 3 * L)
    rho = np.array([np.dot(w[:L - k], w[k:]) for k in range(L)])
    c = R[:L] * rho
    om = 2 * np.pi * bands[0][0] / L
    S = c[0] + 2 * np.array([np.sum(c[1:] * np.cos(o * t[1:])) for o in om])
    E_lag = 2 * dt / (w ** 2).sum() * S.mean()
    assert err < 1e-4 * E
    assert E == pytest.approx(E_lag, rel=max(1e-6, 2 * err / E))
    # segments one apart: E[X_0(a) X_1(b)^*] closed form vs sum_{t,t'} w w' R(t'-t+L) e^..
    bins = bands[0][0]
    Em = np.exp(-2j * np.pi * np.outer(bins, t) / L) * w
    D = t[None, :] - t[:, None] + L
    brute = Em @ R[D] @ Em.conj().T
    mu = ch.eig[0]
    a = ch.modal_weights(idx)[0]
    Wh = VN._hann_z(mu[:, None] * np.exp(2j * np.pi * bins[None, :] / L), L)
    closed = np.einsum("i,ia,ib->ab", a, Wh, Wh)
    assert np.abs(closed - brute).max() < 1e-7 * np.abs(brute).max()
    assert var > 0


def test_command_line_json(capsys):
    """``timesim validate CONFIG --quick --json``: one JSON object, exit 0 when every
    check passed or was skipped (a small unstable model keeps it fast)."""
    status = cli_main(["validate", str(RUNS / "exponential_c99.toml"), "--quick", "--n-points",
                       "20", "--json", "--quiet", "--set", "simulation.seed=3"])
    out = json.loads(capsys.readouterr().out)
    assert status == 0 and out["passed"] and out["N"] == 20 and out["quick"]
    assert out["n_skipped"] == 4 and len(out["checks"]) == out["n_checks"]
