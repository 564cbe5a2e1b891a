"""A learned prediction is brought within the drive limits before it is published
(:func:`flexarm_ros.planner.learned_check.onto_limits`): the optimiser's x* of a fast or heavy
motion lies on an acceleration limit, and a regression of x* overshoots it.

The truth: the drives of the simulated execution (their rates and accelerations against the
limits, :meth:`Problem.limit_penalty`), and SciPy's SLSQP solving the same projection (an
independent solver of the quadratic programme); the model file keeps its metric and a file of
before it still loads.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

from flexarm_ros.description.spec import paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model
from flexarm_ros.planner.bounds import limit_constraints
from flexarm_ros.planner.family import MotionParameters, load_family
from flexarm_ros.planner.learned import FORMAT, LEARNED_VERSION, LearnedPlanner, fit
from flexarm_ros.planner.learned_check import limit_excess, onto_limits
from flexarm_ros.planner.library import robot_fingerprint
from flexarm_ros.planner.problem import Problem
from flexarm_ros.planner.settings import PRESETS, settings_to_dict


@pytest.fixture(scope="module")
def fast_problem():
    """The full preset's limits (2 rad/s, 3 rad/s^2) with 3 knots per drive, a 90-degree
    motion of the paper arm (n = 1) in 2 s on a 40 ms grid: the nominal cycloid peaks at
    2 pi (pi/2) / 2^2 = 2.47 rad/s^2, so a correction of a few degrees passes the acceleration
    limit."""
    cfg = paper_config().with_flexible(n=1)
    model = build_model(cfg)
    family = load_family(Path(cfg.urdf_source).parent, tuple(model.drive_names))
    p = MotionParameters(("theta1", "theta2"), (0.0, math.radians(40.0)),
                         (math.radians(90.0), math.radians(45.0)), 2.0, 0.0)
    settings = replace(PRESETS["full"], knots=3, step=0.04, approach_time=0.5,
                       residual_time=0.5)
    return Problem(model, family.motion(p), settings, rigid=model.rigid)


def _violating(problem: Problem) -> np.ndarray:
    x = np.radians(np.tile([12.0, -8.0, 10.0], len(problem.columns)))
    assert limit_excess(problem, [x])[0] > 0.1  # rad/s^2 beyond: the case to correct
    return x


def test_the_limit_excess_is_the_excess_of_the_constraints_and_of_the_simulated_drives(
        fast_problem):
    """limit_excess (the spline basis at the sample times) is max(G x - g) of the search's
    linear constraints, and what the simulated drives exceed the limits by (on the simulation's
    grid, so within its coarser sampling of the peak)."""
    problem = fast_problem
    x = _violating(problem)
    G, g = limit_constraints(problem)
    assert limit_excess(problem, [x])[0] == pytest.approx(float(np.max(G @ x - g)), abs=1e-12)
    sim = problem.simulate(x)
    ea = np.max(np.abs(sim.theta_dd) - problem.limits.acceleration)
    ev = np.max(np.abs(sim.theta_d) - problem.limits.velocity)
    assert max(ea, ev) == pytest.approx(limit_excess(problem, [x])[0], rel=0.05)
    assert limit_excess(problem, [np.zeros(problem.size)])[0] <= 0  # the nominal keeps them


def test_the_screen_on_the_checks_grid_never_passes_a_correction_beyond_the_limits(
        fast_problem):
    """A correction the cheap screen (the problem's own 40 ms grid, LIMIT_SCREEN of margin)
    passes keeps the limits at the published 100 Hz sample times too (limit_excess there), over
    a sweep of scales of a correction that crosses the acceleration limit; on a grid coarser
    than SCREEN_STEP it passes nothing."""
    from flexarm_ros.planner.learned_check import clearly_within_limits

    problem = fast_problem
    x = _violating(problem)
    rng = np.random.default_rng(5)
    passed = 0
    for c in np.linspace(0.0, 1.0, 41):
        y = c * x + 0.005 * rng.normal(size=x.size) * (c > 0)
        if clearly_within_limits(problem, y):
            passed += 1
            assert limit_excess(problem, [y])[0] <= 0
    assert 5 < passed < 41  # the sweep crosses the screen's boundary
    coarse = Problem(problem.model, problem.motion, replace(problem.settings, step=0.3),
                     rigid=problem.model.rigid)
    assert not clearly_within_limits(coarse, np.zeros(coarse.size))  # too coarse to screen


def test_a_correction_beyond_the_limits_is_scaled_back_onto_them(fast_problem):
    """limit_scale: s x keeps the limits (at the sample times and, re-simulated, the drives'
    rates and accelerations) and any larger multiple does not; 1 for one within them."""
    from flexarm_ros.planner.learned_check import limit_scale

    problem = fast_problem
    x = _violating(problem)
    s = limit_scale(problem, x)
    assert 0 < s < 1
    assert limit_excess(problem, [s * x])[0] <= 1e-12
    assert limit_excess(problem, [1.01 * s * x])[0] > 0
    sim = problem.simulate(s * x)
    assert np.max(np.abs(sim.theta_dd) - problem.limits.acceleration) <= 1e-3
    assert limit_scale(problem, 0.5 * s * x) == 1.0


def test_a_prediction_beyond_the_limits_is_projected_onto_them_in_the_metric(fast_problem):
    """The projection in a metric M keeps the limits (re-simulated: no limit penalty), is the
    quadratic programme's minimum (SLSQP from the scaled-back feasible point agrees), and
    leaves a prediction within the limits as it is."""
    problem = fast_problem
    x = _violating(problem)
    rng = np.random.default_rng(2)
    A = rng.normal(size=(problem.size, problem.size))
    M = A @ A.T + 0.3 * np.eye(problem.size)
    xp = onto_limits(problem, [x], M)[0]
    assert limit_excess(problem, [xp])[0] <= 1e-9
    penalty = problem.limit_penalty(problem.simulate(xp))
    assert np.all(penalty <= 1e-3 * np.max(problem.limit_penalty(problem.simulate(x))))
    G, g = limit_constraints(problem)
    start = 0.5 * x
    while limit_excess(problem, [start])[0] > 0:
        start *= 0.5
    qp = minimize(lambda y: (y - x) @ M @ (y - x), start, jac=lambda y: 2 * M @ (y - x),
                  constraints=[{"type": "ineq", "fun": lambda y: g - G @ y,
                                "jac": lambda y: -G}], method="SLSQP",
                  options={"ftol": 1e-14, "maxiter": 500})
    d = (xp - x) @ M @ (xp - x)
    assert d == pytest.approx(qp.fun, rel=1e-5)
    np.testing.assert_allclose(xp, qp.x, atol=1e-6)
    plain = onto_limits(problem, [x])[0]  # the identity metric: another point, farther in M
    assert (plain - x) @ M @ (plain - x) >= d
    inside = 0.1 * start
    np.testing.assert_array_equal(onto_limits(problem, [inside], M)[0], inside)


def test_the_limits_metric_is_kept_in_the_model_file_and_older_files_load(tmp_path):
    """fit() in the metric of the objective keeps the mean of it (what onto_limits projects
    in); save/load round-trips it; a file without it (before it) loads with none; a metric
    that is not positive definite is refused in one line naming the field."""
    cfg = paper_config().with_flexible(n=1)
    family = load_family(Path(cfg.urdf_source).parent, tuple(build_model(cfg).drive_names))
    settings = replace(PRESETS["paper"], drives=("theta2",))  # 5 decisive values
    rng = np.random.default_rng(0)
    X = np.column_stack([np.zeros(30), rng.uniform(60, 120, 30), rng.uniform(40, 50, 30),
                         rng.uniform(-10, 10, 30), rng.uniform(3, 4, 30), rng.uniform(0, 10, 30)])
    Y = 1e-3 * X[:, 1:] @ rng.normal(size=(5, 5))
    B = rng.normal(size=(30, 5, 5))
    H = np.einsum("nij,nkj->nik", B, B) + np.eye(5)
    model, _ = fit(X, Y, H, degrees=(1,), ridges=(1e-6,))
    np.testing.assert_allclose(model.metric, H.mean(axis=0))
    model.meta = {"format": FORMAT, "version": LEARNED_VERSION, "robot": robot_fingerprint(cfg),
                  "preset": "paper", "settings": settings_to_dict(settings),
                  "family": family.to_dict(), "features": family.feature_names()}
    loaded = LearnedPlanner.load(model.save(tmp_path / "m.npz"))
    np.testing.assert_array_equal(loaded.metric, model.metric)
    old = replace(model, metric=None)
    assert LearnedPlanner.load(old.save(tmp_path / "old.npz")).metric is None
    bad = replace(model, metric=-np.eye(5))
    with pytest.raises(ConfigError, match="limit_metric: not positive definite"):
        LearnedPlanner.load(bad.save(tmp_path / "bad.npz"))
