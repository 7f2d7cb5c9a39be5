"""The one place where numba compile options are set."""
from numba import njit


def jit(fn=None, **extra):
    """``njit(cache=True, error_model="numpy")``; ``extra`` e.g. inline="always"."""
    deco = njit(cache=True, error_model="numpy", **extra)
    return deco if fn is None else deco(fn)


jit_parallel = njit(cache=True, error_model="numpy", parallel=True)
