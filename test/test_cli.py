"""The ``flexarm`` command line: model JSON, simulate CSV, errors as one line and non-zero exit."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import pytest

from flexarm_ros.cli import main


def test_model_json_lists_bodies_and_flexible_coordinates(capsys):
    assert main(["model", "--n", "4", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [b["name"] for b in data["bodies"]][:3] == ["column", "link2", "link3"]  # link3: rfe 0
    assert len(data["bodies"]) == 2 + 5 + 3  # column, link2, 5 rfes, wrist_z, wrist_y, link4
    assert len(data["flexible_coordinates"]) == 12
    assert all(f["stiffness"] > 0 for f in data["flexible_coordinates"])


def test_simulate_writes_csv_with_units(tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert main(["simulate", "--n", "3", "--duration", "1.0", "--out", str(out)]) == 0
    summary = capsys.readouterr().out
    assert "max tip deflection" in summary and "wall" in summary
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 201
    assert float(rows[-1]["t_s"]) == pytest.approx(1.0)
    assert {"P_x_m", "r_P_rigid_m", "tip_defl_z_m", "M_theta2_Nm", "link3_sde3_phi2_rad"} <= set(rows[0])


@pytest.mark.parametrize("args", [["simulate", "--motion", "missing.yaml"],
                                  ["simulate", "--n", "-2"], ["model", "--variant", "cubic"]])
def test_errors_exit_nonzero_with_one_line(args):
    run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", *args], capture_output=True,
                         text=True)
    assert run.returncode != 0
    assert run.stderr.strip().splitlines()[-1].startswith(("flexarm: error:", "usage:")) or \
        "error" in run.stderr.strip().splitlines()[-1]


def test_simulate_and_model_take_any_robot(tmp_path, capsys):
    """--robot DIR (its flexible.yaml and motion.yaml), --robot URDF alone (every link rigid):
    columns and names are the URDF's joints and the flexible coordinates."""
    from flexarm_ros.description.paths import default_config_dir

    robot = default_config_dir() / "robots" / "two_flexible_links"
    out = tmp_path / "run.csv"
    assert main(["simulate", "--robot", str(robot), "--duration", "0.2", "--out", str(out)]) == 0
    header = next(csv.reader(out.open()))
    assert {"lift_rad", "M_lift_Nm", "M_elbow_Nm", "upper_arm_sde1_phi2_rad",
            "forearm_sde4_phi3_rad"} <= set(header)
    capsys.readouterr()
    assert main(["model", "--robot", str(robot / "arm.urdf"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["drives"] == ["lift", "yaw", "shoulder", "elbow"] and data["flexible_coordinates"] == []
    with pytest.raises(SystemExit):
        main(["model", "--robot", str(tmp_path / "missing.urdf")])


def test_plan_refuses_a_motion_beyond_the_urdf_joint_limits(tmp_path):
    """paper_arm.urdf limits theta2 to +-180 deg: a motion to 190 deg is refused before planning."""
    motion = tmp_path / "far.yaml"
    motion.write_text("duration: 2.0\ndrives: {theta2: {start: 45, end: 190}, theta4y: 135}\n")
    run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "plan", "--n", "1", "--motion",
                          str(motion), "--out", str(tmp_path / "plan")], capture_output=True,
                         text=True)
    assert run.returncode == 2
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("flexarm: error: --motion: position of joint theta2")
    assert "3.14159] rad" in last and not (tmp_path / "plan" / "result.json").exists()


def test_plan_refuses_a_motion_faster_than_the_presets_limits_and_names_the_fix(tmp_path):
    """The full preset limits the drives to 2 rad/s; a cycloid of 90 deg in 1 s peaks at
    2 (pi / 2) / 1 = pi rad/s (the cycloid's peak is twice the mean speed). Refused before the
    search (it once searched, then refused what it published), naming the options that fix it."""
    motion = tmp_path / "fast.yaml"
    motion.write_text("duration: 1.0\ndrives:\n  theta1: {law: cycloidal, start: 0, end: 90}\n"
                      "  theta2: 45\n  theta4y: 135\n")
    run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "plan", "--n", "1", "--preset",
                          "full", "--motion", str(motion), "--out", str(tmp_path / "plan")],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 2
    last = run.stderr.strip().splitlines()[-1]
    assert "--max-velocity" in last and "velocity of joint theta1" in last
    shown = float(last.split("velocity of joint theta1")[1].split(": ")[1].split(" rad/s")[0])
    assert shown == pytest.approx(math.pi, rel=1e-3)
    assert "evaluation" not in run.stderr and not (tmp_path / "plan" / "result.json").exists()


def _cli(args: list[str], cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flexarm_ros.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("robot, motion", [
    ("paper_arm", None),                                   # a robot by name
    ("config/robots/paper_arm", None),                     # the README's repository path
    ("config/robots/paper_arm", "config/motions/paper_180.yaml"),
    ("two_flexible_links", None),
])
def test_shipped_robots_and_motions_are_found_from_any_directory(tmp_path, robot, motion):
    """From a directory that is not the repository, robots and motions are found by name or by
    the README's paths in the shipped config; the paper arm's spec names its default motion."""
    args = ["simulate", "--robot", robot, "--n", "1", "--duration", "0.1"]
    run = _cli(args + (["--motion", motion] if motion else []), tmp_path)
    assert run.returncode == 0, run.stderr
    assert "max tip deflection" in run.stdout


def test_an_unknown_robot_name_lists_the_shipped_ones(tmp_path):
    run = _cli(["simulate", "--robot", "no_such_arm"], tmp_path)
    assert run.returncode == 2
    last = run.stderr.strip().splitlines()[-1]
    assert "--robot: 'no_such_arm'" in last and "paper_arm" in last and "ur5_flexible" in last


def test_plan_with_every_link_rigid_is_refused_before_any_work(tmp_path):
    """--n 0 once ran 701 evaluations on a rigid arm and crashed in numpy: nothing to compensate."""
    run = _cli(["plan", "--n", "0", "--out", str(tmp_path / "plan")], tmp_path)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines()[-1].startswith("flexarm: error: n: 0 leaves every link")
    assert "evaluation" not in run.stderr and not (tmp_path / "plan" / "result.json").exists()
