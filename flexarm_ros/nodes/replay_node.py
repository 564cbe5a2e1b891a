"""The ``replay`` node: plays a recorded bag back onto its topics, like ``ros2 bag play``.

``ros2 run flexarm_ros replay --ros-args -p bag:=bags/planner_... [-p rate:=2.0] [-p loop:=true]
[-p topics:="['/flexarm/trajectory']"] [-p clock:=true] [-p on_corrupt:=skip]``

* Verifies the bag before publishing anything (:func:`~flexarm_ros.recorder.reader.verify_bag`):
  footer, summary CRC, data CRC (when stored), and every chunk: position and length as indexed,
  CRC, every record inside parsed; the messages come from the verified chunk bytes. A damaged
  bag is refused with one line naming the bad chunk (exit 2); with ``on_corrupt: skip`` the bad
  chunks are left out with one warning each and the others play. Altered data is never
  republished silently.

* Publishes every message of the bag (or of ``topics``) on its recorded topic with its recorded
  type, as the recorded CDR bytes (no decoding, so any type installed here plays), at the
  recorded log-time spacing divided by ``rate``; ``loop`` starts over at the end.
* Topics recorded as transient local (latched, e.g. the planner's trajectory) are republished
  latched, so a simulator started later still gets them; others reliable, volatile, depth 10.
  ``/rosout``, ``/parameter_events`` and ``/clock`` of the recording are not republished.
* ``clock: true`` publishes ``/clock`` (rosgraph_msgs/Clock) with the recorded time, for
  ``use_sim_time`` consumers.
* Ends by itself ``linger`` s after the last message (``exit_when_done``, default true) unless
  looping; the linger lets late subscribers still get the latched messages.

A replay is not recorded again (its bag would duplicate the one it plays).
"""

from __future__ import annotations

import time
from typing import Any

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from flexarm_ros.errors import ConfigError
from flexarm_ros.nodes.parameters import Param, declare
from flexarm_ros.nodes.process import run_node
from flexarm_ros.recorder.errors import BagError
from flexarm_ros.recorder.reader import BagMessage, message_class, verify_bag

SKIPPED = ("/rosout", "/parameter_events", "/clock")

PARAMETERS = (
    Param("bag", "", "bag directory or .mcap file to play (required)", read_only=True),
    Param("rate", 1.0, "playback speed factor (2.0 = twice as fast)", read_only=True,
          low=1e-3, high=1e3),
    Param("topics", [""], "topics to play (empty: all but /rosout, /parameter_events, /clock)",
          read_only=True),
    Param("loop", False, "start over at the end", read_only=True),
    Param("clock", False, "publish /clock with the recorded time", read_only=True),
    Param("exit_when_done", True, "shut down after the last message (when not looping)",
          read_only=True),
    Param("linger", 2.0, "s to stay up after the last message (latched topics stay available)",
          read_only=True, low=0.0, high=3600.0),
    Param("on_corrupt", "refuse", "a damaged chunk: 'refuse' the bag (exit 2) or 'skip' the "
          "chunk with a warning", read_only=True),
)


class ReplayNode(Node):
    """Republishes a bag with its original timing; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        """Read the bag, make one publisher per played topic, start the playback timer."""
        super().__init__("replay", **kwargs)
        declare(self, PARAMETERS)
        p = {q.name: self.get_parameter(q.name).value for q in PARAMETERS}
        if not p["bag"]:
            raise ConfigError("replay: parameter 'bag' is empty; pass -p bag:=bags/<run>")
        wanted = [t for t in p["topics"] if t]
        verified = verify_bag(p["bag"], p["on_corrupt"])
        for line in verified.skipped:
            self.get_logger().warning(f"skipping {line}")
        self._messages: list[BagMessage] = [
            m for m in verified.messages
            if m.topic not in SKIPPED and (not wanted or m.topic in wanted)]
        if not self._messages:
            raise BagError(f"bag {p['bag']!r} has no messages to play"
                           + (f" on {wanted}" if wanted else ""))
        latched = verified.latched
        self._pubs = {}
        for m in self._messages:
            if m.topic not in self._pubs:
                qos = QoSProfile(depth=1 if m.topic in latched else 10,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL if m.topic in latched
                                 else DurabilityPolicy.VOLATILE)
                self._pubs[m.topic] = self.create_publisher(message_class(m.msg_type), m.topic, qos)
        self._clock_pub = self.create_publisher(Clock, "/clock", 10) if p["clock"] else None
        self._speed, self._loop = p["rate"], p["loop"]
        self.exit_when_done, self.linger = p["exit_when_done"], p["linger"]
        self._t0 = self._messages[0].log_time_ns
        self._start = time.monotonic()
        self._next = 0
        self.done = False
        self.finished_at = 0.0
        self._play_timer = self.create_timer(0.002, self._on_tick)
        self.get_logger().info(
            f"replaying {len(self._messages)} messages on {len(self._pubs)} topics from "
            f"{p['bag']} at rate {self._speed:g}" + (" (loop)" if self._loop else ""))

    def _on_tick(self) -> None:
        """Publish every message that is due; publish /clock; loop or finish at the end."""
        elapsed_ns = (time.monotonic() - self._start) * self._speed * 1e9
        while self._next < len(self._messages) and (
                self._messages[self._next].log_time_ns - self._t0 <= elapsed_ns):
            m = self._messages[self._next]
            self._pubs[m.topic].publish(m.data)
            self._next += 1
        if self._clock_pub is not None:
            now = self._t0 + int(elapsed_ns)
            self._clock_pub.publish(Clock(clock=Time(sec=now // 10**9, nanosec=now % 10**9)))
        if self._next >= len(self._messages):
            if self._loop:
                self._next, self._start = 0, time.monotonic()
            elif not self.done:
                self.done = True
                self.finished_at = time.monotonic()
                self.get_logger().info(f"replay finished: {len(self._messages)} messages")


def _played(node: ReplayNode) -> bool:
    """The bag has played and ``linger`` s have passed (never when looping)."""
    return node.done and node.exit_when_done and time.monotonic() - node.finished_at >= node.linger


def main(args: list[str] | None = None) -> None:
    """Run the replay until the bag is played (or Ctrl-C); exit 2 on a bad bag or parameter."""
    run_node("replay", __doc__, PARAMETERS, ReplayNode, args, done=_played)


if __name__ == "__main__":
    main()
