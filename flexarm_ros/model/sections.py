"""Cross-section properties and rigid-body inertia of prismatic link pieces.

Used to give every rfe and rigid link its mass and inertia tensor (section 2 of the paper) and
every spring-damping element (sde) its stiffness: bending E I / dl and torsion G J / dl.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexarm_ros.config import BeamProperties, Material, Section


@dataclass(frozen=True)
class SectionProperties:
    """Geometric properties of a cross-section in the plane y-z of a link whose axis is x.

    A: area (m^2); I_y, I_z: second moments about y and z (m^4), the bending stiffnesses are E I;
    I_p = I_y + I_z: polar moment (rotary inertia rho I_p per length); J: torsion constant (m^4),
    the torsional stiffness is G J.
    """

    A: float
    I_y: float
    I_z: float
    I_p: float
    J: float


def section_properties(section: Section) -> SectionProperties:
    """Properties of a square hollow ``box`` (sides a_e, a_i), circular ``tube`` (radii r_e, r_i),
    solid ``rectangle`` (width b along y, height h along z) or solid ``circle`` (radius r).

    Box torsion uses Bredt's thin-walled closed-section formula J = 4 A_m^2 t / s with the median
    side b = (a_e + a_i)/2, wall t = (a_e - a_i)/2: J = b^3 t (the polar moment would overestimate
    a thin box's torsional stiffness). A solid box (a_i = 0) uses Saint-Venant's 0.1406 a^4.
    For a tube or circle J = I_p exactly. A rectangle uses Roark's J = a b^3 (1/3 - 0.21 (b/a)
    (1 - b^4 / (12 a^4))) with a >= b its sides (error < 4 %, exact in the thin limit).
    """
    ro, ri = section.outer, section.inner
    if section.shape == "circle":
        section = Section("tube", ro, 0.0)
    if section.shape == "rectangle":
        b, h = section.width, section.height
        A = b * h
        I_y, I_z = b * h**3 / 12.0, h * b**3 / 12.0  # about y (bending in x-z) and about z
        long, short = max(b, h), min(b, h)
        J = long * short**3 * (1.0 / 3.0 - 0.21 * short / long * (1.0 - short**4 / (12.0 * long**4)))
        return SectionProperties(A, I_y, I_z, I_y + I_z, J)
    if section.shape == "box":
        A = ro**2 - ri**2
        second = (ro**4 - ri**4) / 12.0
        if ri == 0.0:
            J = 0.1406 * ro**4
        else:
            b, t = 0.5 * (ro + ri), 0.5 * (ro - ri)
            J = b**3 * t
        return SectionProperties(A, second, second, 2.0 * second, J)
    if section.shape == "tube":
        A = math.pi * (ro**2 - ri**2)
        second = math.pi * (ro**4 - ri**4) / 4.0
        return SectionProperties(A, second, second, 2.0 * second, 2.0 * second)
    raise ValueError(f"section.shape: {section.shape!r} is not one of box, tube, rectangle, circle")


def beam_properties(section: Section, material: Material) -> BeamProperties:
    """E I_y, E I_z, G J, rho A and the rotary inertias per length of a uniform beam."""
    sp = section_properties(section)
    E, rho = material.youngs_modulus, material.density
    return BeamProperties(EI_y=E * sp.I_y, EI_z=E * sp.I_z, GJ=material.G * sp.J, rhoA=rho * sp.A,
                          rhoI_y=rho * sp.I_y, rhoI_z=rho * sp.I_z, rhoI_p=rho * sp.I_p)


def prism_inertia(props: SectionProperties, density: float, length: float,
                  mass: float | None = None) -> tuple[float, np.ndarray]:
    """Mass and inertia tensor (about the centre of mass, axes x along the prism) of a prism.

    I_xx = rho l I_p, I_yy = rho l I_y + m l^2/12, I_zz = rho l I_z + m l^2/12. If ``mass`` is
    given (the paper's column), the tensor is scaled to it, keeping the shape's distribution.
    """
    m = density * props.A * length
    inertia = np.diag([
        density * length * props.I_p,
        density * length * props.I_y + m * length**2 / 12.0,
        density * length * props.I_z + m * length**2 / 12.0,
    ])
    if mass is not None and m > 0:
        inertia *= mass / m
        m = mass
    return m, inertia
