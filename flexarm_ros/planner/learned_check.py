"""The learned planner's checks of a prediction by simulation (:mod:`flexarm_ros.planner.learned`):
the self-check against no correction on a coarse grid, the line search along a prediction that
falls short, and the Levenberg-Marquardt steps ``learned+refine`` takes from it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexarm_ros.description.motion import Motion
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.planner.problem import Problem
from flexarm_ros.planner.settings import PlanSettings

__all__ = ["CHECK_STEP_FACTOR", "LINE_SEARCH_ABOVE", "MAX_SCALE", "GAUSS_NEWTON_STEPS",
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
    docs/BENCHMARKS.md), or along ``x`` alone: F is simulated at 0, each direction, its half and
    the midpoint of each pair (6 points in the plane, 3 on a line), the quadratic through them
    minimised (factors within +-:data:`MAX_SCALE`) and simulated, and the least of the
    simulated points published (7 or 4 simulations). Factors all 0 (none published) only when
    every point scores worse than none: a learned answer is never worse than no correction on
    that grid. ``problem``: the compensation problem on the self-check's grid
    (:func:`check_problem`)."""
    dirs = [x] if fallback is None else [x, fallback]
    k = len(dirs)
    zero = np.zeros(k)
    f1, f0 = problem.objective(x), problem.objective(np.zeros(problem.size))
    tried = [(zero, f0), (np.eye(k)[0], f1)]
    if f1 > LINE_SEARCH_ABOVE * f0:
        D = np.column_stack(dirs)
        points = [np.eye(k)[i] for i in range(1, k)] + [0.5 * np.eye(k)[i] for i in range(k)] + [
            0.5 * (np.eye(k)[i] + np.eye(k)[j]) for i in range(k) for j in range(i + 1, k)]
        tried += [(c, problem.objective(D @ c)) for c in points]
        best = _quadratic_minimum([c for c, _ in tried], np.array([f for _, f in tried]))
        if best is not None:
            tried.append((best, problem.objective(D @ best)))
    c, f = min(tried, key=lambda t: t[1])
    return np.r_[c, np.zeros(2 - k)], (f1, f0), f


def _quadratic_minimum(points: list[np.ndarray], F: np.ndarray) -> np.ndarray | None:
    """The minimiser, within +-:data:`MAX_SCALE`, of the quadratic in the factors through the
    (1 + k)(2 + k)/2 ``points`` with values F; None if the quadratic has no minimum."""
    k = len(points[0])
    pairs = [(i, j) for i in range(k) for j in range(i, k)]
    A = np.array([[1.0, *c, *(c[i] * c[j] for i, j in pairs)] for c in points])
    try:
        q = np.linalg.solve(A, F)
    except np.linalg.LinAlgError:
        return None
    g, Hq = q[1:k + 1], np.zeros((k, k))
    for (i, j), v in zip(pairs, q[k + 1:]):
        Hq[i, j] += v
        Hq[j, i] += v  # the diagonal twice: d2/dc_i^2 of v c_i^2 is 2 v
    if np.any(np.linalg.eigvalsh(Hq) <= 0):
        return None
    return np.clip(np.linalg.solve(Hq, -g), -MAX_SCALE, MAX_SCALE)


GAUSS_NEWTON_STEPS = 6
"""Trial simulations ``learned+refine`` spends at most in Levenberg-Marquardt steps from the
prediction (:func:`gauss_newton`)."""

GAUSS_NEWTON_FTOL = 1e-3
""":func:`gauss_newton` stops, without simulating the step, when the linearised residuals
promise less than this fraction of F: the benchmark's "reached the optimiser's objective"
(docs/BENCHMARKS.md) is within 0.1 %."""


def gauss_newton(problem: Problem, x: np.ndarray, steps: int = GAUSS_NEWTON_STEPS,
                 ) -> tuple[np.ndarray, bool]:
    """Levenberg-Marquardt on F = |r|^2 (eqs. 8-9) from ``x``, ``steps`` trial simulations at
    most: the step -(J^T J + mu I)^-1 J^T r with J by the forward sensitivities
    (:meth:`Problem.jacobian`), mu from 1e-5 of J^T J's mean eigenvalue, a step kept when it
    lowers F (then a new J) and mu x 10 when not. Every simulation is recorded as an evaluation
    of ``problem`` like the optimiser's. A prediction at ~95 % of the optimiser's reduction lies
    where F is nearly quadratic: one step reaches within ~1 % of the optimum's objective, where
    a trust region started there spends most of its simulations growing to the step
    (docs/BENCHMARKS.md). Returns the last point kept and whether it converged: the next step
    promised less than :data:`GAUSS_NEWTON_FTOL` of F (not simulated)."""
    from flexarm_ros.model.simulate import SimulationError

    try:
        sim = problem.simulate(x)
    except SimulationError:
        return x, False
    r = problem.residual_vector(sim)
    problem.record(float(r @ r), x)
    mu, J = 1e-5, None
    for _ in range(steps + 1):
        if J is None:
            J = problem.jacobian(x, sim)
            A, g = J.T @ J, J.T @ r
            scale = np.trace(A) / len(A)
        dx = -np.linalg.solve(A + mu * scale * np.eye(len(A)), g)
        lin = r + J @ dx
        if r @ r - lin @ lin < GAUSS_NEWTON_FTOL * (r @ r):
            return x, True
        if problem.evaluations >= steps + 1:
            break
        try:
            sim_t = problem.simulate(x + dx)
            r_t = problem.residual_vector(sim_t)
        except SimulationError:
            mu *= 10.0
            continue
        problem.record(float(r_t @ r_t), x + dx)
        if r_t @ r_t < r @ r:
            x, sim, r, J = x + dx, sim_t, r_t, None
        else:
            mu *= 10.0
    return x, False
