"""The commands a sweep can run per grid point: name -> (compute function, its keyword
options with defaults; None marks a required option). The functions are imported on
first use, so that reading the names (the CLI's parser) loads no numerical module."""
from __future__ import annotations

import importlib
from typing import Callable

OPTIONS = {
    "modes": {"fast": False, "vectors": False},
    "spectrum": {"tol": 1e-4},
    "tune": {},
    "tone": {"freq": None, "level": 0.0},
    "run": {},
}
FUNCTIONS = {
    "modes": "timesim.commands.modes:compute_modes",
    "spectrum": "timesim.commands.spectrum:compute_spectrum",
    "tune": "timesim.commands.tune:compute_tune",
    "tone": "timesim.commands.tone:compute_tone",
    "run": "timesim.commands.timedomain:compute_run",
}


def command_function(name: str) -> Callable:
    """The compute function of command ``name`` (a key of :data:`OPTIONS`)."""
    module, func = FUNCTIONS[name].split(":")
    return getattr(importlib.import_module(module), func)
