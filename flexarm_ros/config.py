"""Configuration of the manipulator and of its motions: loading, defaults, validation.

Three files describe a run (shipped under ``config/``; installed copies under
``share/flexarm_ros/config``):

* a URDF: the rigid chain (joints, origins, axes, limits, inertials), as robot_state_publisher and
  MoveIt use it; e.g. ``robots/paper_arm/paper_arm.urdf``, the arm of fig. 1 (section 2 of
  Adamiec-Wójcik, 2010);
* a flexible-link spec (``robots/*/flexible.yaml``): which URDF links are flexible and their beam
  data, discretisation, gravity vector, payload, end point P, integrator. SI units throughout;
* ``motions/*.yaml``: one drive function per drive (eq. 6), by URDF joint name. **Angles in
  degrees** (the only place degrees appear, converted to radians on load), times in seconds.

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
"""The paper arm's six drives of eq. (4) (its URDF joint names), in that order: column, link 2,
link 3, wrist x/y/z; the default drives of :func:`parse_motion`. Everything above the model
takes the drives of the robot at hand from ``RfeModel.drive_names``."""

FLEX_COORDINATES: tuple[str, ...] = ("phi1", "phi2", "phi3")
"""The three relative rotations of an rfe (fig. 3): torsion about x, bending about y and z."""

VARIANTS: tuple[str, ...] = ("nonlinear", "linear")
INTEGRATORS: tuple[str, ...] = ("newmark", "hht")
SHAPES: tuple[str, ...] = ("box", "tube", "rectangle", "circle")
LAWS: tuple[str, ...] = ("cycloidal", "trapezoidal", "quintic", "bang_bang", "constant", "table",
                         "spin_up")


class ConfigError(ValueError):
    """A configuration value is missing, unknown or non-physical; the message says which and why."""


# --------------------------------------------------------------------------------------------
# Manipulator description: a URDF (the rigid chain) + a flexible-link spec (this module)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Material:
    """Isotropic linear-elastic material. ``shear_modulus`` defaults to E / (2 (1 + nu))."""

    density: float  # kg/m^3
    youngs_modulus: float  # Pa
    poisson_ratio: float = 0.3
    shear_modulus: float | None = None  # Pa; None -> E / (2 (1 + nu))

    @property
    def G(self) -> float:
        """Shear modulus G in Pa."""
        if self.shear_modulus is not None:
            return self.shear_modulus
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class Section:
    """Constant cross-section of a beam whose axis is x, in its y-z plane.

    ``box``: square hollow section, ``outer``/``inner`` are the side lengths a_e/a_i;
    ``tube``: circular hollow section, ``outer``/``inner`` are the radii r_e/r_i;
    ``rectangle``: solid, ``width`` along y, ``height`` along z; ``circle``: solid, radius ``outer``.
    """

    shape: str
    outer: float = 0.0
    inner: float = 0.0
    width: float = 0.0
    height: float = 0.0


@dataclass(frozen=True)
class BeamProperties:
    """What the RFE discretisation needs of a uniform beam (SI): bending stiffnesses E I_y, E I_z
    (N m^2), torsional stiffness G J (N m^2), mass per length rho A (kg/m) and rotary inertia per
    length about y, z and x (rho I_y, rho I_z, rho I_p; kg m)."""

    EI_y: float
    EI_z: float
    GJ: float
    rhoA: float
    rhoI_y: float = 0.0
    rhoI_z: float = 0.0
    rhoI_p: float = 0.0


@dataclass(frozen=True)
class FlexibleLink:
    """Discretisation settings of a flexible link (fig. 2, eqs. 1-3); the spec's ``flexible:``
    block gives the defaults of every link.

    ``n`` spring-damping elements (sde) split the link into n + 1 rfes; n = 0 is the rigid link.
    ``coordinates`` selects which relative rotations of fig. 3 each rfe has.
    ``damping`` is the stiffness-proportional (Rayleigh) coefficient mu_d (s): each sde's damping
    is d = mu_d * c, giving a modal damping ratio zeta = mu_d * omega / 2 (the paper states none).
    ``variant`` (nonlinear eq. 2 or linear eq. 3) holds for the whole model.
    """

    n: int = 5
    variant: str = "nonlinear"
    coordinates: tuple[str, ...] = FLEX_COORDINATES
    damping: float = 0.003  # s


@dataclass(frozen=True)
class BeamLink:
    """One flexible URDF link: its beam data and optional per-link discretisation.

    The beam runs from the link's frame (the origin of its parent joint) to the origin of the
    joint ``end`` (default: the link's only movable child joint, else its only child joint) or,
    without a child joint, ``length`` metres along ``direction`` (unit vector in the link frame,
    default x). ``n``/``damping``/``coordinates`` None take the spec's ``flexible:`` defaults.
    ``section`` is kept for drawing (URDF visuals) when the beam came from a section.
    """

    name: str
    beam: BeamProperties
    length: float | None = None
    end: str | None = None
    direction: tuple[float, float, float] | None = None
    n: int | None = None
    damping: float | None = None
    coordinates: tuple[str, ...] | None = None
    section: Section | None = None


@dataclass(frozen=True)
class Payload:
    """A rigid payload fixed to a URDF frame: mass (kg), centre of mass (m, in that frame) and
    inertia about the centre of mass (kg m^2, frame axes, 3x3 as nested tuples)."""

    frame: str
    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[tuple[float, ...], ...] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@dataclass(frozen=True)
class EndPoint:
    """The end point P: a point ``offset`` (m) in the URDF frame ``frame``."""

    frame: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Integrator:
    """Integration of eq. (5): Newmark (trapezoidal, beta_N = 1/4, gamma_N = 1/2) or HHT-alpha.

    HHT-alpha with ``hht_alpha`` in [-1/3, 0] uses the Newmark constants beta_N = (1 - alpha_H)^2 / 4,
    gamma_N = 1/2 - alpha_H (alpha_H, beta_N: not the drive functions alpha^(i) of eq. 6 nor the
    damping coefficient); it damps the kHz modes of the rfe chain that a step sized for the ~1 Hz
    arm modes cannot resolve.
    """

    method: str = "hht"
    step: float = 0.005  # s
    hht_alpha: float = -0.05
    tolerance: float = 1e-8  # rad, on the Newton correction of the flexible coordinates
    max_iterations: int = 30


@dataclass(frozen=True)
class ManipulatorConfig:
    """A robot: its URDF (the rigid chain: joints, origins, axes, limits, inertials) and the
    flexible-link spec (which links are beams, their data, gravity, payload, P, integrator).

    ``urdf`` is the URDF text (as in a ``robot_description`` parameter), ``urdf_source`` where it
    came from (for messages). ``drives`` orders the movable URDF joints (all of them are drives;
    default: URDF chain order). See docs/model.md for the format and conventions.
    """

    urdf: str
    links: tuple[BeamLink, ...] = ()
    flexible: FlexibleLink = field(default_factory=FlexibleLink)
    integrator: Integrator = field(default_factory=Integrator)
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)  # m/s^2, the vector g in {0}
    end_point: EndPoint | None = None
    payload: Payload | None = None
    drives: tuple[str, ...] = ()
    urdf_source: str = "<string>"

    def with_flexible(self, **changes: Any) -> ManipulatorConfig:
        """A copy with the ``flexible:`` defaults replaced (e.g. ``n=10``) for every link (the
        per-link values of the changed fields are dropped), validated."""
        links = tuple(replace(b, **{k: None for k in changes if k in ("n", "damping", "coordinates")})
                      for b in self.links)
        cfg = replace(self, flexible=replace(self.flexible, **changes), links=links)
        validate(cfg)
        return cfg

    def with_integrator(self, **changes: Any) -> ManipulatorConfig:
        """A copy with fields of :class:`Integrator` replaced (e.g. ``step=1e-3``), validated."""
        cfg = replace(self, integrator=replace(self.integrator, **changes))
        validate(cfg)
        return cfg

    def with_payload(self, payload: Payload | None) -> ManipulatorConfig:
        """A copy carrying ``payload`` (None: none), e.g. for one motion or goal."""
        return replace(self, payload=payload)

    def link_settings(self, link: BeamLink) -> FlexibleLink:
        """n, damping and coordinates of ``link`` (its own or the defaults) and the variant."""
        d = self.flexible
        return FlexibleLink(n=d.n if link.n is None else link.n, variant=d.variant,
                            coordinates=d.coordinates if link.coordinates is None else link.coordinates,
                            damping=d.damping if link.damping is None else link.damping)


PAPER_ARM = "robots/paper_arm/flexible.yaml"
"""The manipulator of Adamiec-Wójcik (2010), section 2, under the config directory."""


def paper_config() -> ManipulatorConfig:
    """The manipulator of section 2 (``config/robots/paper_arm``: its URDF and flexible spec)."""
    return load_manipulator(default_config_dir() / PAPER_ARM)


def default_motion_file(spec: str | Path | None) -> Path | None:
    """The motion a robot runs unless told otherwise: ``motion.yaml`` next to its spec, else
    for the paper arm (``spec`` None or its shipped spec) ``motions/paper_90.yaml``; None for
    another robot without one. The ``flexarm`` commands plan/simulate it by default and the
    simulator node rests at its start pose."""
    if spec is not None:
        beside = Path(spec).expanduser().parent / "motion.yaml"
        if beside.is_file():
            return beside
        try:
            paper = Path(spec).expanduser().resolve() == (default_config_dir() / PAPER_ARM).resolve()
        except ConfigError:
            paper = False
        if not paper:
            return None
    return default_config_dir() / "motions" / "paper_90.yaml"


# --------------------------------------------------------------------------------------------
# Motion description (eq. 6)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DriveSpec:
    """Drive function alpha^(i)(t) of one drive (eq. 6), angles in radians.

    ``law`` is one of :data:`LAWS`; ``start``/``end`` are the angles before and after the move,
    which lasts ``duration`` seconds from ``t0``. ``table`` laws give ``samples`` (t, angle) instead.
    ``spin_up`` ramps the rate from 0 to ``speed`` (rad/s) in ``duration`` and keeps it (no end).
    For a prismatic drive "angle" reads "position" (m), and the YAML gives metres, not degrees.
    """

    law: str = "constant"
    start: float = 0.0
    end: float | None = None
    t0: float = 0.0
    duration: float | None = None
    samples: tuple[tuple[float, float], ...] = ()
    speed: float | None = None


@dataclass(frozen=True)
class Motion:
    """A motion of the arm: one drive function per drive (by URDF joint name), the motion time
    t_k and the total simulated time (>= t_k, to watch the residual vibration)."""

    duration: float
    drives: dict[str, DriveSpec]
    simulated_time: float
    payload: Payload | None = None  # carried during this motion (None: the spec's)


def paper_motion(theta1_end_deg: float = 90.0) -> Motion:
    """The motion of section 2 (``config/motions/paper_90.yaml``: t = 5 s, theta1 0 -> 90 deg,
    theta2 45 -> 50 deg, cycloidal drives, fig. 4) with theta1 ending at ``theta1_end_deg``
    (180 gives section 3's second case, ``paper_180.yaml``)."""
    motion = load_motion()
    theta1 = replace(motion.drives["theta1"], end=math.radians(theta1_end_deg))
    return replace(motion, drives={**motion.drives, "theta1": theta1})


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
        if (c / PAPER_ARM).is_file():
            return c
    raise ConfigError(
        "config directory not found (looked in " + ", ".join(map(str, candidates)) + "); "
        "pass an explicit --config/--motion file or reinstall the package (pip install .)"
    )


def _read_yaml(path: str | Path, what: str) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        state = "is a directory" if p.is_dir() else "is not a regular file" if p.exists() \
            else "does not exist"
        raise ConfigError(f"{what}: {str(p)!r} {state}; give the path of a YAML file")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what}: {p} is not a UTF-8 text file (byte {exc.start}); give the "
                          "path of a YAML file") from exc
    except OSError as exc:
        raise ConfigError(f"{what}: cannot read {p} ({exc.strerror or exc}); give the path of a "
                          "readable YAML file") from exc
    try:
        data = yaml.safe_load(text)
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


