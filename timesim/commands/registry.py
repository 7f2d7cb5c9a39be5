"""The commands a sweep can run per grid point: name -> (compute function, its keyword
options with defaults; None marks a required option)."""
from timesim.commands.modes import compute_modes
from timesim.commands.spectrum import compute_spectrum
from timesim.commands.timedomain import compute_run
from timesim.commands.tone import compute_tone
from timesim.commands.tune import compute_tune

COMMANDS = {
    "modes": (compute_modes, {"fast": False, "vectors": False}),
    "spectrum": (compute_spectrum, {"tol": 1e-4}),
    "tune": (compute_tune, {}),
    "tone": (compute_tone, {"freq": None, "level": 0.0}),
    "run": (compute_run, {}),
}
