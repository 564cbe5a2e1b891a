"""The memory budget per request (issue 24, :mod:`flexarm_ros.planner.budget`): requests that
would pass it -- a 1e3 s task, a 1e4 s goal, a filter-mode trajectory of 20 000 points over
1e4 s, a 1e6 s simulation -- are refused in one line naming the bound before anything is
simulated (counted: no integration, no static compensation ran); an accepted request whose
estimate is just under its budget stays within it (tracemalloc's peak of its allocations); a
task's motion count and hold are bounded."""

from __future__ import annotations

import sys
import tracemalloc
from dataclasses import replace

import numpy as np
import pytest
import yaml

import flexarm_ros.planner.path_compensation as path_compensation
from flexarm_ros.cli import main
from flexarm_ros.description.motion import parse_motion
from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model
from flexarm_ros.nodes.parameters import settings_from
from flexarm_ros.nodes.plan_requests import PlanRequest, run_request
from flexarm_ros.planner import plan
from flexarm_ros.planner.budget import plan_memory
from flexarm_ros.planner.path_compensation import compensate_trajectory
from flexarm_ros.planner.settings import corrected_drives, settings_with_overrides
from flexarm_ros.planner.tasks import TaskError, parse_task
from flexarm_ros.trajectory import JointTrajectory

NODE_VALUES = {"method": "", "preset": "full", "knots": 0, "max_evaluations": 0,
               "sample_rate": 0, "max_velocity": 0, "max_acceleration": 0, "drives": "",
               "memory_budget": 1e9}


@pytest.fixture
def no_work(monkeypatch):
    """Count integrations and static compensations: a refusal must come before any."""
    calls = []
    modules = [sys.modules[m] for m in ("flexarm_ros.planner.problem", "flexarm_ros.model.simulate")]
    real = modules[1].simulate_drives

    def counted(*args, **kwargs):
        calls.append("simulate")
        return real(*args, **kwargs)

    def static(*args, **kwargs):
        calls.append("static compensation")
        raise AssertionError("static compensation ran")

    for module in modules:
        monkeypatch.setattr(module, "simulate_drives", counted)
    monkeypatch.setattr(path_compensation, "static_offsets", static)
    return calls


def _goal(duration: float):
    return parse_motion({"duration": duration, "drives": {"theta1": {"end": 90},
                                                          "theta2": 45, "theta4y": 135}})


def test_a_1e4_s_goal_is_refused_by_the_budget_before_any_simulation(no_work):
    model = build_model(load_manipulator(None))
    req = PlanRequest(model, _goal(1e4), "goal", settings_from(NODE_VALUES), "goal")
    with pytest.raises(ConfigError) as err:
        run_request(req, lambda *a: None, lambda text: None)
    line = str(err.value)
    assert "\n" not in line and "memory budget 1000 MB (memory_budget)" in line
    assert "10000 s" in line and no_work == []


def test_a_filter_trajectory_of_20000_points_over_1e4_s_is_refused(no_work):
    model = build_model(load_manipulator(None))
    t = np.linspace(0.0, 1e4, 20_000)
    pos = np.tile(np.radians([0.0, 60.0, -30.0, 0.0, 120.0, 0.0]), (t.size, 1))
    pos[:, 0] += np.radians(30.0) * (1 - np.cos(np.pi * t / 1e4)) / 2  # at rest at both ends
    vel = np.zeros_like(pos)
    vel[:, 0] = np.radians(30.0) * np.pi / 2e4 * np.sin(np.pi * t / 1e4)
    vel[[0, -1]] = 0.0
    traj = JointTrajectory(t, pos, vel, np.zeros_like(pos), np.zeros_like(pos),
                           model.drive_names)
    with pytest.raises(ConfigError, match=r"plan: needs about .* more than the memory budget "
                                          r"1000 MB \(memory_budget\).*10000 s"):
        compensate_trajectory(model, traj, hold=2.0, settings=replace(
            path_compensation.TASK_SETTINGS, memory_budget=1e9))
    assert no_work == []


def test_a_1e3_s_task_is_refused_in_one_line_by_the_cli(tmp_path, capsys, no_work):
    task = tmp_path / "long.yaml"
    task.write_text(yaml.safe_dump({
        "start": {"position": [2.3, -0.5, 1.8]},
        "motions": [{"type": "LIN", "goal": {"position": [2.3, 0.5, 1.8]}, "duration": 1e3}],
        "hold": 2.0}))
    with pytest.raises(SystemExit) as exit_:
        main(["plan", "--task", str(task), "--out", str(tmp_path / "p")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "memory_budget" in err[0] and "1000 s" in err[0]
    assert "static compensation" not in no_work


def test_a_1e6_s_simulation_is_refused_by_the_cli(capsys, no_work):
    with pytest.raises(SystemExit) as exit_:
        main(["simulate", "--duration", "1e6"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("flexarm: error: simulate: needs about") and "--memory-budget" in err
    assert no_work == []


def test_task_motions_and_hold_are_bounded():
    base = {"start": {"position": [2.3, -0.5, 1.8]}, "hold": 2.0,
            "motions": [{"type": "LIN", "goal": {"position": [2.3, 0.5, 1.8]}}]}
    parse_task(base)
    with pytest.raises(TaskError, match=r"task.motions: 101 commands exceed 100"):
        parse_task({**base, "motions": base["motions"] * 101})
    with pytest.raises(TaskError, match=r"task.hold: 100000 s exceeds 10000 s"):
        parse_task({**base, "hold": 1e5})
    with pytest.raises(TaskError, match=r"task.motions\[0\].duration: 100000 s exceeds"):
        parse_task({**base, "motions": [{**base["motions"][0], "duration": 1e5}]})


def test_an_accepted_request_stays_within_its_budget():
    """The budget set just above the estimate of a real plan: accepted, and the peak of what it
    allocates (tracemalloc, numpy's arrays included) stays below it."""
    model = build_model(load_manipulator(None).with_flexible(n=1))
    motion = _goal(2.0)
    settings = settings_with_overrides("full", {"max_evaluations": 30, "knots": 4})
    settings = replace(settings, drives=corrected_drives(model, settings))
    estimate = plan_memory(model, settings, motion.duration).total
    plan(model, motion, replace(settings, max_evaluations=1))  # compile and warm the kernels
    tracemalloc.start()
    try:
        plan(model, motion, replace(settings, memory_budget=1.01 * estimate))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak <= 1.01 * estimate
    with pytest.raises(ConfigError, match="memory_budget"):
        plan(model, motion, replace(settings, memory_budget=0.99 * estimate))
