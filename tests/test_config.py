"""Config validation: every bad input names its field, its value and the allowed range."""
import pytest

from timesim.config.loader import load_config
from timesim.model import design

BAD = [
    ('[model]\nN = 3', r"ModelParams\.N = 3: must be an integer >= 4"),
    ('[model]\nrho = -1.0', r"ModelParams\.rho = -1\.0: must be > 0"),
    ('[model]\nsigma_bm = 0.0', r"ModelParams\.sigma_bm = 0\.0: must be > 0"),
    ('[model]\nA_cs = -1e-6', r"ModelParams\.A_cs"),
    ('[model]\nL = 0.0', r"ModelParams\.L = 0\.0: must be > 0"),
    ('[model]\nW_bm = -2.0', r"ModelParams\.W_bm"),
    ('[model]\nxi = nan', r"ModelParams\.xi = nan: must be finite"),
    ('[model]\nw0 = inf', r"ModelParams\.w0 = inf: must be finite"),
    ('[model]\nvariant = "cat"', r"ModelParams\.variant = 'cat': must be one of"),
    ('[model]\nfoo = 1', r"\[model\] unknown key 'foo'"),
    ('[kernel]\ntype = "gaussian"', r"KernelSpec\.type = 'gaussian': must be one of"),
    ('[kernel]\ntype = "exponential"\nalpha1 = 2.0', r"KernelSpec\.alpha1 = 2\.0: is not a parameter"),
    ('[kernel]\ntype = "zero_derivative"\nalpha1 = 1.0', r"KernelSpec\.alpha2 = None: is required"),
    ('[kernel]\ntype = "convolved"\nalpha1 = 1.0\nalpha2 = 1.0', r"KernelSpec\.alpha2"),
    ('[kernel]\ntype = "exponential"\nalpha = -1.0', r"KernelSpec\.alpha = -1\.0: must be > 0"),
    ('[activity]\ntype = "cancel"\nf = 1.6', r"ActivitySpec\.f = 1\.6: must be in \[0\.0, 1\.5\]"),
    ('[activity]\ntype = "cancel"\nf = -0.1', r"ActivitySpec\.f = -0\.1"),
    ('[activity]\ninactive = [0.5, 1.2]', r"ActivitySpec\.inactive = 1\.2: must be in \[0\.0, 1\.0\]"),
    ('[activity]\ninactive = [0.55, 0.45]', r"ActivitySpec\.inactive = \[0\.55, 0\.45\]: must be increasing"),
    ('[activity]\ntype = "boost"', r"ActivitySpec\.type = 'boost'"),
    ('[noise]\ncolor = "red"', r"NoiseSpec\.color = 'red'"),
    ('[noise]\nlevel = 0.0', r"NoiseSpec\.level = 0\.0: must be > 0"),
    ('[stiffness]\nnoise = -0.1', r"StiffnessSpec\.noise = -0\.1"),
    ('[tuning]\nmax_iter = 0', r"TuningSpec\.max_iter = 0"),
    ('[tuning]\nrelax_step = 0', r"TuningSpec\.relax_step = 0: must be in \[1e-06, 1\.0\]"),
    ('[tuning]\nrelax_iter = -1', r"TuningSpec\.relax_iter = -1: must be an integer >= 0"),
    ('[simulashun]\ndt = 1', r"unknown config section \[simulashun\]"),
    ('[input]\ntype = "sweep"', r"InputSpec\.type = 'sweep': must be one of"),
    ('[input]\nfreq_hz = -1.0', r"InputSpec\.freq_hz = -1\.0: must be > 0"),
    ('[input]\nramp_s = -0.1', r"InputSpec\.ramp_s = -0\.1: must be >= 0"),
    ('[input]\nclick_s = 0.01\nperiod_s = 0.005', r"InputSpec\.period_s = 0\.005: must exceed"),
    ('[input]\nlevel_db_spl = 300', r"InputSpec\.level_db_spl = 300: must be in"),
    ('[input]\nloop = 1', r"InputSpec\.loop = 1: must be true or false"),
    ('[input]\nvolume = 3', r"\[input\] unknown key 'volume'"),
    ("[simulation]\ndt = 0.01", r"SimulationSpec\.dt = 0\.01: must be in"),
    ("[simulation]\nduration = -1.0", r"SimulationSpec\.duration = -1\.0: must be > 0"),
    ("[simulation]\nensemble = 0", r"SimulationSpec\.ensemble = 0: must be an integer >= 1"),
    ("[simulation]\nseed = 1.5", r"SimulationSpec\.seed = 1\.5: must be an integer"),
    ("[simulation]\nthreads = -1", r"SimulationSpec\.threads = -1: must be an integer >= 0"),
    ("[simulation]\nthreads = 1.5", r"SimulationSpec\.threads = 1\.5: must be an integer"),
    ("[simulation]\nduration = 1.0\nburn_in = 2.0", r"SimulationSpec\.burn_in = 2\.0: must be in"),
    ('[simulation]\nstart = "hot"', r"SimulationSpec\.start = 'hot'"),
    ("[checkpoint]\nevery = 0", r"CheckpointSpec\.every = 0: must be > 0"),
    ("[output]\nrecord_every = -1e-3", r"OutputSpec\.record_every = -0\.001: must be > 0"),
    ('[output]\ntraces = "some"', r"OutputSpec\.traces = 'some': must be one of"),
    ("[output]\ntraces = [0.01, -0.02]", r"OutputSpec\.traces\[1\] = -0\.02"),
    ("[output]\nfloat32 = 1", r"OutputSpec\.float32 = 1: must be true or false"),
    ("[simulation]\ndtt = 1e-5", r"\[simulation\] unknown key 'dtt'"),
    ('[model\nN = 4', r"invalid TOML"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_bad_input_is_named(text, message):
    with pytest.raises(ValueError, match=message):
        load_config(text=text)


def test_defaults_and_overrides():
    cfg = load_config(text="", overrides=["model.N=50", "kernel.type=zero_derivative",
                                          "kernel.alpha1=1", "kernel.alpha2=2",
                                          "model.xi_ow=5e4", "activity.inactive=[0.4, 0.6]"])
    assert cfg.model.N == 50 and cfg.model.xi_ow == 5e4
    assert cfg.kernel.type == "zero_derivative" and cfg.kernel.alpha2 == 2.0
    assert cfg.activity.inactive == (0.4, 0.6)
    again = load_config(text=cfg.text)  # the stored text reproduces the config
    assert again.model == cfg.model and again.kernel == cfg.kernel
    assert again.activity == cfg.activity
    with pytest.raises(ValueError, match="expected section.key=value"):
        load_config(text="", overrides=["N=4"])


def test_piecewise_nested_tables_validate():
    with pytest.raises(ValueError, match=r"\[kernel\.apex\] unknown key 'beta'"):
        load_config(text='[kernel]\ntype = "piecewise"\nbase = {type = "exponential"}\n'
                         'apex = {type = "exponential", beta = 1.0}')


def test_stiffness_noise_is_seeded():
    a = design(load_config(text="[model]\nN = 30\n[stiffness]\nnoise = 0.01\nseed = 3"))
    b = design(load_config(text="[model]\nN = 30\n[stiffness]\nnoise = 0.01\nseed = 3"))
    c = design(load_config(text="[model]\nN = 30\n[stiffness]\nnoise = 0.01\nseed = 4"))
    p = design(load_config(text="[model]\nN = 30"))
    assert (a.K == b.K).all() and not (a.K == c.K).all()
    rel = a.K / p.K - 1
    assert 0.002 < rel.std() < 0.02 and (a.w_pas == p.w_pas).all()
