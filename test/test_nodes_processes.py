"""The installed ``planner`` and ``simulator`` executables as processes (what ``ros2 run`` starts).

They must be installed into this interpreter's prefix (``pip install --no-deps --force-reinstall
.`` puts the launchers into ``<prefix>/lib/flexarm_ros/``); the test is skipped otherwise. The
processes load the shipped parameter files plus fast overrides, find each other on the per-run
domain of ``conftest.py``, and a test subscriber sees the result. SIGINT (planner) and SIGTERM
(simulator) must end them with status 0 and leave complete bags that rosbags and mcap_ros2 read.

The first run after a reinstall compiles the numba kernels of the installed copy (~10-20 s);
later runs take a few seconds.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import String

from flexarm_ros.nodes.recording import LATCHED

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, only_bag, read_bag, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

PREFIX = Path(sys.prefix)
EXECUTABLES = PREFIX / "lib" / "flexarm_ros"
SHARED_CONFIG = PREFIX / "share" / "flexarm_ros" / "config"
STARTUP_TIMEOUT = 180.0  # s: a cold numba cache compiles the kernels first

pytestmark = pytest.mark.skipif(
    not all(os.access(EXECUTABLES / name, os.X_OK) for name in ("planner", "simulator")),
    reason=f"planner/simulator launchers not installed in {EXECUTABLES}; run "
           "`pip install --no-deps --force-reinstall .` first")


class Process:
    """One node process with its output in a log file."""

    def __init__(self, name: str, cwd: Path, params: dict[str, str]) -> None:
        self.name = name
        self.log = cwd / f"{name}.log"
        env = dict(os.environ, AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH") or str(PREFIX),
                   PYTHONUNBUFFERED="1")
        env.pop("PYTHONPATH", None)  # run the installed package, not the source tree
        args = [str(EXECUTABLES / name), "--ros-args",
                "--params-file", str(SHARED_CONFIG / f"{name}.yaml")]
        for key, value in params.items():
            args += ["-p", f"{key}:={value}"]
        with self.log.open("w") as out:
            self.popen = subprocess.Popen(args, cwd=cwd, env=env, stdout=out,
                                          stderr=subprocess.STDOUT, start_new_session=True)

    def output(self) -> str:
        return self.log.read_text(errors="replace")

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stop(self, signum: int, timeout: float = 30.0) -> int:
        """Send ``signum`` and wait for the exit status (killed after ``timeout``)."""
        if self.alive():
            self.popen.send_signal(signum)
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait(10)
            pytest.fail(f"{self.name} ignored signal {signum} for {timeout} s:\n{self.output()[-3000:]}")


def test_installed_nodes_talk_and_stop_cleanly_on_signals(ros_context, tmp_path):
    bags = tmp_path / "bags"
    simulator = Process("simulator", tmp_path, {"n": "3", "real_time_factor": "0.0",
                                                 "hold_time": "0.5", "bag_dir": str(bags)})
    planner = Process("planner", tmp_path, {"n": "3", "max_evaluations": "30",
                                             "bag_dir": str(bags)})
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, probe)
    tracking = Inbox(probe, String, "/simulator/tracking_summary", LATCHED)
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    poses = Inbox(probe, PoseStamped, "/simulator/end_effector_pose")
    try:
        spin_until(executor, lambda: len(tracking) or not (planner.alive() and simulator.alive()),
                   STARTUP_TIMEOUT, "the simulator's tracking summary of the planner's trajectory")
        for proc in (planner, simulator):
            assert proc.alive(), f"{proc.name} exited {proc.popen.returncode}:\n{proc.output()[-3000:]}"
        spin_until(executor, lambda: len(plans) > 0 and len(poses) > 0, 10, "plan summary and poses")
        # the nominal may reach the simulator after its fast run: the summary then comes again
        spin_until(executor, lambda: json.loads(tracking.last.data)["vs_nominal_path"] is not None, 10,
                   "the tracking summary against the nominal path")
        summary = json.loads(tracking.last.data)
        assert summary["status"] == "completed" and summary["vs_nominal_path"] is not None
        assert json.loads(plans.last.data)["ok"]
    finally:
        codes = {"planner": planner.stop(signal.SIGINT), "simulator": simulator.stop(signal.SIGTERM)}
        probe.destroy_node()
    for proc in (planner, simulator):
        assert codes[proc.name] == 0, f"{proc.name} exited {codes[proc.name]}:\n{proc.output()[-3000:]}"
        assert "Traceback" not in proc.output(), proc.output()[-3000:]

    planner_bag = read_bag(only_bag(bags, "planner"))
    assert len(planner_bag["/flexarm/trajectory"]) == len(planner_bag["/flexarm/nominal_trajectory"]) == 1
    assert json.loads(planner_bag["/planner/parameters"][0].data)["max_evaluations"] == 30
    assert any("done" in m.msg for m in planner_bag["/rosout"])
    sim_bag = read_bag(only_bag(bags, "simulator"))
    assert len(sim_bag["/flexarm/trajectory"]) == 1
    assert json.loads(sim_bag["/simulator/tracking_summary"][0].data) == summary
    assert len(sim_bag["/joint_states"]) == len(sim_bag["/clock"]) > 5.5 * 50
    params = json.loads(sim_bag["/simulator/parameters"][0].data)
    assert params["real_time_factor"] == 0.0 and params["publish_rate"] == 50.0  # file + overrides
