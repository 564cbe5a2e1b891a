"""The drives' limits (``RfeModel.limits``, :mod:`flexarm_ros.description.limits`) against a
third-party URDF reader (yourdfpy), and the one limits check (``check_limits``) against
trajectories built to break exactly one limit each."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_ros.description.limits import DriveLimits
from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.validation import check_limits
from flexarm_ros.model import build_model
from flexarm_ros.trajectory import JointTrajectory, TrajectoryError

ROBOTS = ("paper_arm", "spin_up_beam", "two_flexible_links", "ur5_flexible")


def _expected(joint) -> tuple[float, float, float, float]:
    """lower, upper, velocity, effort as the URDF spec reads a joint (yourdfpy's fields)."""
    lim = joint.limit
    lo = -math.inf if lim is None or lim.lower is None else lim.lower
    hi = math.inf if lim is None or lim.upper is None else lim.upper
    if joint.type == "continuous" or (lo == 0 and hi == 0):
        lo, hi = -math.inf, math.inf
    vel = lim.velocity if lim is not None and lim.velocity else math.inf
    eff = lim.effort if lim is not None and lim.effort else math.inf
    return lo, hi, vel, eff


@pytest.mark.parametrize("robot", ROBOTS)
def test_model_limits_are_the_urdf_limits_read_by_yourdfpy(robot, tmp_path):
    yourdfpy = pytest.importorskip("yourdfpy")
    try:
        cfg = load_manipulator(default_config_dir() / "robots" / robot / "flexible.yaml")
    except ConfigError as err:  # e.g. the UR5's description package not installed
        pytest.skip(str(err))
    model = build_model(cfg)
    path = tmp_path / "robot.urdf"
    path.write_text(cfg.urdf)
    reader = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False,
                                build_scene_graph=False)
    lim = model.limits
    assert lim.names == model.drive_names
    for k, name in enumerate(model.drive_names):
        joint = reader.joint_map[name]
        lo, hi, vel, eff = _expected(joint)
        assert (lim.lower[k], lim.upper[k], lim.velocity[k], lim.effort[k]) == (lo, hi, vel, eff)
        assert lim.acceleration[k] == math.inf  # a URDF has none; the settings add them
        assert lim.unit(k) == ("m" if joint.type == "prismatic" else "rad")


def _rest_to_rest(names, lower, upper, duration=2.0, k=201):
    """A quintic rest-to-rest move of every drive from ``lower`` to ``upper`` (exact
    derivatives: peak velocity 15/8 d/T, peak acceleration 10/sqrt(3) d/T^2)."""
    t = np.linspace(0.0, duration, k)
    s = t / duration
    d = np.asarray(upper) - np.asarray(lower)
    pos = np.asarray(lower) + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, d)
    vel = np.outer((30 * s**2 - 60 * s**3 + 30 * s**4) / duration, d)
    acc = np.outer((60 * s - 180 * s**2 + 120 * s**3) / duration**2, d)
    return JointTrajectory(t, pos, vel, acc, np.zeros_like(pos), tuple(names))


def test_each_limit_is_checked_and_named_with_its_unit():
    names, prismatic = ("lift", "yaw"), ("lift",)
    base = DriveLimits(names, (0.0, -1.0), (0.5, 1.0), (1.0, 1.5), (math.inf, math.inf),
                       (100.0, 10.0), prismatic)
    ok = _rest_to_rest(names, (0.0, -1.0), (0.5, 1.0))  # peak 0.46875 m/s, 1.875 rad/s
    with pytest.raises(TrajectoryError, match=r"velocity of joint yaw .*: 1\.875 rad/s .*"
                                              r"\[-1\.5, 1\.5\] rad/s"):
        check_limits(ok, base)
    narrower = base.with_rates(velocity=(2.0, 1.0))
    assert narrower.velocity.tolist() == [1.0, 1.0]  # the narrower of URDF and configured
    fine = DriveLimits(names, base.lower, base.upper, (1.0, 2.0), base.acceleration, base.effort,
                       prismatic)
    check_limits(ok, fine)
    peak_acc = 10 / math.sqrt(3) * 0.5 / 4.0  # lift: 0.72 m/s^2
    with pytest.raises(TrajectoryError, match=r"acceleration of joint lift .* m/s\^2"):
        check_limits(ok, fine.with_rates(acceleration=(0.99 * peak_acc, math.inf)))
    check_limits(ok, fine.with_rates(acceleration=(1.01 * peak_acc, math.inf)))
    beyond = _rest_to_rest(names, (0.0, -1.0), (0.5 + 1e-3, 1.0))  # the lift 1 mm too far
    with pytest.raises(TrajectoryError, match=r"position of joint lift .*0\.501 m is outside "
                                              r"the limits \[0, 0\.5\] m"):
        check_limits(beyond, fine)
    efforts = ok.efforts.copy()
    efforts[50, 0] = -100.5  # N, beyond <limit effort="100">
    pushed = JointTrajectory(ok.t, ok.positions, ok.velocities, ok.accelerations, efforts, names)
    with pytest.raises(TrajectoryError, match=r"effort of joint lift at t = 0\.5 s \(point 50\)"
                                              r": -100\.5 N is outside"):
        check_limits(pushed, fine)


def test_positions_between_the_points_and_columns_in_any_order():
    names = ("a", "b")
    lim = DriveLimits(names, (-1.0, -1.0), (1.0, 1.0), (math.inf,) * 2, (math.inf,) * 2,
                      (math.inf,) * 2)
    t = np.array([0.0, 1.0])
    pos = np.array([[0.0, 0.99], [0.0, 0.99]])  # both points inside ...
    vel = np.array([[0.0, 0.5], [0.0, 0.0]])  # ... the quintic overshoots between them
    traj = JointTrajectory(t, pos, vel, np.zeros_like(pos), np.zeros_like(pos), names)
    with pytest.raises(TrajectoryError, match=r"position of joint b .*between points 0 and 1"):
        check_limits(traj, lim)
    with pytest.raises(TrajectoryError, match="joint b"):  # the trajectory's columns reordered
        check_limits(traj.reordered(("b", "a")), lim)
