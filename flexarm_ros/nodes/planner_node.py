"""The ``planner`` node: plans compensated drive trajectories and publishes them, latched.

``ros2 run flexarm_ros planner [--ros-args --params-file config/planner.yaml -p name:=value]``

Plans (``flexarm_ros.planner.plan``, 1-5 s) run in a background thread, never in the executor,
and log a progress line about once a second. Each finished plan publishes

* the compensated trajectory on ``trajectory_topic`` and the uncompensated (nominal) one on
  ``nominal_topic``, both ``trajectory_msgs/JointTrajectory``, latched (reliable, transient
  local, depth 1), header.stamp zero, positions/velocities/accelerations/effort (feedforward
  drive moments) for the six drives;
* a summary (``std_msgs/String``, JSON; latched) on ``~/plan_summary`` and one log line: motion,
  objective before/after, reduction, evaluations, wall time. A failed plan publishes
  ``{"ok": false, "error": ...}``.

Re-planning: the ``~/replan`` service (``std_srvs/Trigger``) plans the motion and settings of
the *current* parameters (change them first with the parameter API; invalid values are refused
at set time); it answers at once "planning started" or "already planning". The ``~/goal`` topic
(``std_msgs/String`` holding a YAML or JSON motion mapping as in ``config/motions/*.yaml``,
angles in degrees) plans that motion with the current settings. A goal that does not parse, or
arrives while planning, is rejected: a logged reason and a JSON ``{"reason", "source",
"data"}`` on ``~/rejections``. Everything is recorded (:mod:`flexarm_ros.nodes.recording`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

from flexarm_ros.config import ConfigError, ManipulatorConfig, Motion
from flexarm_ros.model import build_model
from flexarm_ros.nodes.lifecycle import run_node
from flexarm_ros.nodes.messages import to_json, trajectory_to_msg
from flexarm_ros.nodes.motions import motion_from, motion_from_text
from flexarm_ros.nodes.parameters import Param, declare, manipulator_from, settings_from
from flexarm_ros.nodes.recording import LATCHED, NodeRecorder
from flexarm_ros.planner import PlanResult, PlanSettings, plan

PARAMETERS = (
    Param("manipulator_config", "", "manipulator YAML file; '' = the shipped config/manipulator.yaml"),
    Param("n", -1, "number of spring-damping elements of link 3; -1 = the manipulator file's",
          low=-1, high=200),
    Param("variant", "", "'nonlinear' or 'linear' model of link 3; '' = the manipulator file's"),
    Param("motion_file", "", "motion YAML (angles in degrees); '' = the paper's motion given by "
          "theta1_start_deg .. duration"),
    Param("theta1_start_deg", 0.0, "column angle at the start (deg; when motion_file is '')"),
    Param("theta1_end_deg", 90.0, "column angle at the end (deg; when motion_file is '')"),
    Param("theta2_start_deg", 45.0, "link-2 angle at the start (deg; when motion_file is '')"),
    Param("theta2_end_deg", 50.0, "link-2 angle at the end (deg; when motion_file is '')"),
    Param("duration", 5.0, "motion time t_k in s (when motion_file is '')", low=1e-3, high=1e4),
    Param("preset", "full", "planner formulation: 'full' (drives 1-3, rest-to-rest, 3D error and "
          "residual vibration, least squares) or 'paper' (section 3; its spline jumps the drive "
          "velocity at t0)"),
    Param("method", "", "'nelder-mead' or 'least-squares'; '' = the preset's"),
    Param("knots", 0, "decisive values per corrected drive (n3 >= 2); 0 = the preset's",
          low=0, high=100),
    Param("max_evaluations", 0, "simulations the optimiser may run; 0 = the preset's",
          low=0, high=10_000_000),
    Param("sample_rate", 100.0, "sample rate of the published trajectory in Hz; 0 = the preset's",
          low=0.0, high=10_000.0),
    Param("max_velocity", 0.0, "drive velocity limit in rad/s; 0 = the preset's", low=0.0, high=1e6),
    Param("max_acceleration", 0.0, "drive acceleration limit in rad/s^2; 0 = the preset's",
          low=0.0, high=1e9),
    Param("trajectory_topic", "/flexarm/trajectory", "compensated trajectory (latched)",
          read_only=True),
    Param("nominal_topic", "/flexarm/nominal_trajectory", "uncompensated trajectory (latched)",
          read_only=True),
    Param("bag_dir", "bags", "directory for this run's bag; '' = do not record", read_only=True),
    Param("plan_on_start", True, "plan the parameters' motion once at start", read_only=True),
)


class PlanCancelledError(Exception):
    """Raised from the progress callback to stop a plan when the node shuts down."""


@dataclass(frozen=True)
class PlanRequest:
    """Everything one plan needs, fixed when it is requested."""

    cfg: ManipulatorConfig
    motion: Motion
    label: str
    settings: PlanSettings
    source: str


class PlannerNode(Node):
    """Plans in a background thread; publishes latched trajectories and summaries."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters, wire publishers, the goal subscription, the replan service and
        (with ``plan_on_start``) a one-shot timer that starts the first plan once spinning.
        ``kwargs`` go to :class:`rclpy.node.Node` (e.g. ``context``, ``parameter_overrides``)."""
        super().__init__("planner", **kwargs)
        declare(self, PARAMETERS)
        self._request(self._values(), "check")  # fail at start on bad parameters
        self.add_on_set_parameters_callback(self._check_parameters)
        self._lock = threading.Lock()
        self._busy = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._plans = 0
        self.recorder = NodeRecorder(self, self.get_parameter("bag_dir").value)
        rec = self.recorder
        self._trajectory_pub = rec.publisher(
            JointTrajectoryMsg, self.get_parameter("trajectory_topic").value, LATCHED)
        self._nominal_pub = rec.publisher(
            JointTrajectoryMsg, self.get_parameter("nominal_topic").value, LATCHED)
        self._summary_pub = rec.publisher(String, "~/plan_summary", LATCHED)
        self._rejection_pub = rec.publisher(String, "~/rejections", QoSProfile(depth=10))
        rec.subscription(String, "~/goal", self._on_goal, QoSProfile(depth=10))
        self.create_service(Trigger, "~/replan", self._on_replan)
        self._start_timer = None
        if self.get_parameter("plan_on_start").value:
            self._start_timer = self.create_timer(0.0, self._on_start)

    # -- parameters ------------------------------------------------------------------------
    def _values(self, changes: list[Parameter] | None = None) -> dict[str, Any]:
        """Current parameter values, with ``changes`` (a pending set) applied."""
        values = {p.name: self.get_parameter(p.name).value for p in PARAMETERS}
        values.update({p.name: p.value for p in changes or [] if p.name in values})
        return values

    def _request(self, values: dict[str, Any], source: str, motion: Motion | None = None,
                 label: str = "") -> PlanRequest:
        """Build (and so validate) a plan request; raises ConfigError naming the parameter."""
        if motion is None:
            motion, label = motion_from(values)
        return PlanRequest(manipulator_from(values), motion, label, settings_from(values), source)

    def _check_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a change that would make the next plan fail to set up."""
        try:
            self._request(self._values(params), "check")
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    # -- requests --------------------------------------------------------------------------
    def _on_start(self) -> None:
        """One-shot: the first plan (``plan_on_start``), once the node spins."""
        self._start_timer.cancel()
        try:
            self._start_plan(self._request(self._values(), "start"))
        except ConfigError as err:  # e.g. the motion file vanished since the start check
            self.get_logger().error(f"no plan at start: {err}")

    def _on_replan(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """``~/replan``: start a plan of the current parameters; answer at once."""
        try:
            req = self._request(self._values(), "replan")
        except ConfigError as err:
            response.success, response.message = False, f"invalid parameters: {err}"
            return response
        started = self._start_plan(req)
        response.success = started
        response.message = "planning started" if started else "already planning"
        return response

    def _on_goal(self, msg: String) -> None:
        """``~/goal``: plan the motion in the message (YAML/JSON), or reject it."""
        try:
            motion, label = motion_from_text(msg.data)
            req = self._request(self._values(), "goal", motion, label)
        except ConfigError as err:
            self._reject(str(err), msg.data)
            return
        if not self._start_plan(req):
            self._reject("already planning; send the goal again when ~/plan_summary arrives",
                         msg.data)

    def _reject(self, reason: str, data: str) -> None:
        """Log a rejected goal and publish the reason on ``~/rejections``."""
        self.get_logger().warning(f"goal rejected: {reason}")
        self._rejection_pub.publish(String(data=to_json(
            {"reason": reason, "source": "goal", "data": data[:2000]})))

    # -- planning (background thread) --------------------------------------------------------
    def _start_plan(self, req: PlanRequest) -> bool:
        """Start ``req`` in a background thread unless a plan is running."""
        with self._lock:
            if self._busy or self._stop.is_set():
                return False
            self._busy = True
            self._plans += 1
            number = self._plans
        self.get_logger().info(f"plan {number} ({req.source}) started: {req.label}")
        self._thread = threading.Thread(target=self._run, args=(req, number), daemon=True,
                                        name=f"plan-{number}")
        self._thread.start()
        return True

    def _progress(self, label: str) -> Any:
        """The progress callback for plan(): logs, and aborts the plan at shutdown."""
        def report(evaluation: int, best: float, elapsed: float) -> None:
            if self._stop.is_set():
                raise PlanCancelledError
            self.get_logger().info(
                f"planning {label}: evaluation {evaluation}, best F {best:.4g}, {elapsed:.1f} s")
        return report

    def _run(self, req: PlanRequest, number: int) -> None:
        """Body of the planning thread: plan, publish; a failure is logged and summarised."""
        try:
            result = plan(build_model(req.cfg), req.motion, req.settings,
                          progress=self._progress(req.label))
            if not self._stop.is_set():
                self._publish(req, number, result)
        except PlanCancelledError:
            pass
        except Exception as err:  # a failed plan must not kill the node
            if self._stop.is_set():  # shutting down: publishing may fail, nobody listens
                return
            self.get_logger().error(f"plan {number} ({req.source}) failed: {err}")
            self._summary_pub.publish(String(data=to_json(
                {"plan": number, "ok": False, "source": req.source, "motion": req.label,
                 "error": str(err)})))
        finally:
            self._done(number)

    def _done(self, number: int) -> None:
        """Plan ``number`` no longer blocks new plans (a no-op once a newer plan started)."""
        with self._lock:
            if self._plans == number:
                self._busy = False

    def _publish(self, req: PlanRequest, number: int, result: PlanResult) -> None:
        """Publish the trajectories, then log and publish the summary."""
        # the nominal first: a simulator pairs the trajectory with the latest nominal
        self._nominal_pub.publish(trajectory_to_msg(result.nominal_trajectory))
        self._trajectory_pub.publish(trajectory_to_msg(result.trajectory))
        self._done(number)  # before the summary: whoever waits for it may re-plan at once
        summary = result.summary()
        self.get_logger().info(
            f"plan {number} ({req.source}) done: {req.label}: objective {summary['objective']} "
            f"F {result.objective_before:.4g} -> {result.objective_after:.4g} "
            f"({summary['reduction_percent']:.1f} % reduction), {result.evaluations} evaluations, "
            f"{result.wall_time:.2f} s")
        summary.update({"plan": number, "ok": True, "source": req.source, "motion": req.label,
                        "duration_s": result.trajectory.duration,
                        "points": len(result.trajectory.t),
                        "trajectory_topic": self._trajectory_pub.topic,
                        "nominal_topic": self._nominal_pub.topic})
        self._summary_pub.publish(String(data=to_json(summary)))

    # -- shutdown --------------------------------------------------------------------------
    def destroy_node(self) -> None:
        """Stop a running plan (at its next progress report), close the bag, destroy."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self.recorder.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run the planner node until Ctrl-C / SIGTERM / external shutdown; exit 2 on bad
    parameters."""
    run_node("planner", __doc__, PARAMETERS, PlannerNode, args)


if __name__ == "__main__":
    main()
