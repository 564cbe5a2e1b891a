"""Hand-written CDR for the one message the PyPI wheels cannot serialize: tf2_msgs/msg/TFMessage.

XCDR1 little endian (encapsulation 00 01 00 00), alignment relative to the payload, as rmw
fastrtps writes it; checked in the tests against rosbags' deserializer (strict) and mcap_ros2.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable


class _Writer:
    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def align(self, n: int) -> None:
        self.buf += b"\x00" * ((-(len(self.buf) - 4)) % n)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack("<I", v)

    def i32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack("<i", v)

    def string(self, s: str) -> None:
        data = s.encode() + b"\x00"
        self.u32(len(data))
        self.buf += data

    def f64s(self, values: Iterable[float]) -> None:
        self.align(8)
        for v in values:
            self.buf += struct.pack("<d", float(v))


def tf_message(sec: int, nanosec: int, parent: str | None,
               poses: Iterable[tuple]) -> bytes:
    """A TFMessage with one TransformStamped (header stamp, parent -> child) per pose: (child,
    translation xyz, rotation quaternion xyzw) with the common ``parent``, or (parent, child,
    xyz, quaternion) with its own parent (a TF tree, as robot_state_publisher sends)."""
    poses = list(poses)
    w = _Writer()
    w.u32(len(poses))
    for pose in poses:
        frame, (child, xyz, quat) = (pose[0], pose[1:]) if len(pose) == 4 else (parent, pose)
        w.i32(sec)
        w.u32(nanosec)
        w.string(frame)
        w.string(child)
        w.f64s(xyz)
        w.f64s(quat)
    return bytes(w.buf)
