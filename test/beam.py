"""Helpers for the clamped-beam validation: the paper's link 3 as a horizontal cantilever.

The robot is built the way a user builds one: a URDF (a base, one revolute joint ``clamp`` held
at 0, the beam link, a fixed ``tip`` frame at its end carrying a point mass) and a flexible-link
spec naming the beam, with the paper's section and steel.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from flexarm_ros.description.sections import Material, Section, beam_properties
from flexarm_ros.description.spec import BeamLink, FlexibleLink, ManipulatorConfig, paper_config
from flexarm_ros.model.builder import build_model


def cantilever_urdf(L: float, tip_mass: float) -> str:
    """A clamped beam of length L along x with a point mass at its end (URDF text)."""
    return f"""<?xml version="1.0"?>
<robot name="cantilever">
  <link name="base"/>
  <joint name="clamp" type="revolute">
    <parent link="base"/><child link="beam"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <link name="beam"/>
  <joint name="tip_joint" type="fixed">
    <parent link="beam"/><child link="tip"/><origin xyz="{L!r} 0 0"/>
  </joint>
  <link name="tip">
    <inertial>
      <mass value="{tip_mass!r}"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
</robot>
"""


def clamped_link_model(n: int, *, tip_mass: float = 1e-9, link3_mass: float | None = None,
                       coordinates=("phi1", "phi2", "phi3"), gravity: float = 9.81):
    """The paper's link 3 (2.5 m, box 0.06/0.0598 m, steel) as a horizontal cantilever with a
    point mass ``tip_mass`` at the tip; ``link3_mass`` scales the beam's mass (and rotary
    inertia) to that total."""
    paper = paper_config().links[0]
    L = 2.5
    beam = beam_properties(Section("box", 0.06, 0.0598), Material(7801.0, 2.1e11, 0.3))
    assert beam == paper.beam  # the same link as the paper arm's
    if link3_mass is not None:
        s = link3_mass / (beam.rhoA * L)
        beam = replace(beam, rhoA=beam.rhoA * s, rhoI_y=beam.rhoI_y * s, rhoI_z=beam.rhoI_z * s,
                       rhoI_p=beam.rhoI_p * s)
    cfg = ManipulatorConfig(
        urdf=cantilever_urdf(L, tip_mass), links=(BeamLink("beam", beam, end="tip_joint"),),
        flexible=FlexibleLink(n=n, coordinates=tuple(coordinates), damping=0.0),
        gravity=(0.0, 0.0, -gravity), urdf_source="cantilever")
    return build_model(cfg)


def horizontal_theta() -> np.ndarray:
    """Drive values: the clamp at 0 (beam along x, horizontal)."""
    return np.zeros(1)


def beam_constants(model) -> dict[str, float]:
    b = model.config.links[0].beam
    return {"L": model.flexible_links[0].length, "EI": b.EI_y, "GJ": b.GJ, "rhoA": b.rhoA,
            "rhoIp": b.rhoI_p, "g": -float(model.gravity[2]), "pi": math.pi}
