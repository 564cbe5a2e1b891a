"""The learned planner's checks of a prediction by simulation (:mod:`flexarm_ros.planner.learned`):
the self-check against no correction on a coarse grid, the search around a prediction that
falls short, and the Levenberg-Marquardt steps ``learned+refine`` takes from it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from flexarm_ros.description.motion import Motion
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.planner.problem import Problem
from flexarm_ros.planner.settings import PlanSettings

__all__ = ["CHECK_STEP_FACTOR", "LINE_SEARCH_ABOVE", "MAX_SCALE", "GAUSS_NEWTON_REACH",
           "GAUSS_NEWTON_STEPS",
           "check_problem", "checked_decision", "gauss_newton", "self_check"]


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
    (the secants), their least |r|^2 (factors within +-:data:`MAX_SCALE`) simulated, and the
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
            tried.append((c, problem.objective(np.column_stack(dirs) @ c)))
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
