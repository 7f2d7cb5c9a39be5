"""The one place where numba compile options are set."""
from numba import njit

jit = njit(cache=True, error_model="numpy")
jit_parallel = njit(cache=True, error_model="numpy", parallel=True)
