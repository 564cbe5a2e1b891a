"""Configuration of the manipulator and of its motions: loading, defaults, validation.

Two YAML files describe a run (both under ``config/``; installed copies under
``share/flexarm_ros/config``):

* ``manipulator.yaml``: geometry, material and discretisation of the arm of fig. 1, defaulting to
  the data of section 2 of Adamiec-Wójcik (2010). SI units throughout.
* ``motions/*.yaml``: one drive function per drive (eq. 6). **Angles in degrees** (the only place
  degrees appear, converted to radians on load), times in seconds.

Every key is checked: unknown keys, wrong types and non-physical values raise :class:`ConfigError`
whose message names the field (as a dotted path), the value and the fix.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

DRIVES: tuple[str, ...] = ("theta1", "theta2", "theta3", "theta4x", "theta4y", "theta4z")
"""The six drive coordinates of eq. (4), in that order: column, link 2, link 3, wrist x/y/z."""

FLEX_COORDINATES: tuple[str, ...] = ("phi1", "phi2", "phi3")
"""The three relative rotations of an rfe (fig. 3): torsion about x, bending about y and z."""

VARIANTS: tuple[str, ...] = ("nonlinear", "linear")
INTEGRATORS: tuple[str, ...] = ("newmark", "hht")
SHAPES: tuple[str, ...] = ("box", "tube")
LAWS: tuple[str, ...] = ("cycloidal", "trapezoidal", "quintic", "bang_bang", "constant", "table")


class ConfigError(ValueError):
    """A configuration value is missing, unknown or non-physical; the message says which and why."""


# --------------------------------------------------------------------------------------------
# Manipulator description
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Material:
    """Isotropic linear-elastic material. ``shear_modulus`` defaults to E / (2 (1 + nu))."""

    density: float = 7801.0  # kg/m^3 (paper, section 2)
    youngs_modulus: float = 2.1e11  # Pa (paper, section 2)
    poisson_ratio: float = 0.3  # steel; the paper does not state it
    shear_modulus: float | None = None  # Pa; None -> E / (2 (1 + nu))

    @property
    def G(self) -> float:
        """Shear modulus G in Pa."""
        if self.shear_modulus is not None:
            return self.shear_modulus
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class Section:
    """Constant cross-section of a link.

    ``box``: square hollow section, ``outer``/``inner`` are the side lengths a_e/a_i.
    ``tube``: circular hollow section, ``outer``/``inner`` are the radii r_e/r_i.
    """

    shape: str = "box"
    outer: float = 0.06
    inner: float = 0.0598


@dataclass(frozen=True)
class Link:
    """One link of fig. 1: length along its x axis, section, material, optional mass override."""

    length: float
    section: Section
    material: Material = field(default_factory=Material)
    mass: float | None = None  # kg; None -> density * area * length


@dataclass(frozen=True)
class FlexibleLink:
    """Discretisation of link 3 by the modified RFE method (fig. 2, eqs. 1-3).

    ``n`` spring-damping elements (sde) split the link into n + 1 rfes; n = 0 is the rigid link.
    ``coordinates`` selects which relative rotations of fig. 3 each rfe has.
    ``damping`` is the stiffness-proportional (Rayleigh) coefficient mu_d (s): each sde's damping
    is d = mu_d * c, giving a modal damping ratio zeta = mu_d * omega / 2 (the paper states none).
    """

    n: int = 5
    variant: str = "nonlinear"
    coordinates: tuple[str, ...] = FLEX_COORDINATES
    damping: float = 0.003  # s


@dataclass(frozen=True)
class Integrator:
    """Time integration of eq. (5): Newmark (trapezoidal, beta = 1/4, gamma = 1/2) or HHT-alpha.

    HHT-alpha with ``hht_alpha`` in [-1/3, 0] uses the Newmark constants beta_N = (1 - alpha_H)^2 / 4,
    gamma_N = 1/2 - alpha_H (alpha_H, beta_N: not the drive functions alpha^(i) of eq. 6 nor the
    damping coefficient); it damps
    the kHz modes of the rfe chain that a step sized for the ~1 Hz arm modes cannot resolve.
    """

    method: str = "hht"
    step: float = 0.005  # s
    hht_alpha: float = -0.05
    tolerance: float = 1e-8  # rad, on the Newton correction of the flexible coordinates
    max_iterations: int = 30


@dataclass(frozen=True)
class ManipulatorConfig:
    """The whole arm of fig. 1 (section 2 of the paper by default)."""

    column: Link
    link2: Link
    link3: Link
    link4: Link
    flexible: FlexibleLink = field(default_factory=FlexibleLink)
    integrator: Integrator = field(default_factory=Integrator)
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)  # m/s^2, the vector g in {0}

    def with_flexible(self, **changes: Any) -> ManipulatorConfig:
        """A copy with fields of :class:`FlexibleLink` replaced (e.g. ``n=10``), validated."""
        cfg = replace(self, flexible=replace(self.flexible, **changes))
        validate(cfg)
        return cfg

    def with_integrator(self, **changes: Any) -> ManipulatorConfig:
        """A copy with fields of :class:`Integrator` replaced (e.g. ``step=1e-3``), validated."""
        cfg = replace(self, integrator=replace(self.integrator, **changes))
        validate(cfg)
        return cfg


def paper_config() -> ManipulatorConfig:
    """The manipulator of section 2, built in (``config/manipulator.yaml`` says the same)."""
    box23 = Section("box", 0.06, 0.0598)
    return ManipulatorConfig(
        column=Link(0.58, Section("tube", 0.04, 0.03), mass=14.8),
        link2=Link(1.0, box23),
        link3=Link(2.5, box23),
        link4=Link(0.6, Section("box", 0.1, 0.08)),
    )


# --------------------------------------------------------------------------------------------
# Motion description (eq. 6)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DriveSpec:
    """Drive function alpha^(i)(t) of one drive (eq. 6), angles in radians.

    ``law`` is one of :data:`LAWS`; ``start``/``end`` are the angles before and after the move,
    which lasts ``duration`` seconds from ``t0``. ``table`` laws give ``samples`` (t, angle) instead.
    """

    law: str = "constant"
    start: float = 0.0
    end: float | None = None
    t0: float = 0.0
    duration: float | None = None
    samples: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class Motion:
    """A motion of the arm: drive functions for all six drives, the motion time t_k and the total
    simulated time (>= t_k, to watch the residual vibration)."""

    duration: float
    drives: dict[str, DriveSpec]
    simulated_time: float

    def __post_init__(self) -> None:
        missing = [d for d in DRIVES if d not in self.drives]
        if missing:
            raise ConfigError(f"motion.drives: missing {missing}; give every drive of {DRIVES}")


def paper_motion(theta1_end_deg: float = 90.0) -> Motion:
    """The motion of section 2: t = 5 s, theta1 0 -> 90 deg, theta2 45 -> 50 deg, theta3 = 0,
    theta4 = (0, 135, 0) deg, cycloidal drives (fig. 4). ``theta1_end_deg=180`` gives section 3's
    second case."""
    r = math.radians
    return Motion(
        duration=5.0,
        simulated_time=5.0,
        drives={
            "theta1": DriveSpec("cycloidal", 0.0, r(theta1_end_deg), duration=5.0),
            "theta2": DriveSpec("cycloidal", r(45.0), r(50.0), duration=5.0),
            "theta3": DriveSpec("constant", 0.0),
            "theta4x": DriveSpec("constant", 0.0),
            "theta4y": DriveSpec("constant", r(135.0)),
            "theta4z": DriveSpec("constant", 0.0),
        },
    )


# --------------------------------------------------------------------------------------------
# YAML loading
# --------------------------------------------------------------------------------------------
def default_config_dir() -> Path:
    """Where the shipped ``config/`` lives: the source tree, an installed share dir, or ament's."""
    candidates = [Path(__file__).resolve().parent.parent / "config"]
    candidates.append(Path(sys.prefix) / "share" / "flexarm_ros" / "config")
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "flexarm_ros" / "config")
    for c in candidates:
        if (c / "manipulator.yaml").is_file():
            return c
    raise ConfigError(
        "config directory not found (looked in " + ", ".join(map(str, candidates)) + "); "
        "pass an explicit --config/--motion file or reinstall the package (pip install .)"
    )


