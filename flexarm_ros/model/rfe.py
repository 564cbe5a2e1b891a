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

from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_ros.description.spec import FLEX_COORDINATES, BeamLink, ManipulatorConfig, paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model.kernels import Coordinates, KernelModel
from flexarm_ros.model.urdf import joint_origin, parse_urdf

_AXES = {"phi1": np.array([1.0, 0.0, 0.0]), "phi2": np.array([0.0, 1.0, 0.0]),
         "phi3": np.array([0.0, 0.0, 1.0])}
_MOVABLE = ("revolute", "continuous", "prismatic")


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
    end_joint: str | None = None
    rfe_inertials: tuple[tuple[float, np.ndarray, np.ndarray], ...] = ()  # own (m, com, I), beam axes


@dataclass(frozen=True)
class RfeModel:
    """The constant description of the discretised robot, built once (Pinocchio's ``Model``).

    ``q_names`` lists the coordinates of eq. (4); ``drive_names`` the drives (URDF joints) in the
    order of theta arrays; ``drive_index``/``flex_index`` their positions in q;
    ``stiffness``/``damping`` the diagonals of C and D on the flexible coordinates (eq. 5).
    ``kernel`` (the chain) and ``coordinates`` (the drive/flexible split with C and D) are the
    arrays consumed by :mod:`flexarm_ros.model.kernels`; ``gravity`` is the vector g in {0}.
    ``frames`` places every frame of the published URDF (:func:`flexarm_ros.model.urdf.build_urdf`);
    P is ``p_offset`` in body ``p_body``; ``flexible_links`` describes each beam.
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


def build_model(cfg: ManipulatorConfig | None = None) -> RfeModel:
    """Discretise the robot of ``cfg`` (default: the paper's arm) into the chain described above.

    Raises :class:`~flexarm_ros.errors.ConfigError` naming the spec field when the spec does not
    fit the URDF (unknown link, joint or frame, a flexible link without an end, ...).
    """
    cfg = cfg or paper_config()
    robot = parse_urdf(cfg.urdf, cfg.urdf_source)
    beams = {b.name: b for b in cfg.links}
    for name in beams:
        if name not in robot.link_map:
            raise ConfigError(f"flexible_links.{name}: no link {name!r} in {cfg.urdf_source}; its "
                              f"links are {sorted(robot.link_map)}")
    chain = _Chain()
    frames: dict[str, Frame] = {}
    flex_models: list[FlexibleLinkModel] = []
    flex_q: dict[str, tuple[str, ...]] = {}
    eye = np.eye(3)
    root = robot.get_root()
    frames[root] = Frame(root, -1, eye, np.zeros(3))
    movable: list[str] = []
    # per flexible link: (segment starts, bodies' placements, beam rotation) to attach children
    segments: dict[str, tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]], np.ndarray]] = {}

    def placement_of_child(parent_link: str, joint) -> tuple[int, np.ndarray, np.ndarray, str]:
        """Where the joint frame of ``joint`` sits: (body, rotation, offset in that body) and
        its parent frame in the published URDF (the rfe holding it on a flexible link)."""
        Ro, po = joint_origin(joint)
        if parent_link in segments:
            starts, places, Rb = segments[parent_link]
            xb = Rb.T @ po
            i = int(np.clip(np.searchsorted(starts, xb[0], side="right") - 1, 0, len(starts) - 1))
            body, Rp, pp = places[i]
            Ra = Rp @ Rb.T
            pa = pp + Rp @ np.array([-starts[i], 0.0, 0.0])
            parent_frame = parent_link if i == 0 else f"{parent_link}_rfe{i}"
        else:
            f = frames[parent_link]
            body, Ra, pa, parent_frame = f.body, f.rotation, f.offset, parent_link
        return body, Ra @ Ro, pa + Ra @ po, parent_frame

    def visit(link_name: str) -> None:
        for joint_name, child in robot.child_map.get(link_name, []):
            joint = robot.joint_map[joint_name]
            where = f"{cfg.urdf_source}: joint {joint_name!r}"
            body, Rj, pj, parent_frame = placement_of_child(link_name, joint)
            kind = joint.type
            if kind not in _MOVABLE and kind != "fixed":
                raise ConfigError(f"{where}: type {kind!r} is not supported; use revolute, "
                                  "continuous, prismatic or fixed")
            axis = np.array(joint.axis if joint.axis is not None else [1.0, 0.0, 0.0], float)
            if kind in _MOVABLE:
                if not np.linalg.norm(axis) > 0:
                    raise ConfigError(f"{where}: axis {axis.tolist()} must be non-zero")
                axis = axis / np.linalg.norm(axis)
                movable.append(joint_name)
            if child in beams:
                _flexible(child, joint, kind, axis, body, Rj, pj, parent_frame)
            elif kind == "fixed":
                frames[child] = Frame(child, body, Rj, pj, parent_frame, joint_name, True)
                chain.lump(body, *_inertial(robot.link_map[child]), Rj, pj)
            else:
                k = chain.add(joint_name, body, Rj, pj, axis, kind == "prismatic", child)
                chain.q_names.append(joint_name)
                chain.lump(k, *_inertial(robot.link_map[child]), eye, np.zeros(3))
                frames[child] = Frame(child, k, eye, np.zeros(3), parent_frame, joint_name, False)
            visit(child)

    def _flexible(name: str, joint, kind: str, axis: np.ndarray, body: int, Rj: np.ndarray,
                  pj: np.ndarray, parent_frame: str) -> None:
        beam: BeamLink = beams[name]
        where = f"flexible_links.{name}"
        settings = cfg.link_settings(beam)
        children = robot.child_map.get(name, [])
        end = beam.end
        if end is None and children:
            names = [j for j, _ in children]
            moving = [j for j in names if robot.joint_map[j].type in _MOVABLE]
            end = names[0] if len(names) == 1 else (moving[0] if len(moving) == 1 else None)
            if end is None and beam.length is None:
                raise ConfigError(f"{where}: link {name!r} has child joints {names}; name the one "
                                  "that ends the beam with `end: JOINT` (or give length)")
        if end is not None:
            if end not in [j for j, _ in children]:
                raise ConfigError(f"{where}.end: {end!r} is not a child joint of {name!r}; its "
                                  f"child joints are {[j for j, _ in children]}")
            e = joint_origin(robot.joint_map[end])[1]
            L = float(np.linalg.norm(e))
            if not L > 0:
                raise ConfigError(f"{where}: the end joint {end!r} sits at the link's origin; a "
                                  "beam needs a length")
            if beam.length is not None and abs(beam.length - L) > 1e-9 * L:
                raise ConfigError(f"{where}.length: {beam.length} disagrees with the end joint "
                                  f"{end!r} at {L:.9g} m; drop length")
            direction = e
        else:
            if beam.length is None:
                raise ConfigError(f"{where}: link {name!r} has no child joint; give length (m) "
                                  "and optionally direction (default x)")
            L = beam.length
            direction = np.array(beam.direction or (1.0, 0.0, 0.0))
        Rb = beam_frame(direction)
        n = settings.n
        lengths = rfe_lengths(L, n)
        starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        b = beam.beam

        def rfe_inertial(l: float) -> tuple[float, np.ndarray, np.ndarray]:
            m = b.rhoA * l
            return m, np.array([0.5 * l, 0.0, 0.0]), np.diag([
                b.rhoI_p * l, b.rhoI_y * l + m * l * l / 12.0, b.rhoI_z * l + m * l * l / 12.0])

        places: list[tuple[int, np.ndarray, np.ndarray]] = []
        if kind == "fixed":
            places.append((body, Rj @ Rb, pj))
            chain.lump(body, *rfe_inertial(lengths[0]), Rj @ Rb, pj)
            frames[name] = Frame(name, body, Rj, pj, parent_frame, joint.name, True)
        else:
            k = chain.add(joint.name, body, Rj @ Rb, pj, Rb.T @ axis, kind == "prismatic", name,
                          lengths[0])
            chain.q_names.append(joint.name)
            chain.lump(k, *rfe_inertial(lengths[0]), eye, np.zeros(3))
            places.append((k, eye, np.zeros(3)))
            frames[name] = Frame(name, k, Rb.T, np.zeros(3), parent_frame, joint.name, False)
        if n > 0:
            dl = L / n
            missing_gj = "phi1" in settings.coordinates and not np.isfinite(b.GJ)
            if missing_gj:
                raise ConfigError(f"{where}.stiffness.GJ: missing, needed for the torsion "
                                  "coordinate phi1 (or leave phi1 out of coordinates)")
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
                    frames[child_name] = Frame(child_name, k, eye, np.zeros(3), prev_frame, coord)
                    prev_frame = child_name
                places.append((k, eye, np.zeros(3)))
                chain.lump(k, *rfe_inertial(lengths[i]), eye, np.zeros(3))
                names_i = [f"{name}_sde{i}_{c}" for c in FLEX_COORDINATES if c in settings.coordinates]
                chain.q_names.extend(names_i)
                for nm in names_i:
                    stiff_of[nm] = stiff[nm.rsplit("_", 1)[1]]
                    damp_of[nm] = settings.damping * stiff_of[nm]
        flex_q[name] = tuple(c for c in chain.q_names if c.startswith(f"{name}_sde"))
        segments[name] = (starts, places, Rb)
        tip_body, tR, tp = places[-1]
        flex_models.append(FlexibleLinkModel(
            name=name, n=n, length=L, lengths=lengths, coordinates=flex_q[name], beam_rotation=Rb,
            frame=name, tip_body=tip_body, tip_offset=tp + tR @ np.array([lengths[-1], 0.0, 0.0]),
            section=beam.section, end_joint=end,
            rfe_inertials=tuple(rfe_inertial(float(l)) for l in lengths)))

    stiff_of: dict[str, float] = {}
    damp_of: dict[str, float] = {}
    visit(root)
    if cfg.payload is not None:
        pl = cfg.payload
        if pl.frame not in frames:
            raise ConfigError(f"payload.frame: {pl.frame!r} is not a frame of the model; one of "
                              f"{sorted(frames)}")
        com = np.array(pl.com, float)
        if pl.frame in segments:  # on a flexible link: carried by the rfe that holds its centre
            body, Rp, pp, _ = placement_of_child(pl.frame, _Origin(com))
            chain.lump(body, pl.mass, np.zeros(3), np.array(pl.inertia, float), Rp, pp)
        else:
            f = frames[pl.frame]
            chain.lump(f.body, pl.mass, com, np.array(pl.inertia, float), f.rotation, f.offset)
    if not movable:
        raise ConfigError(f"{cfg.urdf_source}: the URDF has no revolute, continuous or prismatic "
                          "joint to drive")
    drive_names = tuple(cfg.drives) or tuple(movable)
    if sorted(drive_names) != sorted(movable):
        raise ConfigError(f"drives: {list(drive_names)} must list each movable URDF joint once: "
                          f"{movable}")
    ep = cfg.end_point
    p_frame = ep.frame if ep is not None else _deepest_frame(frames)
    if p_frame not in frames:
        raise ConfigError(f"end_point.frame: {p_frame!r} is not a frame of the model; one of "
                          f"{sorted(frames)}")
    offset = np.array(ep.offset if ep is not None else (0.0, 0.0, 0.0), float)
    if p_frame in segments:  # a point on a flexible link moves with the rfe that holds it
        p_body, Rp, pp, _ = placement_of_child(p_frame, _Origin(offset))
        p_offset = pp
    else:
        pf = frames[p_frame]
        p_body, p_offset = pf.body, pf.offset + pf.rotation @ offset
    if p_body < 0:
        raise ConfigError(f"end_point.frame: {p_frame!r} is fixed to the base; choose a moving frame")

    q_names = tuple(chain.q_names)
    pos = {name: k for k, name in enumerate(q_names)}
    js = chain.joints
    nj = len(js)
    flex_names = [c for c in q_names if c in stiff_of]
    drive_index = np.array([pos[d] for d in drive_names], dtype=np.int64)
    flex_index = np.array([pos[c] for c in flex_names], dtype=np.int64)
    c_f = np.array([stiff_of[c] for c in flex_names], float)
    d_f = np.array([damp_of[c] for c in flex_names], float)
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
        drive_index=drive_index, flex_index=flex_index, stiffness=c_f, damping=d_f, kernel=kernel,
        coordinates=Coordinates(drive_index, flex_index, c_f, d_f),
        gravity=np.array(cfg.gravity, dtype=float), frames=frames,
        flexible_links=tuple(flex_models), root=root, p_frame=p_frame, p_body=p_body,
        p_offset=p_offset)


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


def describe(model: RfeModel) -> dict[str, Any]:
    """The discretised model as plain data (for ``flexarm model --json`` and other engines).

    Bodies in chain order with their parent body, the joints (coordinate, type, axis, origin and
    rotation in the parent frame, in order) that lead from the parent to them, mass, centre of
    mass and inertia; a massless kernel frame with a single child is folded into that child's
    joint list. Every flexible coordinate with its stiffness c and damping d.
    """
    K = model.kernel
    nj = len(model.joints)
    children = [[k for k in range(nj) if K.parent[k] == j] for j in range(nj)]
    names = [j.body.name if j.body is not None else f"{j.coordinate}_frame" for j in model.joints]
    bodies = []
    pending: dict[int, list[dict[str, Any]]] = {}
    owner: dict[int, str] = {-1: model.root}
    for j, joint in enumerate(model.joints):
        entry = {"coordinate": joint.coordinate, "type": "prismatic" if joint.prismatic else "revolute",
                 "axis": joint.axis.tolist(), "origin_in_parent": joint.offset.tolist(),
                 "rotation_in_parent": (joint.rotation if joint.rotation is not None
                                        else np.eye(3)).tolist()}
        chain = pending.pop(j, []) + [entry]
        parent = owner[int(K.parent[j])]
        if K.mass[j] == 0.0 and len(children[j]) == 1:
            pending[children[j][0]] = chain
            owner[j] = parent
            continue
        owner[j] = names[j]
        bodies.append({"name": names[j], "parent": parent, "mass": float(K.mass[j]),
                       "com": K.com[j].tolist(), "inertia": K.inertia[j].tolist(),
                       "length": joint.body.length if joint.body else 0.0, "joints": chain})
    flex = [{"name": name, "stiffness": float(c), "damping": float(d),
             "unit": "N m/rad, N m s/rad"}
            for name, c, d in zip(model.flex_names, model.stiffness, model.damping)]
    return {
        "units": "SI (m, kg, kg m^2, rad)",
        "frames": "see flexarm_ros/model/rfe.py and docs/model.md",
        "urdf": model.config.urdf_source,
        "n": model.n, "variant": model.config.flexible.variant,
        "gravity": model.gravity.tolist(),
        "coordinates": list(model.q_names),
        "drives": list(model.drive_names),
        "flexible_links": [{"name": f.name, "n": f.n, "length": f.length} for f in model.flexible_links],
        "bodies": bodies,
        "flexible_coordinates": flex,
        "point_P": {"frame": model.p_frame, "body": names[model.p_body],
                    "position": model.p_offset.tolist()},
        "total_mass": model.total_mass,
    }
