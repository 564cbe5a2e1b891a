"""The modified rigid finite element (RFE) model of a manipulator given by a URDF and a
flexible-link spec: the constant description, built once (Pinocchio's ``Model``).

The rigid chain comes from the URDF: every revolute, continuous or prismatic joint is a drive
(prescribed, eq. 6) and moves the body of its child link; a fixed joint merges its child link's
inertial into the parent body (its frame is kept, see :class:`Frame`). A flexible link (named in
the spec) is a beam from its own frame (the origin of its parent joint) to the origin of its end
joint (the child joint that ends it), discretised as in fig. 2:

* n sdes at the centres of n equal segments of length dl = L / n; n + 1 rfes, the end ones of
  length dl / 2, the inner ones of length dl; n = 0 is the rigid link (one rfe of length L);
* rfe i+1 is placed relative to rfe i by eq. (2): a translation l^(i) along the beam axis x, then
  Rz(phi3) Ry(phi2) Rx(phi1): phi1 torsion, phi2 bending about the beam's y, phi3 about its z;
* each sde has the stiffness c = E I / dl in bending and G J / dl in torsion and the damping
  d = mu_d c (stiffness-proportional, mu_d = the spec's ``damping``).

The beam frame has x along the beam; its y axis is the link frame's y made orthogonal to x (the
link's z if y is nearly parallel to the beam), z = x cross y. For the paper's link 3 (x along the
link) the beam frame is the link frame: phi2 > 0 sags the link, phi3 is the in-plane lag.

Generalised coordinates (eq. 4): the URDF's movable joints and the flexible coordinates in chain
order, each sde's in the order phi1, phi2, phi3 (only those configured); a flexible coordinate is
named ``<link>_sde<i>_<phi>``. For the paper's arm::

    q = [theta1, theta2, theta3, link3_sde1_phi1, ..., link3_sde5_phi3, theta4z, theta4y, theta4x]
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexarm_ros.description.limits import DriveLimits, urdf_drive_limits
from flexarm_ros.description.spec import FLEX_COORDINATES, BeamLink, ManipulatorConfig, Payload, paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model.kernels import Coordinates, KernelModel
from flexarm_ros.model.urdf import joint_origin, parse_urdf

_AXES = {"phi1": np.array([1.0, 0.0, 0.0]), "phi2": np.array([0.0, 1.0, 0.0]),
         "phi3": np.array([0.0, 0.0, 1.0])}
_MOVABLE = ("revolute", "continuous", "prismatic")
_VARIANTS_LOCK = threading.Lock()  # guards every model's variant cache (a lock pickles badly)
VARIANTS_KEPT = 32  # payload variants a model keeps (the oldest is dropped first)


@dataclass(frozen=True)
class Body:
    """A rigid body of the chain: mass, centre of mass and inertia in its own frame."""

    name: str
    mass: float
    com: np.ndarray  # m, in the body frame
    inertia: np.ndarray  # kg m^2, about the centre of mass, body-frame axes
    length: float = 0.0  # m, extent along x of an rfe (0 for URDF links)


@dataclass(frozen=True)
class Joint:
    """A single-axis joint of the kernel chain: placement in the parent body's frame
    (``rotation``, ``offset``), then rotation about or translation along ``axis``."""

    coordinate: str  # name of its generalised coordinate (eq. 4): URDF joint or flexible
    axis: np.ndarray  # unit axis in the joint frame
    offset: np.ndarray  # m, origin in the parent body frame
    body: Body | None  # the body it moves (None: a massless intermediate frame)
    parent: int = -1  # kernel index of the parent body (-1: the base)
    rotation: np.ndarray | None = None  # joint frame in the parent body frame (None: identity)
    prismatic: bool = False


@dataclass(frozen=True)
class Frame:
    """A frame of the published URDF (a URDF link, an rfe or an sde frame) fixed in a kernel
    body: ``rotation``/``offset`` place it in body ``body``'s frame (-1: the base {0}).
    ``parent``/``joint``/``fixed``: its parent frame in the URDF tree, the joint between them and
    whether that joint is fixed (what /tf_static carries)."""

    name: str
    body: int
    rotation: np.ndarray
    offset: np.ndarray
    parent: str | None = None
    joint: str | None = None
    fixed: bool = False


@dataclass(frozen=True)
class FlexibleLinkModel:
    """A discretised flexible link: its rfes (kernel bodies, or -1 entries merged into the parent),
    lengths, coordinates, the beam rotation ``beam_rotation`` (beam frame in the link frame) and
    where its undeformed frame and its end sit."""

    name: str
    n: int
    length: float
    lengths: np.ndarray
    coordinates: tuple[str, ...]  # flexible coordinate names, q order
    beam_rotation: np.ndarray
    frame: str  # the URDF link frame (its undeformed frame)
    tip_body: int  # kernel body of the last rfe
    tip_offset: np.ndarray  # the beam's end in that body's frame
    section: Any = None
    rfe_inertials: tuple[tuple[float, np.ndarray, np.ndarray], ...] = ()  # own (m, com, I), beam axes


@dataclass(frozen=True)
class RfeModel:
    """The constant description of the discretised robot, built once (Pinocchio's ``Model``).

    ``q_names`` lists the coordinates of eq. (4); ``drive_names`` the drives (URDF joints) in the
    order of theta arrays; ``drive_index``/``flex_index`` their positions in q;
    ``stiffness``/``damping`` the diagonals of C and D on the flexible coordinates (eq. 5).
    ``kernel`` (the chain) and ``coordinates`` (the drive/flexible split with C and D) are the
    arrays consumed by :mod:`flexarm_ros.model.kernels`; ``gravity`` is the vector g in {0}.
    ``frames`` places every frame of the published URDF (:func:`flexarm_ros.model.publish.build_urdf`);
    P is ``p_offset`` in body ``p_body``; ``flexible_links`` describes each beam; ``limits`` the
    drives' URDF limits (:class:`~flexarm_ros.description.limits.DriveLimits`, drive order).

    The model owns its variants, built once and kept: :attr:`rigid` and :meth:`with_payload`.
    A model holds no workspace (every kernel allocates its own or takes it from the caller),
    so a model and its variants can be shared between threads.
    """

    config: ManipulatorConfig
    joints: tuple[Joint, ...]
    q_names: tuple[str, ...]
    drive_names: tuple[str, ...]
    drive_index: np.ndarray
    flex_index: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    kernel: KernelModel
    coordinates: Coordinates
    gravity: np.ndarray  # m/s^2, the vector g in {0}
    frames: dict[str, Frame]
    flexible_links: tuple[FlexibleLinkModel, ...]
    root: str  # the URDF's root link: the base frame {0}
    p_frame: str
    p_body: int  # kernel body carrying P
    p_offset: np.ndarray  # P in that body's frame
    limits: DriveLimits  # the drives' URDF limits, read once (description.limits)
    _variants: dict[Any, RfeModel] = field(default_factory=dict, init=False, repr=False,
                                           compare=False)

    @property
    def rigid(self) -> RfeModel:
        """The same arm with every flexible link rigid (n = 0: one rfe per link, no flexible
        coordinate; payload, drives and P as here): the rigid arm whose path is the desired one
        (eq. 7). Built once per model."""
        return self._variant("rigid", lambda: build_model(self.config.with_flexible(n=0)))

    def with_payload(self, payload: Payload | None) -> RfeModel:
        """The same arm carrying ``payload`` instead of its config's payload: this model itself
        for None or the config's own payload, else the model rebuilt with it, built once per
        payload (the last :data:`VARIANTS_KEPT` kept)."""
        if payload is None or payload == self.config.payload:
            return self
        return self._variant(("payload", repr(payload)),
                             lambda: build_model(self.config.with_payload(payload)))

    def _variant(self, key: Any, build: Callable[[], RfeModel]) -> RfeModel:
        """The variant ``key`` from the cache, or ``build()`` kept there (built outside the
        lock; of two threads building the same variant at once the first to finish wins, so
        every caller gets the same object)."""
        with _VARIANTS_LOCK:
            found = self._variants.get(key)
        if found is not None:
            return found
        built = build()
        with _VARIANTS_LOCK:
            found = self._variants.setdefault(key, built)
            payloads = [k for k in self._variants if k != "rigid"]
            for old in payloads[:-VARIANTS_KEPT]:
                del self._variants[old]
        return found

    @property
    def n(self) -> int:
        """Number of spring-damping elements of the first flexible link (0 without one)."""
        return self.flexible_links[0].n if self.flexible_links else 0

    @property
    def prismatic_drives(self) -> tuple[str, ...]:
        """Drives that translate (m, N) rather than rotate (rad, N m)."""
        moving = {j.coordinate for j in self.joints if j.prismatic}
        return tuple(d for d in self.drive_names if d in moving)

    @property
    def nq(self) -> int:
        return len(self.q_names)

    @property
    def flex_names(self) -> tuple[str, ...]:
        return tuple(self.q_names[i] for i in self.flex_index)

    @property
    def total_mass(self) -> float:
        """Mass of all moving bodies (links fixed to the base are not counted)."""
        return float(self.kernel.mass.sum())

    # the first flexible link's end and undeformed frame (the paper's link 3)
    @property
    def tip_body(self) -> int:
        return self.flexible_links[0].tip_body if self.flexible_links else self.p_body

    @property
    def tip_offset(self) -> np.ndarray:
        return self.flexible_links[0].tip_offset if self.flexible_links else self.p_offset


def rfe_lengths(L: float, n: int) -> np.ndarray:
    """Lengths of the n + 1 rfes of the two-stage discretisation (fig. 2)."""
    if n == 0:
        return np.array([L])
    dl = L / n
    return np.array([0.5 * dl] + [dl] * (n - 1) + [0.5 * dl])


def beam_frame(direction: np.ndarray) -> np.ndarray:
    """Rotation whose x axis is ``direction`` (in the link frame); y is the link's y made
    orthogonal to it (z if y is within 25 deg of the beam axis), z = x cross y."""
    x = np.asarray(direction, float) / np.linalg.norm(direction)
    for c in (np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])):
        if abs(c @ x) < 0.9:
            y = c - (c @ x) * x
            y /= np.linalg.norm(y)
            return np.column_stack([x, y, np.cross(x, y)])
    raise AssertionError("unreachable: y and z cannot both be parallel to x")


def _inertial(link) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre of mass and inertia (about it, in link axes) of a URDF link."""
    if link.inertial is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    R, p = joint_origin(link.inertial)
    I = np.array(link.inertial.inertia.to_matrix(), float) if link.inertial.inertia else np.zeros((3, 3))
    return float(link.inertial.mass or 0.0), p, R @ I @ R.T


class _Chain:
    """The kernel chain under construction: joints, their bodies' inertials, q names."""

    def __init__(self) -> None:
        self.joints: list[dict[str, Any]] = []
        self.q_names: list[str] = []

    def add(self, coordinate: str, parent: int, rotation: np.ndarray, offset: np.ndarray,
            axis: np.ndarray, prismatic: bool, name: str, length: float = 0.0) -> int:
        self.joints.append({"coordinate": coordinate, "parent": parent, "rotation": rotation,
                            "offset": offset, "axis": axis, "prismatic": prismatic, "name": name,
                            "mass": 0.0, "com": np.zeros(3), "inertia": np.zeros((3, 3)),
                            "length": length})
        return len(self.joints) - 1

    def lump(self, body: int, mass: float, com: np.ndarray, inertia: np.ndarray,
             rotation: np.ndarray, offset: np.ndarray) -> None:
        """Add a rigid mass (com, inertia in a frame placed at rotation/offset in ``body``)."""
        if body < 0 or mass == 0.0 and not np.any(inertia):
            return  # fixed to the base: it never moves
        b = self.joints[body]
        c2 = offset + rotation @ com
        I2 = rotation @ inertia @ rotation.T
        m1, c1, I1 = b["mass"], b["com"], b["inertia"]
        m = m1 + mass
        c = (m1 * c1 + mass * c2) / m if m > 0 else c1
        d1, d2 = c1 - c, c2 - c
        steiner = lambda d: d @ d * np.eye(3) - np.outer(d, d)
        b["mass"], b["com"] = m, c
        b["inertia"] = I1 + m1 * steiner(d1) + I2 + mass * steiner(d2)


def _rfe_inertial(beam: Any, length: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre of mass and inertia (about it, beam axes) of an rfe of ``length`` cut from
    the beam section ``beam`` (rho A, rho I per unit length): a slender prism along x."""
    m = beam.rhoA * length
    return m, np.array([0.5 * length, 0.0, 0.0]), np.diag([
        beam.rhoI_p * length, beam.rhoI_y * length + m * length * length / 12.0,
        beam.rhoI_z * length + m * length * length / 12.0])


class RfeBuilder:
    """Builds the :class:`RfeModel` of one robot description: :meth:`visit` walks the URDF tree
    from its root, :meth:`flexible_link` discretises a beam into its rfe chain, :meth:`place_child`
    finds the body (and rfe) that carries a child joint, the payload or P, :meth:`finish`
    assembles the arrays. Used once, by :func:`build_model`."""

    def __init__(self, cfg: ManipulatorConfig) -> None:
        self.cfg = cfg
        self.robot = parse_urdf(cfg.urdf, cfg.urdf_source)
        self.beams = {b.name: b for b in cfg.links}
        for name in self.beams:
            if name not in self.robot.link_map:
                raise ConfigError(f"flexible_links.{name}: no link {name!r} in {cfg.urdf_source}; "
                                  f"its links are {sorted(self.robot.link_map)}")
        self.chain = _Chain()
        self.root = self.robot.get_root()
        self.frames: dict[str, Frame] = {self.root: Frame(self.root, -1, np.eye(3), np.zeros(3))}
        self.flexible_links: list[FlexibleLinkModel] = []
        self.movable: list[str] = []  # the URDF's movable joints, in chain order
        # per flexible link: (segment starts, bodies' placements, beam rotation) to attach children
        self.segments: dict[str, tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]],
                                       np.ndarray]] = {}
        self.stiffness: dict[str, float] = {}  # per flexible coordinate: c of its sde
        self.damping: dict[str, float] = {}  # and d

    def place_child(self, parent_link: str, joint: Any) -> tuple[int, np.ndarray, np.ndarray, str]:
        """Where the joint frame of ``joint`` (anything with a URDF ``origin``) sits: (body,
        rotation, offset in that body) and its parent frame in the published URDF (the rfe
        holding it on a flexible link)."""
        Ro, po = joint_origin(joint)
        if parent_link in self.segments:
            starts, places, Rb = self.segments[parent_link]
            xb = Rb.T @ po
            i = int(np.clip(np.searchsorted(starts, xb[0], side="right") - 1, 0, len(starts) - 1))
            body, Rp, pp = places[i]
            Ra = Rp @ Rb.T
            pa = pp + Rp @ np.array([-starts[i], 0.0, 0.0])
            parent_frame = parent_link if i == 0 else f"{parent_link}_rfe{i}"
        else:
            f = self.frames[parent_link]
            body, Ra, pa, parent_frame = f.body, f.rotation, f.offset, parent_link
        return body, Ra @ Ro, pa + Ra @ po, parent_frame

    def visit(self, link_name: str) -> None:
        """Add the joints below ``link_name`` and their subtrees (depth first, URDF order)."""
        robot, chain, eye = self.robot, self.chain, np.eye(3)
        for joint_name, child in robot.child_map.get(link_name, []):
            joint = robot.joint_map[joint_name]
            where = f"{self.cfg.urdf_source}: joint {joint_name!r}"
            body, Rj, pj, parent_frame = self.place_child(link_name, joint)
            kind = joint.type
            if kind not in _MOVABLE and kind != "fixed":
                raise ConfigError(f"{where}: type {kind!r} is not supported; use revolute, "
                                  "continuous, prismatic or fixed")
            axis = np.array(joint.axis if joint.axis is not None else [1.0, 0.0, 0.0], float)
            if kind in _MOVABLE:
                if not np.linalg.norm(axis) > 0:
                    raise ConfigError(f"{where}: axis {axis.tolist()} must be non-zero")
                axis = axis / np.linalg.norm(axis)
                self.movable.append(joint_name)
            if child in self.beams:
                self.flexible_link(child, joint, axis, body, Rj, pj, parent_frame)
            elif kind == "fixed":
                self.frames[child] = Frame(child, body, Rj, pj, parent_frame, joint_name, True)
                chain.lump(body, *_inertial(robot.link_map[child]), Rj, pj)
            else:
                k = chain.add(joint_name, body, Rj, pj, axis, kind == "prismatic", child)
                chain.q_names.append(joint_name)
                chain.lump(k, *_inertial(robot.link_map[child]), eye, np.zeros(3))
                self.frames[child] = Frame(child, k, eye, np.zeros(3), parent_frame, joint_name,
                                           False)
            self.visit(child)

    def beam_axis(self, name: str) -> tuple[float, np.ndarray]:
        """Length L and direction (in the link frame) of the flexible link ``name``: to its end
        joint (named in the spec, or the link's only child joint, or its only movable one),
        else the spec's length and direction."""
        beam: BeamLink = self.beams[name]
        where = f"flexible_links.{name}"
        children = self.robot.child_map.get(name, [])
        names = [j for j, _ in children]
        end = beam.end
        if end is None and children:
            moving = [j for j in names if self.robot.joint_map[j].type in _MOVABLE]
            end = names[0] if len(names) == 1 else (moving[0] if len(moving) == 1 else None)
            if end is None and beam.length is None:
                raise ConfigError(f"{where}: link {name!r} has child joints {names}; name the one "
                                  "that ends the beam with `end: JOINT` (or give length)")
        if end is None:
            if beam.length is None:
                raise ConfigError(f"{where}: link {name!r} has no child joint; give length (m) "
                                  "and optionally direction (default x)")
            return beam.length, np.array(beam.direction or (1.0, 0.0, 0.0))
        if end not in names:
            raise ConfigError(f"{where}.end: {end!r} is not a child joint of {name!r}; its "
                              f"child joints are {names}")
        e = joint_origin(self.robot.joint_map[end])[1]
        L = float(np.linalg.norm(e))
        if not L > 0:
            raise ConfigError(f"{where}: the end joint {end!r} sits at the link's origin; a "
                              "beam needs a length")
        if beam.length is not None and abs(beam.length - L) > 1e-9 * L:
            raise ConfigError(f"{where}.length: {beam.length} disagrees with the end joint "
                              f"{end!r} at {L:.9g} m; drop length")
        return L, e

    def flexible_link(self, name: str, joint: Any, axis: np.ndarray, body: int, Rj: np.ndarray,
                      pj: np.ndarray, parent_frame: str) -> None:
        """Discretise the flexible link ``name`` (fig. 2), moved by ``joint`` whose frame sits at
        (Rj, pj) in ``body``: rfe 0 on the joint, then per sde its coordinates and rfe i."""
        beam: BeamLink = self.beams[name]
        settings = self.cfg.link_settings(beam)
        chain, eye = self.chain, np.eye(3)
        L, direction = self.beam_axis(name)
        Rb = beam_frame(direction)
        n = settings.n
        lengths = rfe_lengths(L, n)
        b = beam.beam
        places: list[tuple[int, np.ndarray, np.ndarray]] = []
        if joint.type == "fixed":
            places.append((body, Rj @ Rb, pj))
            chain.lump(body, *_rfe_inertial(b, lengths[0]), Rj @ Rb, pj)
            self.frames[name] = Frame(name, body, Rj, pj, parent_frame, joint.name, True)
        else:
            k = chain.add(joint.name, body, Rj @ Rb, pj, Rb.T @ axis, joint.type == "prismatic",
                          name, lengths[0])
            chain.q_names.append(joint.name)
            chain.lump(k, *_rfe_inertial(b, lengths[0]), eye, np.zeros(3))
            places.append((k, eye, np.zeros(3)))
            self.frames[name] = Frame(name, k, Rb.T, np.zeros(3), parent_frame, joint.name, False)
        if n > 0:
            self.sdes(name, settings, L, lengths, places)
        self.segments[name] = (np.concatenate([[0.0], np.cumsum(lengths)[:-1]]), places, Rb)
        tip_body, tR, tp = places[-1]
        self.flexible_links.append(FlexibleLinkModel(
            name=name, n=n, length=L, lengths=lengths,
            coordinates=tuple(c for c in chain.q_names if c.startswith(f"{name}_sde")),
            beam_rotation=Rb, frame=name, tip_body=tip_body,
            tip_offset=tp + tR @ np.array([lengths[-1], 0.0, 0.0]), section=beam.section,
            rfe_inertials=tuple(_rfe_inertial(b, float(l)) for l in lengths)))

    def sdes(self, name: str, settings: Any, L: float, lengths: np.ndarray,
             places: list[tuple[int, np.ndarray, np.ndarray]]) -> None:
        """The n sdes of the flexible link ``name`` (length L) after its rfe 0 (eq. 2): per sde
        one revolute joint per coordinate (phi3, phi2, phi1 in chain order) with massless frames
        between them, the last one moving rfe i; stiffness c = E I / dl (G J / dl in torsion)
        and damping d = mu_d c. Appends each rfe's placement to ``places``."""
        chain, eye = self.chain, np.eye(3)
        n = settings.n
        b = self.beams[name].beam
        dl = L / n
        if "phi1" in settings.coordinates and not np.isfinite(b.GJ):
            raise ConfigError(f"flexible_links.{name}.stiffness.GJ: missing, needed for the "
                              "torsion coordinate phi1 (or leave phi1 out of coordinates)")
        stiff = {"phi1": b.GJ / dl, "phi2": b.EI_y / dl, "phi3": b.EI_z / dl}
        order = [c for c in reversed(FLEX_COORDINATES) if c in settings.coordinates]
        prev_frame = name
        for i in range(1, n + 1):
            pb, pR, pp = places[-1]
            for c_i, c in enumerate(order):
                coord = f"{name}_sde{i}_{c}"
                last = c_i == len(order) - 1
                child_name = f"{name}_rfe{i}" if last else f"{coord}_frame"
                if c_i == 0:
                    k = chain.add(coord, pb, pR, pp + pR @ np.array([lengths[i - 1], 0.0, 0.0]),
                                  _AXES[c], False, child_name, lengths[i] if last else 0.0)
                else:
                    k = chain.add(coord, len(chain.joints) - 1, eye, np.zeros(3), _AXES[c],
                                  False, child_name, lengths[i] if last else 0.0)
                self.frames[child_name] = Frame(child_name, k, eye, np.zeros(3), prev_frame, coord)
                prev_frame = child_name
            places.append((k, eye, np.zeros(3)))
            chain.lump(k, *_rfe_inertial(b, lengths[i]), eye, np.zeros(3))
            names_i = [f"{name}_sde{i}_{c}" for c in FLEX_COORDINATES if c in settings.coordinates]
            chain.q_names.extend(names_i)
            for nm in names_i:
                self.stiffness[nm] = stiff[nm.rsplit("_", 1)[1]]
                self.damping[nm] = settings.damping * self.stiffness[nm]

    def add_payload(self) -> None:
        """Lump the config's payload into the body that carries its frame (on a flexible link:
        the rfe that holds its centre)."""
        pl = self.cfg.payload
        if pl is None:
            return
        if pl.frame not in self.frames:
            raise ConfigError(f"payload.frame: {pl.frame!r} is not a frame of the model; one of "
                              f"{sorted(self.frames)}")
        com = np.array(pl.com, float)
        if pl.frame in self.segments:
            body, Rp, pp, _ = self.place_child(pl.frame, _Origin(com))
            self.chain.lump(body, pl.mass, np.zeros(3), np.array(pl.inertia, float), Rp, pp)
        else:
            f = self.frames[pl.frame]
            self.chain.lump(f.body, pl.mass, com, np.array(pl.inertia, float), f.rotation,
                            f.offset)

    def drive_names(self) -> tuple[str, ...]:
        """The drives in the order of theta arrays: the spec's ``drives``, else chain order."""
        if not self.movable:
            raise ConfigError(f"{self.cfg.urdf_source}: the URDF has no revolute, continuous or "
                              "prismatic joint to drive")
        drive_names = tuple(self.cfg.drives) or tuple(self.movable)
        if sorted(drive_names) != sorted(self.movable):
            raise ConfigError(f"drives: {list(drive_names)} must list each movable URDF joint "
                              f"once: {self.movable}")
        return drive_names

    def end_point(self) -> tuple[str, int, np.ndarray]:
        """P: its frame (the spec's, else the deepest frame), the body carrying it and its
        position in that body (on a flexible link: the rfe that holds it)."""
        ep, frames = self.cfg.end_point, self.frames
        p_frame = ep.frame if ep is not None else _deepest_frame(frames)
        if p_frame not in frames:
            raise ConfigError(f"end_point.frame: {p_frame!r} is not a frame of the model; one of "
                              f"{sorted(frames)}")
        offset = np.array(ep.offset if ep is not None else (0.0, 0.0, 0.0), float)
        if p_frame in self.segments:  # a point on a flexible link moves with the rfe holding it
            p_body, _, p_offset, _ = self.place_child(p_frame, _Origin(offset))
        else:
            pf = frames[p_frame]
            p_body, p_offset = pf.body, pf.offset + pf.rotation @ offset
        if p_body < 0:
            raise ConfigError(f"end_point.frame: {p_frame!r} is fixed to the base; choose a "
                              "moving frame")
        return p_frame, p_body, p_offset

    def finish(self) -> RfeModel:
        """The model: the whole tree visited, the payload lumped, drives and P resolved, the
        chain as the kernels' arrays (:class:`KernelModel`, :class:`Coordinates`)."""
        self.visit(self.root)
        self.add_payload()
        drive_names = self.drive_names()
        p_frame, p_body, p_offset = self.end_point()
        cfg, js = self.cfg, self.chain.joints
        q_names = tuple(self.chain.q_names)
        pos = {name: k for k, name in enumerate(q_names)}
        nj = len(js)
        flex_names = [c for c in q_names if c in self.stiffness]
        drive_index = np.array([pos[d] for d in drive_names], dtype=np.int64)
        flex_index = np.array([pos[c] for c in flex_names], dtype=np.int64)
        c_f = np.array([self.stiffness[c] for c in flex_names], float)
        d_f = np.array([self.damping[c] for c in flex_names], float)
        kernel = KernelModel(
            parent=np.array([j["parent"] for j in js], dtype=np.int64),
            qidx=np.array([pos[j["coordinate"]] for j in js], dtype=np.int64),
            prismatic=np.array([j["prismatic"] for j in js], dtype=np.bool_),
            axis=np.array([j["axis"] for j in js], float).reshape(nj, 3),
            Rfix=np.array([j["rotation"] for j in js], float).reshape(nj, 3, 3),
            pfix=np.array([j["offset"] for j in js], float).reshape(nj, 3),
            mass=np.array([j["mass"] for j in js], float),
            com=np.array([j["com"] for j in js], float).reshape(nj, 3),
            inertia=np.array([j["inertia"] for j in js], float).reshape(nj, 3, 3))
        joints = tuple(Joint(
            coordinate=j["coordinate"], axis=j["axis"], offset=j["offset"], parent=j["parent"],
            rotation=j["rotation"], prismatic=j["prismatic"],
            body=Body(j["name"], j["mass"], j["com"], j["inertia"], j["length"])
            if j["mass"] > 0 else None) for j in js)
        return RfeModel(
            config=cfg, joints=joints, q_names=q_names, drive_names=drive_names,
            drive_index=drive_index, flex_index=flex_index, stiffness=c_f, damping=d_f,
            kernel=kernel, coordinates=Coordinates(drive_index, flex_index, c_f, d_f),
            gravity=np.array(cfg.gravity, dtype=float), frames=self.frames,
            flexible_links=tuple(self.flexible_links), root=self.root, p_frame=p_frame,
            p_body=p_body, p_offset=p_offset, limits=urdf_drive_limits(self.robot, drive_names))


def build_model(cfg: ManipulatorConfig | None = None) -> RfeModel:
    """Discretise the robot of ``cfg`` (default: the paper's arm) into the chain described above
    (:class:`RfeBuilder`).

    Raises :class:`~flexarm_ros.errors.ConfigError` naming the spec field when the spec does not
    fit the URDF (unknown link, joint or frame, a flexible link without an end, ...).
    """
    return RfeBuilder(cfg or paper_config()).finish()


@dataclass(frozen=True)
class _Origin:
    """A point as a URDF origin (for placing it like a child joint's origin)."""

    xyz: np.ndarray

    @property
    def origin(self) -> _Origin:
        return self

    @property
    def rpy(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0)


def _deepest_frame(frames: dict[str, Frame]) -> str:
    """The last frame in chain order of the URDF's longest branch (the default end point)."""
    depth: dict[str, int] = {}
    for name, f in frames.items():
        depth[name] = 0 if f.parent is None else depth.get(f.parent, 0) + 1
    return max(frames, key=lambda n: (depth[n], list(frames).index(n)))