def _read_yaml(path: str | Path, what: str) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{what}: file {str(p)!r} does not exist; give the path of a YAML file")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{what}: {p} is not valid YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{what}: {p} must hold a mapping at top level, got {type(data).__name__}")
    return data


class _Fields:
    """Reads a YAML mapping field by field, remembering the dotted path for error messages."""

    def __init__(self, data: Any, path: str, allowed: tuple[str, ...]) -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a mapping, got {data!r}")
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise ConfigError(
                f"{path}: unknown key(s) {unknown}; allowed keys are {list(allowed)}"
            )
        self.data, self.path = data, path

    def has(self, key: str) -> bool:
        return key in self.data

    def sub(self, key: str) -> Any:
        return self.data.get(key, {})

    def number(self, key: str, default: float | None = None, *, positive: bool = False,
               nonneg: bool = False) -> float:
        where = f"{self.path}.{key}"
        if key not in self.data:
            if default is None:
                raise ConfigError(f"{where}: missing; give a number")
            return default
        v = self.data[key]
        if isinstance(v, str):  # PyYAML reads 2.1e11 (no dot) as a string: accept it
            try:
                v = float(v)
            except ValueError:
                pass
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{where}: {v!r} is not a finite number")
        if positive and v <= 0:
            raise ConfigError(f"{where}: {v!r} must be > 0")
        if nonneg and v < 0:
            raise ConfigError(f"{where}: {v!r} must be >= 0")
        return float(v)

    def vector(self, key: str, default: tuple[float, float, float]) -> tuple[float, float, float]:
        """Three finite numbers (a list in YAML), e.g. the gravity vector."""
        if key not in self.data:
            return default
        v = self.data[key]
        if not isinstance(v, (list, tuple)) or len(v) != 3:
            raise ConfigError(f"{self.path}.{key}: {v!r} must be a list of three numbers, "
                              "e.g. [0, 0, -9.81]")
        sub = _Fields(dict(enumerate(v)), f"{self.path}.{key}", (0, 1, 2))
        return (sub.number(0), sub.number(1), sub.number(2))

    def integer(self, key: str, default: int, *, minimum: int) -> int:
        where = f"{self.path}.{key}"
        v = self.data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{where}: {v!r} is not an integer")
        if v < minimum:
            raise ConfigError(f"{where}: {v!r} must be >= {minimum}")
        return v

    def choice(self, key: str, default: str, options: tuple[str, ...]) -> str:
        v = self.data.get(key, default)
        if v not in options:
            raise ConfigError(f"{self.path}.{key}: {v!r} is not one of {list(options)}")
        return v


