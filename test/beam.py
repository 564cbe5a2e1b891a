"""Helpers for the clamped-beam validation: link 3 horizontal and clamped, other links rigid."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from flexarm_ros.config import Link, Section, paper_config
from flexarm_ros.model.rfe import build_model


def clamped_link_model(n: int, *, tip_mass: float = 1e-9, link3_mass: float | None = None,
                       coordinates=("phi1", "phi2", "phi3"), gravity: float = 9.81):
    """The paper's link 3 as a horizontal cantilever: theta2 = theta3 = 0 clamp it at link 2's
    end; link 4 shrunk to a point mass ``tip_mass`` at the tip (1e-9 kg: negligible)."""
    cfg = paper_config()
    tiny = Link(1e-6, Section("box", 1e-3, 0.0), mass=tip_mass)
    cfg = replace(cfg, link4=tiny, link3=replace(cfg.link3, mass=link3_mass),
                  gravity=(0.0, 0.0, -gravity))
    cfg = cfg.with_flexible(n=n, coordinates=tuple(coordinates), damping=0.0)
    return build_model(cfg)


def horizontal_theta() -> np.ndarray:
    """Drive angles: arm horizontal, wrist straight (link 4 continues link 3)."""
    return np.zeros(6)


def beam_constants(model) -> dict[str, float]:
    from flexarm_ros.model.sections import section_properties

    link = model.config.link3
    props = section_properties(link.section)
    mat = link.material
    return {
        "L": link.length, "EI": mat.youngs_modulus * props.I_y, "GJ": mat.G * props.J,
        "rhoA": mat.density * props.A, "rhoIp": mat.density * props.I_p,
        "g": -float(model.gravity[2]), "pi": math.pi,
    }
