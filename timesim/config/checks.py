"""Validation helpers of the config dataclasses: each raises ``ValueError`` naming
``Class.field``, the value and what is allowed."""
import math


def fail(cls: str, name: str, value, allowed: str):
    """Raise ``ValueError("Class.field = value: allowed")``."""
    raise ValueError(f"{cls}.{name} = {value!r}: {allowed}")


def check_finite(cls, name, value):
    """A finite real number (bool is refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        fail(cls, name, value, "must be a real number")
    if not math.isfinite(value):
        fail(cls, name, value, "must be finite")


def check_positive(cls, name, value):
    """A finite number > 0."""
    check_finite(cls, name, value)
    if value <= 0:
        fail(cls, name, value, "must be > 0")


def check_in_range(cls, name, value, lo, hi):
    """A finite number in [lo, hi]."""
    check_finite(cls, name, value)
    if not lo <= value <= hi:
        fail(cls, name, value, f"must be in [{lo}, {hi}]")


def check_choice(cls, name, value, options):
    """One of ``options``."""
    if value not in options:
        fail(cls, name, value, f"must be one of {', '.join(map(repr, options))}")


def check_integer(cls, name, value, lo, hi=None):
    """An int >= lo (and <= hi if given; bool is refused)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lo \
            or (hi is not None and value > hi):
        fail(cls, name, value, f"must be an integer >= {lo}" +
              (f" and <= {hi}" if hi is not None else ""))


def check_flag(cls, name, value):
    """True or false (a bool, not 0/1)."""
    if not isinstance(value, bool):
        fail(cls, name, value, "must be true or false")


def as_float(obj, *names):
    """Store the fields ``names`` of the frozen dataclass ``obj`` as floats."""
    for name in names:
        object.__setattr__(obj, name, float(getattr(obj, name)))


def check_interval(cls, name, value, lo=-math.inf, hi=math.inf):
    """[a, b] with a < b, each in [lo, hi] (inf allowed); returns a tuple of floats."""
    if value is None:
        return None
    if isinstance(value, str) or len(tuple(value)) != 2:
        fail(cls, name, value if isinstance(value, str) else list(value), "must be [low, high]")
    a, b = tuple(value)
    for v in (a, b):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
            fail(cls, name, list(value), "must be [low, high] of real numbers")
        if not lo <= v <= hi:
            fail(cls, name, list(value), f"entries must be in [{lo}, {hi}]")
    if not a < b:
        fail(cls, name, list(value), "must be increasing: low < high")
    return float(a), float(b)