def _material(data: Any, path: str, base: Material) -> Material:
    f = _Fields(data, path, ("density", "youngs_modulus", "poisson_ratio", "shear_modulus"))
    g = f.number("shear_modulus", -1.0) if f.has("shear_modulus") else None
    if g is not None and g <= 0:
        raise ConfigError(f"{path}.shear_modulus: {g!r} must be > 0")
    nu = f.number("poisson_ratio", base.poisson_ratio)
    if not -1.0 < nu < 0.5:
        raise ConfigError(f"{path}.poisson_ratio: {nu!r} must lie in (-1, 0.5)")
    return Material(
        density=f.number("density", base.density, positive=True),
        youngs_modulus=f.number("youngs_modulus", base.youngs_modulus, positive=True),
        poisson_ratio=nu,
        shear_modulus=g if g is not None else base.shear_modulus,
    )


def _link(data: Any, path: str, base: Link, material: Material) -> Link:
    f = _Fields(data, path, ("length", "section", "material", "mass"))
    s = _Fields(f.sub("section"), path + ".section", ("shape", "outer", "inner"))
    section = Section(
        shape=s.choice("shape", base.section.shape, SHAPES),
        outer=s.number("outer", base.section.outer, positive=True),
        inner=s.number("inner", base.section.inner, nonneg=True),
    )
    mat = _material(f.sub("material"), path + ".material", material) if f.has("material") else material
    mass = f.number("mass", positive=True) if f.has("mass") else base.mass
    return Link(f.number("length", base.length, positive=True), section, mat, mass)


