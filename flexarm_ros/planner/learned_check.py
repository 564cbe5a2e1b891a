"""The learned planner's checks of a prediction (:mod:`flexarm_ros.planner.learned`): within
the drive limits (linear in it, no simulation), and by simulation: the self-check against no
correction on a coarse grid, the search around a prediction that falls short, and the
Levenberg-Marquardt steps ``learned+refine`` takes from it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from flexarm_ros.description.motion import Motion
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.planner.problem import Problem
from flexarm_ros.planner.settings import PlanSettings

__all__ = ["CHECK_STEP_FACTOR", "GAUSS_NEWTON_REACH", "GAUSS_NEWTON_STEPS", "LIMIT_SCREEN",
           "LINE_SEARCH_ABOVE", "MAX_SCALE", "SCREEN_STEP", "check_problem", "checked_decision",
           "clearly_within_limits", "gauss_newton", "limit_excess", "limit_scale", "onto_limits",
           "self_check"]


CHECK_STEP_FACTOR = 4
"""The self-check simulates on the search's grid coarsened this many times (the full preset's
10 ms -> 40 ms): it only ranks the prediction against no correction, and at 40 ms the shares of
the optimiser's reduction it gives agree with the step-converged re-simulation to ~5 points
(docs/BENCHMARKS.md) at ~5 ms of CPU a simulation instead of ~12."""

LINE_SEARCH_ABOVE = 0.25
"""A prediction that keeps more than this fraction of no correction's objective (on the check's
grid) is searched around (:func:`checked_decision`): the optimiser reduces the full preset's
objective by >= 98 % (the libraries), so such a prediction has lost a quarter of that
reduction or more."""

MAX_SCALE = 1.5
"""Largest factor of a direction in that search."""


LIMIT_SCREEN = 0.02
"""A correction whose drives on the problem's own time grid stay this fraction of every limit
inside it (no G, no basis at the sample times: microseconds) is taken as within the limits at
the published sample times too: between the self-check's 40 ms grid points a drive's
acceleration of the full preset rises by ~|a''| h^2 / 8 ~ 0.03 rad/s^2 (1 % of 3 rad/s^2) at
most; closer to a limit, or on a coarser grid (:data:`SCREEN_STEP`), :func:`limit_excess`
decides."""

SCREEN_STEP = 0.04
"""The coarsest time step (s) of a problem's grid :func:`clearly_within_limits` screens on (the
self-check's for the full preset; an answer without the check samples 10 steps: no screen)."""


