"""Frozen, validated parameter dataclasses (SI units throughout).

Each class checks itself in ``__post_init__``; errors name the field, the
value and the allowed range, e.g. ``ModelParams.N = 3: must be an integer >= 4``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

TWO_PI = 2.0 * math.pi


def _fail(cls: str, name: str, value, allowed: str):
    raise ValueError(f"{cls}.{name} = {value!r}: {allowed}")


def _finite(cls, name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(cls, name, value, "must be a real number")
    if not math.isfinite(value):
        _fail(cls, name, value, "must be finite")


def _positive(cls, name, value):
    _finite(cls, name, value)
    if value <= 0:
        _fail(cls, name, value, "must be > 0")


def _in_range(cls, name, value, lo, hi):
    _finite(cls, name, value)
    if not lo <= value <= hi:
        _fail(cls, name, value, f"must be in [{lo}, {hi}]")


def _choice(cls, name, value, options):
    if value not in options:
        _fail(cls, name, value, f"must be one of {', '.join(map(repr, options))}")


@dataclass(frozen=True)
class ModelParams:
    """Box-model mechanics (MODEL.md, human defaults of Talmadge et al. 1998)."""

    N: int = 1000                  # grid points; point 0 is the oval window
    variant: str = "standard"      # "standard" | "talmadge"
    rho: float = 1.0e3             # kg/m^3, fluid density
    A_cs: float = 1.1e-6           # m^2, cross-section of one chamber
    A_ow: float = 3.2e-6           # m^2, oval-window area
    W_bm: float = 2.9e-4           # m, BM width
    xi_ow: float = 500.0           # 1/s, oval-window damping
    xi: float = 100.0              # 1/s, BM damping per unit mass (gamma0 in Talmadge)
    w_ow: float = TWO_PI * 1500.0  # rad/s, middle-ear (OW) resonance
    w0: float = TWO_PI * 20800.0   # rad/s, BM resonance at the base
    k: float = 1.38e2              # 1/m, stiffness decay rate
    sigma_ow: float = 18.5         # kg/m^2, OW areal density
    sigma_bm: float = 5.5e-2       # kg/m^2, BM areal density
    G_me: float = 21.4             # 1, middle-ear gain
    L: float = 3.5e-2              # m, BM length
    w1: float = -TWO_PI * 145.5    # rad/s, Talmadge resonance offset (variant "talmadge")
    gamma1: float = 100.0          # 1/s, Talmadge basal friction term (variant "talmadge")

    def __post_init__(self):
        c = "ModelParams"
        if isinstance(self.N, bool) or not isinstance(self.N, int) or self.N < 4:
            _fail(c, "N", self.N, "must be an integer >= 4")
        _choice(c, "variant", self.variant, ("standard", "talmadge"))
        for name in ("rho", "A_cs", "A_ow", "W_bm", "sigma_ow", "sigma_bm", "L",
                     "w0", "w_ow", "k"):
            _positive(c, name, getattr(self, name))
        for name in ("xi_ow", "xi", "G_me", "w1", "gamma1"):
            _finite(c, name, getattr(self, name))
        for name in ("xi_ow", "xi", "gamma1"):
            if getattr(self, name) < 0:
                _fail(c, name, getattr(self, name), "must be >= 0")
        if self.variant == "talmadge" and self.w0 * math.exp(-self.k * self.L) + self.w1 <= 0:
            _fail(c, "w1", self.w1, "makes the Talmadge resonance w0 e^{-kx} + w1 "
                  "non-positive inside the cochlea; need w1 > -w0 e^{-kL}")


KERNEL_TYPES = ("exponential", "approximate_derivative", "zero_derivative", "convolved",
                "piecewise", "derivative", "exponentials")
_KERNEL_FIELDS = {
    "exponential": {"alpha"},
    "approximate_derivative": {"alpha1", "alpha2"},
    "zero_derivative": {"alpha1", "alpha2"},
    "convolved": {"alpha1", "alpha2"},
    "piecewise": {"base", "apex", "split"},
    "derivative": set(),
    "exponentials": {"coefficients", "alphas"},
}


@dataclass(frozen=True)
class KernelSpec:
    """Hair-cell response kernel g(x, dt); rates r_j = alpha_j w_res_pas(x) (1/s).

    ``piecewise`` uses ``base`` for x < split*L and ``apex`` for x >= split*L.
    ``exponentials``: g / (xi w0^2) = sum_j coefficients[j] exp(-alphas[j] w_res_pas dt).
    """

    type: str = "exponential"
    alpha: float | None = None
    alpha1: float | None = None
    alpha2: float | None = None
    coefficients: tuple[float, ...] | None = None
    alphas: tuple[float, ...] | None = None
    base: "KernelSpec | None" = None
    apex: "KernelSpec | None" = None
    split: float | None = None

    def __post_init__(self):
        c = "KernelSpec"
        _choice(c, "type", self.type, KERNEL_TYPES)
        allowed = _KERNEL_FIELDS[self.type]
        for f in fields(self):
            if f.name == "type":
                continue
            v = getattr(self, f.name)
            if v is not None and f.name not in allowed:
                _fail(c, f.name, v, f"is not a parameter of kernel type {self.type!r} "
                      f"(allowed: {', '.join(sorted(allowed)) or 'none'})")
        if self.type == "exponential":
            if self.alpha is None:
                object.__setattr__(self, "alpha", 1.0)
            _positive(c, "alpha", self.alpha)
        elif self.type in ("approximate_derivative", "zero_derivative", "convolved"):
            for name in ("alpha1", "alpha2"):
                if getattr(self, name) is None:
                    _fail(c, name, None, f"is required for kernel type {self.type!r}")
                _positive(c, name, getattr(self, name))
            if self.type == "convolved" and self.alpha1 == self.alpha2:
                _fail(c, "alpha2", self.alpha2, "must differ from alpha1 for the "
                      "convolved kernel (the formula divides by r2 - r1)")
        elif self.type == "exponentials":
            if not self.coefficients or not self.alphas:
                _fail(c, "coefficients", self.coefficients,
                      "coefficients and alphas are required, non-empty lists")
            object.__setattr__(self, "coefficients", tuple(self.coefficients))
            object.__setattr__(self, "alphas", tuple(self.alphas))
            if len(self.coefficients) != len(self.alphas):
                _fail(c, "alphas", self.alphas,
                      f"must have the same length as coefficients ({len(self.coefficients)})")
            for j, (cj, aj) in enumerate(zip(self.coefficients, self.alphas)):
                _finite(c, f"coefficients[{j}]", cj)
                _positive(c, f"alphas[{j}]", aj)
        elif self.type == "piecewise":
            for name in ("base", "apex"):
                v = getattr(self, name)
                if not isinstance(v, KernelSpec):
                    _fail(c, name, v, "must be a kernel table for piecewise kernels")
                if v.type == "piecewise":
                    _fail(c, f"{name}.type", v.type, "piecewise kernels cannot nest")
            if self.split is None:
                object.__setattr__(self, "split", 0.5)
            _in_range(c, "split", self.split, 0.0, 1.0)


@dataclass(frozen=True)
class ActivitySpec:
    """Hair-cell strength C(x) (dimensionless).

    ``cancel``: C_100f cancels a fraction ``f`` of the local friction at the
    resonance, with the resonance solved together with C (``self_consistent``)
    or taken as the passive one (``passive``). ``profile``: explicit values per BM
    point or a dataset ``C`` read from an HDF5 result at ``path``.
    ``inactive = [a, b]`` forces C = 0 for a L < x < b L, on top of any type.
    """

    type: str = "none"
    f: float = 0.99
    resonance: str = "self_consistent"
    inactive: tuple[float, float] | None = None
    profile: tuple[float, ...] | None = None
    path: str | None = None

    def __post_init__(self):
        c = "ActivitySpec"
        _choice(c, "type", self.type, ("none", "cancel", "profile"))
        _in_range(c, "f", self.f, 0.0, 1.5)
        _choice(c, "resonance", self.resonance, ("self_consistent", "passive"))
        if self.inactive is not None:
            band = tuple(self.inactive)
            if len(band) != 2:
                _fail(c, "inactive", self.inactive, "must be [start, end] as fractions of L")
            for v in band:
                _in_range(c, "inactive", v, 0.0, 1.0)
            if band[0] >= band[1]:
                _fail(c, "inactive", list(band), "must be increasing: start < end")
            object.__setattr__(self, "inactive", band)
        if self.type == "profile":
            if (self.profile is None) == (self.path is None):
                _fail(c, "profile", self.profile,
                      "type 'profile' needs exactly one of profile (list) or path (HDF5 file)")
            if self.profile is not None:
                object.__setattr__(self, "profile", tuple(float(v) for v in self.profile))
                for j, v in enumerate(self.profile):
                    _finite(c, f"profile[{j}]", v)


@dataclass(frozen=True)
class StiffnessSpec:
    """Multiplicative stiffness noise: K_n -> K_n (1 + noise * gamma_n), gamma_n ~ N(0,1)."""

    noise: float = 0.0  # 1, relative standard deviation
    seed: int = 0

    def __post_init__(self):
        _finite("StiffnessSpec", "noise", self.noise)
        if not 0 <= self.noise < 1:
            _fail("StiffnessSpec", "noise", self.noise, "must be in [0, 1)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            _fail("StiffnessSpec", "seed", self.seed, "must be an integer >= 0")


@dataclass(frozen=True)
class NoiseSpec:
    """Ear-canal noise. White: <P(t)P(t')> = level^2 delta(t-t') (level in Pa s^1/2).

    Pink / blue: the white noise passed through a rational shaping filter whose
    power slope is -1 / +1 per decade of frequency between ``f_lo_hz`` and
    ``f_hi_hz``; its gain is 1 at the band's geometric centre.
    """

    color: str = "white"
    level: float = 1.0e-3   # Pa s^(1/2)
    f_lo_hz: float = 20.0   # Hz, lower band edge (pink, blue)
    f_hi_hz: float = 20.0e3  # Hz, upper band edge (pink, blue)

    def __post_init__(self):
        c = "NoiseSpec"
        _choice(c, "color", self.color, ("white", "pink", "blue"))
        _positive(c, "level", self.level)
        _positive(c, "f_lo_hz", self.f_lo_hz)
        _positive(c, "f_hi_hz", self.f_hi_hz)
        if self.f_hi_hz <= self.f_lo_hz * 10 ** 0.5:
            _fail(c, "f_hi_hz", self.f_hi_hz,
                  f"must exceed f_lo_hz * sqrt(10) = {self.f_lo_hz * 10 ** 0.5:g} Hz")


@dataclass(frozen=True)
class TuningSpec:
    """Spectral self-tuning C <- C + step * C_scale * (1 - <h^2>/h0^2) (see tuning.py)."""

    target: float = 10.0      # h0 / passive RMS height
    step: float = 0.5         # 1, relative step size (damped, see tuning.py)
    tol: float = 1e-3         # max |1 - <h^2>/h0^2| at convergence
    max_iter: int = 200
    profile: tuple[float, ...] | None = None  # explicit h0 per BM point (m), overrides target

    def __post_init__(self):
        c = "TuningSpec"
        _positive(c, "target", self.target)
        _in_range(c, "step", self.step, 1e-6, 1.0)
        _in_range(c, "tol", self.tol, 1e-12, 0.5)
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) \
                or self.max_iter < 1:
            _fail(c, "max_iter", self.max_iter, "must be an integer >= 1")
        if self.profile is not None:
            object.__setattr__(self, "profile", tuple(float(v) for v in self.profile))
            for j, v in enumerate(self.profile):
                _positive(c, f"profile[{j}]", v)


@dataclass(frozen=True)
class Config:
    """Everything one command needs; ``text`` is the TOML source it came from."""

    model: ModelParams = field(default_factory=ModelParams)
    kernel: KernelSpec = field(default_factory=KernelSpec)
    activity: ActivitySpec = field(default_factory=ActivitySpec)
    stiffness: StiffnessSpec = field(default_factory=StiffnessSpec)
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    tuning: TuningSpec = field(default_factory=TuningSpec)
    text: str = ""
