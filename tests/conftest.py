"""Shared fixtures: small models built once per session (keeps JIT and design cost low)."""
import pytest

from timesim.config.loader import load_config
from timesim.model import design

KERNELS = {
    "exponential": 'type = "exponential"\nalpha = 1.5',
    "approximate_derivative": 'type = "approximate_derivative"\nalpha1 = 1.0\nalpha2 = 2.0',
    "zero_derivative": 'type = "zero_derivative"\nalpha1 = 1.0\nalpha2 = 2.0',
    "convolved": 'type = "convolved"\nalpha1 = 1.0\nalpha2 = 3.0',
    "piecewise": 'type = "piecewise"\nsplit = 0.4\nbase = {type = "exponential", alpha = 1.0}\n'
                 'apex = {type = "zero_derivative", alpha1 = 1.0, alpha2 = 2.0}',
    "derivative": 'type = "derivative"',
    "exponentials": 'type = "exponentials"\ncoefficients = [1.0, -0.3, 0.1]\nalphas = [1.0, 2.5, 0.5]',
}


def make_config(N=40, kernel="exponential", variant="standard",
                activity='type = "cancel"\nf = 0.9', extra=""):
    text = (f'[model]\nN = {N}\nvariant = "{variant}"\n[kernel]\n{KERNELS[kernel]}\n'
            f'[activity]\n{activity}\n{extra}')
    return load_config(text=text)


def make_case(**kw):
    """(config, designed model) of :func:`make_config`."""
    cfg = make_config(**kw)
    return cfg, design(cfg)


def make_model(**kw):
    return make_case(**kw)[1]


@pytest.fixture(scope="session")
def model_factory():
    cache = {}

    def get(**kw):
        key = tuple(sorted(kw.items()))
        if key not in cache:
            cache[key] = make_model(**kw)
        return cache[key]

    return get
