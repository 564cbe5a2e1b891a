"""Beams of the robot description: materials, cross-sections and the beam properties the RFE
discretisation needs (section 2 of the paper), with the section formulas that turn a section and a
material into them.

Used to give every rfe its mass and rotary inertia and every spring-damping element (sde) its
stiffness: bending E I / dl and torsion G J / dl.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

SHAPES: tuple[str, ...] = ("box", "tube", "rectangle", "circle")
"""The cross-sections :class:`Section` knows."""


@dataclass(frozen=True)
class Material:
    """Isotropic linear-elastic material. ``shear_modulus`` defaults to E / (2 (1 + nu))."""

    density: float  # kg/m^3
    youngs_modulus: float  # Pa
    poisson_ratio: float = 0.3
    shear_modulus: float | None = None  # Pa; None -> E / (2 (1 + nu))

    @property
    def G(self) -> float:
        """Shear modulus G in Pa."""
        if self.shear_modulus is not None:
            return self.shear_modulus
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class Section:
    """Constant cross-section of a beam whose axis is x, in its y-z plane.

    ``box``: square hollow section, ``outer``/``inner`` are the side lengths a_e/a_i;
    ``tube``: circular hollow section, ``outer``/``inner`` are the radii r_e/r_i;
    ``rectangle``: solid, ``width`` along y, ``height`` along z; ``circle``: solid, radius ``outer``.
    """

    shape: str
    outer: float = 0.0
    inner: float = 0.0
    width: float = 0.0
    height: float = 0.0


@dataclass(frozen=True)
class BeamProperties:
    """What the RFE discretisation needs of a uniform beam (SI): bending stiffnesses E I_y, E I_z
    (N m^2), torsional stiffness G J (N m^2), mass per length rho A (kg/m) and rotary inertia per
    length about y, z and x (rho I_y, rho I_z, rho I_p; kg m)."""

    EI_y: float
    EI_z: float
    GJ: float
    rhoA: float
    rhoI_y: float = 0.0
    rhoI_z: float = 0.0
    rhoI_p: float = 0.0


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
