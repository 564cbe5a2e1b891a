"""The constrained least squares of the planner's search (:mod:`flexarm_ros.planner.constrained_lsq`)
against independent solvers and closed forms: the linear subproblem (Lawson & Hanson's LSI)
against scipy's bounded least squares (``lsq_linear``) on box constraints and against SLSQP on a
general polytope; the nonlinear search against a constrained optimum known in closed form, from
a start on the active bound (where a penalty has its kink) and from one outside."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear, minimize

from flexarm_ros.planner.constrained_lsq import constrained_least_squares, lsi


def test_lsi_with_box_constraints_is_scipys_bounded_least_squares():
    rng = np.random.default_rng(7)
    for _ in range(20):
        A, b = rng.normal(size=(15, 6)), 3 * rng.normal(size=15)
        lo, hi = -rng.uniform(0.05, 0.5, 6), rng.uniform(0.05, 0.5, 6)
        G, g = np.vstack([np.eye(6), -np.eye(6)]), np.r_[hi, -lo]
        ref = lsq_linear(A, b, bounds=(lo, hi), tol=1e-14, method="bvls").x
        assert np.allclose(lsi(A, b, G, g), ref, atol=1e-9)


def _slsqp(A: np.ndarray, b: np.ndarray, G: np.ndarray, g: np.ndarray) -> np.ndarray:
    """min |A x - b|^2 subject to G x <= g by scipy's SLSQP (another algorithm)."""
    return minimize(lambda z: np.sum((A @ z - b) ** 2), np.zeros(A.shape[1]),
                    jac=lambda z: 2 * A.T @ (A @ z - b), method="SLSQP",
                    constraints={"type": "ineq", "fun": lambda z: g - G @ z,
                                 "jac": lambda z: -G},
                    options={"ftol": 1e-14, "maxiter": 500}).x


def test_lsi_on_a_polytope_is_slsqps_optimum_and_feasible():
    rng = np.random.default_rng(11)
    for _ in range(10):
        A, b = rng.normal(size=(12, 5)), 2 * rng.normal(size=12)
        G, g = rng.normal(size=(30, 5)), rng.uniform(0.1, 1.0, 30)  # x = 0 inside
        x = lsi(A, b, G, g, feasible=np.zeros(5))
        ref = _slsqp(A, b, G, g)
        assert np.all(G @ x <= g + 1e-10)
        assert np.sum((A @ x - b) ** 2) <= np.sum((A @ ref - b) ** 2) + 1e-9
        assert np.allclose(x, ref, atol=1e-5)


def _rosenbrock(x: np.ndarray) -> np.ndarray:
    return np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]])


def _rosenbrock_jacobian(x: np.ndarray) -> np.ndarray:
    return np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0]])


@pytest.mark.parametrize("secant", [False, True])
@pytest.mark.parametrize("x0", [[0.5, -1.0], [0.5, 0.25], [2.0, 3.0]])
def test_the_search_finds_the_constrained_optimum_from_on_and_off_the_bound(x0, secant):
    """Rosenbrock's valley with x_1 <= 1/2: the optimum is on the bound at x_1 = 1/2, x_2 = 1/4
    (there the first residual vanishes and the second is as small as the bound lets it be).
    Starts: on the bound, at the optimum itself, and outside the bound (projected first); with
    the exact Jacobian at every accepted point, and with Broyden updates after the steps the
    model predicted well (``secant``, the planner's search: the Jacobian evaluated again only
    where an updated model failed)."""
    G, g = np.array([[1.0, 0.0]]), np.array([0.5])
    x, nfev = constrained_least_squares(_rosenbrock, _rosenbrock_jacobian, np.array(x0), G, g,
                                        ftol=1e-12, xtol=1e-12, max_nfev=200, secant=secant)
    assert x[0] <= 0.5 + 1e-12
    assert np.allclose(x, [0.5, 0.25], atol=1e-6)
    assert nfev < 200


@pytest.mark.parametrize("jac_cost", [0.0, 3.0, 10.0])
def test_the_budget_counts_the_jacobians_at_their_cost(jac_cost):
    """The search's budget is what it spends: evaluations of the residuals plus ``jac_cost`` per
    Jacobian (counted here by the calls themselves). From a start far from Rosenbrock's optimum
    with too small a budget the search ends by it: no step tried once the spending reached it,
    so it ends within one step and one Jacobian past it; with ``jac_cost`` 0, the residuals
    alone are counted (scipy's ``max_nfev``)."""
    calls = {"fun": 0, "jac": 0}

    def fun(x: np.ndarray) -> np.ndarray:
        calls["fun"] += 1
        return _rosenbrock(x)

    def jac(x: np.ndarray) -> np.ndarray:
        calls["jac"] += 1
        return _rosenbrock_jacobian(x)

    G, g = np.zeros((0, 2)), np.zeros(0)
    budget = 8
    _, nfev = constrained_least_squares(fun, jac, np.array([-1.9, 2.0]), G, g, ftol=1e-15,
                                        xtol=1e-15, max_nfev=budget, jac_cost=jac_cost,
                                        secant=False)
    spent = calls["fun"] + jac_cost * calls["jac"]
    assert nfev == calls["fun"]
    assert budget <= spent <= budget + 1 + jac_cost


