"""The modified rigid finite element (RFE) model of the manipulator of fig. 1.

Frames and signs (all frames right-handed, SI units, angles in radians)::

            Z0 (up)                               link 4 hangs down when theta4y = 135 deg
            |      theta2 raises link 2 (rotation about -Y, so + is up)
            |     /  link 2 (l2)  theta3   link 3 = rfe_0 .. rfe_n (flexible, l3)
            |    o-------------------o~~~~~~~~~~~~~~~~~~~~~~~~~o wrist (theta4z, theta4y, theta4x)
         column |  (0.58 m)                                    |
     theta1 about Z0                                          | link 4 (l4)
            |                                                  P
     ------ {0} ----- X0

* {0}: base, Z0 vertical up (gravity along -Z0); theta1 rotates the column about Z0.
* Every link frame has x along the link. At theta1 = 0 the arm lies in the X0-Z0 plane and the
  link frames' y axis is +Y0 (horizontal, normal to the arm's plane); z = x cross y.
* theta2 (top of the column) and theta3 (end of link 2) rotate about **-y**, so positive angles
  raise the arm: theta2 = 45 deg points links 2-3 45 deg above the horizontal.
* The wrist at the end of link 3 is a 3-rotation joint of the same form as an sde (eq. 2):
  Rz(theta4z) Ry(theta4y) Rx(theta4x) about the axes of the last rfe. theta4y rotates about +y,
  lowering link 4, so theta4y = 135 deg makes link 4 hang vertically from the 45-deg link 3.
* rfe i+1 is placed relative to rfe i by eq. (2): a translation l^(i) along x, then
  Rz(phi3) Ry(phi2) Rx(phi1): phi1 torsion, phi2 bending about y (positive sags the link
  downward), phi3 bending about z (in-plane lag when the column turns).

Discretisation of link 3 (fig. 2): n sdes at the centres of n equal segments of length
dl = L / n; n + 1 rfes, the end ones of length dl / 2, the inner ones of length dl. Each sde has
the stiffness c = E I / dl in bending and G J / dl in torsion and the damping d = mu_d c.
n = 0 gives the rigid link (one rfe of length L).

The generalised coordinates are ordered as eq. (4)::

    q = [theta1, theta2, theta3, phi_1^(1), phi_2^(1), phi_3^(1), ..., phi_3^(n),
         theta4x, theta4y, theta4z]

(with only the configured subset of phi1..phi3 per sde).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_ros.config import DRIVES, FLEX_COORDINATES, ManipulatorConfig, paper_config
from flexarm_ros.model.kernels import Coordinates, KernelModel
from flexarm_ros.model.sections import prism_inertia, section_properties

_AXES = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]),
         "z": np.array([0.0, 0.0, 1.0])}
_PHI_AXIS = {"phi1": "x", "phi2": "y", "phi3": "z"}


@dataclass(frozen=True)
class Body:
    """A rigid body of the chain: mass, centre of mass and inertia in its own frame."""

    name: str
    mass: float
    com: np.ndarray  # m, in the body frame
    inertia: np.ndarray  # kg m^2, about the centre of mass, body-frame axes
    length: float  # m, extent along the body's x axis (0 for the column, which is along z)


@dataclass(frozen=True)
class Joint:
    """A single-axis revolute joint: placement in the parent body's frame, then rotation."""

    coordinate: str  # name of its generalised coordinate (eq. 4)
    axis: np.ndarray  # unit axis in the joint frame
    offset: np.ndarray  # m, origin in the parent body frame
    body: Body | None  # the body it moves (None: a massless intermediate frame)


