"""Building the :class:`~flexarm_ros.model.rfe.RfeModel` of a robot: the URDF tree walked from
its root, each flexible link discretised into its rfe chain (fig. 2, eqs. 1-3; the conventions
are in :mod:`flexarm_ros.model.rfe`), joint elasticity inserted at its drive, payload and P
placed on the body (the rfe) that holds them, and the chain assembled into the kernels' arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_ros.description.limits import urdf_drive_limits
from flexarm_ros.description.spec import FLEX_COORDINATES, BeamLink, ManipulatorConfig, paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model.kernels import Coordinates, KernelModel, placement_kinds
from flexarm_ros.model.rfe import Body, FlexibleLinkModel, Frame, Joint, RfeModel
from flexarm_ros.model.urdf import joint_origin, parse_urdf

_AXES = {"phi1": np.array([1.0, 0.0, 0.0]), "phi2": np.array([0.0, 1.0, 0.0]),
         "phi3": np.array([0.0, 0.0, 1.0])}
_MOVABLE = ("revolute", "continuous", "prismatic")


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
        self.elastic = {e.joint: e for e in cfg.elastic_joints}
        for name in self.elastic:
            j = self.robot.joint_map.get(name)
            if j is None or j.type not in _MOVABLE:
                raise ConfigError(f"flexible_joints.{name}: not a movable joint of "
                                  f"{cfg.urdf_source}; its drives are joints of type {_MOVABLE}")

    def drive_joint(self, joint: Any, body: int, R: np.ndarray, p: np.ndarray, axis: np.ndarray,
                    child: str, length: float, parent_frame: str,
                    frame_rotation: np.ndarray | None = None) -> tuple[int, str, str]:
        """The drive ``joint`` (its coordinate in q) placed at (R, p) in ``body``, moving a new
        body named ``child``; with joint elasticity (spec ``flexible_joints``) a massless motor
        body on the drive and the spring-damper coordinate ``<joint>_elastic`` (same axis)
        between it and ``child``. Returns the child's kernel body, the frame its URDF joint hangs
        from and that joint's name. ``frame_rotation``: the URDF joint frame in the drive's
        body frame (identity unless the body is an rfe with beam axes)."""
        prismatic = joint.type == "prismatic"
        elastic = self.elastic.get(joint.name)
        if elastic is None:
            k = self.chain.add(joint.name, body, R, p, axis, prismatic, child, length)
            self.chain.q_names.append(joint.name)
            return k, parent_frame, joint.name
        motor = f"{joint.name}_motor"
        k0 = self.chain.add(joint.name, body, R, p, axis, prismatic, motor)
        self.chain.q_names.append(joint.name)
        self.frames[motor] = Frame(motor, k0, np.eye(3) if frame_rotation is None else frame_rotation,
                                   np.zeros(3), parent_frame, joint.name)
        coord = f"{joint.name}_elastic"
        k = self.chain.add(coord, k0, np.eye(3), np.zeros(3), axis, prismatic, child, length)
        self.chain.q_names.append(coord)
        self.stiffness[coord], self.damping[coord] = elastic.stiffness, elastic.damping
        return k, motor, coord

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
                k, hung, urdf_joint = self.drive_joint(joint, body, Rj, pj, axis, child, 0.0,
                                                       parent_frame)
                chain.lump(k, *_inertial(robot.link_map[child]), eye, np.zeros(3))
                self.frames[child] = Frame(child, k, eye, np.zeros(3), hung, urdf_joint, False)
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
            k, hung, urdf_joint = self.drive_joint(joint, body, Rj @ Rb, pj, Rb.T @ axis, name,
                                                   lengths[0], parent_frame, Rb.T)
            chain.lump(k, *_rfe_inertial(b, lengths[0]), eye, np.zeros(3))
            places.append((k, eye, np.zeros(3)))
            self.frames[name] = Frame(name, k, Rb.T, np.zeros(3), hung, urdf_joint, False)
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

    def add_payload(self) -> str | None:
        """Lump the config's payload into the body that carries its frame (on a flexible link:
        the rfe that holds its centre); returns the published frame of that body (the rfe's
        link on a flexible link), None without a payload."""
        pl = self.cfg.payload
        if pl is None:
            return None
        if pl.frame not in self.frames:
            raise ConfigError(f"payload.frame: {pl.frame!r} is not a frame of the model; one of "
                              f"{sorted(self.frames)}")
        com = np.array(pl.com, float)
        if pl.frame in self.segments:
            body, Rp, pp, holder = self.place_child(pl.frame, _Origin(com))
            self.chain.lump(body, pl.mass, np.zeros(3), np.array(pl.inertia, float), Rp, pp)
            return holder
        f = self.frames[pl.frame]
        self.chain.lump(f.body, pl.mass, com, np.array(pl.inertia, float), f.rotation, f.offset)
        return pl.frame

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
        payload_frame = self.add_payload()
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
            inertia=np.array([j["inertia"] for j in js], float).reshape(nj, 3, 3),
            placement=placement_kinds(np.array([j["rotation"] for j in js], float).reshape(nj, 3, 3),
                                      np.array([j["offset"] for j in js], float).reshape(nj, 3)))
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
            p_body=p_body, p_offset=p_offset, payload_frame=payload_frame,
            limits=urdf_drive_limits(self.robot, drive_names))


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
