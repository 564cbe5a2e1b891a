"""Static compensation of the sagging arm on any robot: from the paper arm's stretched rest pose
(theta3 = 0, where the drives' Jacobian of the sagging P is near singular) P of the sagging arm
is put on the rigid arm's P; where no drive angles reach a point, the point named is the nearest
one: the distance's gradient with respect to the drives vanishes there. The independent truth is
the model's own statics, C phi + G_f = 0 at the returned angles (the residual of eq. 5 at rest
evaluated with the recursive Newton-Euler gravity forces), not the solver's bookkeeping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import load_manipulator, paper_config
from flexarm_ros.model import build_model
from flexarm_ros.model.dynamics import gravity_forces, points
from flexarm_ros.model.statics import static_equilibrium
from flexarm_ros.planner import ik
from flexarm_ros.planner.static_compensation import (
    StaticCompensationError,
    static_compensation_point,
    static_drives,
)


@pytest.fixture(scope="module")
def paper():
    return build_model(paper_config().with_flexible(n=3))


def _at_rest(model, theta):
    """P of the arm resting at ``theta`` and the largest residual of C phi + G_f = 0."""
    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    q[model.flex_index] = static_equilibrium(model, theta)
    r = model.stiffness * q[model.flex_index] + gravity_forces(model, q)[model.flex_index]
    return points(model, q)["P"], float(np.max(np.abs(r)) / np.max(model.stiffness))


def test_static_compensation_from_the_paper_arms_rest_pose(paper):
    rest = np.radians([0.0, 45.0, 0.0, 0.0, 135.0, 0.0])  # ptp.yaml's start: link 3 stretched
    target = ik.forward(paper, rest).position
    assert np.linalg.norm(_at_rest(paper, rest)[0] - target) > 0.05  # the sag to take out
    sol = static_compensation_point(paper, rest, target)
    P, residual = _at_rest(paper, sol)
    assert np.linalg.norm(P - target) < 1e-8 and residual < 1e-9
    names = paper.drive_names
    moved = {names[i] for i in np.flatnonzero(np.abs(sol - rest) > 1e-12)}
    assert moved <= set(static_drives(paper))
    # the solution lies beyond the stretched singularity: link 3 bent (not |theta3| < 2 deg)
    assert abs(math.degrees(sol[names.index("theta3")])) > 2.0


def test_the_nearest_reachable_point_is_named_where_none_reaches(paper):
    rest = np.radians([0.0, 45.0, 0.0, 0.0, 135.0, 0.0])
    target = ik.forward(paper, rest).position + np.array([3.0, 0.0, 0.0])  # far out of reach
    with pytest.raises(StaticCompensationError, match="nearest point it reaches") as err:
        static_compensation_point(paper, rest, target)
    nearest, theta = err.value.nearest, err.value.theta
    P, _ = _at_rest(paper, theta)
    assert np.allclose(P, nearest, atol=1e-9)
    # first-order optimality of |P_sag(theta) - target|^2 over the drives that move P
    cols = [paper.drive_names.index(d) for d in static_drives(paper)]
    d0 = np.linalg.norm(P - target)
    for c in cols:
        for h in (1e-4, -1e-4):
            t = theta.copy()
            t[c] += h
            assert np.linalg.norm(_at_rest(paper, t)[0] - target) >= d0 - 1e-7
    # and the message names no remedy with drives already in use
    assert "allow the drive" not in str(err.value)


@pytest.mark.parametrize("robot", ["ur5_flexible", "two_flexible_links"])
def test_static_compensation_on_other_robots(robot):
    spec = default_config_dir() / "robots" / robot / "flexible.yaml"
    model = build_model(load_manipulator(spec).with_flexible(n=2))
    start = {"ur5_flexible": [0.0, -1.2, 1.4, -1.77, -math.pi / 2, 0.0],
             "two_flexible_links": [0.25, 0.3, 0.4, -0.9]}[robot]
    theta = np.array(start)
    target = ik.forward(model, theta).position
    sol = static_compensation_point(model, theta, target)
    P, residual = _at_rest(model, sol)
    assert np.linalg.norm(P - target) < 1e-8 and residual < 1e-9
    assert np.linalg.norm(_at_rest(model, theta)[0] - target) > 1e-5  # there was a sag