@dataclass(frozen=True)
class RfeModel:
    """The constant description of the discretised arm, built once (Pinocchio's ``Model``).

    ``q_names`` lists the coordinates of eq. (4); ``drive_index``/``flex_index`` give the positions
    of the six drives and of the flexible coordinates in q; ``stiffness``/``damping`` are the
    diagonal of C and D restricted to the flexible coordinates (eq. 5). ``kernel`` (the chain) and
    ``coordinates`` (the drive/flexible split with C and D) are the arrays consumed by
    :mod:`flexarm_ros.model.kernels`; ``gravity`` is the vector g in {0}.
    """

    config: ManipulatorConfig
    joints: tuple[Joint, ...]
    q_names: tuple[str, ...]
    drive_index: np.ndarray
    flex_index: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    kernel: KernelModel
    coordinates: Coordinates
    gravity: np.ndarray  # m/s^2, the vector g in {0}
    p_body: int  # chain index of link 4
    p_offset: np.ndarray  # P in the link-4 frame
    tip_body: int  # chain index of the last rfe
    tip_offset: np.ndarray  # end of link 3 in the last rfe's frame
    frame3_body: int  # chain index of rfe_0 (its frame is the undeformed link-3 frame)

    @property
    def n(self) -> int:
        """Number of spring-damping elements of link 3."""
        return self.config.flexible.n

    @property
    def nq(self) -> int:
        return len(self.q_names)

    @property
    def flex_names(self) -> tuple[str, ...]:
        return tuple(self.q_names[i] for i in self.flex_index)

    @property
    def total_mass(self) -> float:
        return float(self.kernel.mass.sum())


def _segment(name: str, link, length: float, mass: float | None = None) -> Body:
    props = section_properties(link.section)
    m, inertia = prism_inertia(props, link.material.density, length, mass)
    return Body(name, m, np.array([0.5 * length, 0.0, 0.0]), inertia, length)


def rfe_lengths(L: float, n: int) -> np.ndarray:
    """Lengths of the n + 1 rfes of the two-stage discretisation (fig. 2)."""
    if n == 0:
        return np.array([L])
    dl = L / n
    return np.array([0.5 * dl] + [dl] * (n - 1) + [0.5 * dl])


def build_model(cfg: ManipulatorConfig | None = None) -> RfeModel:
    """Discretise the arm of ``cfg`` (default: the paper's) into the chain described above."""
    cfg = cfg or paper_config()
    ex = np.array([1.0, 0.0, 0.0])
    zero = np.zeros(3)
    # column: a tube along z, centre of mass at mid-height
    col_props = section_properties(cfg.column.section)
    m_col, I_col_x = prism_inertia(col_props, cfg.column.material.density, cfg.column.length,
                                   cfg.column.mass)
    I_col = np.diag([I_col_x[1, 1], I_col_x[2, 2], I_col_x[0, 0]])  # axis of the tube along z
    column = Body("column", m_col, np.array([0.0, 0.0, 0.5 * cfg.column.length]), I_col, 0.0)
    joints: list[Joint] = [
        Joint("theta1", _AXES["z"], zero, column),
        Joint("theta2", -_AXES["y"], np.array([0.0, 0.0, cfg.column.length]),
              _segment("link2", cfg.link2, cfg.link2.length, cfg.link2.mass)),
    ]
    fl = cfg.flexible
    L = cfg.link3.length
    lengths = rfe_lengths(L, fl.n)
    mass3 = cfg.link3.mass
    scale = (mass3 / (cfg.link3.material.density * section_properties(cfg.link3.section).A * L)
             if mass3 is not None else None)

    def rfe(i: int) -> Body:
        b = _segment(f"rfe{i}", cfg.link3, float(lengths[i]))
        if scale is not None:
            b = Body(b.name, b.mass * scale, b.com, b.inertia * scale, b.length)
        return b

    joints.append(Joint("theta3", -_AXES["y"], cfg.link2.length * ex, rfe(0)))
    props3 = section_properties(cfg.link3.section)
    stiff = {}
    if fl.n > 0:
        dl = L / fl.n
        E, G = cfg.link3.material.youngs_modulus, cfg.link3.material.G
        stiff = {"phi1": G * props3.J / dl, "phi2": E * props3.I_y / dl, "phi3": E * props3.I_z / dl}
    coords = [c for c in reversed(FLEX_COORDINATES) if c in fl.coordinates]  # chain order z, y, x
    for i in range(1, fl.n + 1):
        for k, c in enumerate(coords):
            joints.append(Joint(
                f"sde{i}_{c}", _AXES[_PHI_AXIS[c]],
                float(lengths[i - 1]) * ex if k == 0 else zero,
                rfe(i) if k == len(coords) - 1 else None,
            ))
    link4 = _segment("link4", cfg.link4, cfg.link4.length, cfg.link4.mass)
    joints += [
        Joint("theta4z", _AXES["z"], float(lengths[-1]) * ex, None),
        Joint("theta4y", _AXES["y"], zero, None),
        Joint("theta4x", _AXES["x"], zero, link4),
    ]
    # eq. (4) order of the coordinates
    flex_names = [f"sde{i}_{c}" for i in range(1, fl.n + 1) for c in FLEX_COORDINATES
                  if c in fl.coordinates]
    q_names = ("theta1", "theta2", "theta3", *flex_names, "theta4x", "theta4y", "theta4z")
    pos = {name: k for k, name in enumerate(q_names)}
    nj = len(joints)
    qidx = np.array([pos[j.coordinate] for j in joints], dtype=np.int64)
    axis = np.array([j.axis for j in joints], dtype=float)
    Rfix = np.repeat(np.eye(3)[None], nj, axis=0)
    pfix = np.array([j.offset for j in joints], dtype=float)
    mass = np.array([j.body.mass if j.body else 0.0 for j in joints])
    com = np.array([j.body.com if j.body else zero for j in joints], dtype=float)
    inertia = np.array([j.body.inertia if j.body else np.zeros((3, 3)) for j in joints])
    c_f = np.array([stiff[name.split("_")[1]] for name in flex_names])
    drive_index = np.array([pos[d] for d in DRIVES], dtype=np.int64)
    flex_index = np.array([pos[c] for c in flex_names], dtype=np.int64)
    chain = [j.coordinate for j in joints]
    tip_body = max(k for k, j in enumerate(joints) if j.body is not None and j.body.name.startswith("rfe"))
    return RfeModel(
        config=cfg,
        joints=tuple(joints),
        q_names=q_names,
        drive_index=drive_index,
        flex_index=flex_index,
        stiffness=c_f,
        damping=fl.damping * c_f,
        kernel=KernelModel(parent=np.arange(nj, dtype=np.int64) - 1, qidx=qidx,
                           prismatic=np.zeros(nj, dtype=np.bool_), axis=axis, Rfix=Rfix, pfix=pfix,
                           mass=mass, com=com, inertia=inertia),
        coordinates=Coordinates(drive_index, flex_index, c_f, fl.damping * c_f),
        gravity=np.array(cfg.gravity, dtype=float),
        p_body=chain.index("theta4x"),
        p_offset=np.array([cfg.link4.length, 0.0, 0.0]),
        tip_body=tip_body,
        tip_offset=np.array([float(lengths[-1]), 0.0, 0.0]),
        frame3_body=chain.index("theta3"),
    )


