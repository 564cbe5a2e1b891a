"""Robust mode: the models of the arm a plan should work on, not only the nominal one.

A plan optimised on one model (n = 5 sdes, the paper's data) cancels the residual vibration of
*that* model; the real arm differs (a payload at P, the stiffness EI of link 3, its damping, and
the discretisation itself: n = 20 is closer to the continuous beam). :func:`vary` builds such a
model from the nominal one; :data:`ROBUST_SET` is the default set the robust mode of
:func:`flexarm_ros.planner.search.plan` averages its objective over (``robust=``).

The payload is a point mass at P, a fraction of the mass of the body carrying P (link 4 on the
paper's arm; negative: lighter, which a :class:`~flexarm_ros.description.spec.Payload` cannot express),
merged into that body: its mass, centre of mass and inertia about the new centre (parallel
axes).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from flexarm_ros.model.builder import build_model
from flexarm_ros.model.rfe import RfeModel


@dataclass(frozen=True)
class Variation:
    """One model of the arm relative to the nominal configuration.

    n: sdes per flexible link (None: the nominal's); payload: point mass at P as a fraction of
    the mass of P's body (link 4); stiffness: factor on the bending stiffness EI of the flexible
    links; damping: factor on their sdes' damping coefficient (the spec's default).
    """

    name: str
    n: int | None = None
    payload: float = 0.0
    stiffness: float = 1.0
    damping: float = 1.0


ROBUST_SET: tuple[Variation, ...] = (
    Variation("payload +20 %", payload=0.2),
    Variation("payload +13 %", payload=0.4 / 3),
    Variation("payload +7 %", payload=0.2 / 3),
    Variation("payload -7 %", payload=-0.2 / 3),
    Variation("payload -13 %", payload=-0.4 / 3),
    Variation("payload -20 %", payload=-0.2),
    Variation("EI +10 %", stiffness=1.1),
    Variation("EI +5 %", stiffness=1.05),
    Variation("EI -5 %", stiffness=0.95),
    Variation("EI -10 %", stiffness=0.9),
    Variation("damping x2", damping=2.0),
    Variation("damping x0.5", damping=0.5),
)
"""The models the robust mode adds to the nominal one: all n = 5 (a model at n = 20 costs 6x per
simulation and more per Jacobian; its first mode is 0.8 % below n = 5's, inside the +-5 % that
EI +-10 % spans), payload +-1/15, +-2/15 and +-3/15 of link 4's mass (+-7, 13, 20 %: evenly
over the issue's +-20 %), EI +-5 and +-10 %, and the sdes' damping x0.5 and x2 (the issue's
range). The inner members matter: with the extremes alone, a 20-knot plan cancelled the
vibration at the sampled models and left 3-10x more between them; with payload +-10 and +-20 %
only, it left its peak at +-13 % (0.13-0.27 mm, at every weight tried); the damping members
about halve the nominal and n = 20 residual (docs/planner.md). The weight that makes the set
count is the ``robust`` preset's ``robust_weight``."""


def vary(model: RfeModel, variation: Variation) -> RfeModel:
    """``model`` changed by ``variation``: rebuilt from its config where the variation changes
    the discretisation, the damping or the stiffness, then with the payload at P."""
    cfg = model.config
    if variation.n is not None:
        cfg = cfg.with_flexible(n=variation.n)
    if variation.damping != 1.0:  # every flexible link's own or default coefficient
        cfg = replace(cfg, links=tuple(replace(b, damping=cfg.link_settings(b).damping
                                               * variation.damping) for b in cfg.links))
    if variation.stiffness != 1.0:  # EI of every flexible link (GJ unchanged)
        k = variation.stiffness
        cfg = replace(cfg, links=tuple(replace(b, beam=replace(
            b.beam, EI_y=b.beam.EI_y * k, EI_z=b.beam.EI_z * k)) for b in cfg.links))
    varied = model if cfg is model.config else build_model(cfg)
    return with_payload(varied, variation.payload) if variation.payload else varied


def with_payload(model: RfeModel, fraction: float) -> RfeModel:
    """``model`` with a point mass ``fraction`` x (the mass of P's body) at P, merged into it."""
    K = model.kernel
    b = model.p_body
    m, c, inertia = float(K.mass[b]), K.com[b], K.inertia[b]
    dm = fraction * m
    m_new = m + dm
    if not m_new > 0:
        raise ValueError(f"payload: {fraction!r} would leave link 4 without mass")
    c_new = (m * c + dm * model.p_offset) / m_new

    def shift(mass: float, r: np.ndarray) -> np.ndarray:  # parallel axes
        return mass * (float(r @ r) * np.eye(3) - np.outer(r, r))

    I_new = inertia + shift(m, c - c_new) + shift(dm, model.p_offset - c_new)
    if np.linalg.eigvalsh(I_new).min() <= 0:
        raise ValueError(f"payload: {fraction!r} makes link 4's inertia indefinite")
    mass, com, inert = K.mass.copy(), K.com.copy(), K.inertia.copy()
    mass[b], com[b], inert[b] = m_new, c_new, I_new
    return replace(model, kernel=K._replace(mass=mass, com=com, inertia=inert))
