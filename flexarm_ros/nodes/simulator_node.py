"""The ``simulator`` node: executes joint trajectories on the RFE model of the flexible arm.

``ros2 run flexarm_ros simulator [--ros-args --params-file config/simulator.yaml -p name:=value]``

It plays the role of the arm plus its ``joint_trajectory_controller``:

* Subscribes ``trajectory_msgs/JointTrajectory`` on ``trajectory_topic``. With
  ``trajectory_qos: both`` (default) through two reliable subscriptions, one transient local
  (gets a latched trajectory published before the simulator started) and one volatile (the only
  kind a volatile publisher can talk to: a transient-local subscription is incompatible with a
  volatile publisher); a sample reaching both is handled once. A volatile publisher logs one
  "incompatible QoS" warning about the transient-local subscription; ``transient_local`` or
  ``volatile`` keep only one subscription.
* Validates every message (:func:`flexarm_ros.execution.validation.msg_to_trajectory`: joint names a
  permutation of the six drives, consistent lengths, strictly increasing times, finite values,
  ``max_duration``, ``max_velocity``/``max_acceleration``). A bad one is rejected: a logged
  reason and a JSON ``{"reason", ...}`` on ``~/rejections``; the node keeps running.
* Executes an accepted trajectory at once with the core (``simulate_drives``): the drives follow
  the trajectory (``sample()``, quintic Hermite like the controller), then stay at its last point
  for ``hold_time`` s; the flexible coordinates start from the static equilibrium for the first
  trajectory, and from the current flexible state for later ones. A new trajectory replaces the
  running one from the current instant (the running one is reported as ``preempted``).
* Publishes on a timer at ``publish_rate`` the state interpolated (linearly) in the precomputed
  run: ``/joint_states`` (drives + flexible coordinates ``model.flex_names``; efforts = drive
  moments, 0 for the flexible ones), ``~/end_effector_pose`` (P in ``base_frame``, identity
  orientation), ``~/reference_pose`` (P of the rigid arm at the same drive angles) and
  ``~/tip_deflection`` (end of link 3 minus its rigid position, in the undeformed link-3 frame
  ``link3_frame``: x along the link, z up-normal). While idle it publishes the resting state: at
  start the static equilibrium at ``initial_positions_deg``.
* Time: ``real_time_factor`` > 0 paces the simulated time to the wall clock (stamps from the
  node's clock). ``real_time_factor: 0`` runs trajectories as fast as possible (one frame per
  millisecond timer tick, frames ``1/publish_rate`` apart in simulated time), publishes
  ``/clock`` (``rosgraph_msgs/Clock``) and stamps everything with that simulated time (from 0);
  while idle the simulated time passes at wall-clock pace.
* After each trajectory (end of the hold, or preemption): one log line and a JSON summary on
  ``~/tracking_summary`` (latched): max and RMS radial error |r_P - r_P^0| and max 3D error of P
  against the rigid arm at the commanded angles, peak residual deflection of link 3 during the
  hold (largest distance from its value at the end of the hold), peak drive moments. A
  compensated trajectory deliberately moves the rigid arm off the desired path, so the errors
  that matter for it are against the *nominal* path: the simulator also listens (latched) to
  ``reference_topic`` (default the planner's nominal trajectory) and, when the latest reference
  has the same duration as the executed trajectory, adds the same figures against the rigid arm
  at the reference angles under ``"nominal"`` (eq. 7-8 of the paper).

Everything published and received is recorded into one bag (:mod:`.recording`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

from flexarm_ros.config import DRIVES, ConfigError
from flexarm_ros.execution.validation import StartState, TrajectoryRejectedError, msg_to_trajectory
from flexarm_ros.model import Simulation, SimulationError, build_model, simulate_drives
from flexarm_ros.model.simulate import time_grid
from flexarm_ros.model.urdf import build_urdf, tf_transforms
from flexarm_ros.nodes.lifecycle import run_node
from flexarm_ros.nodes.messages import (
    clock_msg,
    joint_state_msg,
    pose_msg,
    seconds_to_time,
    to_json,
    vector_msg,
)
from flexarm_ros.nodes.parameters import (
    Param,
    declare,
    limits_from,
    manipulator_from,
    radians_from_deg_list,
)
from flexarm_ros.nodes.recording import LATCHED, DuplicateFilter, NodeRecorder
from flexarm_ros.planner.trajectory import JointTrajectory, sample
from flexarm_ros.recorder.cdr import tf_message

TRAJECTORY_QOS = ("both", "transient_local", "volatile")
FAST_TICK_S = 0.001
"""Timer period while a trajectory runs with real_time_factor 0 (one frame per tick)."""

PARAMETERS = (
    Param("manipulator_config", "", "flexible-link spec YAML (names its URDF); '' = the paper arm's",
          read_only=True),
    Param("n", -1, "number of spring-damping elements of link 3; -1 = the manipulator file's",
          read_only=True, low=-1, high=200),
    Param("variant", "", "'nonlinear' or 'linear' model of link 3; '' = the manipulator file's",
          read_only=True),
    Param("trajectory_topic", "/flexarm/trajectory", "JointTrajectory input", read_only=True),
    Param("trajectory_qos", "both", "input durability: 'both' (transient local + volatile "
          "subscriptions), 'transient_local' or 'volatile'", read_only=True),
    Param("joint_states_topic", "/joint_states", "JointState output", read_only=True),
    Param("publish_rate", 50.0, "state messages per second of simulated time (Hz)",
          read_only=True, low=0.1, high=1000.0),
    Param("real_time_factor", 1.0, "simulated seconds per wall second; 0 = as fast as possible, "
          "with /clock", read_only=True, low=0.0, high=1000.0),
    Param("hold_time", 2.0, "s the drives are held at the end of a trajectory (residual vibration)",
          low=0.0, high=3600.0),
    Param("initial_positions_deg", [0.0, 45.0, 0.0, 0.0, 135.0, 0.0],
          "drive angles before the first trajectory, degrees, order " + ", ".join(DRIVES),
          read_only=True),
    Param("max_velocity", 0.0, "drive velocity limit in rad/s; 0 = unlimited", low=0.0, high=1e6),
    Param("max_acceleration", 0.0, "drive acceleration limit in rad/s^2; 0 = unlimited",
          low=0.0, high=1e9),
    Param("reference_topic", "/flexarm/nominal_trajectory", "JointTrajectory whose rigid-arm "
          "path the tracking summary also measures against (latched); '' = none", read_only=True),
    Param("max_duration", 600.0, "longest trajectory accepted, s", low=0.0, high=1e5),
    Param("start_tolerance_deg", 0.5, "largest jump of a drive at a trajectory's first point "
          "(time 0) from the current commanded angle, deg; larger ones are rejected",
          low=0.0, high=360.0),
    Param("base_frame", "base", "frame_id of the poses (the base frame {0})", read_only=True),
    Param("link3_frame", "link3", "frame_id of the tip deflection (undeformed link-3 frame)",
          read_only=True),
    Param("bag_dir", "bags", "directory for this run's bag; '' = do not record", read_only=True),
)


@dataclass(frozen=True)
class Frame:
    """The arm's state at one instant (SI units, drives in DRIVES order)."""

    theta: np.ndarray
    theta_d: np.ndarray
    theta_dd: np.ndarray
    moments: np.ndarray
    phi: np.ndarray
    phi_d: np.ndarray
    P: np.ndarray
    P_rigid: np.ndarray
    tip: np.ndarray