def describe(model: RfeModel) -> dict[str, Any]:
    """The discretised model as plain data (for ``flexarm model --json`` and other engines).

    Bodies in chain order with their parent body, the joints (coordinate, axis, origin in the
    parent frame, in order) that lead from the parent to them, mass, centre of mass and inertia;
    and every flexible coordinate with its stiffness c and damping d.
    """
    bodies = []
    parent = "base"
    pending: list[dict[str, Any]] = []
    for j in model.joints:
        pending.append({"coordinate": j.coordinate, "axis": j.axis.tolist(),
                        "origin_in_parent": j.offset.tolist()})
        if j.body is not None:
            bodies.append({
                "name": j.body.name, "parent": parent, "mass": j.body.mass,
                "com": j.body.com.tolist(), "inertia": j.body.inertia.tolist(),
                "length": j.body.length, "joints": pending,
            })
            parent, pending = j.body.name, []
    flex = [{"name": name, "stiffness": float(c), "damping": float(d),
             "unit": "N m/rad, N m s/rad"}
            for name, c, d in zip(model.flex_names, model.stiffness, model.damping)]
    return {
        "units": "SI (m, kg, kg m^2, rad)",
        "frames": "see flexarm_ros/model/rfe.py and docs/model.md",
        "n": model.n, "variant": model.config.flexible.variant,
        "gravity": model.gravity.tolist(),
        "coordinates": list(model.q_names),
        "drives": list(DRIVES),
        "bodies": bodies,
        "flexible_coordinates": flex,
        "point_P": {"body": "link4", "position": model.p_offset.tolist()},
        "total_mass": model.total_mass,
    }
