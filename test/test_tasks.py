"""Tasks in space: rigid-arm IK, static compensation in space, time laws, bad tasks refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from paper_geometry import COLUMN, LINK2, LINK3, LINK4, closed_form_P

from flexarm_ros.description.spec import paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model
from flexarm_ros.model.dynamics import points
from flexarm_ros.model.statics import static_equilibrium
from flexarm_ros.planner import ik
from flexarm_ros.planner.static_compensation import static_compensation_point
from flexarm_ros.planner.tasks import TaskError, build_reference, parse_task, time_law


@pytest.fixture(scope="module")
def model():
    return build_model(paper_config().with_flexible(n=3))




def test_forward_kinematics_matches_the_closed_form_geometry(model):
    rng = np.random.default_rng(3)
    for _ in range(20):
        th = rng.uniform(-2.5, 2.5, 6)
        assert np.allclose(ik.forward(model, th).position, closed_form_P(th), atol=1e-12)


def test_ik_round_trips_to_1e9_m_with_link4_vertical(model):
    rng = np.random.default_rng(7)
    for _ in range(25):
        # reachable points: a random pose of the arm (elbow up) with link 4 hanging vertically
        t2, t3 = rng.uniform(0.4, 1.2), rng.uniform(-1.0, -0.2)
        th = np.array([rng.uniform(-2.0, 2.0), t2, t3, 0.0, t2 + t3 + math.pi / 2, 0.0])
        x = closed_form_P(th)
        sol = ik.solve(model, x)
        pose = ik.forward(model, sol)
        assert np.linalg.norm(closed_form_P(sol) - x) < 1e-9
        assert np.allclose(pose.axis, [0, 0, -1], atol=1e-9)  # the redundancy resolution
        assert abs(sol[3]) < 1e-9  # theta4x held at its seed (it moves neither P nor the axis)


def test_ik_with_an_orientation_reaches_pose_and_rotation(model):
    th = np.array([0.3, 0.9, -0.5, 0.2, 1.9, 0.1])
    target = ik.forward(model, th)
    sol = ik.solve(model, target.position, rotation=target.rotation, theta0=th + 0.05)
    got = ik.forward(model, sol)
    assert np.linalg.norm(got.position - target.position) < 1e-9
    assert np.allclose(got.rotation, target.rotation, atol=1e-9)


def test_unreachable_target_is_refused_with_its_distance(model):
    reach = LINK2 + LINK3  # shoulder to wrist, stretched
    # a point straight out at the shoulder's height + link 4: the wrist would be 5 m out
    x = np.array([5.0, 0.0, COLUMN - LINK4])
    with pytest.raises(ik.UnreachableError, match="unreachable") as err:
        ik.solve(model, x)
    stated = float(str(err.value).split("P stays ")[1].split(" m")[0])
    assert stated == pytest.approx(5.0 - reach, abs=1e-3)


def _sagging_P(model, theta):
    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    q[model.flex_index] = static_equilibrium(model, theta)
    return points(model, q)["P"], q


@pytest.mark.parametrize("drives", [("theta1", "theta2", "theta3"),
                                    ("theta1", "theta2", "theta3", "theta4y", "theta4z")])
def test_static_compensation_puts_the_sagging_P_on_the_target(model, drives):
    x = np.array([2.6, -0.5, 1.8])
    th = ik.solve(model, x)
    P_rigid_sag, _ = _sagging_P(model, th)
    assert np.linalg.norm(P_rigid_sag - x) > 0.05  # the sag the compensation must remove
    sol = static_compensation_point(model, th, x, drives)
    # independent check: the model's static equilibrium at the returned angles
    P, q = _sagging_P(model, sol)
    assert np.linalg.norm(P - x) < 1e-4
    moved = [ik.drive_names(model)[i] for i in np.flatnonzero(np.abs(sol - th) > 1e-12)]
    assert set(moved) <= set(drives)
    pts = points(model, q)  # link 4 runs from the end of link 3 (the wrist) to P
    tilt = math.acos(-(pts["P"] - pts["tip"])[2] / np.linalg.norm(pts["P"] - pts["tip"]))
    if "theta4y" in drives:  # the wrist also puts link 4 of the deformed arm back upright
        assert tilt < 1e-6
    else:  # without it link 4 keeps the slope of the sagging link 3
        assert tilt > 0.02
    # and the sagging arm at these angles stays at rest: C phi + G_f = 0 holds
    from flexarm_ros.model.dynamics import gravity_forces

    r = model.stiffness * q[model.flex_index] + gravity_forces(model, q)[model.flex_index]
    assert np.max(np.abs(r)) < 1e-6 * np.max(model.stiffness)


def test_time_laws_respect_the_limits_at_every_sample():
    for profile in ("trapezoidal", "cycloidal"):
        for duration in (None, 4.0):
            law = time_law(1.5, profile, 0.8, 0.6, duration)
            t = np.linspace(0.0, law.duration, 4001)
            s, sd, sdd = law(t)
            assert s[0] == 0.0 and s[-1] == pytest.approx(1.5, abs=1e-12)
            assert np.all(sd <= 0.8 + 1e-12) and np.all(np.abs(sdd) <= 0.6 + 1e-12)
            assert sd[0] == 0.0 and abs(sd[-1]) < 1e-12
            # the rates are the derivatives of the positions
            assert np.allclose(np.gradient(s, t), sd, atol=2e-3)
    with pytest.raises(TaskError, match="give >= "):
        time_law(1.5, "cycloidal", 0.8, 0.6, 2.0)


LINE = {"start": {"position": [2.6, -0.3, 1.8]},
        "motions": [{"type": "LIN", "goal": {"position": [2.6, 0.3, 1.8]}, "profile": "trapezoidal"}],
        "cartesian_limits": {"max_trans_vel": 0.5, "max_trans_acc": 0.8},
        "drive_limits": {"max_velocity": 0.25, "max_acceleration": 0.3}}


def test_task_reference_keeps_path_and_drive_limits_at_every_sample(model):
    ref = build_reference(model, parse_task(LINE))
    t = np.linspace(0.0, ref.duration, 3001)
    th, thd, thdd = ref.drives(t)
    P = ref.path(t)
    # P on the line, and the rigid arm at the reference angles on it too
    d = (P - P[0]) @ np.array([0.0, 1.0, 0.0])
    assert np.allclose(P - P[0], np.outer(d, [0, 1, 0]), atol=1e-12)
    assert np.abs(ik.forward_path(model, th) - P).max() < 1e-7
    speed = np.linalg.norm(np.gradient(P, t, axis=0), axis=1)
    assert speed.max() <= 0.5 * (1 + 1e-3)
    assert np.abs(thd).max() <= 0.25 + 1e-9 and np.abs(thdd).max() <= 0.3 + 1e-9
    # the drive limits bind (the law was stretched), and the angles are consistent with the rates
    assert max(np.abs(thd).max() / 0.25, np.abs(thdd).max() / 0.3) > 0.99
    assert np.allclose(np.gradient(th, t, axis=0)[2:-2], thd[2:-2], atol=1e-3)


@pytest.mark.parametrize("change, reason", [
    ({"motions": [{"type": "LIN", "goal": {"position": [6.0, 0.0, 1.8]}, "duration": 3.0}]},
     "unreachable"),
    ({"motions": [{"type": "LIN", "goal": {"position": [2.6, -0.3, 1.8]}, "duration": 3.0}]},
     "LIN of length"),
    ({"motions": [{"type": "CIRC", "goal": {"position": [2.6, 0.3, 1.8]},
                   "interim": [2.6, 0.0, 1.8], "duration": 3.0}]}, "collinear"),
    ({"cartesian_limits": {"max_trans_vel": 0.0, "max_trans_acc": 1.0}}, "must be > 0"),
    ({"drive_limits": {"max_velocity": -1.0}}, "must be > 0"),
    ({"motions": [{"type": "LIN", "goal": {"position": [2.6, 0.3, 1.8]}, "duration": 0.2}]},
     "give >= "),
    ({"motions": [{"type": "JOG", "goal": {"position": [2.6, 0.3, 1.8]}}]}, "not one of"),
])
def test_bad_tasks_are_refused_with_a_one_line_reason(model, change, reason):
    data = {**LINE, **change}
    with pytest.raises(ConfigError, match=reason) as err:  # TaskError is one
        build_reference(model, parse_task(data))
    assert "\n" not in str(err.value)


@pytest.fixture(scope="module")
def coarse():
    return build_model(paper_config().with_flexible(n=2).with_integrator(step=0.01))


def _quick_settings(reference, hold):
    from dataclasses import replace

    from flexarm_ros.planner.path_compensation import TASK_SETTINGS, task_settings

    return task_settings(reference, hold, replace(TASK_SETTINGS, approach_time=1.0,
                                                  max_evaluations=400), knots_per_second=3.0)


def test_full_compensation_follows_the_task_path_better_than_static_and_none(coarse):
    from dataclasses import replace

    from flexarm_ros.planner.path_compensation import plan_path
    from flexarm_ros.planner.problem import Problem

    task = parse_task({**LINE, "drive_limits": {}, "cartesian_limits": {}, "hold": 0.5,
                       "motions": [{"type": "LIN", "goal": {"position": [2.6, 0.3, 1.8]},
                                    "duration": 1.5, "profile": "cycloidal"}]})
    ref = build_reference(coarse, task).reference()
    settings = _quick_settings(ref, task.hold)
    p = plan_path(coarse, ref, hold=task.hold, settings=settings)
    u, s, f = p.uncompensated.metrics, p.static.metrics, p.full.metrics
    assert s["rms_3d_error_m"] < 0.5 * u["rms_3d_error_m"]  # the sag removed
    assert f["rms_3d_error_m"] < 0.5 * s["rms_3d_error_m"]  # and the dynamics too
    assert f["rms_3d_error_m"] < 0.01
    # independent re-execution of the published trajectory at h = 2.5 ms, measured against the
    # task's line computed here from the task alone (cycloidal law along it)
    traj = p.full.trajectory
    problem = Problem(coarse, ref, replace(settings, step=0.0025))
    sim = problem.execute(traj)
    m = problem.motion_mask
    tau = np.clip((sim.t[m] - settings.approach_time) / 1.5, 0, 1)
    line = np.array([2.6, -0.3, 1.8]) + np.outer(tau - np.sin(2 * np.pi * tau) / (2 * np.pi),
                                                 [0.0, 0.6, 0.0])
    err = np.linalg.norm(sim.P[m] - line, axis=1)
    assert np.sqrt(np.mean(err**2)) == pytest.approx(f["rms_3d_error_m"], rel=0.1, abs=3e-4)
    # it starts at rest at the nominal start pose and ends at rest
    assert np.allclose(traj.positions[0], ref.drives(np.zeros(1))[0][0], atol=1e-9)
    assert np.allclose(traj.velocities[[0, -1]], 0.0, atol=1e-9)


def test_filter_core_keeps_joint_names_and_timing_and_reduces_the_error(coarse):
    from dataclasses import replace

    from flexarm_ros.planner.path_compensation import compensate_trajectory
    from flexarm_ros.planner.problem import Problem
    from flexarm_ros.trajectory import JointTrajectory

    # a rigid quintic PTP as an upstream planner would send it, joints in another order
    t = np.linspace(0.0, 2.0, 41)
    s = t / 2.0
    b = 10 * s**3 - 15 * s**4 + 6 * s**5
    bd = (30 * s**2 - 60 * s**3 + 30 * s**4) / 2.0
    bdd = (60 * s - 180 * s**2 + 120 * s**3) / 4.0
    a = np.radians([0, 60, -30, 0, 120, 0])  # away from the stretched elbow (theta3 = 0)
    d = np.radians([30, -5, 5, 0, 0, 0])
    names = ("theta4z", "theta2", "theta1", "theta3", "theta4y", "theta4x")
    order = [ik.drive_names(coarse).index(n) for n in names]
    pos = (a + np.outer(b, d))[:, order]
    traj = JointTrajectory(t, pos, np.outer(bd, d)[:, order], np.outer(bdd, d)[:, order],
                           np.zeros_like(pos), names)
    out, p = compensate_trajectory(coarse, traj, hold=0.5,
                                   settings=_quick_settings(p_ref(coarse, traj), 0.5))
    settings = p.result.settings
    ta = settings.approach_time
    assert out.joint_names == names
    assert np.allclose(out.t[out.t >= ta - 1e-12], ta + t)
    # re-execute input and output; P against the rigid arm at the input's samples (closed form)
    back = [names.index(n) for n in ik.drive_names(coarse)]
    rigid = np.array([closed_form_P(th) for th in traj.positions[:, back]])

    def rms(tr: JointTrajectory, approach: float) -> float:
        reordered = JointTrajectory(tr.t, tr.positions[:, back], tr.velocities[:, back],
                                    tr.accelerations[:, back], tr.efforts[:, back],
                                    ik.drive_names(coarse))
        problem = Problem(coarse, p.reference, replace(settings, approach_time=approach,
                                                       step=0.005))
        sim = problem.execute(reordered)
        k = np.searchsorted(sim.t, approach + t - 1e-9)  # the grid hits the input's times
        assert np.allclose(sim.t[k], approach + t)
        return float(np.sqrt(np.mean(np.sum((sim.P[k] - rigid) ** 2, axis=1))))

    assert rms(out, ta) < 0.3 * rms(traj, 0.0)


def p_ref(model, traj):
    from flexarm_ros.planner.path_compensation import reference_from_trajectory

    return reference_from_trajectory(model, traj)


@pytest.mark.parametrize("objective", ["p3d", "radial"])
def test_exact_jacobian_of_a_task_problem_matches_central_differences(coarse, objective):
    from dataclasses import replace

    from flexarm_ros.planner.path_compensation import TASK_SETTINGS
    from flexarm_ros.planner.problem import Problem

    task = parse_task({"start": {"position": [2.6, -0.1, 1.8]}, "hold": 0.3, "motions": [
        {"type": "LIN", "goal": {"position": [2.6, 0.1, 1.8]}, "duration": 0.8,
         "profile": "cycloidal"}]})
    ref = build_reference(coarse, task).reference()
    settings = replace(TASK_SETTINGS, knots=3, residual_time=0.3, approach_time=0.5,
                       objective=objective, limits=TASK_SETTINGS.limits.uniform())
    problem = Problem(coarse, ref, settings)
    x = np.random.default_rng(1).normal(0.0, 0.01, problem.size)
    J = problem.jacobian(x, every=1)  # exact: the linearisation at every step
    h = 1e-6
    fd = np.column_stack([(problem.residual_vector(problem.simulate(x + h * e))
                           - problem.residual_vector(problem.simulate(x - h * e))) / (2 * h)
                          for e in np.eye(problem.size)])
    assert np.abs(J - fd).max() <= 1e-4 * np.abs(fd).max()
