"""The model published: the URDF of the discretised robot, so RViz or Foxglove can show it
bending from ``/joint_states``, its TF tree, and the model as plain data.

The published URDF is the user's with every flexible link replaced by its rfe chain: the link
keeps its name and frame (the undeformed link frame; it carries rfe 0), each sde becomes one
revolute joint per flexible coordinate named as in ``/joint_states`` (``<link>_sde<i>_<phi>``)
with massless frame links ``<joint>_frame`` between them, rfe i is the link ``<link>_rfe<i>``, and
the link's children are re-attached to the rfe that holds them. An elastic drive (spec
``flexible_joints``) moves a massless ``<joint>_motor`` link, and ``<joint>_elastic`` (its spring)
carries the drive's link. Masses and inertia tensors are the
model's. Frame links carry tiny inertials (:data:`FRAME_MASS`) so MuJoCo accepts them.
:func:`tf_transforms` gives every frame's transform from its URDF parent (what /tf carries);
:func:`describe` the bodies, joints and sdes (``flexarm model --json``).
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_ros.errors import ConfigError
from flexarm_ros.model.dynamics import frame_poses
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.urdf import matrix_rpy, rpy_matrix

FRAME_MASS, FRAME_INERTIA = 1e-12, 1e-14
"""Inertial of massless frame links in the published URDF (kg, kg m^2): MuJoCo rejects moving
bodies below mjMINVAL = 1e-15; 1e-12 kg changes no figure by more than 1e-12 relative. A link
whose inertia tensor has a zero principal moment (a beam given without rotary inertia) gets
FRAME_INERTIA added on the diagonal for the same reason."""


def _f(values) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.atleast_1d(values))


def _origin(parent: ET.Element, R: np.ndarray, p: np.ndarray) -> None:
    ET.SubElement(parent, "origin", xyz=_f(p), rpy=_f(matrix_rpy(R)))


def _set_inertial(link: ET.Element, mass: float, com: np.ndarray, inertia: np.ndarray,
                  R: np.ndarray | None = None) -> None:
    """Replace the link's inertial by (mass, com, inertia) given in a frame rotated by R."""
    for old in link.findall("inertial"):
        link.remove(old)
    R = np.eye(3) if R is None else R
    if mass <= 0.0:
        mass, inertia, com = FRAME_MASS, FRAME_INERTIA * np.eye(3), np.zeros(3)
        R = np.eye(3)
    inertial = ET.Element("inertial")
    link.insert(0, inertial)
    c, I = R @ com, R @ inertia @ R.T
    if np.linalg.eigvalsh(I).min() < FRAME_INERTIA:  # a beam without rotary inertia: MuJoCo
        I = I + FRAME_INERTIA * np.eye(3)  # needs positive principal moments
    _origin(inertial, np.eye(3), c)
    ET.SubElement(inertial, "mass", value=f"{mass:.17g}")
    ET.SubElement(inertial, "inertia", ixx=f"{I[0, 0]:.17g}", ixy=f"{I[0, 1]:.17g}",
                  ixz=f"{I[0, 2]:.17g}", iyy=f"{I[1, 1]:.17g}", iyz=f"{I[1, 2]:.17g}",
                  izz=f"{I[2, 2]:.17g}")


