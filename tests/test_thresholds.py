"""The exponential kernel's stability threshold in alpha: the bisection's bracket against
dense eigenvalues recomputed from configs written here."""
import numpy as np
import pytest

from timesim.config.loader import load_config
from timesim.model import design
from timesim.solvers.statespace import jacobian
from timesim.solvers.thresholds import exponential_threshold

N = 40


def exponential(alpha=1.0, f=0.9, resonance="self_consistent", n=N):
    return load_config(text=f'[model]\nN = {n}\n[kernel]\ntype = "exponential"\n'
                            f'alpha = {float(alpha)!r}\n[activity]\ntype = "cancel"\n'
                            f'f = {f}\nresonance = "{resonance}"\n')


def dense_top(alpha, f, resonance):
    """The eigenvalue of largest Re (1/s) of the dense J, built from a config of its own."""
    lam = np.linalg.eigvals(jacobian(design(exponential(alpha, f, resonance)))[0])
    return lam[np.argmax(lam.real)]


@pytest.mark.parametrize("resonance", ["self_consistent", "passive"])
@pytest.mark.parametrize("f", [0.9, 0.99])
def test_bracket_holds_a_sign_change(resonance, f):
    r = exponential_threshold(exponential(), f, resonance=resonance, N=N)
    assert (r.f, r.N, r.resonance, r.route) == (f, N, resonance, "fast")
    assert 0 < r.alpha_lo < r.alpha_hi <= 1.01 * r.alpha_lo
    # bisection of (1, 100) to 1 %: ceil(log2(ln 100 / ln 1.01)) = 9 midpoints
    assert r.n_evaluations == 2 + 9
    lo, hi = dense_top(r.alpha_lo, f, resonance), dense_top(r.alpha_hi, f, resonance)
    # unstable below the threshold, stable above
    assert lo.real >= 0 > hi.real
    # the fast path's growth rates are the dense ones (its Arnoldi accuracy, relative
    # ~1e-10 of |lambda|, with the margin test_eigen allows it)
    assert abs(r.growth_lo - lo.real) <= 1e-7 * abs(lo)
    assert abs(r.growth_hi - hi.real) <= 1e-7 * abs(hi)


def test_dense_route_gives_the_same_bracket():
    fast = exponential_threshold(exponential(), 0.9, N=N)
    dense = exponential_threshold(exponential(), 0.9, N=N, route="dense")
    assert (dense.alpha_lo, dense.alpha_hi) == (fast.alpha_lo, fast.alpha_hi)
    assert dense.route == "dense"


def test_defaults_come_from_the_config():
    cfg = exponential(f=0.5, resonance="passive")
    r = exponential_threshold(cfg, 0.9, bracket=(2.0, 4.0), rtol=0.1)
    assert (r.resonance, r.N) == ("passive", N)
    assert r.alpha_hi / r.alpha_lo <= 1.1


@pytest.mark.parametrize("kw, match", [
    ({"f": 1.0}, r"f = 1\.0: must be a number in \(0, 1\)"),
    ({"f": 0}, r"f = 0: must be"),
    ({"f": True}, r"f = True: must be"),
    ({"resonance": "local"}, r"resonance = 'local': must be one of"),
    ({"N": 3}, r"N = 3: must be an integer >= 4"),
    ({"route": "exact"}, r"route = 'exact': must be one of 'fast', 'dense'"),
    ({"rtol": 0.0}, r"rtol = 0\.0: must be a number in \(0, 1\)"),
    ({"bracket": (5.0, 1.0)}, r"bracket = \(5\.0, 1\.0\): must be finite with 0 < lo < hi"),
    ({"bracket": (1.0,)}, r"bracket = \(1\.0,\): must be two numbers"),
    ({"bracket": (20.0, 40.0)}, r"bracket = \(20\.0, 40\.0\): has the same verdict at "
                                r"both ends .* widen it"),
])
def test_bad_arguments_are_named(kw, match):
    args = {"f": 0.9} | kw
    with pytest.raises(ValueError, match=match):
        exponential_threshold(exponential(), args.pop("f"), **args)


def test_non_exponential_kernel_or_family_refused():
    cfg = load_config(text='[kernel]\ntype = "zero_derivative"\nalpha1 = 1.0\nalpha2 = 2.0\n')
    with pytest.raises(ValueError, match=r"\[kernel\] type = 'zero_derivative'; needs "
                                         r'type = "exponential"'):
        exponential_threshold(cfg, 0.9)
    nk = load_config(text='[model]\nfamily = "neely_kim"\nN = 40\n')
    with pytest.raises(ValueError, match=r"family = 'neely_kim'; needs family = \"box\""):
        exponential_threshold(nk, 0.9)