def validate(cfg: ManipulatorConfig) -> None:
    """Check cross-field constraints that single fields cannot (raises :class:`ConfigError`)."""
    for name in ("column", "link2", "link3", "link4"):
        link: Link = getattr(cfg, name)
        if link.length <= 0:
            raise ConfigError(f"links.{name}.length: {link.length!r} must be > 0")
        if not 0 <= link.section.inner < link.section.outer:
            raise ConfigError(
                f"links.{name}.section: inner ({link.section.inner}) must be >= 0 and smaller "
                f"than outer ({link.section.outer})"
            )
    fl = cfg.flexible
    if not isinstance(fl.n, int) or fl.n < 0:
        raise ConfigError(f"flexible_link.n: {fl.n!r} must be an integer >= 0 (0 = rigid link)")
    if fl.variant not in VARIANTS:
        raise ConfigError(f"flexible_link.variant: {fl.variant!r} is not one of {list(VARIANTS)}")
    bad = [c for c in fl.coordinates if c not in FLEX_COORDINATES]
    if bad or len(set(fl.coordinates)) != len(fl.coordinates) or not fl.coordinates:
        raise ConfigError(
            f"flexible_link.coordinates: {list(fl.coordinates)!r} must be a non-empty subset of "
            f"{list(FLEX_COORDINATES)} without repeats"
        )
    if fl.damping < 0:
        raise ConfigError(f"flexible_link.damping: {fl.damping!r} must be >= 0 (seconds)")
    it = cfg.integrator
    if it.method not in INTEGRATORS:
        raise ConfigError(f"integrator.method: {it.method!r} is not one of {list(INTEGRATORS)}")
    if not it.step > 0:
        raise ConfigError(f"integrator.step: {it.step!r} must be > 0 seconds")
    if not -1.0 / 3.0 <= it.hht_alpha <= 0.0:
        raise ConfigError(f"integrator.hht_alpha: {it.hht_alpha!r} must lie in [-1/3, 0] (HHT-alpha)")
    if len(cfg.gravity) != 3 or not all(math.isfinite(g) for g in cfg.gravity):
        raise ConfigError(f"gravity: {cfg.gravity!r} must be three finite numbers (m/s^2, the "
                          "vector g in the base frame, e.g. [0, 0, -9.81])")


def load_manipulator(path: str | Path | None = None) -> ManipulatorConfig:
    """Load ``manipulator.yaml`` (default: the shipped one); missing keys take the paper's values."""
    data = _read_yaml(path or default_config_dir() / "manipulator.yaml", "manipulator config")
    base = paper_config()
    f = _Fields(data, "manipulator", ("gravity", "material", "links", "flexible_link", "integrator"))
    material = _material(f.sub("material"), "material", Material())
    links = _Fields(f.sub("links"), "links", ("column", "link2", "link3", "link4"))
    fl = _Fields(f.sub("flexible_link"), "flexible_link", ("n", "variant", "coordinates", "damping"))
    coords = fl.data.get("coordinates", list(FLEX_COORDINATES))
    if not isinstance(coords, list):
        raise ConfigError(f"flexible_link.coordinates: {coords!r} must be a list like [phi1, phi2]")
    it = _Fields(f.sub("integrator"), "integrator",
                 ("method", "step", "hht_alpha", "tolerance", "max_iterations"))
    cfg = ManipulatorConfig(
        column=_link(links.sub("column"), "links.column", base.column, material),
        link2=_link(links.sub("link2"), "links.link2", base.link2, material),
        link3=_link(links.sub("link3"), "links.link3", base.link3, material),
        link4=_link(links.sub("link4"), "links.link4", base.link4, material),
        flexible=FlexibleLink(
            n=fl.integer("n", base.flexible.n, minimum=0),
            variant=fl.choice("variant", base.flexible.variant, VARIANTS),
            coordinates=tuple(coords),
            damping=fl.number("damping", base.flexible.damping, nonneg=True),
        ),
        integrator=Integrator(
            method=it.choice("method", base.integrator.method, INTEGRATORS),
            step=it.number("step", base.integrator.step, positive=True),
            hht_alpha=it.number("hht_alpha", base.integrator.hht_alpha),
            tolerance=it.number("tolerance", base.integrator.tolerance, positive=True),
            max_iterations=it.integer("max_iterations", base.integrator.max_iterations, minimum=1),
        ),
        gravity=f.vector("gravity", base.gravity),
    )
    validate(cfg)
    return cfg


