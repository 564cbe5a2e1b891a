"""The one limits check at every entry point (issues 19 and 24): ``flexarm simulate``, ``flexarm
plan``, the planner's publish path (whatever made the trajectory) and the planner node refuse a
trajectory beyond the URDF's limits, read here by urdf_parser_py from the shipped URDF; the full
preset on ``two_flexible_links`` keeps its prismatic lift within the URDF's [0, 0.5] m."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from urdf_parser_py.urdf import URDF

from flexarm_ros.cli import main
from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model
from flexarm_ros.nodes.parameters import settings_from
from flexarm_ros.nodes.plan_requests import PlanRequest, run_request
from flexarm_ros.planner.settings import PRESETS
from flexarm_ros.trajectory import JointTrajectory

ROBOTS = default_config_dir() / "robots"


def _urdf_limit(path, joint: str):
    """The ``<limit>`` of ``joint`` read by urdfdom's Python parser (independent of the model)."""
    robot = URDF.from_xml_string(path.read_bytes())
    return next(j for j in robot.joints if j.name == joint).limit


def _refused(argv: list[str], capsys) -> str:
    """Run the CLI; it must exit 2 with one line; that line."""
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_cli_simulate_refuses_positions_and_velocities_beyond_the_urdf(tmp_path, capsys):
    upper = _urdf_limit(ROBOTS / "paper_arm" / "paper_arm.urdf", "theta2").upper  # pi
    motion = tmp_path / "m.yaml"
    motion.write_text("duration: 2.0\ndrives: {theta2: {start: 45, end: 200}, theta4y: 135}\n")
    err = _refused(["simulate", "--n", "1", "--motion", str(motion)], capsys)
    assert "--motion: position of joint theta2" in err and f"{upper:.6g}] rad" in err
    velocity = _urdf_limit(ROBOTS / "paper_arm" / "paper_arm.urdf", "theta1").velocity  # 10
    motion.write_text("duration: 1.0\ndrives: {theta1: {end: 1000}, theta2: 45, theta4y: 135}\n")
    err = _refused(["simulate", "--n", "1", "--motion", str(motion)], capsys)
    assert "velocity of joint theta1" in err and f"{velocity:.6g}] rad/s" in err


def test_cli_plan_refuses_a_motion_beyond_the_limits_before_searching(tmp_path, capsys):
    motion = tmp_path / "m.yaml"
    motion.write_text("duration: 2.0\ndrives: {theta2: {start: 45, end: 200}, theta4y: 135}\n")
    err = _refused(["plan", "--n", "1", "--motion", str(motion), "--out", str(tmp_path / "p")],
                   capsys)
    assert err.startswith("flexarm: error: --motion: position of joint theta2")
    assert not (tmp_path / "p" / "result.json").exists()


def _beyond(model, drive: str, value: float) -> JointTrajectory:
    """A rest-to-rest move of ``drive`` to ``value`` over 2 s, the others still at 0.1."""
    t = np.linspace(0.0, 2.0, 201)
    s = t / 2.0
    pos = np.full((t.size, len(model.drive_names)), 0.1)
    k = model.drive_names.index(drive)
    pos[:, k] = 0.1 + (value - 0.1) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    vel = np.zeros_like(pos)
    vel[:, k] = (value - 0.1) * (30 * s**2 - 60 * s**3 + 30 * s**4) / 2.0
    acc = np.zeros_like(pos)
    acc[:, k] = (value - 0.1) * (60 * s - 180 * s**2 + 120 * s**3) / 4.0
    return JointTrajectory(t, pos, vel, acc, np.zeros_like(pos), model.drive_names)


def test_the_publish_path_refuses_whatever_made_the_trajectory():
    """Filter mode published theta2 at 3.676 rad, a learned model 5.12 rad: the check runs on
    the result of every kind of request, after the work and before anything is published."""
    model = build_model(load_manipulator(None).with_flexible(n=1))
    upper = _urdf_limit(ROBOTS / "paper_arm" / "paper_arm.urdf", "theta2").upper
    settings = PRESETS["full"]
    for value in (3.676, 5.12):
        made = SimpleNamespace(trajectory=_beyond(model, "theta2", value), settings=settings)
        req = PlanRequest(model, None, "filter", settings, "rigid_trajectory",
                          spatial=lambda m, progress, made=made: (made, {}))
        with pytest.raises(ConfigError, match=rf"refused to publish .*position of joint theta2 "
                                              rf".*: {value:.6g} rad .* {upper:.6g}\] rad"):
            run_request(req, lambda *a: None, lambda text: None)
    inside = SimpleNamespace(trajectory=_beyond(model, "theta2", 1.0), settings=settings)
    req = PlanRequest(model, None, "filter", settings, "rigid_trajectory",
                      spatial=lambda m, progress: (inside, {}))
    assert run_request(req, lambda *a: None, lambda text: None)[0] is inside


def test_the_planner_nodes_drives_parameter_is_the_cli_drives_option():
    values = {"method": "", "preset": "full", "knots": 0, "max_evaluations": 0, "sample_rate": 0,
              "max_velocity": 0, "max_acceleration": 0}
    assert settings_from({**values, "drives": "lift, elbow"}).drives == ("lift", "elbow")
    assert settings_from({**values, "drives": ""}).drives == PRESETS["full"].drives


def test_full_preset_on_two_flexible_links_keeps_the_lift_within_the_urdf(tmp_path, capsys):
    lift = _urdf_limit(ROBOTS / "two_flexible_links" / "arm.urdf", "lift")  # [0, 0.5] m
    out = tmp_path / "plan"
    assert main(["plan", "--robot", str(ROBOTS / "two_flexible_links"), "--preset", "full",
                 "--no-baseline", "--out", str(out)]) == 0
    rows = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    summary = json.loads((out / "result.json").read_text())
    traj_lift = rows["lift_pos_rad"]
    assert traj_lift.min() >= lift.lower - 1e-9 and traj_lift.max() <= lift.upper + 1e-9
    # and between the samples, as a controller interpolates (quintic through p, v, a)
    from flexarm_ros.trajectory import sample

    names = ("lift", "yaw", "shoulder", "elbow")
    cols = lambda kind, unit: np.column_stack([rows[f"{n}_{kind}_{unit}"] for n in names])
    traj = JointTrajectory(rows["t_s"], cols("pos", "rad"), cols("vel", "rad_s"),
                           cols("acc", "rad_s2"), cols("effort", "Nm"), names)
    dense = sample(traj, np.linspace(0.0, traj.duration, 40 * len(traj.t)))[0][:, 0]
    assert dense.min() >= lift.lower - 1e-9
    # and compensates as well as without the bound: the lift starts on its lower bound, which
    # the search keeps as a constraint (a penalty's kink there stalled it at 94 %, RMS 1.35 mm;
    # unbounded it reached 99.7 %, 0.3 mm), re-simulated step-converged
    assert summary["objective_after"] < 0.01 * summary["objective_before"]
    assert summary["metrics_after"]["rms_3d_error_m"] < 0.1e-3
    assert summary["metrics_after"]["step_change"] <= 0.01
