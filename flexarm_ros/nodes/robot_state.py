"""The simulator as robot_state_publisher: ``/robot_description``, ``/tf`` and ``/tf_static``.

``/robot_description`` is the URDF with the flexible joints (latched); ``/tf`` carries each
moving frame from its URDF parent at every published state, ``/tf_static`` the fixed joints
(latched). The TF topics are published where tf2_msgs is installed and always recorded, so that
the bag alone shows the arm bending (:func:`flexarm_ros.recorder.cdr.tf_message` writes the CDR).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import String

from flexarm_ros.execution.run import ArmState
from flexarm_ros.model.publish import build_urdf, tf_transforms
from flexarm_ros.nodes.recording import LATCHED, NodeRecorder
from flexarm_ros.recorder.cdr import tf_message


class RobotStatePublisher:
    """Publishes (and records) the model's URDF at once, its fixed frames once, and its moving
    frames on every :meth:`publish`."""

    def __init__(self, node: Node, recorder: NodeRecorder, model: Any) -> None:
        self._model = model
        self._recorder = recorder
        recorder.publisher(String, "/robot_description", LATCHED).publish(
            String(data=build_urdf(model)))
        qos = QoSProfile(depth=100)
        recorder.add_bag_topic("/tf", "tf2_msgs/msg/TFMessage", qos)
        recorder.add_bag_topic("/tf_static", "tf2_msgs/msg/TFMessage", LATCHED)
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            self._tf_pub = tf_static_pub = None
        else:
            self._tf_pub = node.create_publisher(TFMessage, "/tf", qos)
            tf_static_pub = node.create_publisher(TFMessage, "/tf_static", LATCHED)
        stamp = node.get_clock().now().to_msg()
        static = tf_transforms(model, np.zeros(model.nq), fixed=True)
        data = tf_message(stamp.sec, stamp.nanosec, None, static)
        recorder.write_raw("/tf_static", data)
        if tf_static_pub is not None:
            tf_static_pub.publish(data)

    def publish(self, stamp: Any, f: ArmState) -> None:
        """The moving frames of state ``f`` on ``/tf`` at ``stamp`` (builtin_interfaces/Time)."""
        model = self._model
        q = np.zeros(model.nq)
        q[model.drive_index] = f.theta
        q[model.flex_index] = f.phi
        data = tf_message(stamp.sec, stamp.nanosec, None, tf_transforms(model, q, fixed=False))
        self._recorder.write_raw("/tf", data)
        if self._tf_pub is not None:
            self._tf_pub.publish(data)
