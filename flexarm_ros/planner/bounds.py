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
"""

from __future__ import annotations

import numpy as np

from flexarm_ros.execution.validation import LIMIT_TOLERANCE
from flexarm_ros.planner.problem import Problem
from flexarm_ros.trajectory import JointTrajectory, sample, sample_times

SAFETY = 1.0 - 1e-6
"""The factor found is shrunk by this much (rounding must not put a sample back outside)."""


def correction_scale(nominal: np.ndarray, correction: np.ndarray, lower: float,
                     upper: float) -> float:
    """The largest s in [0, 1] with lower <= nominal + s correction <= upper at every sample
    (0 where the nominal itself is outside)."""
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


def within_bounds(problem: Problem, x: np.ndarray, per_segment: int = 16) -> tuple[np.ndarray,
                                                                                    dict]:
    """``x`` with the decisive values of each corrected drive whose published trajectory leaves
    the limits (``problem.limits``) scaled back by :func:`correction_scale` (on the points and
    ``per_segment`` points between them, as the limits check samples), and the factors applied
    by drive name (empty if none was needed)."""
    lim = problem.limits
    cols = problem.columns
    nominal, corrected = (_drives(problem.trajectory(v), cols) for v in (np.zeros_like(x), x))
    s = np.arange(per_segment) / per_segment
    tt = nominal.t
    t = np.r_[(tt[:-1, None] + s[None, :] * np.diff(tt)[:, None]).ravel(), tt[-1]]
    base, moved = sample(nominal, t)[:3], sample(corrected, t)[:3]
    slack = 0.5 * LIMIT_TOLERANCE  # what the check forgives: a drive on its bound may stay
    bounds = ((lim.lower - slack, lim.upper + slack), (-lim.velocity - slack, lim.velocity + slack),
              (-lim.acceleration - slack, lim.acceleration + slack))
    values, scales = problem.values(x).copy(), {}
    for i, col in enumerate(cols):
        f = min(correction_scale(b[:, i], m[:, i] - b[:, i], lo[col], hi[col])
                for b, m, (lo, hi) in zip(base, moved, bounds))
        if f < 1.0:
            values[i] *= f * SAFETY
            scales[problem.drive_names[col]] = f * SAFETY
    return values.reshape(-1), scales
