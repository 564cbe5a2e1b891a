"""``flexarm ros ...`` against a live rclpy peer, and the README's ros2cli task line as ros2cli
parses it.

Truth: what the peer node received or holds (its own callbacks and parameters), the shipped task
file's bytes, ``csv`` reading of the trajectory file; for the README line, bash expanding it and
``yaml.safe_load`` (what ``ros2 topic pub`` calls on its ``values`` argument) giving back the file.
"""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from rcl_interfaces.msg import SetParametersResult
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import Inbox, executor_for, spin_until
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

pytest_plugins = ["ros_helpers"]

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "config" / "tasks" / "circ.yaml"


class Peer:
    """A node with what the README's commands talk to: a Trigger service, a String and a
    JointTrajectory subscription, a parameter with a refusing rule, a latched publisher."""

    def __init__(self, context) -> None:
        import rclpy

        self.node = rclpy.create_node("peer", context=context)
        self.calls = 0
        self.node.create_service(Trigger, "/peer/replan", self._replan)
        self.tasks = Inbox(self.node, String, "/peer/task")
        self.trajectories = Inbox(self.node, JointTrajectoryMsg, "/peer/rigid_trajectory")
        self.node.declare_parameter("n", 5)
        self.node.add_on_set_parameters_callback(self._check)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_publisher(String, "/peer/plan_summary", latched).publish(
            String(data='{"status": "done"}'))
        self.executor = executor_for(context, self.node)

    def _replan(self, _req, res):
        self.calls += 1
        res.success, res.message = True, f"plan {self.calls} queued"
        return res

    @staticmethod
    def _check(params):
        for p in params:
            if p.name == "n" and p.value < 0:
                return SetParametersResult(successful=False, reason="n: must be >= 0")
        return SetParametersResult(successful=True)

    def run(self, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
        """``flexarm ros ARGS`` as a process, spinning the peer meanwhile."""
        proc = subprocess.Popen([sys.executable, "-m", "flexarm_ros.cli", "ros", *args],
                                cwd=ROOT, env=dict(os.environ), text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        spin_until(self.executor, lambda: proc.poll() is not None, timeout,
                   f"flexarm ros {' '.join(args)}")
        out, err = proc.communicate()
        return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


@pytest.fixture
def peer(ros_context):
    p = Peer(ros_context)
    try:
        yield p
    finally:
        p.node.destroy_node()


def test_call_pub_param_echo_reach_the_peer(peer, tmp_path):
    r = peer.run("call", "/peer/replan", "std_srvs/srv/Trigger")
    assert r.returncode == 0, r.stderr
    assert yaml.safe_load(r.stdout) == {"success": True, "message": "plan 1 queued"}
    assert peer.calls == 1

    r = peer.run("pub", "/peer/task", "std_msgs/String", "--file", str(TASK))
    assert r.returncode == 0, r.stderr
    spin_until(peer.executor, lambda: peer.tasks.messages, 10, "the task")
    assert peer.tasks.messages[-1].data == TASK.read_text()

    r = peer.run("pub", "/peer/task", "std_msgs/msg/String", "{data: 'kind: ptp'}")
    assert r.returncode == 0, r.stderr
    spin_until(peer.executor, lambda: len(peer.tasks.messages) == 2, 10, "the inline task")
    assert peer.tasks.messages[-1].data == "kind: ptp"

    csv_path = tmp_path / "trajectory.csv"
    t = np.linspace(0.0, 1.0, 11)
    names = ["a", "b"]
    with open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s"] + [f"{j}_{k}" for k in ("pos_rad", "vel_rad_s", "acc_rad_s2", "effort_Nm")
                              for j in names])
        for tk in t:
            s = tk * tk * (3 - 2 * tk)
            w.writerow([tk, s, -s, 6 * tk * (1 - tk), -6 * tk * (1 - tk), 6 - 12 * tk,
                        12 * tk - 6, 1.0, 2.0])
    r = peer.run("pub", "/peer/rigid_trajectory", "trajectory_msgs/msg/JointTrajectory",
                 "--file", str(csv_path))
    assert r.returncode == 0, r.stderr
    spin_until(peer.executor, lambda: peer.trajectories.messages, 10, "the trajectory")
    msg = peer.trajectories.messages[-1]
    assert list(msg.joint_names) == names and len(msg.points) == len(t)
    rows = list(csv.reader(open(csv_path)))[1:]
    for point, row in zip(msg.points, rows):
        stamp = point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
        assert stamp == pytest.approx(float(row[0]), abs=1e-9)
        assert list(point.positions) == pytest.approx([float(row[1]), float(row[2])])
        assert list(point.effort) == []  # a rigid trajectory for filter mode: no effort

    r = peer.run("param", "set", "/peer", "n", "7")
    assert r.returncode == 0, r.stderr
    assert peer.node.get_parameter("n").value == 7
    r = peer.run("param", "set", "peer", "n", "-1")
    assert r.returncode == 1 and "n: must be >= 0" in r.stderr
    assert peer.node.get_parameter("n").value == 7
    r = peer.run("param", "get", "peer", "n")
    assert r.returncode == 0 and yaml.safe_load(r.stdout) == 7

    r = peer.run("echo", "/peer/plan_summary")  # latched, published before this process started
    assert r.returncode == 0, r.stderr
    assert yaml.safe_load(r.stdout) == {"data": '{"status": "done"}'}


def test_bad_input_is_one_line_naming_the_field(peer):
    cases = {
        ("pub", "/peer/task", "std_msgs/String", "{dat: x}"): "dat",
        ("pub", "/peer/task", "std_msgs/Strin", "{data: x}"): "std_msgs/Strin",
        ("pub", "/peer/task", "std_msgs/String", "{data: 3"): "VALUES",
        ("call", "/peer/nobody", "std_srvs/srv/Trigger", "--timeout", "1"): "/peer/nobody",
        ("pub", "/peer/task", "std_msgs/String", "--file", "/nonexistent.yaml"): "--file",
    }
    for args, field in cases.items():
        r = peer.run(*args)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and field in lines[0], (args, r.stderr)
    assert peer.tasks.messages == [] and peer.calls == 0


def _readme_ros2cli_task_line() -> str:
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", text, re.S)
    for block in blocks:
        m = re.search(r'^ros2 topic pub --once /planner/task std_msgs/String (".*?")\s*(#.*)?$',
                      block, re.S | re.M)
        if m:
            return m.group(1)
    raise AssertionError("the README has no `ros2 topic pub --once /planner/task` line")


def test_the_readmes_ros2cli_task_line_survives_yaml_safe_load():
    """ros2cli's ``topic pub`` runs ``yaml.safe_load`` on its values argument: the README's
    argument, expanded by bash in the repository root, must give back the task file itself."""
    argument = _readme_ros2cli_task_line()
    expanded = subprocess.run(["bash", "-c", f"printf %s {argument}"], cwd=ROOT, text=True,
                              capture_output=True, check=True).stdout
    values = yaml.safe_load(expanded)
    assert isinstance(values, dict) and set(values) == {"data"}
    assert values["data"].rstrip("\n") == TASK.read_text().rstrip("\n")
    assert yaml.safe_load(values["data"]) == yaml.safe_load(TASK.read_text())


def test_run_names_a_node_of_this_package():
    r = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "ros", "run", "planner", "--help"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "manipulator_config" in r.stdout, r.stderr
