"""What defines a compensation problem and its solver (:class:`PlanSettings`, one rule table), the
named formulations (:data:`PRESETS`) and the one way a preset takes overrides
(:func:`settings_with_overrides`: the ``flexarm`` command, the planner node and the trajectory
library all use it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any

from flexarm_ros.errors import ConfigError
from flexarm_ros.planner.budget import DEFAULT_MEMORY_BUDGET
from flexarm_ros.planner.robust import ROBUST_SET
from flexarm_ros.planner.splines import BOUNDARIES
from flexarm_ros.trajectory import Limits

if TYPE_CHECKING:
    from flexarm_ros.model.rfe import RfeModel

METHODS = ("nelder-mead", "least-squares")
JACOBIANS = ("sensitivities", "finite-differences")
OBJECTIVES = ("radial", "p3d")


@dataclass(frozen=True)
class PlanSettings:
    """Everything that defines a compensation problem and its solver.

    drives: which drives get a correction, by URDF joint name; empty: those the robot's spec
      names for ``formulation`` (``planning.corrected_drives``; the paper arm's ``paper``:
      theta2 only), else the robot's first three drives in chain order
      (:func:`corrected_drives`; the paper arm: theta1, theta2, theta3 -- the arm, not the
      wrist).
    formulation: the name under which the robot's spec lists the drives of an empty
      ``drives`` (a preset's name, or ``task``).
    knots: n3, the number of free decisive values per corrected drive.
    boundary: ``natural`` (paper: Delta alpha(t0) = 0 pinned, knots at j t_k / n3, j = 1..n3, free
      end slopes; published blended to rest, see ``blend_time``) or ``rest`` (quintic spline,
      values at j t_k / (n3 - 1), j = 0..n3-1, all free, zero rate and acceleration at t0 and
      t_k: starts and ends at rest, the start value pre-compensates the sag).
    objective: ``radial`` (eq. 8) or ``p3d`` (mean squared 3D distance of P from the rigid path).
    residual_time: seconds after t_k, with the drives at rest, over which the distance of P from
      its rest position is integrated too (the residual vibration); 0 in the paper.
    residual_weight: weight of that residual window relative to the motion window.
    approach_time: seconds before the motion (``boundary="rest"`` only) in which the corrections
      may already move the arm, from rest at the nominal start pose (Delta alpha = 0 pinned there)
      to a pre-compensated start; the trajectory then begins where the arm rests, and the
      objective judges the approach with the motion (P should stay at the path's start: what
      the arm does in it counts). With 0 and ``rest`` the start value is free instead (the arm
      must already rest at the corrected start).
    approach_from: the drive positions (rad; m for a prismatic drive; one per drive in the
      model's drive order) at which the arm rests before the approach; empty: the motion's
      start pose. Given, the nominal drives move from there to the motion's start during the
      approach (the quintic 10 s^3 - 15 s^4 + 6 s^5, s = t / approach_time, at rest at both
      ends), so the trajectory begins where the arm is (a planner node planning from the
      robot's current state); needs ``approach_time`` > 0.
    limits: drive velocity/acceleration limits, enforced by a penalty and checked at the end.
    jacobian: least squares' Jacobian: ``sensitivities`` (exact, forward sensitivities through
      the integrator, :meth:`Problem.jacobian`: one pass instead of one simulation per value)
      or ``finite-differences`` (one simulation per value, in ``workers`` threads; also used
      for the linear variant, which the sensitivities do not cover).
    step: integrator step during the optimisation (s); None: the manipulator config's.
    robust_power: p of the robust mode's p-norm over the other models' residual vibration
      (:class:`Ensemble`; 1: their mean, larger: nearer the worst case). The mean is the
      default: with n3 = 20 it left every model less vibration than p = 4 (docs/planner.md).
    robust_weight: w, the weight of that p-norm relative to the nominal model's objective,
      F = |r_0|^2 + w M_p(E) (:class:`Ensemble`). 1: the other models together weigh as much
      as the nominal model's own vibration, which the nominal path error (the larger part of
      |r_0|^2, and one no plan can take out of the other models) then outweighs; the
      ``robust`` preset's w = 7 N weighs each of its N models 7x the nominal's vibration.
    tangent_interval: seconds between the steps at which the sensitivities linearise the
      integrator's step (interpolated linearly in between; 0: at every step, the exact
      Jacobian of the discrete map). 40 ms changes the Jacobians by < 1e-4 (relative) at a
      third of the cost.
    blend_time: with ``natural``, the seconds at each end over which the published trajectory
      replaces the spline by the quintic that brings its rate and acceleration to zero.
    memory_budget: bytes one plan may need (:mod:`flexarm_ros.planner.budget`, counted before
      anything is allocated); not part of the formulation (:func:`settings_to_dict` leaves it
      out).
    """

    method: str = "least-squares"
    drives: tuple[str, ...] = ()
    knots: int = 8
    boundary: str = "rest"
    objective: str = "p3d"
    residual_time: float = 2.0
    residual_weight: float = 10.0
    approach_time: float = 0.0
    approach_from: tuple[float, ...] = ()
    max_evaluations: int = 2000
    tolerance: float = 1e-6  # relative change of F that ends the search
    x_tolerance: float = 1e-5  # rad, simplex size (Nelder-Mead) / step (least squares)
    limits: Limits = field(default_factory=Limits)
    jacobian: str = "sensitivities"
    step: float | None = None
    tangent_interval: float = 0.04
    robust_power: float = 1.0
    robust_weight: float = 1.0
    workers: int = 2
    sample_rate: float = 100.0  # Hz, of the published trajectory
    blend_time: float = 0.25  # s, natural spline brought to rest at both ends for publishing
    memory_budget: float = DEFAULT_MEMORY_BUDGET  # bytes one plan may need (planner.budget)
    formulation: str = ""

    def __post_init__(self) -> None:
        checks = [
            (self.method in METHODS, "method", f"one of {list(METHODS)}"),
            (self.jacobian in JACOBIANS, "jacobian", f"one of {list(JACOBIANS)}"),
            (self.objective in OBJECTIVES, "objective", f"one of {list(OBJECTIVES)}"),
            (self.boundary in BOUNDARIES, "boundary", f"one of {list(BOUNDARIES)}"),
            (isinstance(self.drives, tuple) and len(set(self.drives)) == len(self.drives),
             "drives", "distinct URDF joint names (empty: the robot's first three drives)"),
            (isinstance(self.knots, int) and self.knots >= 2, "knots", "an integer n3 >= 2"),
            (self.residual_time >= 0, "residual_time", ">= 0 s"),
            (self.approach_time >= 0 and (self.approach_time == 0 or self.boundary == "rest"),
             "approach_time", ">= 0 s, and 0 unless boundary is 'rest'"),
            (isinstance(self.approach_from, tuple)
             and all(math.isfinite(v) for v in self.approach_from)
             and (not self.approach_from or self.approach_time > 0), "approach_from",
             "finite drive positions, and empty unless approach_time > 0"),
            (self.max_evaluations >= 1, "max_evaluations", ">= 1"),
            (self.step is None or self.step > 0, "step", "> 0 s"),
            (self.tangent_interval >= 0, "tangent_interval", ">= 0 s"),
            (self.robust_power >= 1, "robust_power", ">= 1"),
            (self.robust_weight > 0, "robust_weight", "> 0"),
            (self.sample_rate > 0, "sample_rate", "> 0 Hz"),
            (self.blend_time > 0, "blend_time", "> 0 s"),
            (self.memory_budget > 0, "memory_budget", "> 0 bytes"),
        ]
        for ok, name, need in checks:
            if not ok:
                raise ConfigError(f"plan.{name}: {getattr(self, name)!r} must be {need}")


def settings_to_dict(settings: PlanSettings) -> dict[str, Any]:
    """PlanSettings as plain data (JSON has no infinity: an unlimited drive is null);
    :func:`settings_from_dict` is the inverse."""
    s = asdict(settings)
    del s["memory_budget"]  # a bound of the request, not of the formulation (library hashes)
    if settings.drives:  # resolved: the formulation no longer matters (and hashes stay stable)
        del s["formulation"]
    s["limits"] = {k: [None if math.isinf(x) else float(x) for x in v]
                   for k, v in s["limits"].items()}
    return s


def settings_from_dict(data: Mapping[str, Any]) -> PlanSettings:
    """PlanSettings from :func:`settings_to_dict`'s data (fields this version does not know
    are ignored)."""
    d = dict(data)
    lim = d.pop("limits")
    unlimited = lambda v: tuple(math.inf if x is None else float(x) for x in v)
    known = {f.name for f in fields(PlanSettings)}
    d = {k: v for k, v in d.items() if k in known}
    d["drives"] = tuple(d["drives"])
    d["approach_from"] = tuple(float(v) for v in d.get("approach_from", ()))
    return PlanSettings(**d, limits=Limits(unlimited(lim["velocity"]),
                                           unlimited(lim["acceleration"])))


def corrected_drives(model: RfeModel, settings: PlanSettings) -> tuple[str, ...]:
    """The drives ``settings`` corrects on ``model`` (URDF joint names, as given; empty
    ``settings.drives``: those the robot's spec lists for ``settings.formulation``, else the
    model's first three drives in chain order). Raises :class:`ConfigError` naming the drives
    the robot does not have."""
    names = tuple(model.drive_names)
    drives = (settings.drives or model.config.planning.corrected_drives(settings.formulation)
              or names[:3])
    unknown = [d for d in drives if d not in names]
    if unknown:
        raise ConfigError(f"plan.drives: {unknown} are not drives of this robot; name some of "
                          f"{list(names)} (e.g. --drives {','.join(names[:3])})")
    return tuple(drives)


PAPER = PlanSettings(method="nelder-mead", knots=5, boundary="natural", objective="radial",
                     residual_time=0.0, step=0.02, formulation="paper")
"""The paper's formulation (section 3; the paper arm's spec corrects theta2 only under
``paper``); use ``replace(PAPER, knots=7)`` for the 180-degree case.
The search simulates at h = 20 ms (the objective has no residual window, whose vibration a coarse
step would misjudge): decisive values within 0.002 deg of a search at 5 ms and the published
figures the same to 4 digits (they are scored step-converged from 5 ms, :func:`step_converged`),
in 0.55 of the time (225 evaluations of 251 steps against 197 of 1001; 10 ms: 197 of 501)."""


PRESETS: dict[str, PlanSettings] = {
    "paper": PAPER,
    "full": PlanSettings(knots=12, residual_weight=100.0, approach_time=2.0, tolerance=1e-4,
                         limits=Limits.uniform(velocity=2.0, acceleration=3.0), step=0.01,
                         tangent_interval=0.16, formulation="full"),
}
"""Named formulations: ``paper`` (section 3 as published) and ``full`` (drives 1-3, n3 = 12, 3D
error, 2 s of residual vibration weighted 100, rest-to-rest from the resting pose with a 2 s
approach to the pre-compensated start, least squares stopped at a relative change of F of 1e-4
(1e-6 takes 1.8x the simulations for the same metrics to 3 digits), drive limits 2 rad/s and
3 rad/s^2 — the nominal 180-degree motion peaks at 1.26 rad/s and 0.79 rad/s^2; the search at
h = 10 ms, the published trajectory scored step-converged; the sensitivities linearised every
160 ms: Jacobians within ~1e-3, the same optimum to 4 digits, 20 % less search time), and
``robust``: ``full`` with n3 = 20, for the robust mode (``plan(..., robust=...)``,
``flexarm plan --preset robust``): with 12 knots per drive over 7 s (one per 0.64 s against the
first mode's 1 s period) the corrections cannot shape the motion near the mode frequency finely
enough to leave several models at rest (docs/planner.md; its figures were measured with the
linearisation every 40 ms, kept here), and the other models' vibration weighted
``robust_weight`` = 7 x their number (:data:`~flexarm_ros.planner.robust.ROBUST_SET`'s 12: 84),
each 7x the nominal's: with the mean alone (w = 1) the nominal path error outweighed them and
the plan left 1.7-4.9x its nominal residual at payloads of +-7 to +-20 %; with w = 7 N, at most
1.5x, its nominal residual itself lower, for 2 % more path error (docs/planner.md)."""
PRESETS["robust"] = replace(PRESETS["full"], knots=20, tangent_interval=0.04,
                            robust_weight=7.0 * len(ROBUST_SET), formulation="robust")



DEFAULT_PRESET = "full"
"""The preset of a plan that names none: ``flexarm plan`` and the planner node alike."""

LIMIT_OVERRIDES = ("max_velocity", "max_acceleration")
"""Overrides besides the fields of :class:`PlanSettings`: one drive limit for every drive (rad/s,
rad/s^2; m/s, m/s^2 for a prismatic drive)."""


def settings_with_overrides(preset: str | PlanSettings, overrides: Mapping[str, Any] | None = None,
                            *, preset_field: str = "preset") -> PlanSettings:
    """``preset`` (a name of :data:`PRESETS`, or settings) with the ``overrides`` that are set.

    ``overrides`` maps fields of :class:`PlanSettings` to values; None leaves the preset's value.
    ``drives`` may be a comma-separated string of URDF joint names. ``max_velocity`` and
    ``max_acceleration`` (:data:`LIMIT_OVERRIDES`) set one limit for every drive, replacing the
    preset's. The result passes :class:`PlanSettings`' rule table; every error is one
    :class:`ConfigError` line naming ``plan.field`` (an unknown preset: ``preset_field``), the
    value and the fix."""
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise ConfigError(f"{preset_field}: {preset!r} is not one of {sorted(PRESETS)}")
        preset = PRESETS[preset]
    given = {k: v for k, v in (overrides or {}).items() if v is not None and v != ""}
    known = {f.name for f in fields(PlanSettings)}
    unknown = sorted(set(given) - known - set(LIMIT_OVERRIDES))
    if unknown:
        raise ConfigError(f"plan: unknown setting(s) {unknown}; known are "
                          f"{sorted(known | set(LIMIT_OVERRIDES))}")
    vel, acc = (given.pop(k, None) for k in LIMIT_OVERRIDES)
    if vel is not None or acc is not None:
        lim = given.get("limits", preset.limits)
        given["limits"] = Limits((float(vel),) if vel is not None else lim.velocity,
                                 (float(acc),) if acc is not None else lim.acceleration)
    if isinstance(given.get("drives"), str):
        given["drives"] = tuple(d.strip() for d in given["drives"].split(",") if d.strip())
    return replace(preset, **given)
