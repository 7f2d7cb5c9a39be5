"""Plain JSON values from NumPy results (what the CLI prints and sweep files store)."""
from __future__ import annotations

import math

import numpy as np


def jsonable(v):
    """Plain JSON types; non-finite floats become null (JSON has no inf/nan)."""
    if isinstance(v, dict):
        return {k: jsonable(e) for k, e in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(e) for e in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    return v