class Execution:
    """One accepted trajectory and its precomputed simulation (trajectory + hold)."""

    FIELDS = ("theta", "theta_d", "theta_dd", "moments", "phi", "phi_d", "P", "P_rigid",
              "tip_deflection")

    def __init__(self, number: int, traj: JointTrajectory, sim: Simulation, start: float,
                 start_stamp: float, path: np.ndarray | None = None) -> None:
        """Tabulate the simulation for fast interpolation; ``path``: the reference P path."""
        self.number, self.traj, self.sim, self.path = number, traj, sim, path
        self.start = start  # simulated time at tau = 0
        self.start_stamp = start_stamp  # header stamp (s) at tau = 0
        self.duration = traj.duration
        self.end = float(sim.t[-1])
        self.h = float(sim.t[1] - sim.t[0])
        blocks = [np.asarray(getattr(sim, f), dtype=float).reshape(len(sim.t), -1)
                  for f in self.FIELDS]
        self._table = np.hstack(blocks)
        edges = np.cumsum([0] + [b.shape[1] for b in blocks])
        self._slices = [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]

    def frame(self, tau: float) -> Frame:
        """The state at ``tau`` s after the start, linear between integrator steps."""
        x = min(max(tau, 0.0), self.end) / self.h
        i = min(int(x), len(self._table) - 2)
        w = x - i
        row = (1.0 - w) * self._table[i] + w * self._table[i + 1]
        return Frame(*(row[s] for s in self._slices))

    def summary(self, status: str, executed: float) -> dict[str, Any]:
        """Tracking figures over what was executed (``executed`` s from the start)."""
        sim = self.sim
        t = sim.t
        motion = t <= min(self.duration, executed) + 1e-12
        hold = (t > self.duration + 1e-12) & (t <= executed + 1e-12)
        residual = None
        if hold.any():
            d = sim.tip_deflection[hold]
            residual = float(np.linalg.norm(d - d[-1], axis=1).max())

        def errors(reference: np.ndarray) -> dict[str, float | None]:
            radial = sim.radius[motion] - np.hypot(reference[motion, 0], reference[motion, 1])
            err3 = np.linalg.norm(sim.P - reference, axis=1)
            return {
                "max_radial_error_m": float(np.abs(radial).max()),
                "rms_radial_error_m": float(np.sqrt(np.mean(radial**2))),
                "max_P_error_m": float(err3[motion].max()),
                "peak_residual_P_error_m": float(err3[hold].max()) if hold.any() else None,
            }
        return {
            "trajectory": self.number,
            "status": status,
            "duration_s": self.duration,
            "executed_s": min(executed, self.end),
            "hold_time_s": self.end - self.duration,
            "points": len(self.traj.t),
            "start_stamp_s": self.start_stamp,
            **errors(sim.P_rigid),
            "nominal": None if self.path is None else errors(self.path),
            "peak_residual_deflection_m": residual,
            "max_tip_deflection_m": float(np.linalg.norm(sim.tip_deflection[t <= executed + 1e-12],
                                                         axis=1).max()),
            "max_abs_moment_Nm": dict(zip(DRIVES, np.abs(sim.moments[t <= executed + 1e-12])
                                          .max(axis=0).tolist())),
            "simulation_wall_time_s": sim.wall_time,
        }