def _material(data: Any, path: str) -> Material:
    f = _Fields(data, path, ("density", "youngs_modulus", "poisson_ratio", "shear_modulus"))
    g = f.number("shear_modulus", positive=True) if f.has("shear_modulus") else None
    nu = f.number("poisson_ratio", 0.3)
    if not -1.0 < nu < 0.5:
        raise ConfigError(f"{path}.poisson_ratio: {nu!r} must lie in (-1, 0.5)")
    return Material(density=f.number("density", positive=True),
                    youngs_modulus=f.number("youngs_modulus", positive=True),
                    poisson_ratio=nu, shear_modulus=g)


def _section(data: Any, path: str) -> Section:
    shape = _Fields(data, path, ("shape", "outer", "inner", "width", "height", "radius")).choice(
        "shape", "", SHAPES)
    keys = {"box": ("outer", "inner"), "tube": ("outer", "inner"), "rectangle": ("width", "height"),
            "circle": ("radius",)}[shape]
    f = _Fields(data, path, ("shape", *keys))
    if shape == "rectangle":
        return Section(shape, width=f.number("width", positive=True),
                       height=f.number("height", positive=True))
    if shape == "circle":
        return Section(shape, outer=f.number("radius", positive=True))
    s = Section(shape, outer=f.number("outer", positive=True), inner=f.number("inner", 0.0, nonneg=True))
    if not s.inner < s.outer:
        raise ConfigError(f"{path}: inner ({s.inner}) must be smaller than outer ({s.outer})")
    return s


