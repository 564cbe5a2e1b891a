"""The simulator node on a plant (its ``plant`` parameter), and the bag as ``flexarm learn`` /
``flexarm identify`` read it.

Independent truth: the plant executed offline by the core (no ROS, no noise), the same
trajectory from the same rest. What the node published and recorded must be that truth plus
noise of exactly the plant's standard deviation (on P and on the drive positions), and the
bag's parameter snapshot must hold the plant's text, from which the same plant is rebuilt.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import rclpy
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from test_simulator_node import SUMMARIES, N, _json, _sampled, _simulator
from trajectory_msgs.msg import JointTrajectory

from flexarm_ros.description.motion import DRIVES
from flexarm_ros.description.spec import paper_config
from flexarm_ros.execution.plant import load_plant, plant_model, run_on_plant
from flexarm_ros.execution.recorded import bag_runs

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, only_bag, read_bag, spin_until

pytest_plugins = ["ros_helpers"]

PLANT = """description: test plant
flexible_links: {link3: {EI: 0.85, damping: 3.0}}
payload: {frame: P, mass: 3.37}
noise: {joint_position: 1.0e-3, end_point: 2.0e-3, seed: 4}
delay: 0.02
"""
HOLD = 1.0


def test_the_node_plays_the_plant_and_records_it(ros_context, tmp_path):
    bags = tmp_path / "bags"
    simulator = _simulator(ros_context, bags, plant=PLANT, hold_time=HOLD)
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, simulator, probe)
    tracking = Inbox(probe, String, "/simulator/tracking_summary", SUMMARIES)
    pub = probe.create_publisher(JointTrajectory, "/flexarm/trajectory", QoSProfile(depth=10))
    try:
        spin_until(executor, lambda: pub.get_subscription_count() >= 1, 10, "matching")
        pub.publish(_sampled(20.0, duration=2.0))
        spin_until(executor, lambda: any(s["status"] == "completed" for s in _json(tracking)),
                   60, "the trajectory's completion")
    finally:
        simulator.destroy_node()
        probe.destroy_node()
    bag = only_bag(bags, "simulator")
    params = json.loads(read_bag(bag)["/simulator/parameters"][0].data)
    assert params["plant"] == PLANT
    plant = load_plant(params["plant_description"])  # the snapshot rebuilds the plant
    assert plant.links == load_plant(PLANT).links and plant.delay == 0.02
    [run] = bag_runs(bag, DRIVES)
    m = run.measurement
    model = plant_model(paper_config().with_flexible(n=N), plant)
    truth = run_on_plant(model, plant, run.trajectory, HOLD).truth
    assert m.t[-1] == pytest.approx(run.trajectory.duration + HOLD, abs=0.021)
    at = lambda a: np.column_stack([np.interp(m.t, truth.t, c) for c in a.T])
    for measured, true, sigma in ((m.P, truth.P, 2e-3), (m.theta, truth.theta, 1e-3)):
        e = measured - at(true)
        assert np.std(e) == pytest.approx(sigma, rel=0.1), np.std(e)  # 150 samples x 3 / x 6
        assert abs(np.mean(e)) < 4 * sigma / np.sqrt(e.size)
    # the delay: the drives start moving 20 ms after the command (truth), and the noise-free
    # efforts are the plant's (3.37 kg more at P than the spec: theta2 holds more)
    start = truth.theta[:, 0] != truth.theta[0, 0]
    assert truth.t[np.argmax(start)] == pytest.approx(0.02 + truth.t[1], abs=1e-9)
    assert np.allclose(m.efforts, at(truth.moments), atol=1e-6)