def _read_inertial(link: ET.Element) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, com, inertia about it in link axes) of a URDF link element."""
    el = link.find("inertial")
    if el is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    o = el.find("origin")
    xyz = np.array([float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()])
    R = rpy_matrix([float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()])
    mass = float(el.find("mass").get("value")) if el.find("mass") is not None else 0.0
    i = el.find("inertia")
    g = (lambda k: float(i.get(k, 0.0))) if i is not None else (lambda k: 0.0)
    I = np.array([[g("ixx"), g("ixy"), g("ixz")], [g("ixy"), g("iyy"), g("iyz")],
                  [g("ixz"), g("iyz"), g("izz")]])
    return mass, xyz, R @ I @ R.T


def _rfe_visual(link: ET.Element, length: float, section: Any, R: np.ndarray) -> None:
    side = 0.04
    if section is not None:
        side = section.outer * (2.0 if section.shape in ("tube", "circle") else 1.0) or \
            max(section.width, section.height)
    visual = ET.SubElement(link, "visual")
    _origin(visual, R, R @ np.array([0.5 * length, 0.0, 0.0]))
    geom = ET.SubElement(visual, "geometry")
    ET.SubElement(geom, "box", size=_f([max(length, 1e-4), side, side]))
    material = ET.SubElement(visual, "material", name="rfe")
    ET.SubElement(material, "color", rgba="0.85 0.45 0.1 1")


def _add_payload(model: RfeModel, root: ET.Element, relative: Callable[[str, str], Any]) -> None:
    """Lump the config's payload into the published link whose body carries it
    (:attr:`RfeModel.payload_frame`: on a flexible link the rfe holding its centre of mass, as
    the model lumps it), its centre and inertia moved from the payload's frame into that
    link's (undeformed, q = 0) frame; the link's own inertial combined by Steiner's rule."""
    pl = model.config.payload
    holder = model.payload_frame or pl.frame
    el = next(e for e in root.findall("link") if e.get("name") == holder)
    R, p = relative(holder, pl.frame)  # the payload's frame in the holder's
    pc = p + R @ np.array(pl.com, float)
    Ip = R @ np.array(pl.inertia, float) @ R.T
    m0, c0, I0 = _read_inertial(el)
    m = m0 + pl.mass
    c = (m0 * c0 + pl.mass * pc) / m if m > 0 else c0
    steiner = lambda d: d @ d * np.eye(3) - np.outer(d, d)
    _set_inertial(el, m, c, I0 + m0 * steiner(c0 - c) + Ip + pl.mass * steiner(pc - c))


def _spring_joint(root: ET.Element, name: str, kind: str, parent: str, child: str,
                  origin: tuple[np.ndarray, np.ndarray], axis: np.ndarray,
                  spring: tuple[float, float]) -> ET.Element:
    """A joint of the discretised robot's elasticity (an sde coordinate, or a drive's
    ``<joint>_elastic``): ``kind`` revolute (or continuous, or prismatic) from ``parent`` to
    ``child`` at ``origin`` (R, p) about (along) ``axis``, its damping d as ``<dynamics
    damping>`` and its stiffness c, about the spring's rest at 0, as SDFormat's extension
    ``<gazebo reference><springStiffness>`` (the URDF has no joint spring; Gazebo reads it, and
    an engine such as MuJoCo takes it from there into its joint stiffness)."""
    el = ET.SubElement(root, "joint", name=name, type=kind)
    ET.SubElement(el, "parent", link=parent)
    ET.SubElement(el, "child", link=child)
    _origin(el, *origin)
    ET.SubElement(el, "axis", xyz=_f(axis))
    if kind != "continuous":
        ET.SubElement(el, "limit", lower="-0.5", upper="0.5", effort="10000", velocity="10")
    c, d = spring
    ET.SubElement(el, "dynamics", damping=f"{d:.17g}", friction="0")
    gz = ET.SubElement(root, "gazebo", reference=name)
    ET.SubElement(gz, "springStiffness").text = f"{c:.17g}"
    ET.SubElement(gz, "springReference").text = "0"
    return el


def _elastic_drives(model: RfeModel, root: ET.Element, joints: dict[str, ET.Element],
                    links: dict[str, ET.Element], springs: dict[str, tuple[float, float]],
                    relative: Callable[[str, str], Any]) -> None:
    """Joint elasticity (spec ``flexible_joints``) as the model has it: the drive's URDF joint
    moves a massless motor link ``<joint>_motor`` (:data:`FRAME_MASS`), and a joint of the
    drive's type about (along) the same axis, ``<joint>_elastic`` (the flexible coordinate of
    ``/joint_states``), carries the drive's child link with the spring-damper c, d
    (:func:`_spring_joint`)."""
    for elastic in model.config.elastic_joints:
        el = joints[elastic.joint]
        child = el.find("child").get("link")
        motor = f"{elastic.joint}_motor"
        links[motor] = new = ET.SubElement(root, "link", name=motor)
        _set_inertial(new, 0.0, np.zeros(3), np.zeros((3, 3)))
        el.find("child").set("link", motor)
        axis = el.find("axis")
        axis = np.array([float(v) for v in axis.get("xyz").split()]) if axis is not None \
            else np.array([1.0, 0.0, 0.0])  # the URDF's default axis
        coord = f"{elastic.joint}_elastic"
        joints[coord] = _spring_joint(root, coord, el.get("type"), motor, child,
                                      relative(motor, child), axis, springs[coord])