def _coordinates(value: Any, path: str) -> tuple[str, ...]:
    if (not isinstance(value, list) or not value or len(set(value)) != len(value)
            or any(c not in FLEX_COORDINATES for c in value)):
        raise ConfigError(f"{path}: {value!r} must be a non-empty list of distinct names from "
                          f"{list(FLEX_COORDINATES)}, like [phi1, phi2]")
    return tuple(value)


def _beam_link(name: str, data: Any, path: str, material: Material | None) -> tuple[BeamLink, Any]:
    from flexarm_ros.model.sections import beam_properties  # the section formulas live there

    f = _Fields(data, path, ("section", "material", "stiffness", "length", "end", "direction", "n",
                             "damping", "coordinates", "attach"))
    if f.has("section") == f.has("stiffness"):
        raise ConfigError(f"{path}: give either section (with material) or stiffness "
                          "(EI, GJ, rhoA directly)")
    section = None
    if f.has("section"):
        section = _section(f.sub("section"), path + ".section")
        mat = _material(f.sub("material"), path + ".material") if f.has("material") else material
        if mat is None:
            raise ConfigError(f"{path}.material: missing; give density and youngs_modulus (or a "
                              "top-level material)")
        beam = beam_properties(section, mat)
    else:
        s = _Fields(f.sub("stiffness"), path + ".stiffness",
                    ("EI", "EI_y", "EI_z", "GJ", "rhoA", "rhoI_y", "rhoI_z", "rhoI_p"))
        EI = s.number("EI", positive=True) if s.has("EI") else None
        EI_y = s.number("EI_y", EI, positive=True)
        rho_p = s.number("rhoI_p", 0.0, nonneg=True)
        beam = BeamProperties(
            EI_y=EI_y, EI_z=s.number("EI_z", EI if EI is not None else EI_y, positive=True),
            GJ=s.number("GJ", positive=True) if s.has("GJ") else math.nan,
            rhoA=s.number("rhoA", positive=True), rhoI_p=rho_p,
            # a section's polar moment is I_y + I_z: without them, half of rho I_p each
            rhoI_y=s.number("rhoI_y", 0.5 * rho_p, nonneg=True),
            rhoI_z=s.number("rhoI_z", 0.5 * rho_p, nonneg=True))
    end = f.data.get("end")
    if end is not None and not isinstance(end, str):
        raise ConfigError(f"{path}.end: {end!r} must be the name of a child joint of {name}")
    link = BeamLink(
        name=name, beam=beam, section=section, end=end,
        length=f.number("length", positive=True) if f.has("length") else None,
        direction=f.vector("direction", (1.0, 0.0, 0.0)) if f.has("direction") else None,
        n=f.integer("n", 0, minimum=0) if f.has("n") else None,
        damping=f.number("damping", nonneg=True) if f.has("damping") else None,
        coordinates=_coordinates(f.data["coordinates"], path + ".coordinates")
        if f.has("coordinates") else None)
    return link, f.data.get("attach")