def test_the_limit_rows_are_the_published_samples_against_the_limits():
    """``limit_constraints`` is linear algebra on the spline basis; the truth is the published
    trajectory itself (``Problem.trajectory``, sampled from the drive functions): for random
    corrections large enough to break the 2 rad/s and 3 rad/s^2 limits, G x - g is each sample's
    excess over its bound, so the largest row is the largest excess and as many rows are
    positive as sample values are beyond a limit."""
    from dataclasses import replace

    from flexarm_ros.description.motion import paper_motion
    from flexarm_ros.description.spec import paper_config
    from flexarm_ros.model import build_model
    from flexarm_ros.planner.bounds import limit_constraints
    from flexarm_ros.planner.problem import Problem
    from flexarm_ros.planner.settings import PRESETS

    model = build_model(paper_config().with_flexible(n=1))
    settings = replace(PRESETS["full"], knots=4, step=0.02, sample_rate=20.0)
    problem = Problem(model, paper_motion(), settings)
    G, g = limit_constraints(problem)
    lim = problem.limits
    rng = np.random.default_rng(5)
    for _ in range(3):
        x = rng.normal(scale=4.0, size=problem.size)
        traj = problem.trajectory(x)
        excess = []
        for values, lo, hi in ((traj.positions, lim.lower, lim.upper),
                               (traj.velocities, -lim.velocity, lim.velocity),
                               (traj.accelerations, -lim.acceleration, lim.acceleration)):
            for col in problem.columns:
                for e in (values[:, col] - hi[col], lo[col] - values[:, col]):
                    excess.append(e[np.isfinite(e)])
        excess = np.concatenate(excess)
        assert excess.max() > 0  # some limit broken: the case the rows are for
        assert (G @ x - g).max() == pytest.approx(excess.max(), rel=1e-9)
        assert np.sum(G @ x - g > 1e-12) == np.sum(excess > 1e-12)


def test_within_bounds_scales_each_correction_to_the_largest_the_limits_check_accepts():
    """What is published is checked as the limits check checks it (``check_limits``: the samples
    and the controller's quintics between them); the truth is that check itself: for random
    corrections beyond the 2 rad/s and 3 rad/s^2 limits, ``within_bounds`` leaves a trajectory
    the check accepts, and each scaled drive's factor is the largest it accepts (0.1 % more on
    that drive alone is refused)."""
    from dataclasses import replace

    from flexarm_ros.description.motion import paper_motion
    from flexarm_ros.description.spec import paper_config
    from flexarm_ros.execution.validation import check_limits, plan_limits
    from flexarm_ros.model import build_model
    from flexarm_ros.planner.bounds import within_bounds
    from flexarm_ros.planner.problem import Problem
    from flexarm_ros.planner.settings import PRESETS
    from flexarm_ros.trajectory import TrajectoryError

    model = build_model(paper_config().with_flexible(n=1))
    settings = replace(PRESETS["full"], knots=4, step=0.02, sample_rate=20.0)
    problem = Problem(model, paper_motion(), settings)
    limits = plan_limits(model.limits, settings.limits)
    rng = np.random.default_rng(7)
    x = rng.normal(scale=4.0, size=problem.size)
    with pytest.raises(TrajectoryError):
        check_limits(problem.trajectory(x), limits)  # beyond the limits: the case at hand
    values, scales = within_bounds(problem, x)
    check_limits(problem.trajectory(values), limits)
    assert scales
    n3 = settings.knots
    for i, col in enumerate(problem.columns):
        if problem.drive_names[col] not in scales:
            continue
        more = values.copy()
        more[i * n3:(i + 1) * n3] *= 1.001
        with pytest.raises(TrajectoryError):
            check_limits(problem.trajectory(more), limits)


def test_a_correction_on_its_bound_at_the_samples_is_published_not_scaled():
    """The search keeps the limits at the published samples; between two samples on a bound the
    controller's quintic may pass it by nanometres. two_flexible_links' lift starts on its lower
    bound (0 m): a lowered lift, projected onto the limits at the samples, dips ~7 nm below 0
    between two of them, which the limits check (the truth here) refuses. What is published
    must pass the check, and the correction must survive as it is (changed by far less than a
    micrometre, no factor), not scaled back for those nanometres."""
    from dataclasses import replace

    from flexarm_ros.description.motion import load_motion
    from flexarm_ros.description.paths import default_config_dir
    from flexarm_ros.description.spec import load_manipulator
    from flexarm_ros.execution.validation import check_limits, plan_limits
    from flexarm_ros.model import build_model
    from flexarm_ros.planner.bounds import limit_constraints, within_bounds
    from flexarm_ros.planner.constrained_lsq import project
    from flexarm_ros.planner.problem import Problem
    from flexarm_ros.planner.settings import PRESETS, corrected_drives
    from flexarm_ros.trajectory import TrajectoryError

    robot = default_config_dir() / "robots" / "two_flexible_links"
    model = build_model(load_manipulator(robot / "flexible.yaml").with_flexible(n=1))
    motion = load_motion(robot / "motion.yaml", model.drive_names, model.prismatic_drives)
    settings = replace(PRESETS["full"], knots=4, step=0.02, sample_rate=100.0)
    settings = replace(settings, drives=corrected_drives(model, settings))
    problem = Problem(model, motion, settings)
    limits = plan_limits(model.limits, settings.limits)
    lift = problem.columns.index(model.drive_names.index("lift"))
    x = np.zeros(problem.size)
    x[lift * settings.knots:(lift + 1) * settings.knots] = -0.01  # m: the lift lowered
    G, g = limit_constraints(problem)
    x = project(x, G, g, np.ones(x.size))  # on its lower bound at the samples, as searched
    assert (G @ x - g).max() < 1e-12
    with pytest.raises(TrajectoryError, match="lift"):
        check_limits(problem.trajectory(x), limits)  # between two samples below 0 m
    values, scales = within_bounds(problem, x)
    check_limits(problem.trajectory(values), limits)
    assert scales == {}
    assert np.abs(values - x).max() < 1e-7  # m: nanometres, not the whole correction
