"""Neely & Kim (1986) model family: config and units, element, eigen, frequency, stepper."""
import numpy as np
import pytest

from timesim.config.loader import load_config
from timesim.solvers.freqdomain import transfer_function
from timesim.model import design
from timesim.solvers.mode_analysis import (max_growth, element_modes, participation_ratio,
                                     stability_boundary, zero_crossings)
from timesim.solvers.statespace import jacobian


def nk(N=60, **kw):
    lines = ['family = "neely_kim"', f"N = {N}"]
    for k, v in kw.items():
        lines.append(f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {v}")
    return design(load_config(text="[model]\n" + "\n".join(lines) + "\n"))


# --------------------------------------------------------------------------- units

def test_cgs_to_si_at_two_positions():
    # hand-computed from the cgs table: x = 1 cm and 2 cm are grid points 100, 200 at N = 250
    # (dx = 2.5 cm / 250 = 0.1 mm). e^-4 = 0.0183156389, e^-2 = 0.135335283,
    # e^-8 = 3.35462628e-4, e^-0.8 = 0.449328964, e^-1.6 = 0.201896518.
    m = nk(N=250, params="elliott2007")
    x1, x2 = 99, 199
    assert m.x[x1] == pytest.approx(0.01, rel=1e-12) and m.x[x2] == pytest.approx(0.02, rel=1e-12)
    hand = {  # name: (value at 1 cm, value at 2 cm), SI
        "k1": (1.1e9 * 0.0183156389 * 10, 1.1e9 * 3.35462628e-4 * 10),        # N/m^3
        "c1": ((20 + 1500 * 0.135335283) * 10, (20 + 1500 * 0.0183156389) * 10),  # N s/m^3
        "m1": (3e-3 * 10, 3e-3 * 10),                                          # kg/m^2
        "c3": (10 * 0.449328964 * 10, 10 * 0.201896518 * 10),                  # 2007 row
        "c4": (10 * 0.449328964 * 10, 10 * 0.201896518 * 10),
        "k4": (6.15e8 * 0.0183156389 * 10, 6.15e8 * 3.35462628e-4 * 10),
    }
    for name, (v1, v2) in hand.items():
        assert m.prof[name][x1] == pytest.approx(v1, rel=1e-8), name
        assert m.prof[name][x2] == pytest.approx(v2, rel=1e-8), name
    p = nk(params="erratum2011").params
    assert (p.H, p.W, p.L, p.rho) == pytest.approx((2e-3, 1e-3, 2.5e-2, 1e3))
    assert (p.k_m, p.c_m, p.m_m, p.A_s, p.A_m) == pytest.approx((2.1e6, 4e3, 0.45, 1e-6, 3.5e-5))
    assert nk(params="1986").params.H == pytest.approx(1e-3)


def test_config_overrides_and_errors():
    m = nk(params="1986", H=3e-3, gamma=0.5)
    assert m.params.H == 3e-3 and np.all(m.C == 0.5)
    text = '[model]\nfamily = "neely_kim"\nk1 = [0.0, 1.0e10, 400.0]\n'
    assert load_config(text=text).model.k1 == (0.0, 1e10, 400.0)
    bad = [("params = '1999'", "NeelyKimParams.params = '1999'"),
           ("gamma = -1.0", "NeelyKimParams.gamma = -1.0"),
           ("H = 0.0", "NeelyKimParams.H = 0.0"),
           ("k1 = [1.0, 2.0]", "NeelyKimParams.k1"),
           ("stapes_sign = 'up'", "NeelyKimParams.stapes_sign = 'up'"),
           ("w0 = 1.0", "unknown key 'w0'")]
    for line, msg in bad:
        with pytest.raises(ValueError, match=msg.replace("[", r"\[").replace("(", r"\(")):
            load_config(text=f'[model]\nfamily = "neely_kim"\n{line}\n')
    with pytest.raises(ValueError, match=r"\[kernel\]: not used"):
        load_config(text='[model]\nfamily = "neely_kim"\n[kernel]\ntype = "exponential"\n')
    with pytest.raises(ValueError, match="ModelParams.family = 'cat'"):
        load_config(text='[model]\nfamily = "cat"\n')


# --------------------------------------------------------------------------- element

def test_uncoupled_element_roots_are_zeros_of_its_impedance():
    # segment_blocks (time-domain rows) against the impedance formula (frequency domain):
    # with the pressure clamped to 0, the element's eigenvalues lambda satisfy
    # Z_n(w = -i lambda) = 0 for the BM-coupled roots; det(lambda - D_n) = 0 always.
    m = nk(N=40, gamma=0.6)
    D0, D1, _ = m.segment_blocks()
    D = D0 + m.C[:, None, None] * D1
    for n in (0, 20, 38):
        lam = np.linalg.eigvals(D[n])
        z = m.impedance_at(np.full(m.x.size, 0j) + (-1j * lam[:, None]))[:, n]
        # Z has a pole where Z2 + Z3 = 0; scale by that denominator to compare residuals
        q = m.tm[:, n]
        s = lam
        den = (q[3] + q[4] * s + q[5] * s * s) + (q[6] + q[7] * s)
        scale = np.abs(q[0]) + np.abs(q[2] * s * s) + np.abs(q[8])
        assert np.all(np.abs(z * den) <= 1e-9 * scale * np.abs(den).max()), n


# --------------------------------------------------------------------------- frequency domain

@pytest.mark.parametrize("params,conv", [
    ("erratum2011", {}), ("elliott2007", {}), ("1986", {"fluid_coupling": "unit"}),
    ("erratum2011", {"stapes_sign": "as_printed", "stapes_area": "one"})])
def test_transfer_function_matches_state_space(params, conv):
    m = nk(N=50, params=params, **conv)
    J, b, c = jacobian(m)
    w = 2 * np.pi * np.array([40.0, 333.0, 2500.0, 21000.0])
    tf = transfer_function(m, w)
    eye = np.eye(J.shape[0])
    for i, wi in enumerate(w):
        X = np.linalg.solve(1j * wi * eye - J, b)
        h = c @ X
        assert np.abs(tf.h[i] - h).max() <= 1e-8 * np.abs(h).max()
        assert abs(tf.ow[i] - X[1]) <= 1e-8 * abs(X[1])


def test_mean_square_matches_lyapunov():
    import scipy.linalg as sla

    from timesim.solvers.freqdomain import mean_square_height
    from timesim.model.noise import noise_spectrum
    from timesim.config.specs import NoiseSpec
    from timesim.solvers.statespace import state_scaling

    m = nk(N=30, gamma=0.3)
    J, b, c = jacobian(m)
    T = state_scaling(m)
    Js = J * (T[None, :] / T[:, None])                  # T^-1 J T
    bs = b / T
    P = sla.solve_continuous_lyapunov(Js, -np.outer(bs, bs))
    sigma = 1e-3
    ref = sigma ** 2 * np.diag((c.toarray() * T) @ P @ (c.toarray() * T).T)
    ms = mean_square_height(m, noise_spectrum(NoiseSpec(level=sigma)), tol=1e-6)
    assert np.abs(ms.value / ref - 1).max() <= 1e-4


# --------------------------------------------------------------------------- eigen

def test_passive_stable_every_set_and_printed_stapes_sign_is_not():
    for params in ("1986", "elliott2007", "erratum2011"):
        assert max_growth(nk(N=80, params=params, gamma=0.0)) < 0, params
    # the printed sign of the stapes coupling makes the passive model grow (a real mode)
    lam = np.linalg.eigvals(jacobian(nk(N=80, gamma=0.0, stapes_sign="as_printed"))[0])
    top = lam[np.argmax(lam.real)]
    assert top.real > 0 and abs(top.imag) < 1e-6 * abs(top.real)


def test_stability_boundary_brackets_a_sign_change():
    m = nk(N=60, params="1986")
    lo, hi = stability_boundary(m, tol=1e-3)
    assert hi - lo <= 1e-3 and 0 < lo < hi < 2
    assert max_growth(m.with_activity(np.full(m.x.size, lo))) < 0
    assert max_growth(m.with_activity(np.full(m.x.size, hi))) >= 0


def test_shape_measures_on_known_shapes():
    x = np.linspace(0, 1, 201)
    for k in (0, 1, 4):
        v = np.cos((k + 0.5) * np.pi * x) * np.exp(1j * 0.7)   # k + 1 half waves, a phase
        assert zero_crossings(v) == k
    assert participation_ratio(np.ones(50)) == pytest.approx(1.0)
    e = np.zeros(50)
    e[7] = 1
    assert participation_ratio(e) == pytest.approx(1 / 50)


def test_modes_split_and_shapes():
    m = nk(N=60)
    md = element_modes(m, vectors=True)
    assert md.n_extended == np.count_nonzero(md.oscillating.imag <= m.w_res_last)
    assert np.allclose(np.abs(md.bm).max(axis=1), 1.0)
    J = jacobian(m)[0]
    i = md.n_extended  # lowest localized mode: its eigenvector satisfies J v = lambda v
    from timesim.solvers.statespace import layout
    lay = layout(m)
    lam, V = np.linalg.eig(J)
    j = np.argmin(np.abs(lam - md.oscillating[i]))
    v = V[:, j] / V[lay.h, j][np.abs(V[lay.h, j]).argmax()]
    assert np.allclose(v[lay.h], md.bm[i], atol=1e-8)
    assert np.allclose(v[lay.q[1]], md.tm[i], atol=1e-8)


# --------------------------------------------------------------------------- time domain

def test_stepper_one_step_map_is_the_cayley_transform_of_J():
    from timesim.timedomain.stepper import design_stepper, transition_matrices

    m = nk(N=30)
    dt = 1e-5
    A, Bw = transition_matrices(design_stepper(m, dt))
    J, b, _ = jacobian(m)
    eye = np.eye(J.shape[0])
    A_ref = np.linalg.solve(eye - dt / 2 * J, eye + dt / 2 * J)
    B_ref = np.linalg.solve(eye - dt / 2 * J, b)
    assert np.abs(A - A_ref).max() <= 1e-12 * np.abs(A_ref).max()
    assert np.abs(Bw - B_ref).max() <= 1e-12 * np.abs(B_ref).max()


# --------------------------------------------------------------------------- CLI and figure

def test_cli_modes_tone_spectrum_and_figure(tmp_path, capsys):
    import importlib.util
    import json
    from pathlib import Path

    from timesim.cli.main import main

    cfg = Path(__file__).parents[1] / "runs" / "neely_kim_erratum2011.toml"
    files = []
    for N in (40, 60):
        out = tmp_path / f"m{N}.h5"
        assert main(["modes", str(cfg), "--set", f"model.N={N}", "--vectors", "--json",
                     "--out", str(out)]) == 0
        s = json.loads(capsys.readouterr().out)
        assert s["family"] == "neely_kim" and s["N"] == N and s["n_states"] == 2 + 4 * (N - 1)
        assert s["n_extended"] == len(s["extended_hz"]) and s["n_localized"] > 0
        files.append(out)
    assert main(["tone", str(cfg), "--set", "model.N=60", "--freq", "1000", "--json"]) == 0
    t = json.loads(capsys.readouterr().out)
    assert 0 < t["peak_x_m"] < 0.025 and t["peak_amplitude_m"] > 0
    assert main(["spectrum", str(cfg), "--set", "model.N=60", "--set", "model.gamma=0.5",
                 "--json", "--tol", "1e-3"]) == 0
    sp = json.loads(capsys.readouterr().out)
    assert len(sp["rms_height_m"]) == 59 and min(sp["rms_height_m"]) > 0
    spec = importlib.util.spec_from_file_location(
        "nk_fig", Path(__file__).parents[1] / "analysis" / "neely_kim_modes.py")
    fig = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fig)
    for compare in ([], [str(files[0])]):
        png = tmp_path / f"fig{len(compare)}.png"
        assert fig.main([str(files[1]), "--out", str(png), *(["--compare", *compare]
                                                             if compare else [])]) == 0
        assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_run_noise_and_tone(tmp_path, capsys):
    import json

    from timesim.cli.main import main

    base = ('[model]\nfamily = "neely_kim"\nN = 40\ngamma = 0.3\n'
            '[simulation]\ndt = 1e-6\nduration = 0.004\n[checkpoint]\nevery = 0.004\n')
    for inp in ('[input]\ntype = "noise"\n', '[input]\ntype = "tone"\nfreq_hz = 2000.0\n'):
        cfg = tmp_path / "c.toml"
        cfg.write_text(base + inp)
        out = tmp_path / "r.h5"
        assert main(["run", str(cfg), "--out", str(out), "--force", "--quiet"]) == 0
        capsys.readouterr()
        assert main(["info", str(out), "--json"]) == 0
        info = json.loads(capsys.readouterr().out)
        assert info["status"] == "completed" and min(info["rms_height_m"]) > 0
    bad = tmp_path / "a.toml"
    bad.write_text(base + "[adaptation]\nenabled = true\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "a.h5"), "--quiet"]) == 2
    assert "not available for [model] family = 'neely_kim'" in capsys.readouterr().err


@pytest.mark.slow
def test_validate_quick_passes():
    from timesim.config.loader import load_config
    from timesim.validation.suite import validate

    cfg = load_config(text='[model]\nfamily = "neely_kim"\nN = 40\ngamma = 0.3\n'
                           '[simulation]\ndt = 1e-6\n')
    checks = validate(cfg, quick=True)
    failed = [c.name for c in checks if not c.skipped and not c.passed]
    assert not failed and sum(not c.skipped for c in checks) >= 20


def test_scan_script_smoke(capsys):
    from timesim.experiments import neely_kim_scan as scan

    assert scan.main(["--N", "30", "40", "60", "--sets", "1986", "--signs", "reciprocal",
                      "--fluids", "b", "--gamma", "0.2"]) == 0
    row = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("1986")]
    assert len(row) == 1 and "reciprocal" in row[0] and "stable" in row[0]