def _attach(urdf: str, name: str, data: Any, path: str) -> str:
    """Add link ``name`` to the URDF text, fixed to the frame ``parent`` at xyz/rpy (a tool or
    extension the robot's own URDF does not have)."""
    import xml.etree.ElementTree as ET

    f = _Fields(data, path, ("parent", "xyz", "rpy"))
    parent = f.data.get("parent")
    root = ET.fromstring(urdf)
    links = {el.get("name") for el in root.iter("link")}
    if parent not in links:
        raise ConfigError(f"{path}.parent: {parent!r} is not a link of the URDF; one of {sorted(links)}")
    if name in links:
        raise ConfigError(f"{path}: the URDF has a link {name!r} already; attach adds a new link")
    xyz, rpy = f.vector("xyz", (0.0, 0.0, 0.0)), f.vector("rpy", (0.0, 0.0, 0.0))
    ET.SubElement(root, "link", name=name)
    joint = ET.SubElement(root, "joint", name=f"{name}_joint", type="fixed")
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=name)
    ET.SubElement(joint, "origin", xyz=" ".join(map(repr, xyz)), rpy=" ".join(map(repr, rpy)))
    return ET.tostring(root, encoding="unicode")


def _urdf_text(value: Any, spec_dir: Path, path: str) -> tuple[str, str]:
    """The URDF named by the spec: a path relative to the spec, or a file inside an installed
    Python distribution ({distribution: NAME, path: PATH}); returns (text, source)."""
    if isinstance(value, dict):
        from importlib import metadata

        f = _Fields(value, path, ("distribution", "path"))
        dist = f.data.get("distribution")
        try:
            file = Path(str(metadata.distribution(dist).locate_file(f.data.get("path", ""))))
        except metadata.PackageNotFoundError as exc:
            raise ConfigError(f"{path}.distribution: {dist!r} is not installed; pip install {dist}") from exc
    elif isinstance(value, str):
        file = (spec_dir / value).expanduser()
    else:
        raise ConfigError(f"{path}: give the URDF file (relative to the spec) or "
                          "{distribution: NAME, path: PATH}")
    if not file.is_file():
        raise ConfigError(f"{path}: URDF file {str(file)!r} does not exist")
    return file.read_text(), str(file)