MESH_MODES = ("resolve", "path", "keep", "drop")
"""What :func:`build_urdf` does with the user's mesh references: ``resolve`` writes every
``package://PKG/...`` as the ``file://`` URI of the installed file (what a reader without the ROS
package needs: RViz, Foxglove, yourdfpy), ``path`` as its plain absolute path (MuJoCo reads no
URI), ``keep`` leaves them as written,
``drop`` removes every visual and collision that names a mesh (an engine that reads only the
dynamics, or cannot read the mesh format: MuJoCo reads no COLLADA .dae)."""


def package_share(package: str, urdf_source: str) -> Path | None:
    """The directory ``package://PACKAGE/`` stands for: the ament index's share directory of
    PACKAGE (``ament_index_python``, which reads ``AMENT_PREFIX_PATH``), else the nearest
    directory named PACKAGE above the URDF file (an installed share tree such as
    example-robot-data's ``cmeel.prefix/share/example-robot-data``), or a ``share/PACKAGE``
    beside one of those parents; None if neither exists."""
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(package))
    except (ImportError, LookupError, ValueError, OSError):
        pass
    here = Path(urdf_source).resolve() if urdf_source and not urdf_source.startswith("<") else None
    for parent in (here.parents if here is not None else ()):
        if parent.name == package:
            return parent
        if (parent / "share" / package).is_dir():
            return parent / "share" / package
    return None


def _meshes(root: ET.Element, mode: str, urdf_source: str) -> None:
    """Apply :data:`MESH_MODES`' ``mode`` to every mesh of the URDF tree ``root``. Raises
    :class:`ConfigError` naming a package (or file) that is not found when resolving."""
    if mode not in MESH_MODES:
        raise ConfigError(f"meshes: {mode!r} is not one of {list(MESH_MODES)}")
    if mode == "keep":
        return
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                mesh = el.find("geometry/mesh")
                if mesh is None:
                    continue
                if mode == "drop":
                    link.remove(el)
                    continue
                name = mesh.get("filename", "")
                if not name.startswith("package://"):
                    continue
                package, _, rest = name[len("package://"):].partition("/")
                share = package_share(package, urdf_source)
                if share is None or not (share / rest).is_file():
                    raise ConfigError(
                        f"{urdf_source}: link {link.get('name')!r}: mesh {name!r} not found (no "
                        f"package {package!r} in the ament index (AMENT_PREFIX_PATH) nor above "
                        "the URDF file); install it, or drop meshes (flexarm urdf --meshes drop)")
                file = (share / rest).resolve()
                mesh.set("filename", file.as_uri() if mode == "resolve" else str(file))