def _limit_arrays(problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """The upper and lower limits of the corrected drives' value, rate and acceleration,
    (3, corrected drives) each (inf where a drive has none)."""
    lim, cols = problem.limits, problem.columns
    return (np.array([lim.upper, lim.velocity, lim.acceleration])[:, cols],
            np.array([lim.lower, -lim.velocity, -lim.acceleration])[:, cols])


def clearly_within_limits(problem: Problem, x: np.ndarray) -> bool:
    """Whether ``x`` keeps every limit by :data:`LIMIT_SCREEN` of it (of 1 rad, rad/s, rad/s^2
    at least) on the problem's grid; False on a grid coarser than :data:`SCREEN_STEP`."""
    if len(problem.t) < 2 or problem.t[1] - problem.t[0] > SCREEN_STEP * (1 + 1e-9):
        return False
    cols = problem.columns
    delta = np.einsum("dkn,cn->dkc", problem.basis, problem.values(x))
    drives = np.stack([problem.theta0, problem.theta0_d, problem.theta0_dd])[:, :, cols] + delta
    upper, lower = _limit_arrays(problem)
    with np.errstate(invalid="ignore"):  # an unlimited drive: inf - inf, never closer
        hi = np.where(np.isfinite(upper), upper - LIMIT_SCREEN * np.maximum(abs(upper), 1), upper)
        lo = np.where(np.isfinite(lower), lower + LIMIT_SCREEN * np.maximum(abs(lower), 1), lower)
    return bool(np.all(drives <= hi[:, None, :]) and np.all(drives >= lo[:, None, :]))


def _limit_rows(problem: Problem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The limits at the published sample times as B (3, K, n3), the spline basis of value,
    rate and acceleration, and the room g_up, g_lo (3, K, corrected drives) of the nominal
    drives to each limit: the rows of :func:`~flexarm_ros.planner.bounds.limit_constraints`,
    sign * B x_i <= g, without building G. Beyond a limit already at no correction a row only
    forbids going further (g >= 0); an unlimited drive's g is inf."""
    from flexarm_ros.planner.bounds import sample_times

    t = sample_times(problem.t_end, problem.settings.sample_rate)
    nominal = np.stack(problem.nominal(t))[:, :, problem.columns]  # (3, K, corrected drives)
    upper, lower = _limit_arrays(problem)
    return (problem.basis_at(t), np.maximum(upper[:, None, :] - nominal, 0.0),
            np.maximum(nominal - lower[:, None, :], 0.0))


def limit_excess(problem: Problem, xs: Sequence[np.ndarray]) -> np.ndarray:
    """The largest excess of the drive limits by each correction of ``xs``, in the units of
    each limit (rad, rad/s, rad/s^2; <= 0: within them): max(G x - g) of
    :func:`~flexarm_ros.planner.bounds.limit_constraints`, evaluated from one spline basis at
    the published sample times for all of ``xs`` (:func:`_limit_rows`; ~1.5 ms for the full
    preset, G ~3 ms)."""
    B, g_up, g_lo = _limit_rows(problem)
    return np.array([float(np.max(np.maximum(delta - g_up, -delta - g_lo)))
                     for delta in (np.einsum("dkn,cn->dkc", B, problem.values(x)) for x in xs)])


def limit_scale(problem: Problem, x: np.ndarray) -> float:
    """The largest s in [0, 1] for which s x keeps the drive limits (no correction keeps them,
    and they are linear in x: the least ratio g / (G x) over the rows G x > 0)."""
    from flexarm_ros.planner.bounds import correction_scale

    B, g_up, g_lo = _limit_rows(problem)
    return correction_scale(0.0, np.einsum("dkn,cn->dkc", B, problem.values(x)), -g_lo, g_up)


def onto_limits(problem: Problem, xs: Sequence[np.ndarray], metric: np.ndarray | None = None,
                ) -> list[np.ndarray]:
    """Each correction of ``xs`` brought within the drive limits, the optimiser's constraints
    G x <= g (:func:`~flexarm_ros.planner.bounds.limit_constraints`): ``x`` itself when it
    keeps them (on the problem's grid with a margin, :data:`LIMIT_SCREEN`, or else by
    :func:`limit_excess`; no G built), else argmin (x' - x)^T M (x' - x) subject to
    them, M = ``metric`` (the learned planner's mean Gauss-Newton metric of its training
    motions; None: the identity). Why: the optimiser's x* of a fast or heavy motion lies on an
    acceleration limit, so a regression of x* overshoots it now and then (6 of 18 such
    held-out motions of the 2000-motion library), and the penalty of the excess
    (:meth:`Problem.limit_penalty`) then costs 10-200 times the optimiser's
    reduction (docs/BENCHMARKS.md); in the plain metric the step back loses much of the
    reduction, in the objective's metric it keeps it. No simulation: the limits are linear in
    x (eq. 9). The active set starts from the violated rows and grows by the rows the
    projection violates (one round for every held-out motion measured)."""
    from flexarm_ros.planner.bounds import limit_constraints
    from flexarm_ros.planner.constrained_lsq import lsi

    xs = [np.asarray(x, dtype=float) for x in xs]
    if all(clearly_within_limits(problem, x) for x in xs):
        return xs
    excess = limit_excess(problem, xs)
    if not np.any(excess > 0):
        return xs
    G, g = limit_constraints(problem)
    M = np.eye(problem.size) if metric is None else np.asarray(metric, dtype=float)
    L = np.linalg.cholesky(M).T  # |L (x' - x)|^2 = (x' - x)^T M (x' - x)
    tol = 1e-12 * np.maximum(1.0, np.abs(g))
    out = []
    for x, e in zip(xs, excess):
        if e > 0:
            rows = G @ x - g > tol
            for _ in range(8):
                xp = lsi(L, L @ x, G[rows], g[rows])
                beyond = G @ xp - g > tol
                if not np.any(beyond & ~rows):
                    break
                rows |= beyond
            x = xp
        out.append(x)
    return out


def check_problem(model: RfeModel, motion: Motion, settings: PlanSettings) -> Problem:
    """The compensation problem of ``settings`` on the self-check's grid (the search's step x
    :data:`CHECK_STEP_FACTOR`)."""
    step = settings.step or model.config.integrator.step
    return Problem(model, motion, replace(settings, step=step * CHECK_STEP_FACTOR),
                   rigid=model.rigid)


def self_check(model: RfeModel, motion: Motion, settings: PlanSettings, x: np.ndarray,
               ) -> tuple[float, float]:
    """(F at the decision vector ``x``, F without correction): the objective of ``settings``
    simulated once each on the self-check's grid (:func:`check_problem`)."""
    problem = check_problem(model, motion, settings)
    return problem.objective(x), problem.objective(np.zeros(problem.size))


def checked_decision(problem: Problem, x: np.ndarray, fallback: np.ndarray | None = None,
                     ) -> tuple[np.ndarray, tuple[float, float], float]:
    """What a learned answer publishes of the prediction ``x``: (its factors on the directions
    [x, fallback] (one or two), (F(x), F(0)), F of what is published), every F simulated on the
    self-check's grid (:func:`check_problem`). A prediction that reduces F(0) to less than
    :data:`LINE_SEARCH_ABOVE` of it is kept (factors (1, 0), two simulations). One that does
    not is searched around in the plane of ``x`` and the ``fallback`` prediction (the linear
    fit: it does not overshoot at the edge of the library where a quadratic one does,
    docs/BENCHMARKS.md), or along ``x`` alone, by Gauss-Newton on the residual vectors
    (eqs. 8-9) already simulated: with r(0), r(x) and r(fallback) (one more simulation) the
    residuals in the plane are taken linear, r(c) ~ r(0) + [r(x) - r(0), r(fallback) - r(0)] c
    (the secants), their least |r|^2 (factors within +-:data:`MAX_SCALE`, scaled back into the
    drive limits by :func:`limit_scale`: ``x`` and ``fallback`` keep them) simulated, and the
    least of the simulated points published (4 simulations, 3 along ``x`` alone, where a
    quadratic fit of F needs 6 points in the plane). Factors all 0 (none published) only when
    every point scores worse than none: a learned answer is never worse than no correction on
    that grid. ``problem``: the compensation problem on the self-check's grid
    (:func:`check_problem`)."""
    dirs = [x] if fallback is None else [x, fallback]
    k = len(dirs)
    r0, r1 = problem.residuals(np.zeros(problem.size)), problem.residuals(x)
    f0, f1 = float(r0 @ r0), float(r1 @ r1)
    tried = [(np.zeros(k), f0), (np.eye(k)[0], f1)]
    if f1 > LINE_SEARCH_ABOVE * f0:
        secants = [r1 - r0]
        for i in range(1, k):
            r = problem.residuals(dirs[i])
            tried.append((np.eye(k)[i], float(r @ r)))
            secants.append(r - r0)
        A = np.column_stack(secants)
        c = np.clip(np.linalg.lstsq(A, -r0, rcond=None)[0], -MAX_SCALE, MAX_SCALE)
        if np.all(np.isfinite(c)):
            y = np.column_stack(dirs) @ c
            if not clearly_within_limits(problem, y):  # a step out of the limits: cut back
                c = c * limit_scale(problem, y)
                y = np.column_stack(dirs) @ c
            tried.append((c, problem.objective(y)))
    c, f = min(tried, key=lambda t: t[1])
    return np.r_[c, np.zeros(2 - k)], (f1, f0), f


GAUSS_NEWTON_STEPS = 6
"""Trial simulations ``learned+refine`` spends at most in Levenberg-Marquardt steps from the
prediction (:func:`gauss_newton`)."""

GAUSS_NEWTON_FTOL = 1e-3
""":func:`gauss_newton` stops, without simulating the step, when the linearised residuals
promise less than this fraction of F: the benchmark's "reached the optimiser's objective"
(docs/BENCHMARKS.md) is within 0.1 %."""


GAUSS_NEWTON_MU = 1e-5
"""The first damping of :func:`gauss_newton`, relative to the unit norms of J's scaled columns.
The cold search starts at 1e-4 (:data:`~flexarm_ros.planner.search.LM_DAMPING`) from its
static pre-compensation; a prediction is nearer the optimum, and there the step the objective
asks for runs along directions it hardly sees (the full preset's scaled J: condition ~1e4 on
the paper arm), which 1e-3 (before) damped away: its steps stopped ~0.3 % above the cold
start's objective, and 1e-4 reached within 0.1 % of it on 7 of 12 paper-arm motions; 1e-5 on
22 of 24 (docs/BENCHMARKS.md, "learned+refine damped for a prediction"; on the UR5 one motion is
lost to a rejected first step, another gained); 1e-6 and 1e-7 take steps the residuals are
not linear over."""

GAUSS_NEWTON_REACH = 3.0
"""A step of :func:`gauss_newton` is at most this many times the learned model's held-out RMS
error of the decisive values long (|dx| <= reach rms sqrt(size), the damping raised until it
is): the optimum is believed within that error of the prediction, and a longer step (the
paper arm: 16-30 deg from a prediction ~1 deg off) leaves the region where the residuals are
linear and is rejected, a simulation lost."""


def gauss_newton(problem: Problem, x: np.ndarray, steps: int = GAUSS_NEWTON_STEPS,
                 error: float = math.inf) -> tuple[np.ndarray, bool, int]:
    """Levenberg-Marquardt on F = |r|^2 (eqs. 8-9) from ``x``, ``steps`` trial simulations at
    most, with the drive limits kept as the search keeps them (linear constraints G x <= g,
    :func:`~flexarm_ros.planner.bounds.limit_constraints`; a prediction outside them is
    projected onto them first; no penalty in r): the step min |J dx + r|^2 + mu |D dx|^2
    within the limits (:func:`~flexarm_ros.planner.constrained_lsq.lsi`, D the column norms of
    J by the forward sensitivities, :meth:`Problem.jacobian`), mu from
    :data:`GAUSS_NEWTON_MU` and raised by quarter decades until |dx| <= reach ``error``
    sqrt(size) (``error``: the prediction's held-out RMS error of the decisive values, rad;
    reach :data:`GAUSS_NEWTON_REACH`), a step kept when it lowers F (then a new J and mu by
    Nielsen's rule) and mu x 10 when not. Every simulation is recorded as an evaluation of
    ``problem`` like the optimiser's. A prediction at ~95 % of the optimiser's reduction lies
    where F is nearly quadratic: one or two steps reach within ~0.1 % of the optimum's
    objective (docs/BENCHMARKS.md). Returns the last point kept, whether it converged (the
    next step promised less than :data:`GAUSS_NEWTON_FTOL` of F; not simulated) and the
    sensitivity passes taken (one at the start and one after every step kept; like the
    search's own, ``PlanResult.jacobians``, not counted as evaluations)."""
    from flexarm_ros.model.simulate import SimulationError
    from flexarm_ros.planner.bounds import limit_constraints
    from flexarm_ros.planner.constrained_lsq import lsi, project

    problem.penalised = False  # the limits are constraints here, as in the search
    G, g = limit_constraints(problem)
    x = project(np.asarray(x, dtype=float), G, g, np.ones(problem.size))
    try:
        sim = problem.simulate(x)
    except SimulationError:
        return x, False, 0
    r = problem.residual_vector(sim)
    problem.record(float(r @ r), x)
    mu, J, n, passes = GAUSS_NEWTON_MU, None, problem.size, 0
    radius = GAUSS_NEWTON_REACH * error * math.sqrt(n)

    def step(mu: float) -> np.ndarray:
        dz = lsi(np.vstack([R[:n, :n], np.sqrt(mu) * np.eye(n)]), np.r_[-R[:n, n], np.zeros(n)],
                 G / scale, slack, feasible=np.zeros(n))
        return dz / scale

    for _ in range(steps + 1):
        if J is None:
            J = problem.jacobian(x, sim)
            passes += 1
            scale = np.linalg.norm(J, axis=0)
            scale[scale == 0] = 1.0
            R = np.linalg.qr(np.column_stack([J / scale, r]), mode="r")  # |Js dz + r| reduced
            slack = np.maximum(g - G @ x, 0.0)
        dx = step(mu)
        while np.linalg.norm(dx) > radius and mu < 1.0:
            mu *= 10.0 ** 0.25
            dx = step(mu)
        lin = r + J @ dx
        if r @ r - lin @ lin < GAUSS_NEWTON_FTOL * (r @ r):
            return x, True, passes
        if problem.evaluations >= steps + 1:
            break
        try:
            sim_t = problem.simulate(x + dx)
            r_t = problem.residual_vector(sim_t)
        except SimulationError:
            mu *= 10.0
            continue
        problem.record(float(r_t @ r_t), x + dx)
        if r_t @ r_t < r @ r:  # Nielsen's update of the damping (constrained_lsq's)
            rho = (r @ r - r_t @ r_t) / (r @ r - lin @ lin)
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            x, sim, r, J = x + dx, sim_t, r_t, None
        else:
            mu *= 10.0
    return x, False, passes