def validate(cfg: ManipulatorConfig) -> None:
    """Check cross-field constraints that single fields cannot (raises :class:`ConfigError`)."""
    fl = cfg.flexible
    if not isinstance(fl.n, int) or fl.n < 0:
        raise ConfigError(f"flexible.n: {fl.n!r} must be an integer >= 0 (0 = rigid link)")
    if fl.variant not in VARIANTS:
        raise ConfigError(f"flexible.variant: {fl.variant!r} is not one of {list(VARIANTS)}")
    _coordinates(list(fl.coordinates), "flexible.coordinates")
    if fl.damping < 0:
        raise ConfigError(f"flexible.damping: {fl.damping!r} must be >= 0 (seconds)")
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


def load_manipulator(path: str | Path | None = None, *, urdf: str | None = None) -> ManipulatorConfig:
    """Load a flexible-link spec (default: the paper's arm, ``config/robots/paper_arm``) and the
    URDF it names; ``urdf`` (URDF text, e.g. a ``robot_description``, or a file path) replaces the
    spec's ``urdf:``. Missing keys take the defaults of the dataclasses above."""
    p = Path(path) if path else default_config_dir() / PAPER_ARM
    data = _read_yaml(p, "flexible-link spec")
    f = _Fields(data, "spec", ("description", "urdf", "gravity", "drives", "end_point", "payload",
                               "material", "flexible", "flexible_links", "integrator"))
    if urdf is not None:
        text, source = (urdf, "<robot_description>") if urdf.lstrip().startswith("<") else \
            _urdf_text(urdf, Path.cwd(), "urdf")
    elif f.has("urdf"):
        text, source = _urdf_text(f.data["urdf"], p.parent, "urdf")
    else:
        raise ConfigError(f"urdf: {p} names no URDF; add `urdf: FILE` or pass --robot URDF")
    material = _material(f.sub("material"), "material") if f.has("material") else None
    fl = _Fields(f.sub("flexible"), "flexible", ("n", "variant", "coordinates", "damping"))
    base = FlexibleLink()
    flexible = FlexibleLink(
        n=fl.integer("n", base.n, minimum=0), variant=fl.choice("variant", base.variant, VARIANTS),
        coordinates=_coordinates(fl.data["coordinates"], "flexible.coordinates")
        if fl.has("coordinates") else base.coordinates,
        damping=fl.number("damping", base.damping, nonneg=True))
    links_data = f.data.get("flexible_links") or {}
    if not isinstance(links_data, dict):
        raise ConfigError("flexible_links: give a mapping URDF link name -> beam data")
    links = []
    for name, entry in links_data.items():
        link, attach = _beam_link(str(name), entry, f"flexible_links.{name}", material)
        if attach is not None:
            text = _attach(text, link.name, attach, f"flexible_links.{name}.attach")
        links.append(link)
    end_point = None
    if f.has("end_point"):
        e = _Fields(f.sub("end_point"), "end_point", ("frame", "offset"))
        end_point = EndPoint(str(e.data.get("frame", "")), e.vector("offset", (0.0, 0.0, 0.0)))
    payload = _payload(f.sub("payload"), "payload") if f.has("payload") else None
    drives = f.data.get("drives", [])
    if not isinstance(drives, list) or not all(isinstance(d, str) for d in drives):
        raise ConfigError(f"drives: {drives!r} must be a list of URDF joint names")
    b = Integrator()
    it = _Fields(f.sub("integrator"), "integrator",
                 ("method", "step", "hht_alpha", "tolerance", "max_iterations"))
    cfg = ManipulatorConfig(
        urdf=text, links=tuple(links), flexible=flexible,
        integrator=Integrator(
            method=it.choice("method", b.method, INTEGRATORS),
            step=it.number("step", b.step, positive=True),
            hht_alpha=it.number("hht_alpha", b.hht_alpha),
            tolerance=it.number("tolerance", b.tolerance, positive=True),
            max_iterations=it.integer("max_iterations", b.max_iterations, minimum=1)),
        gravity=f.vector("gravity", (0.0, 0.0, -9.81)), end_point=end_point, payload=payload,
        drives=tuple(drives), urdf_source=source)
    validate(cfg)
    return cfg