class SimulatorNode(Node):
    """Validates, simulates and replays joint trajectories; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters, build the model and the resting state, wire subscriptions,
        publishers and the publish timer. ``kwargs`` go to :class:`rclpy.node.Node`."""
        super().__init__("simulator", **kwargs)
        declare(self, PARAMETERS)
        p = {q.name: self.get_parameter(q.name).value for q in PARAMETERS}
        if p["trajectory_qos"] not in TRAJECTORY_QOS:
            raise ConfigError(f"trajectory_qos: {p['trajectory_qos']!r} is not one of {list(TRAJECTORY_QOS)}")
        self._model = build_model(manipulator_from(p))
        self._rate = float(p["publish_rate"])
        self._rtf = float(p["real_time_factor"])
        self._base_frame, self._link3_frame = p["base_frame"], p["link3_frame"]
        self._names = (*DRIVES, *self._model.flex_names)
        self._rest = self._resting_frame(radians_from_deg_list(p["initial_positions_deg"],
                                                               "initial_positions_deg"))
        self._active: Execution | None = None
        self._moved = False  # has any trajectory been accepted (then the flexible state carries on)
        self._reference: JointTrajectory | None = None
        self._count = 0
        self._ticks = 0
        self._mono0 = time.monotonic()

        self.recorder = rec = NodeRecorder(self, p["bag_dir"])
        sensor = QoSProfile(depth=10)
        self._joint_pub = rec.publisher(JointState, p["joint_states_topic"], sensor)
        self._pose_pub = rec.publisher(PoseStamped, "~/end_effector_pose", sensor)
        self._reference_pub = rec.publisher(PoseStamped, "~/reference_pose", sensor)
        self._tip_pub = rec.publisher(Vector3Stamped, "~/tip_deflection", sensor)
        self._clock_pub = rec.publisher(Clock, "/clock", sensor) if self._rtf == 0 else None
        self._rejection_pub = rec.publisher(String, "~/rejections", QoSProfile(depth=10))
        self._summary_pub = rec.publisher(String, "~/tracking_summary", LATCHED)
        self._setup_tf(rec)
        self._subscribe(p["trajectory_topic"], p["trajectory_qos"])
        if p["reference_topic"]:
            rec.subscription(JointTrajectoryMsg, p["reference_topic"], self._on_reference, LATCHED)
        self._timer = self.create_timer(1.0 / self._rate, self._on_tick)
        self.get_logger().info(
            f"simulator ready: n = {self._model.n}, {len(self._names)} joints, idle at "
            f"{np.round(np.degrees(self._rest.theta), 3).tolist()} deg, {self._rate:g} Hz, "
            f"real_time_factor {self._rtf:g}")

    # -- wiring ----------------------------------------------------------------------------
    def _subscribe(self, topic: str, kind: str) -> None:
        """The trajectory subscription(s) for ``trajectory_qos`` (see the module docstring)."""
        latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        volatile = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
        bag_qos = volatile if kind == "volatile" else LATCHED
        duplicates = DuplicateFilter() if kind == "both" else None
        if kind in ("both", "transient_local"):
            quiet = SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible_qos)
            self.recorder.subscription(JointTrajectoryMsg, topic, self._on_trajectory, latched,
                                       bag_qos=bag_qos, duplicates=duplicates,
                                       event_callbacks=quiet if kind == "both" else None)
        if kind in ("both", "volatile"):
            self.recorder.subscription(JointTrajectoryMsg, topic, self._on_trajectory, volatile,
                                       bag_qos=bag_qos, duplicates=duplicates)

    def _on_incompatible_qos(self, _event: Any) -> None:
        """Expected with trajectory_qos 'both': a volatile publisher cannot serve the
        transient-local subscription; the volatile one receives its messages."""
        self.get_logger().debug("volatile trajectory publisher: served by the volatile subscription")

    # -- time ------------------------------------------------------------------------------
    def _now(self) -> float:
        """Simulated time in s: ticks / rate (real_time_factor 0) or wall time * factor."""
        if self._rtf == 0:
            return self._ticks / self._rate
        return (time.monotonic() - self._mono0) * self._rtf

    def _stamp_seconds(self, sim_time: float) -> float:
        """The header stamp (s) of the frame at simulated time ``sim_time``."""
        if self._rtf == 0:
            return sim_time
        return self.get_clock().now().nanoseconds * 1e-9

    # -- states ----------------------------------------------------------------------------
    def _resting_frame(self, theta: np.ndarray) -> Frame:
        """The arm at rest at ``theta`` in static equilibrium (a two-step core simulation)."""
        h = self._model.config.integrator.step
        still = np.tile(theta, (2, 1))
        zero = np.zeros_like(still)
        sim = simulate_drives(self._model, np.array([0.0, h]), still, zero, zero)
        return Execution(0, JointTrajectory(sim.t, still, zero, zero, zero), sim, 0.0, 0.0).frame(0.0)

    def _current(self) -> Frame:
        """The state being published now (running trajectory or rest)."""
        if self._active is None:
            return self._rest
        return self._active.frame(self._now() - self._active.start)

    # -- trajectories in -------------------------------------------------------------------
    def _on_reference(self, msg: JointTrajectoryMsg) -> None:
        """Keep the latest reference (nominal) trajectory for the tracking summary."""
        try:
            self._reference = msg_to_trajectory(msg)
        except TrajectoryRejectedError as err:
            self.get_logger().warning(f"reference trajectory ignored: {err}")
            return
        ex = self._active
        if ex is not None and ex.path is None:  # it came just after its trajectory
            ex.path = self._reference_path(ex.traj, ex.sim.t)

    def _on_trajectory(self, msg: JointTrajectoryMsg) -> None:
        """Validate, simulate and start a trajectory (replacing a running one), or reject it."""
        now = self._current()
        try:
            traj = msg_to_trajectory(
                msg,
                limits=limits_from(self.get_parameter("max_velocity").value,
                                   self.get_parameter("max_acceleration").value),
                max_duration=self.get_parameter("max_duration").value,
                start_tolerance=math.radians(self.get_parameter("start_tolerance_deg").value),
                start=StartState(now.theta, now.theta_d, now.theta_dd))
            sim = self._simulate(traj, now)
            path = self._reference_path(traj, sim.t)
        except (TrajectoryRejectedError, SimulationError, ValueError) as err:
            self._reject(str(err), msg)
            return
        if self._active is not None:
            self._finish(self._active, "preempted", self._now() - self._active.start)
        self._count += 1
        self._moved = True
        start = self._now() + (1.0 / self._rate if self._rtf == 0 else 0.0)  # next frame is tau 0
        self._active = Execution(self._count, traj, sim, start, self._stamp_seconds(start), path)
        if self._rtf == 0:
            self._timer.timer_period_ns = int(FAST_TICK_S * 1e9)
        self.get_logger().info(
            f"trajectory {self._count} accepted: {len(traj.t)} points, {traj.duration:g} s + "
            f"{self._active.end - traj.duration:g} s hold, simulated in {sim.wall_time * 1e3:.0f} ms")

    def _simulate(self, traj: JointTrajectory, now: Frame) -> Simulation:
        """Run the core over the trajectory plus the hold (drives at rest at its last point)."""
        hold = float(self.get_parameter("hold_time").value)
        t = time_grid(traj.duration + hold, self._model.config.integrator.step)
        pos, vel, acc, _ = sample(traj, t)
        after = t > traj.duration
        vel[after] = 0.0
        acc[after] = 0.0
        if self._moved:
            return simulate_drives(self._model, t, pos, vel, acc, phi0=now.phi, phid0=now.phi_d)
        return simulate_drives(self._model, t, pos, vel, acc)

    def _reference_path(self, traj: JointTrajectory, t: np.ndarray) -> np.ndarray | None:
        """P of the rigid arm at the reference angles on the grid ``t`` (held after its end),
        if the latest reference trajectory has the duration of ``traj``."""
        ref = self._reference
        if ref is None or abs(ref.duration - traj.duration) > 1e-6:
            return None
        pos, vel, acc, _ = sample(ref, t)
        after = t > ref.duration
        vel[after] = 0.0
        acc[after] = 0.0
        return simulate_drives(self._model, t, pos, vel, acc, moments=False).P_rigid

    def _reject(self, reason: str, msg: JointTrajectoryMsg) -> None:
        """Log a rejected trajectory and publish the reason on ``~/rejections``."""
        self.get_logger().warning(f"trajectory rejected: {reason}")
        self._rejection_pub.publish(String(data=to_json({
            "reason": reason, "source": "trajectory", "joint_names": list(msg.joint_names),
            "points": len(msg.points)})))

    def _finish(self, ex: Execution, status: str, executed: float) -> None:
        """Log and publish the tracking summary of ``ex``."""
        summary = ex.summary(status, executed)
        residual = summary["peak_residual_deflection_m"]
        nominal = summary["nominal"]
        self.get_logger().info(
            f"trajectory {ex.number} {status}: P radial error vs the rigid arm max "
            f"{summary['max_radial_error_m'] * 1e3:.2f} mm, RMS "
            f"{summary['rms_radial_error_m'] * 1e3:.2f} mm"
            + ("" if nominal is None else
               f" (vs the nominal path: max {nominal['max_radial_error_m'] * 1e3:.2f} mm, RMS "
               f"{nominal['rms_radial_error_m'] * 1e3:.2f} mm)")
            + "; peak residual deflection "
            + ("-" if residual is None else f"{residual * 1e3:.2f} mm")
            + f" during the {summary['hold_time_s']:g} s hold")
        self._summary_pub.publish(String(data=to_json(summary)))

    # -- states out ------------------------------------------------------------------------
    def _on_tick(self) -> None:
        """Advance the simulated time and publish the state; end a finished trajectory."""
        if self._rtf == 0:
            self._ticks += 1
        now = self._now()
        ex = self._active
        if ex is None:
            self._publish(self._rest, now)
            return
        tau = now - ex.start
        if tau < ex.end - 1e-9:
            self._publish(ex.frame(tau), now)
            return
        final = ex.frame(ex.end)
        self._publish(final, now)
        self._active = None
        self._rest = final
        self._finish(ex, "completed", ex.end)
        if self._rtf == 0:
            self._timer.timer_period_ns = int(1e9 / self._rate)

    def _publish(self, f: Frame, sim_time: float) -> None:
        """Publish one frame (and /clock with real_time_factor 0), all with one stamp."""
        if self._rtf == 0:
            stamp = seconds_to_time(sim_time)
            self._clock_pub.publish(clock_msg(stamp))
        else:
            stamp = self.get_clock().now().to_msg()
        self._joint_pub.publish(joint_state_msg(
            stamp, self._names, np.r_[f.theta, f.phi], np.r_[f.theta_d, f.phi_d],
            np.r_[f.moments, np.zeros_like(f.phi)]))
        self._pose_pub.publish(pose_msg(stamp, self._base_frame, f.P))
        self._reference_pub.publish(pose_msg(stamp, self._base_frame, f.P_rigid))
        self._tip_pub.publish(vector_msg(stamp, self._link3_frame, f.tip))
        self._publish_tf(stamp, f)

    # -- the arm for RViz / Foxglove -------------------------------------------------------
    def _setup_tf(self, rec: NodeRecorder) -> None:
        """``/robot_description`` (the URDF with the flexible joints, latched), ``/tf`` (each
        moving frame from its URDF parent, as robot_state_publisher) and ``/tf_static`` (the
        fixed joints, latched): published where tf2_msgs is installed, always recorded (so the
        bag alone shows the arm bending)."""
        rec.publisher(String, "/robot_description", LATCHED).publish(
            String(data=build_urdf(self._model)))
        qos = QoSProfile(depth=100)
        rec.add_bag_topic("/tf", "tf2_msgs/msg/TFMessage", qos)
        rec.add_bag_topic("/tf_static", "tf2_msgs/msg/TFMessage", LATCHED)
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            self._tf_pub = None
            tf_static_pub = None
        else:
            self._tf_pub = self.create_publisher(TFMessage, "/tf", qos)
            tf_static_pub = self.create_publisher(TFMessage, "/tf_static", LATCHED)
        stamp = self.get_clock().now().to_msg()
        static = tf_transforms(self._model, np.zeros(self._model.nq), fixed=True)
        data = tf_message(stamp.sec, stamp.nanosec, None, static)
        self.recorder.write_raw("/tf_static", data)
        if tf_static_pub is not None:
            tf_static_pub.publish(data)

    def _publish_tf(self, stamp, f: Frame) -> None:
        q = np.zeros(self._model.nq)
        q[self._model.drive_index] = f.theta
        q[self._model.flex_index] = f.phi
        data = tf_message(stamp.sec, stamp.nanosec, None, tf_transforms(self._model, q, fixed=False))
        self.recorder.write_raw("/tf", data)
        if self._tf_pub is not None:
            self._tf_pub.publish(data)

    # -- shutdown --------------------------------------------------------------------------
    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        self.recorder.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run the simulator node until Ctrl-C / SIGTERM / external shutdown; exit 2 on bad
    parameters."""
    run_node("simulator", __doc__, PARAMETERS, SimulatorNode, args)


if __name__ == "__main__":
    main()

