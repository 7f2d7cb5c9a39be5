"""C_100f and the resonance with activity."""
import numpy as np
import pytest

from timesim.model.kernels import impedance_at

from conftest import KERNELS


def z_at_resonance(m):
    return impedance_at(m.K, m.xi, m.C, m.terms, m.w_res[None, :])[0]


@pytest.mark.parametrize("variant", ["standard", "talmadge"])
@pytest.mark.parametrize("kernel", list(KERNELS))
@pytest.mark.parametrize("f", [0.5, 0.99, 1.0])
def test_cancel_sets_net_friction_and_resonance(model_factory, kernel, variant, f):
    m = model_factory(kernel=kernel, variant=variant, activity=f'type = "cancel"\nf = {f}')
    z = z_at_resonance(m)
    assert np.max(np.abs(z.real) / m.K) <= 1e-10
    xi_net = z.imag / (m.xi * m.w_res)
    assert np.max(np.abs(xi_net - (1 - f))) <= 1e-10


@pytest.mark.parametrize("kernel", ["exponential", "zero_derivative", "approximate_derivative"])
def test_passive_resonance_option_uses_w_pas(model_factory, kernel):
    m = model_factory(kernel=kernel, activity='type = "cancel"\nf = 0.9\nresonance = "passive"')
    from timesim.model.kernels import kernel_response_at
    w_pas = np.sqrt(m.K)
    im_z = m.xi * w_pas + m.C * kernel_response_at(m.terms, w_pas).imag
    assert np.allclose(im_z / (m.xi * w_pas), 0.1, atol=1e-10, rtol=0)
    # the resonance is then re-solved with that C: Re Z = 0 holds there, Xi_net != 1 - f
    z = z_at_resonance(m)
    assert np.max(np.abs(z.real) / m.K) <= 1e-10
    assert np.max(np.abs(z.imag / (m.xi * m.w_res) - 0.1)) > 1e-3


def test_exponential_resonance_shift_is_analytic(model_factory):
    """For g ~ 1/(r + iw), Re g / Im g = -r/w, so w_res^2 = K + f xi r exactly."""
    m = model_factory(kernel="exponential", activity='type = "cancel"\nf = 0.99')
    r = m.terms.r[0]
    assert np.allclose(m.w_res ** 2, m.K + 0.99 * m.xi * r, rtol=1e-12)
    # the shift is far from negligible near the apex (docs/model.md): several percent
    assert m.w_res[-1] / np.sqrt(m.K[-1]) - 1 > 0.02


def test_inactive_band_and_passive_limit(model_factory):
    m = model_factory(kernel="zero_derivative",
                      activity='type = "cancel"\nf = 0.99\ninactive = [0.45, 0.55]')
    L = m.params.L
    band = (m.x > 0.45 * L) & (m.x < 0.55 * L)
    assert band.any() and np.all(m.C[band] == 0) and np.all(m.C[~band] != 0)
    assert np.allclose(m.w_res[band], np.sqrt(m.K[band]), rtol=1e-14)
    p = model_factory(kernel="zero_derivative", activity='type = "none"')
    assert np.all(p.C == 0) and np.allclose(p.w_res, np.sqrt(p.K), rtol=1e-14)


def test_zero_derivative_with_alpha1_below_alpha2_gives_negative_C(model_factory):
    m = model_factory(kernel="zero_derivative", activity='type = "cancel"\nf = 0.99')
    assert np.all(m.C < 0)


def test_profile_activity_and_file(tmp_path, model_factory):
    import h5py
    from conftest import make_model
    ref = model_factory(kernel="exponential", activity='type = "cancel"\nf = 0.5')
    path = tmp_path / "c.h5"
    with h5py.File(path, "w") as f:
        f["C"] = ref.C
    m = make_model(kernel="exponential", activity=f'type = "profile"\npath = "{path}"')
    assert np.array_equal(m.C, ref.C)
    vals = ", ".join(repr(float(v)) for v in ref.C)
    m2 = make_model(kernel="exponential", activity=f'type = "profile"\nprofile = [{vals}]')
    assert np.array_equal(m2.C, ref.C)
    with pytest.raises(ValueError, match="profile"):
        make_model(kernel="exponential", activity='type = "profile"\nprofile = [1.0, 2.0]')
