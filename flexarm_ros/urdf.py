"""URDF of the discretised arm, so RViz or Foxglove can show it bending from ``/joint_states``.

Every generalised coordinate of eq. (4) becomes one revolute joint named exactly as in
``/joint_states`` (the drives ``theta1``..``theta4z`` and the flexible coordinates
``sde<i>_phi<k>``); the three rotations of an sde or of the wrist are chained through massless
frame links (``<joint>_frame``). Masses and inertia tensors are the model's, so they sum to it.
Visuals: the column as a cylinder, every rfe and rigid link as a box of its section.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from flexarm_ros.model.rfe import RfeModel

BASE = "base"
"""Name of the fixed base frame {0} (also the frame_id of the simulator's poses)."""


def _f(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.atleast_1d(values))


def _inertial(link: ET.Element, body) -> None:
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=_f(body.com), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=f"{body.mass:.12g}")
    I = body.inertia
    ET.SubElement(inertial, "inertia", ixx=f"{I[0, 0]:.12g}", ixy=f"{I[0, 1]:.12g}",
                  ixz=f"{I[0, 2]:.12g}", iyy=f"{I[1, 1]:.12g}", iyz=f"{I[1, 2]:.12g}",
                  izz=f"{I[2, 2]:.12g}")


def _visual(link: ET.Element, body, model: RfeModel) -> None:
    cfg = model.config
    visual = ET.SubElement(link, "visual")
    if body.name == "column":
        ET.SubElement(visual, "origin", xyz=_f([0, 0, cfg.column.length / 2]), rpy="0 0 0")
        geom = ET.SubElement(visual, "geometry")
        ET.SubElement(geom, "cylinder", radius=f"{cfg.column.section.outer:.6g}",
                      length=f"{cfg.column.length:.6g}")
        return
    section = {"link2": cfg.link2, "link4": cfg.link4}.get(body.name, cfg.link3).section
    side = section.outer if section.shape == "box" else 2 * section.outer
    ET.SubElement(visual, "origin", xyz=_f([body.length / 2, 0, 0]), rpy="0 0 0")
    geom = ET.SubElement(visual, "geometry")
    ET.SubElement(geom, "box", size=_f([max(body.length, 1e-4), side, side]))
    material = ET.SubElement(visual, "material", name="steel" if body.name[:3] != "rfe" else "rfe")
    ET.SubElement(material, "color", rgba="0.6 0.6 0.65 1" if body.name[:3] != "rfe" else
                  "0.85 0.45 0.1 1")


def build_urdf(model: RfeModel, robot_name: str = "flexarm") -> str:
    """The URDF text of ``model``; joint names equal ``model.q_names``."""
    robot = ET.Element("robot", name=robot_name)
    ET.SubElement(robot, "link", name=BASE)
    parent = BASE
    flex = set(model.flex_names)
    for joint, child in zip(model.joints, link_names(model)):
        link = ET.SubElement(robot, "link", name=child)
        if joint.body is not None:
            _inertial(link, joint.body)
            _visual(link, joint.body, model)
        j = ET.SubElement(robot, "joint", name=joint.coordinate, type="revolute")
        ET.SubElement(j, "parent", link=parent)
        ET.SubElement(j, "child", link=child)
        ET.SubElement(j, "origin", xyz=_f(joint.offset), rpy="0 0 0")
        ET.SubElement(j, "axis", xyz=_f(joint.axis))
        bound = 0.5 if joint.coordinate in flex else np.pi
        ET.SubElement(j, "limit", lower=f"{-bound:.6g}", upper=f"{bound:.6g}", effort="10000",
                      velocity="10")
        parent = child
    ET.SubElement(robot, "link", name="P")
    tool = ET.SubElement(robot, "joint", name="P_fixed", type="fixed")
    ET.SubElement(tool, "parent", link="link4")
    ET.SubElement(tool, "child", link="P")
    ET.SubElement(tool, "origin", xyz=_f(model.p_offset), rpy="0 0 0")
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def link_names(model: RfeModel) -> list[str]:
    """The URDF's links (besides ``base``) in chain order, ``P`` last."""
    return [j.body.name if j.body is not None else f"{j.coordinate}_frame"
            for j in model.joints] + ["P"]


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


def link_poses(model: RfeModel, q: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(link, position, quaternion xyzw) of every URDF link in {0} = ``base`` at coordinates
    ``q`` (eq. 4 order): what TF needs to draw the URDF bending."""
    from flexarm_ros.model.dynamics import _frames

    R, p, _ = _frames(model, q)
    names = link_names(model)
    out = [(names[j], p[j].copy(), quaternion(R[j])) for j in range(len(model.joints))]
    b = model.p_body
    out.append(("P", p[b] + R[b] @ model.p_offset, quaternion(R[b])))
    return out
