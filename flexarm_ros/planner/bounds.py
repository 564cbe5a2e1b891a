"""Keep a plan's corrections within the drive limits.

The drives' positions, rates and accelerations are linear in the decisive values (eq. 9), so
the limits are linear constraints G x <= g on them (:func:`limit_constraints`), which the
least-squares search keeps exactly (:mod:`flexarm_ros.planner.constrained_lsq`) at the published
samples. Nelder-Mead penalises every excursion instead (:meth:`Problem.limit_penalty`), and a
penalty is soft: the optimum may still pass a bound by a little (e.g. the lift of
``two_flexible_links`` starts at its lower bound 0 m, and a correction that lowers it helps P).
Between the samples a controller interpolates quintics, which may overshoot a bound by a hair.
What is published must not leave the limits: :func:`within_bounds` scales the correction of each drive that
leaves its position, velocity or acceleration limits back by the largest factor s in [0, 1]
that keeps it inside. The published positions, rates and accelerations of a drive are
alpha^(i,0) + s Delta alpha^(i) (eq. 9: linear in the decisive values, and so is the quintic a
controller interpolates between the samples), so every sample bounds s by one division and
the nominal (s = 0) is inside whenever the nominal motion is.

A correction the search left on a bound at the samples (the constraints hold there exactly)
may pass it between them by a few nm (the quintic between two samples on the bound); where the
nominal itself runs close to that bound, the factor that removes those nm is small (0.09 in one
plan of ``two_flexible_links``, whose lift starts on its lower bound): the whole correction
would be lost for nothing physical. An excursion of at most :data:`ROUNDING_REACH` is therefore
removed by the least change of the drive's decisive values instead (the projection onto the
limits at the checked points, :func:`nudged`), and only a larger one by the factor.
"""

from __future__ import annotations

import numpy as np

from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.validation import LIMIT_TOLERANCE
from flexarm_ros.planner.constrained_lsq import lsi
from flexarm_ros.planner.problem import Problem
from flexarm_ros.trajectory import JointTrajectory, checked_times, sample, sample_times

SAFETY = 1.0 - 1e-6
"""The factor found is shrunk by this much (rounding must not put a sample back outside)."""

ROUNDING_REACH = 1e-6
"""rad, m, rad/s, m/s, rad/s^2, m/s^2: an excursion beyond a limit up to this far is removed by
:func:`nudged` (a change of the decisive values of that order, far below anything a drive
resolves), a larger one by scaling the correction back."""


def correction_scale(nominal: np.ndarray | float, correction: np.ndarray,
                     lower: np.ndarray | float, upper: np.ndarray | float) -> float:
    """The largest s in [0, 1] with lower <= nominal + s correction <= upper at every sample
    (0 where the nominal itself is outside); the bounds may be arrays of the samples' shape."""
    s = 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(correction > 0, (upper - nominal) / correction, np.inf)
        down = np.where(correction < 0, (lower - nominal) / correction, np.inf)
    s = min(s, float(np.min(up, initial=np.inf)), float(np.min(down, initial=np.inf)))
    return max(0.0, s)