def _payload(data: Any, path: str) -> Payload:
    """A payload mapping {frame, mass, com, inertia: [ixx, iyy, izz, ixy, ixz, iyz] or 3x3}."""
    f = _Fields(data, path, ("frame", "mass", "com", "inertia"))
    I = f.data.get("inertia", [0.0] * 6)
    try:
        a = [float(v) for v in (I if len(I) == 6 else [])] or None
        if a is not None:
            M = ((a[0], a[3], a[4]), (a[3], a[1], a[5]), (a[4], a[5], a[2]))
        else:
            M = tuple(tuple(float(v) for v in row) for row in I)
            if len(M) != 3 or any(len(r) != 3 for r in M):
                raise ValueError
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}.inertia: {I!r} must be [ixx, iyy, izz, ixy, ixz, iyz] or a 3x3 "
                          "list (kg m^2, about the centre of mass)") from exc
    return Payload(frame=str(f.data.get("frame", "")), mass=f.number("mass", nonneg=True),
                   com=f.vector("com", (0.0, 0.0, 0.0)), inertia=M)


def _drive(data: Any, path: str, duration: float, linear: bool = False) -> DriveSpec:
    """One drive function; angles in degrees (``linear``: a prismatic drive, metres)."""
    to_si = (lambda v: v) if linear else math.radians
    if isinstance(data, (int, float)) and not isinstance(data, bool):
        data = {"start": data}
    f = _Fields(data, path, ("law", "start", "end", "t0", "duration", "samples", "speed"))
    law = f.choice("law", "table" if f.has("samples") else
                   ("cycloidal" if f.has("end") else "constant"), LAWS)
    if law == "table":
        samples = f.data.get("samples")
        if (not isinstance(samples, list) or len(samples) < 2
                or not all(isinstance(s, (list, tuple)) and len(s) == 2 for s in samples)):
            raise ConfigError(f"{path}.samples: give a list of at least two [t_s, angle_deg] pairs")
        try:
            pts = tuple((float(t), to_si(float(a))) for t, a in samples)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{path}.samples: entries must be numbers ({exc})") from exc
        ts = [t for t, _ in pts]
        if any(b <= a for a, b in zip(ts, ts[1:])) or not all(map(math.isfinite, ts)):
            raise ConfigError(f"{path}.samples: times must be finite and strictly increasing")
        return DriveSpec("table", pts[0][1], pts[-1][1], samples=pts)
    start = to_si(f.number("start", 0.0))
    if law == "constant":
        if f.has("end"):
            raise ConfigError(f"{path}.end: a constant drive has no end angle; use law: cycloidal")
        return DriveSpec("constant", start)
    t0 = f.number("t0", 0.0, nonneg=True)
    dur = f.number("duration", duration, positive=True)
    if law == "spin_up":
        if f.has("end"):
            raise ConfigError(f"{path}.end: a spin_up drive has no end angle; give speed (deg/s)")
        return DriveSpec(law, start, None, t0, dur, speed=to_si(f.number("speed")))
    end = to_si(f.number("end"))
    return DriveSpec(law, start, end, t0, dur)


