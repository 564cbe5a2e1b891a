"""The shortest LIN of a task (issue 22's task option with a path error bound,
planner/cycle_path.py): parsing, and a search whose published trajectory, re-simulated at a finer
step outside the planner, stays near the line during the motion and settles within the bound."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_jtc_rules import controller_message, execution_from_rest, validate_trajectory_msg

from flexarm_ros.description.motion import DRIVES
from flexarm_ros.description.spec import paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model
from flexarm_ros.model.dynamics import points
from flexarm_ros.model.simulate import simulate_drives, time_grid
from flexarm_ros.model.statics import static_equilibrium
from flexarm_ros.planner.cycle_path import minimum_time_path
from flexarm_ros.planner.tasks import build_reference, parse_task
from flexarm_ros.trajectory import commanded

A, B = np.array([2.6, -0.3, 1.8]), np.array([2.6, 0.3, 1.8])
LINE = {"start": {"position": A.tolist()},
        "motions": [{"type": "LIN", "goal": {"position": B.tolist()}, "profile": "trapezoidal"}],
        "cartesian_limits": {"max_trans_vel": 0.5, "max_trans_acc": 0.8},
        "drive_limits": {"max_velocity": 0.25, "max_acceleration": 0.3}, "hold": 1.0}


def test_the_option_takes_a_path_error_bound_for_a_lin_and_refuses_it_for_a_ptp():
    assert parse_task({**LINE, "minimise_time": True}).path_error_bound == 1e-3
    task = parse_task({**LINE, "minimise_time": {"residual_bound": 2e-3, "path_error_bound": 0.01}})
    assert (task.minimise_time, task.path_error_bound) == (2e-3, 0.01)
    ptp = {**LINE, "motions": [{"type": "PTP", "goal": {"position": B.tolist()}}]}
    assert parse_task({**ptp, "minimise_time": True}).path_error_bound is None
    two = {**LINE, "motions": LINE["motions"] * 2, "minimise_time": True}
    for data, field in (({**ptp, "minimise_time": {"path_error_bound": 1e-3}},
                         "task.minimise_time.path_error_bound"),
                        (two, "task.minimise_time"),
                        ({**LINE, "minimise_time": {"path_error_bound": 0.0}},
                         "task.minimise_time.path_error_bound")):
        with pytest.raises(ConfigError) as err:
            parse_task(data)
        assert "\n" not in str(err.value) and str(err.value).startswith(field), str(err.value)


def test_the_shortest_lin_keeps_the_path_and_residual_bounds_when_simulated_again():
    """n = 2 at a 10 ms step and a small budget (the quick settings of test_tasks): at the time
    law's own duration the path error is ~12.4 mm (~18 mm while the budget counted one
    simulation per value per Jacobian), above the 12 mm bound, so the search stretches the
    law."""
    from flexarm_ros.planner.path_compensation import TASK_SETTINGS, plan_path, task_settings

    model = build_model(paper_config().with_flexible(n=2).with_integrator(step=0.01))
    path_bound, residual_bound = 0.012, 2e-3
    task = parse_task({**LINE, "minimise_time": {"residual_bound": residual_bound,
                                                 "path_error_bound": path_bound}})

    def plan_for(reference):
        s = task_settings(reference, task.hold, replace(TASK_SETTINGS, approach_time=1.0,
                                                        max_evaluations=400),
                          knots_per_second=3.0)
        return plan_path(model, reference, hold=task.hold, settings=s)

    best, summary = minimum_time_path(model, task, plan_for, residual_bound, path_bound)
    T0 = build_reference(model, replace(task, commands=(
        replace(task.commands[0], duration=None),))).reference().duration
    assert summary["plans"][0]["duration_s"] == pytest.approx(T0)
    assert not summary["plans"][0]["feasible"]  # the law's own duration breaks the bound
    assert T0 < best.duration <= 2 * T0
    traj = best.plan.result.trajectory.reordered(model.drive_names)
    ta = best.plan.result.settings.approach_time
    h = 0.005  # half the planner's step, simulated here from rest in static equilibrium
    t = time_grid(traj.duration + task.hold, h)
    p, v, a = commanded(traj, t)
    sim = simulate_drives(model, t, p, v, a, phi0=static_equilibrium(model, p[0]),
                          moments=False)
    during = (t >= ta) & (t <= ta + best.duration)
    u = (B - A) / np.linalg.norm(B - A)
    off_line = sim.P[during] - A - np.outer((sim.P[during] - A) @ u, u)
    assert np.linalg.norm(off_line, axis=1).max() <= path_bound  # a lower bound of the error
    q = np.zeros(model.nq)
    q[model.drive_index] = p[-1]
    q[model.flex_index] = static_equilibrium(model, p[-1])
    after = t > traj.duration
    residual = np.linalg.norm(sim.P[after] - points(model, q)["P"], axis=1).max()
    assert residual <= residual_bound * 1.05
    for interfaces in (["position"], ["position", "velocity", "acceleration"]):
        msg = controller_message(traj, interfaces)
        assert validate_trajectory_msg(msg, list(DRIVES), interfaces) is None
        assert execution_from_rest(msg) is None


def test_flexarm_plan_task_refuses_a_ptp_with_minimise_time_in_one_line(tmp_path, capsys):
    """(A PTP's shortest motion is ``flexarm plan --motion M --minimise-time`` or the node's
    task; the LIN branch of ``flexarm plan --task`` runs in docs/BENCHMARKS.md's command.)"""
    import yaml

    from flexarm_ros.cli import main

    path = tmp_path / "ptp.yaml"
    path.write_text(yaml.safe_dump({**LINE, "minimise_time": True, "motions": [
        {"type": "PTP", "goal": {"position": B.tolist()}}]}))
    with pytest.raises(SystemExit) as exc:
        main(["plan", "--task", str(path), "--n", "1", "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "minimise_time" in err[0], err