def _drive(data: Any, path: str, duration: float) -> DriveSpec:
    if isinstance(data, (int, float)) and not isinstance(data, bool):
        data = {"start": data}
    f = _Fields(data, path, ("law", "start", "end", "t0", "duration", "samples"))
    law = f.choice("law", "table" if f.has("samples") else
                   ("cycloidal" if f.has("end") else "constant"), LAWS)
    if law == "table":
        samples = f.data.get("samples")
        if (not isinstance(samples, list) or len(samples) < 2
                or not all(isinstance(s, (list, tuple)) and len(s) == 2 for s in samples)):
            raise ConfigError(f"{path}.samples: give a list of at least two [t_s, angle_deg] pairs")
        try:
            pts = tuple((float(t), math.radians(float(a))) for t, a in samples)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{path}.samples: entries must be numbers ({exc})") from exc
        ts = [t for t, _ in pts]
        if any(b <= a for a, b in zip(ts, ts[1:])) or not all(map(math.isfinite, ts)):
            raise ConfigError(f"{path}.samples: times must be finite and strictly increasing")
        return DriveSpec("table", pts[0][1], pts[-1][1], samples=pts)
    start = math.radians(f.number("start", 0.0))
    if law == "constant":
        if f.has("end"):
            raise ConfigError(f"{path}.end: a constant drive has no end angle; use law: cycloidal")
        return DriveSpec("constant", start)
    end = math.radians(f.number("end"))
    t0 = f.number("t0", 0.0, nonneg=True)
    dur = f.number("duration", duration, positive=True)
    return DriveSpec(law, start, end, t0, dur)


def parse_motion(data: dict[str, Any], where: str = "motion") -> Motion:
    """Build a :class:`Motion` from a mapping as found in ``config/motions/*.yaml``."""
    f = _Fields(data, where, ("duration", "simulated_time", "drives", "description"))
    duration = f.number("duration", positive=True)
    sim = f.number("simulated_time", duration, positive=True)
    if sim < duration:
        raise ConfigError(f"{where}.simulated_time: {sim} must be >= duration ({duration})")
    drives = f.data.get("drives")
    if not isinstance(drives, dict):
        raise ConfigError(f"{where}.drives: give a mapping drive -> drive function, drives {DRIVES}")
    unknown = sorted(set(drives) - set(DRIVES))
    if unknown:
        raise ConfigError(f"{where}.drives: unknown drive(s) {unknown}; the drives are {list(DRIVES)}")
    specs = {d: _drive(drives.get(d, 0.0), f"{where}.drives.{d}", duration) for d in DRIVES}
    return Motion(duration=duration, drives=specs, simulated_time=sim)


def load_motion(path: str | Path | None = None) -> Motion:
    """Load a motion YAML (default: the paper's 90 deg motion, ``config/motions/paper_90.yaml``)."""
    p = path or default_config_dir() / "motions" / "paper_90.yaml"
    return parse_motion(_read_yaml(p, "motion file"), where=f"motion({Path(p).name})")
