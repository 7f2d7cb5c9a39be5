"""The grid every model family shares: N points, dx = L/N, point 0 the oval window."""
from __future__ import annotations

import numpy as np


class Grid:
    """N points, dx = L/N (m), read from the family's ``params`` ([model] section)."""

    params: object

    @property
    def N(self) -> int:
        """Grid points (point 0 is the oval window)."""
        return self.params.N

    @property
    def dx(self) -> float:
        """m, grid spacing."""
        return self.params.L / self.N


def bm_positions(N: int, L: float) -> np.ndarray:
    """x_n = n L/N (m) of the BM points n = 1..N-1."""
    return np.arange(1, N) * (L / N)


def frozen(a) -> np.ndarray:
    """A contiguous, read-only copy-or-view of ``a``."""
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a