def parse_motion(data: dict[str, Any], where: str = "motion",
                 drives: tuple[str, ...] = DRIVES, prismatic: tuple[str, ...] = ()) -> Motion:
    """Build a :class:`Motion` from a mapping as found in ``config/motions/*.yaml`` for a robot
    whose drives (URDF joint names) are ``drives`` (default: the paper arm's); a drive the
    mapping does not name holds 0. Values of the ``prismatic`` drives are metres, not degrees."""
    f = _Fields(data, where, ("duration", "simulated_time", "drives", "description", "payload"))
    duration = f.number("duration", positive=True)
    sim = f.number("simulated_time", duration, positive=True)
    if sim < duration:
        raise ConfigError(f"{where}.simulated_time: {sim} must be >= duration ({duration})")
    names = tuple(drives)
    given = f.data.get("drives")
    if not isinstance(given, dict):
        raise ConfigError(f"{where}.drives: give a mapping drive -> drive function, drives "
                          f"{list(names)}")
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise ConfigError(f"{where}.drives: unknown drive(s) {unknown}; the drives are {list(names)}")
    specs = {d: _drive(given.get(d, 0.0), f"{where}.drives.{d}", duration, d in prismatic)
             for d in names}
    payload = _payload(f.sub("payload"), f"{where}.payload") if f.has("payload") else None
    return Motion(duration=duration, drives=specs, simulated_time=sim, payload=payload)


def load_motion(path: str | Path | None = None, drives: tuple[str, ...] = DRIVES,
                prismatic: tuple[str, ...] = ()) -> Motion:
    """Load a motion YAML (default: the paper's 90 deg motion, ``config/motions/paper_90.yaml``)
    for the drives ``drives`` (``prismatic`` ones in metres)."""
    p = path or default_config_dir() / "motions" / "paper_90.yaml"
    return parse_motion(_read_yaml(p, "motion file"), where=f"motion({Path(p).name})", drives=drives,
                        prismatic=prismatic)