def build_urdf(model: RfeModel, robot_name: str | None = None, *, meshes: str = "keep") -> str:
    """The URDF text of the discretised ``model``: the user's URDF with the flexible links'
    rfe chains (joint names as in ``/joint_states``) and the elastic drives' motor links and
    spring joints (:func:`_elastic_drives`); loads in MuJoCo, urdf_parser_py, yourdfpy.
    Each sde joint and each elastic drive's ``<joint>_elastic`` carries its damping d
    (``<dynamics damping>``) and its stiffness c as the SDFormat extension
    ``<gazebo reference="JOINT"><springStiffness>`` (the URDF itself has no joint spring;
    Gazebo reads it, other engines from there). The config's payload joins the
    link whose body carries it in the model (:func:`_add_payload`). ``meshes``: one of
    :data:`MESH_MODES` (default ``keep``: what the nodes publish as ``robot_description``)."""
    root = ET.fromstring(model.config.urdf)
    if robot_name:
        root.set("name", robot_name)
    _meshes(root, meshes, model.config.urdf_source)
    links = {el.get("name"): el for el in root.findall("link")}
    joints = {el.get("name"): el for el in root.findall("joint")}
    K = model.kernel
    springs = {name: (float(c), float(d)) for name, c, d in
               zip(model.flex_names, model.stiffness, model.damping)}
    poses0 = frame_poses(model, np.zeros(model.nq))  # at q = 0 a joint's origin is its child's pose

    def relative(parent: str, child: str) -> tuple[np.ndarray, np.ndarray]:
        (Rp, pp), (Rc, pc) = poses0[parent], poses0[child]
        return Rp.T @ Rc, Rp.T @ (pc - pp)

    _elastic_drives(model, root, joints, links, springs, relative)  # before the re-attachment:
    for fl in model.flexible_links:  # a drive on a flexible link hangs its motor from the rfe
        link = links[fl.name]
        Rb = fl.beam_rotation
        for v in link.findall("visual") + link.findall("collision"):
            link.remove(v)
        _set_inertial(link, *fl.rfe_inertials[0], Rb)  # the link carries rfe 0 (beam axes)
        _rfe_visual(link, float(fl.lengths[0]), fl.section, Rb)
        for name, frame in model.frames.items():  # sde joints and rfe links, in chain order
            if frame.joint is None or not frame.joint.startswith(f"{fl.name}_sde"):
                continue
            new = ET.SubElement(root, "link", name=name)
            kj = frame.body
            if name.startswith(f"{fl.name}_rfe"):
                i = int(name.rsplit("rfe", 1)[1])
                _set_inertial(new, *fl.rfe_inertials[i])
                _rfe_visual(new, float(fl.lengths[i]), fl.section, np.eye(3))
            else:
                _set_inertial(new, 0.0, np.zeros(3), np.zeros((3, 3)))
            _spring_joint(root, frame.joint, "revolute", frame.parent, name,
                          relative(frame.parent, name), K.axis[kj], springs[frame.joint])
        for el in joints.values():  # re-attach the link's children to the rfe holding them
            child = el.find("child").get("link")
            f = model.frames.get(child)
            if el.find("parent").get("link") != fl.name or f is None or f.parent == fl.name:
                continue
            el.find("parent").set("link", f.parent)
            for o in el.findall("origin"):
                el.remove(o)
            origin = ET.Element("origin")
            R, p = relative(f.parent, child)
            origin.set("xyz", _f(p))
            origin.set("rpy", _f(matrix_rpy(R)))
            el.insert(0, origin)
    if model.config.payload is not None:
        _add_payload(model, root, relative)
    # frame links without an inertial get the tiny one (MuJoCo: moving bodies need mass)
    for name, el in links.items():
        f = model.frames.get(name)
        if el.find("inertial") is None and f is not None and f.body >= 0 and not f.fixed:
            _set_inertial(el, 0.0, np.zeros(3), np.zeros((3, 3)))
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(copy.deepcopy(root), encoding="unicode") + "\n"


def quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def tf_transforms(model: RfeModel, q: np.ndarray, *, fixed: bool | None = None,
                  ) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(parent, child, translation, quaternion xyzw) of every joint of the published URDF: the
    child frame in its URDF parent's frame, as robot_state_publisher sends on /tf.
    ``fixed``: True only fixed joints (/tf_static), False only moving ones, None all."""
    poses = frame_poses(model, q)
    out = []
    for name, f in model.frames.items():
        if f.parent is None or (fixed is not None and f.fixed != fixed):
            continue
        Rp, pp = poses[f.parent]
        Rc, pc = poses[name]
        out.append((f.parent, name, Rp.T @ (pc - pp), quaternion(Rp.T @ Rc)))
    return out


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