def limit_constraints(problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """The limits (``problem.limits``: positions, rates, accelerations) of the corrected drives
    at the published sample times as G x <= g on the decision vector x: alpha^(i,0)(t) + B(t)
    x_i within [lower, upper] for each derivative (eq. 9, the spline basis B of the search).
    Where the nominal motion itself is beyond a limit, the row only forbids going further
    (g = max(g, 0): no correction, x = 0, is always feasible). Rows that no x can change (a
    pinned start) and rows of unlimited drives are left out."""
    lim = problem.limits
    t = sample_times(problem.t_end, problem.settings.sample_rate)
    B = problem.basis_at(t)  # (3, K, n3): value, rate, acceleration
    nominal = problem.nominal(t)
    bounds = ((lim.lower, lim.upper), (-lim.velocity, lim.velocity),
              (-lim.acceleration, lim.acceleration))
    n3, rows, rhs = problem.settings.knots, [], []
    for d, (lo, hi) in enumerate(bounds):
        for i, col in enumerate(problem.columns):
            for sign, bound in ((1.0, hi[col]), (-1.0, lo[col])):
                if not np.isfinite(bound):
                    continue
                G = np.zeros((len(t), problem.size))
                G[:, i * n3:(i + 1) * n3] = sign * B[d]
                g = np.maximum(sign * (bound - nominal[d][:, col]), 0.0)
                keep = np.abs(G).max(axis=1) > 1e-12
                rows.append(G[keep])
                rhs.append(g[keep])
    if not rows:
        return np.zeros((0, problem.size)), np.zeros(0)
    return np.vstack(rows), np.concatenate(rhs)


def _drives(traj: JointTrajectory, cols: list[int]) -> JointTrajectory:
    """The columns ``cols`` of ``traj`` alone (the corrected drives: the others do not move, and
    the interpolation between samples is column by column, so the same numbers in half the
    time for the paper arm's three of six)."""
    return JointTrajectory(traj.t, traj.positions[:, cols], traj.velocities[:, cols],
                           traj.accelerations[:, cols], traj.efforts[:, cols],
                           tuple(traj.joint_names[c] for c in cols))


def _excess(values: tuple[np.ndarray, ...], bounds: tuple, col: int, i: int) -> np.ndarray:
    """How far the checked points of drive ``i`` (column ``col`` of the limits) pass each finite
    bound, one row of points per bound (derivative and side), <= 0 inside."""
    rows = [np.zeros(0)]
    for v, (lo, hi) in zip(values, bounds):
        rows += [v[:, i] - hi[col]] if np.isfinite(hi[col]) else []
        rows += [lo[col] - v[:, i]] if np.isfinite(lo[col]) else []
    return np.concatenate(rows)


def nudged(problem: Problem, x: np.ndarray, i: int, t: np.ndarray, bounds: tuple,
           ) -> np.ndarray | None:
    """The decisive values of corrected drive ``i`` changed as little as possible (least
    Euclidean change, :func:`~flexarm_ros.planner.constrained_lsq.lsi`) so that its published
    positions, rates and accelerations at the checked times ``t`` lie within ``bounds``
    (value = nominal + Q v: linear in the values, eq. 9 and the quintics; Q by the trajectory
    of each unit value), or None where that fails. The bounds passed by more than
    :data:`ROUNDING_REACH` nowhere (the caller's test), this is a change of that order: a
    lift of ``two_flexible_links`` 6.7 nm below its lower bound between two samples (its
    nominal on that bound at the start) is lifted by changes of its values of 5.8 nm, where
    scaling changed them by 310 nm (a factor 0.99997)."""
    n3, col = problem.settings.knots, problem.columns[i]
    values = problem.values(x)

    def checked(v: np.ndarray) -> tuple[np.ndarray, ...]:
        w = values.copy()
        w[i] = v
        return sample(_drives(problem.trajectory(w.reshape(-1)), [col]), t)[:3]

    zero = checked(np.zeros(n3))
    base = _excess(zero, bounds, col, 0)
    now = _excess(checked(values[i]), bounds, col, 0)
    Q = np.stack([_excess(checked(np.eye(n3)[j]), bounds, col, 0) - base for j in range(n3)],
                 axis=-1)  # d excess / d value (affine in the values)
    near = now > -ROUNDING_REACH
    try:  # a tenth of the bounds' forgiveness inside them (rounding of the check's sample)
        dv = lsi(np.eye(n3), np.zeros(n3), Q[near], -now[near] - 0.05 * LIMIT_TOLERANCE)
    except ConfigError:  # no such change: the caller scales instead
        return None
    v = values[i] + dv
    if _excess(checked(v), bounds, col, 0).max() > 0.0:
        return None
    return v


def within_bounds(problem: Problem, x: np.ndarray, per_segment: int = 16) -> tuple[np.ndarray,
                                                                                    dict]:
    """``x`` with the decisive values of each corrected drive whose published trajectory leaves
    the limits (``problem.limits``) by more than rounding scaled back by
    :func:`correction_scale` (on the points and ``per_segment`` points between them, as the
    limits check samples), and the factors applied by drive name (empty if none was needed);
    an excursion within :data:`ROUNDING_REACH` is removed by :func:`nudged` instead (not a
    factor: not reported)."""
    lim = problem.limits
    cols = problem.columns
    corrected = _drives(problem.trajectory(x), cols)
    t = checked_times(corrected.t, per_segment)
    moved = sample(corrected, t)[:3]
    slack = 0.5 * LIMIT_TOLERANCE  # what the check forgives: a drive on its bound may stay
    bounds = ((lim.lower - slack, lim.upper + slack), (-lim.velocity - slack, lim.velocity + slack),
              (-lim.acceleration - slack, lim.acceleration + slack))
    values, scales = problem.values(x).copy(), {}
    if all(_excess(moved, bounds, col, i).max(initial=-np.inf) <= 0.0
           for i, col in enumerate(cols)):
        # every checked point inside: each factor would be 1 exactly (IEEE subtraction is
        # monotonic, so (bound - nominal) / (moved - nominal) >= 1), the nominal not needed
        return values.reshape(-1), scales
    base = sample(_drives(problem.trajectory(np.zeros_like(x)), cols), t)[:3]
    for i, col in enumerate(cols):
        f = min(correction_scale(b[:, i], m[:, i] - b[:, i], lo[col], hi[col])
                for b, m, (lo, hi) in zip(base, moved, bounds))
        if f >= 1.0:
            continue
        if _excess(moved, bounds, col, i).max() <= ROUNDING_REACH:
            v = nudged(problem, x, i, t, bounds)
            if v is not None:
                values[i] = v
                continue
        values[i] *= f * SAFETY
        scales[problem.drive_names[col]] = f * SAFETY
    return values.reshape(-1), scales
