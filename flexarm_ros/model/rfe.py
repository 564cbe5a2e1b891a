"""The modified rigid finite element (RFE) model of a manipulator given by a URDF and a
flexible-link spec: the constant description, built once (Pinocchio's ``Model``), by
:func:`flexarm_ros.model.builder.build_model`.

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
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from flexarm_ros.description.limits import DriveLimits
from flexarm_ros.description.spec import ManipulatorConfig, Payload
from flexarm_ros.model.kernels import Coordinates, KernelModel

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
    P is ``p_offset`` in body ``p_body``; ``flexible_links`` describes each beam.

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
    limits: DriveLimits  # the drives' URDF limits, read once (description.limits), drive order
    payload_frame: str | None = None  # the published frame whose body carries the payload
    _variants: dict[Any, RfeModel] = field(default_factory=dict, init=False, repr=False,
                                           compare=False)

    @property
    def rigid(self) -> RfeModel:
        """The same arm with every flexible link rigid (n = 0: one rfe per link, no flexible
        coordinate; payload, drives and P as here): the rigid arm whose path is the desired one
        (eq. 7). Built once per model."""
        from flexarm_ros.model.builder import build_model

        return self._variant("rigid", lambda: build_model(
            replace(self.config.with_flexible(n=0), elastic_joints=())))

    def with_payload(self, payload: Payload | None) -> RfeModel:
        """The same arm carrying ``payload`` instead of its config's payload: this model itself
        for None or the config's own payload, else the model rebuilt with it, built once per
        payload (the last :data:`VARIANTS_KEPT` kept)."""
        if payload is None or payload == self.config.payload:
            return self
        from flexarm_ros.model.builder import build_model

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
