"""The robot: a URDF (the rigid chain) and a flexible-link spec (``config/robots/*/flexible.yaml``:
which URDF links are beams and their data, discretisation, gravity, payload, end point P,
integrator), loaded and validated. SI units throughout.

Three files describe a run (shipped under ``config/``; installed copies under
``share/flexarm_ros/config``):

* a URDF: the rigid chain (joints, origins, axes, limits, inertials), as robot_state_publisher and
  MoveIt use it; e.g. ``robots/paper_arm/paper_arm.urdf``, the arm of fig. 1 (section 2 of
  Adamiec-Wójcik, 2010);
* a flexible-link spec (this module);
* a motion (:mod:`flexarm_ros.description.motion`).

Every key is checked: unknown keys, wrong types and non-physical values raise :class:`ConfigError`
whose message names the field (as a dotted path), the value and the fix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

from flexarm_ros.description.fields import Fields, read_yaml, shown
from flexarm_ros.description.paths import PAPER_ARM, default_config_dir
from flexarm_ros.description.sections import (
    SHAPES,
    BeamProperties,
    Material,
    Section,
    beam_properties,
)
from flexarm_ros.errors import ConfigError

FLEX_COORDINATES: tuple[str, ...] = ("phi1", "phi2", "phi3")
"""The three relative rotations of an rfe (fig. 3): torsion about x, bending about y and z."""

VARIANTS: tuple[str, ...] = ("nonlinear", "linear")
INTEGRATORS: tuple[str, ...] = ("newmark", "hht")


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
class ElasticJoint:
    """Joint (gearbox) elasticity of a drive: a spring-damper between the motor, whose position
    follows the command (eq. 6), and the link, which is free to lag it: one more flexible
    coordinate ``<joint>_elastic`` about (along) the joint's axis, a one-coordinate sde at the
    drive. ``stiffness`` N m/rad (N/m for a prismatic joint), ``damping`` N m s/rad (N s/m)."""

    joint: str
    stiffness: float
    damping: float = 0.0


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
class Planning:
    """What the planner knows of a robot beyond its mechanics (the spec's ``planning:`` block),
    by URDF joint name, so that no module above the model names a joint of one robot.

    ``corrected``: per formulation (a preset name of
    :data:`~flexarm_ros.planner.settings.PRESETS`, or ``task`` for tasks in space and filter
    mode), the drives that get a correction; a formulation not listed corrects the robot's first
    three drives (the paper arm: theta1-theta3). ``static_drives``: the drives static
    compensation may move to put the sagging P on a point (empty: every drive).
    ``tool_axis``: the task redundancy rule "the tool axis (from P's body origin to P) kept along
    this direction in {0}" (the paper arm: link 4 vertical, [0, 0, -1]); None: no such rule.
    ``posture``: drives kept near these values (rad, m for a prismatic drive) in the null space
    of the tasks. ``seed``: drive values the inverse kinematics starts from when it has no
    previous solution (picks the branch, e.g. elbow up); drives not named start at 0.
    """

    corrected: tuple[tuple[str, tuple[str, ...]], ...] = ()
    static_drives: tuple[str, ...] = ()
    tool_axis: tuple[float, float, float] | None = None
    posture: tuple[tuple[str, float], ...] = ()
    seed: tuple[tuple[str, float], ...] = ()

    def corrected_drives(self, formulation: str) -> tuple[str, ...]:
        """The drives ``formulation`` corrects on this robot; () if the spec names none."""
        return dict(self.corrected).get(formulation, ())

    def names(self) -> set[str]:
        """Every joint name the block uses (checked against the URDF's drives)."""
        out = set(self.static_drives) | {n for n, _ in self.posture} | {n for n, _ in self.seed}
        for _, drives in self.corrected:
            out |= set(drives)
        return out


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
    elastic_joints: tuple[ElasticJoint, ...] = ()  # spec ``flexible_joints:``
    planning: Planning = field(default_factory=Planning)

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



def paper_config() -> ManipulatorConfig:
    """The manipulator of section 2 (``config/robots/paper_arm``: its URDF and flexible spec)."""
    return load_manipulator(default_config_dir() / PAPER_ARM)


def robot_drives(cfg: ManipulatorConfig) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The drives of a robot (its spec's ``drives:`` order, else the URDF's movable joints in
    document order) and the prismatic ones among them, from its files alone (no model built)."""
    joints = _movable_joints(cfg.urdf)
    drives = tuple(cfg.drives) or tuple(joints)
    return drives, tuple(d for d in drives if joints.get(d) == "prismatic")


@lru_cache(maxsize=1)
def default_drives() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """:func:`robot_drives` of the default robot (the paper arm): what a motion without a robot
    is read for."""
    return robot_drives(paper_config())


def _material(data: Any, path: str) -> Material:
    f = Fields(data, path, ("density", "youngs_modulus", "poisson_ratio", "shear_modulus"))
    g = f.number("shear_modulus", positive=True) if f.has("shear_modulus") else None
    nu = f.number("poisson_ratio", 0.3)
    if not -1.0 < nu < 0.5:
        raise ConfigError(f"{path}.poisson_ratio: {nu!r} must lie in (-1, 0.5)")
    return Material(density=f.number("density", positive=True),
                    youngs_modulus=f.number("youngs_modulus", positive=True),
                    poisson_ratio=nu, shear_modulus=g)


def _section(data: Any, path: str) -> Section:
    shape = Fields(data, path, ("shape", "outer", "inner", "width", "height", "radius")).choice(
        "shape", "", SHAPES)
    keys = {"box": ("outer", "inner"), "tube": ("outer", "inner"), "rectangle": ("width", "height"),
            "circle": ("radius",)}[shape]
    f = Fields(data, path, ("shape", *keys))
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
    f = Fields(data, path, ("section", "material", "stiffness", "length", "end", "direction", "n",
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
        s = Fields(f.sub("stiffness"), path + ".stiffness",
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

    f = Fields(data, path, ("parent", "xyz", "rpy"))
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

        f = Fields(value, path, ("distribution", "path"))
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
    data = read_yaml(p, "flexible-link spec")
    f = Fields(data, "spec", ("description", "urdf", "motion", "gravity", "drives", "end_point",
                              "payload", "material", "flexible", "flexible_links", "integrator",
                              "flexible_joints", "planning"), top=True)
    if urdf is not None:
        text, source = (urdf, "<robot_description>") if urdf.lstrip().startswith("<") else \
            _urdf_text(urdf, Path.cwd(), "urdf")
    elif f.has("urdf"):
        text, source = _urdf_text(f.data["urdf"], p.parent, "urdf")
    else:
        raise ConfigError(f"urdf: {p} names no URDF; add `urdf: FILE` or pass --robot URDF")
    material = _material(f.sub("material"), "material") if f.has("material") else None
    fl = Fields(f.sub("flexible"), "flexible", ("n", "variant", "coordinates", "damping"))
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
        e = Fields(f.sub("end_point"), "end_point", ("frame", "offset"))
        end_point = EndPoint(str(e.data.get("frame", "")), e.vector("offset", (0.0, 0.0, 0.0)))
    payload = parse_payload(f.sub("payload"), "payload") if f.has("payload") else None
    drives = f.data.get("drives", [])
    if not isinstance(drives, list) or not all(isinstance(d, str) for d in drives):
        raise ConfigError(f"drives: {drives!r} must be a list of URDF joint names")
    b = Integrator()
    it = Fields(f.sub("integrator"), "integrator",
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
        drives=tuple(drives), urdf_source=source,
        elastic_joints=parse_elastic_joints(f.sub("flexible_joints"), "flexible_joints")
        if f.has("flexible_joints") else (),
        planning=parse_planning(f.sub("planning"), "planning", text) if f.has("planning")
        else Planning())
    validate(cfg)
    return cfg


def _movable_joints(urdf: str) -> dict[str, str]:
    """Name -> type of the URDF's movable joints (the drives)."""
    import xml.etree.ElementTree as ET

    return {j.get("name"): j.get("type") for j in ET.fromstring(urdf).iter("joint")
            if j.get("type") not in (None, "fixed")}


def _joint_list(value: Any, path: str, joints: dict[str, str]) -> tuple[str, ...]:
    if (not isinstance(value, list) or not all(isinstance(d, str) for d in value)
            or len(set(value)) != len(value)):
        raise ConfigError(f"{path}: {shown(value)} must be a list of distinct URDF joint names")
    unknown = [d for d in value if d not in joints]
    if unknown:
        raise ConfigError(f"{path}: {unknown} are not drives of the URDF; its drives are "
                          f"{list(joints)}")
    return tuple(value)


def _joint_values(data: Any, path: str, joints: dict[str, str]) -> tuple[tuple[str, float], ...]:
    """A mapping joint -> value, degrees (metres for a prismatic joint), as (name, SI) pairs."""
    f = Fields(data, path, None)
    _joint_list(list(f.data), path, joints)
    return tuple((name, f.number(name) if joints[name] == "prismatic"
                  else math.radians(f.number(name))) for name in f.data)


def parse_planning(data: Any, path: str, urdf: str) -> Planning:
    """The ``planning:`` block (:class:`Planning`); joint names are checked against ``urdf``."""
    joints = _movable_joints(urdf)
    f = Fields(data, path, ("corrected_drives", "static_drives", "tool_axis", "posture_deg",
                            "ik_seed_deg"))
    corrected = Fields(f.sub("corrected_drives"), path + ".corrected_drives", None)
    pairs = tuple((str(k), _joint_list(v, f"{path}.corrected_drives.{k}", joints))
                  for k, v in corrected.data.items())
    axis = None
    if f.has("tool_axis"):
        axis = f.vector("tool_axis", (0.0, 0.0, -1.0))
        n = math.sqrt(sum(a * a for a in axis))
        if n < 1e-9:
            raise ConfigError(f"{path}.tool_axis: {list(axis)} is zero; give a direction in the "
                              "base frame, e.g. [0, 0, -1] (straight down)")
        axis = tuple(a / n for a in axis)
    return Planning(
        corrected=pairs,
        static_drives=_joint_list(f.data["static_drives"], path + ".static_drives", joints)
        if f.has("static_drives") else (),
        tool_axis=axis,
        posture=_joint_values(f.sub("posture_deg"), path + ".posture_deg", joints)
        if f.has("posture_deg") else (),
        seed=_joint_values(f.sub("ik_seed_deg"), path + ".ik_seed_deg", joints)
        if f.has("ik_seed_deg") else ())


def parse_elastic_joints(data: Any, path: str) -> tuple[ElasticJoint, ...]:
    """``flexible_joints: {JOINT: {stiffness: c, damping: d}}`` (URDF joint names of drives;
    SI: N m/rad and N m s/rad, N/m and N s/m for a prismatic joint)."""
    joints = []
    for name in Fields(data, path, None).data:
        e = Fields(Fields(data, path, None).sub(name), f"{path}.{name}", ("stiffness", "damping"))
        joints.append(ElasticJoint(str(name), e.number("stiffness", positive=True),
                                   e.number("damping", 0.0, nonneg=True)))
    return tuple(joints)


def parse_payload(data: Any, path: str) -> Payload:
    """A payload mapping {frame, mass, com, inertia: [ixx, iyy, izz, ixy, ixz, iyz] or 3x3}."""
    f = Fields(data, path, ("frame", "mass", "com", "inertia"))
    I = f.data.get("inertia", [0.0] * 6)
    try:
        a = [float(v) for v in (I if len(I) == 6 else [])] or None
        if a is not None:
            M = ((a[0], a[3], a[4]), (a[3], a[1], a[5]), (a[4], a[5], a[2]))
        else:
            M = tuple(tuple(float(v) for v in row) for row in I)
            if len(M) != 3 or any(len(r) != 3 for r in M):
                raise ValueError
        if not all(math.isfinite(v) for row in M for v in row):
            raise ValueError
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigError(f"{path}.inertia: {shown(I)} must be [ixx, iyy, izz, ixy, ixz, iyz] or "
                          "a 3x3 list of finite numbers (kg m^2, about the centre of mass)") from exc
    return Payload(frame=str(f.data.get("frame", "")), mass=f.number("mass", nonneg=True),
                   com=f.vector("com", (0.0, 0.0, 0.0)), inertia=M)
