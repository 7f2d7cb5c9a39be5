"""timesim: eigenmode, frequency-domain and time-domain simulation of an active 1D
cochlea box model (Momi et al., PRX Life 2025; Talmadge et al. 1998).

Typical use::

    import timesim
    cfg = timesim.load_config("runs/quickstart.toml", overrides=["model.N=400"])
    model = timesim.design(cfg)
    verdict = timesim.stability(timesim.modes(model))
    result = timesim.run(timesim.load_config("runs/run_white.toml"), "out/r.h5")

The names below are re-exported lazily (PEP 562): ``import timesim`` loads no
numerical module, so it neither imports numba nor compiles any kernel; each
name is imported from its module on first access.
"""
from __future__ import annotations

import importlib

from timesim.version import __version__

_EXPORTS = {
    # configuration
    "load_config": "config.loader", "config_from_dict": "config.loader",
    "Config": "config.specs", "ModelParams": "config.specs", "KernelSpec": "config.specs",
    "ActivitySpec": "config.specs", "StiffnessSpec": "config.specs",
    "NoiseSpec": "config.specs", "TuningSpec": "config.specs",
    "AdaptationSpec": "config.specs", "NeelyKimParams": "config.neely_kim",
    # model
    "design": "model.family", "Model": "model.family",
    "noise_spectrum": "model.noise", "NoiseSpectrum": "model.noise",
    # eigen solver
    "modes": "solvers.eigen", "stability": "solvers.eigen",
    "stability_fast": "solvers.eigen", "uncoupled_eigenvalues": "solvers.eigen",
    "Modes": "solvers.eigen", "StabilitySummary": "solvers.eigen",
    "FastStability": "solvers.eigen", "UncoupledModes": "solvers.eigen",
    "element_modes": "solvers.mode_analysis", "ElementModes": "solvers.mode_analysis",
    "exponential_threshold": "solvers.thresholds", "AlphaThreshold": "solvers.thresholds",
    # frequency domain and self-tuning
    "transfer_function": "solvers.freqdomain", "tone_response": "solvers.freqdomain",
    "mean_square_height": "solvers.freqdomain", "stability_criterion": "solvers.freqdomain",
    "net_friction_map": "solvers.freqdomain",
    "TransferFunction": "solvers.freqdomain", "ToneResponse": "solvers.freqdomain",
    "MeanSquare": "solvers.freqdomain",
    "self_tune": "solvers.tuning", "TuningResult": "solvers.tuning",
    # time domain
    "run": "timedomain.run", "resume": "timedomain.run", "info": "timedomain.run",
    "RunResult": "timedomain.run",
    "design_stepper": "timedomain.stepper", "init_state": "timedomain.stepper",
    "run_segment": "timedomain.stepper", "member_generators": "timedomain.stepper",
    "white_noise": "timedomain.stepper", "State": "timedomain.stepper",
    "StepperCoeffs": "timedomain.stepper",
    "design_adaptation": "timedomain.adaptation",
    # files
    "write_result": "files.results", "read_result": "files.results", "Result": "files.results",
}

_SUBPACKAGES = ("commands", "config", "constants", "experiments", "files", "model",
                "solvers", "timedomain", "validation")

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    if name in _SUBPACKAGES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'timesim' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS) | set(_SUBPACKAGES))
