"""A node's health as ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` (the ROS convention
that ``rqt_robot_monitor`` and ``diagnostic_aggregator`` read), besides the JSON summaries.

:class:`NodeStatus` (no ROS) holds what a node reports: its state (``idle``, ``planning``,
``executing``), the number of the current or last request, the last figures (SI, from the
metrics vocabulary of :mod:`flexarm_ros.execution.metrics`), and counters (rejections, ...).
:class:`DiagnosticsPublisher` sends it as one ``DiagnosticStatus`` named ``<node name>: <what>``
(hardware_id the robot) about once a second and at once when it changes. Level: OK, WARN
after a failed request or a rejection since the last success (the message says which).
"""

from __future__ import annotations

import math
import threading
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile

from flexarm_ros.nodes.guards import guarded

DIAGNOSTICS_TOPIC = "/diagnostics"
PERIOD_S = 1.0
"""Seconds between two diagnostics without a change (the ROS convention: about 1 Hz)."""

STATES = ("idle", "planning", "executing")


def _text(value: Any) -> str:
    """A KeyValue's value: numbers with 6 significant digits, the rest as str."""
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    return str(value)


class NodeStatus:
    """What a node reports (thread-safe: workers and the executor update it). Every update
    that changes the report bumps :attr:`version`."""

    def __init__(self, what: str) -> None:
        self.what = what
        self._lock = threading.Lock()
        self._state = "idle"
        self._fields: dict[str, Any] = {}
        self._counts: dict[str, int] = {}
        self._warning = ""
        self.version = 0

    def set(self, state: str | None = None, warning: str | None = None, **fields: Any) -> None:
        """Change the state (one of :data:`STATES`), the warning ('' clears it) and fields."""
        if state is not None and state not in STATES:
            raise ValueError(f"state: {state!r} is not one of {STATES}")
        with self._lock:
            old = (self._state, self._warning, dict(self._fields))
            self._state = state or self._state
            self._warning = self._warning if warning is None else warning
            self._fields.update(fields)
            if (self._state, self._warning, self._fields) != old:
                self.version += 1

    def count(self, name: str, warning: str | None = None) -> None:
        """Add one to counter ``name`` (e.g. ``rejections``), optionally with a warning."""
        with self._lock:
            self._counts[name] = self._counts.get(name, 0) + 1
            if warning is not None:
                self._warning = warning
            self.version += 1

    def report(self) -> tuple[bool, str, list[tuple[str, str]]]:
        """(warn, message, key-value pairs): the state first, then fields and counters."""
        with self._lock:
            message = self._state + (f"; {self._warning}" if self._warning else "")
            pairs = [("state", self._state)]
            pairs += [(k, _text(v)) for k, v in self._fields.items()]
            pairs += [(k, str(v)) for k, v in self._counts.items()]
            return bool(self._warning), message, pairs


class DiagnosticsPublisher:
    """Publishes a :class:`NodeStatus` on ``/diagnostics`` at ~1 Hz and on change."""

    def __init__(self, node: Node, status: NodeStatus, hardware_id: str) -> None:
        self._node, self.status, self._hardware_id = node, status, hardware_id
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, QoSProfile(depth=10))
        self._sent_version = -1
        self._since = 0.0
        self._timer = node.create_timer(0.1, guarded(  # a change goes out within 0.1 s
            self._tick, "diagnostics", lambda reason, _args: node.get_logger().error(reason)))

    def _tick(self) -> None:
        self._since += 0.1
        if self.status.version != self._sent_version or self._since >= PERIOD_S - 1e-9:
            self.publish()

    def publish(self) -> None:
        """Send the status now."""
        version = self.status.version
        warn, message, pairs = self.status.report()
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [DiagnosticStatus(
            level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK,
            name=f"{self._node.get_name()}: {self.status.what}", message=message,
            hardware_id=self._hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in pairs])]
        self._pub.publish(msg)
        self._sent_version, self._since = version, 0.0
