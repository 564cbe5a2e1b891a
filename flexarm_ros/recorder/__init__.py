"""Record ROS 2 topics from inside a node into rosbag2-compatible MCAP bags (no rosbag2 needed).

See :mod:`flexarm_ros.recorder.bag` for the format written, the ``serialize_message`` trailing
bytes trap and what a killed process leaves behind.
"""

from __future__ import annotations

from .bag import (
    BagError,
    BagRecorder,
    QosSpec,
    StorageError,
    check_bag,
    new_bag_path,
    offered_qos_profiles_yaml,
    recover_bag,
)
from .msgdefs import DEFAULT_STORE, DefinitionError, DefinitionStore

__all__ = [
    "DEFAULT_STORE",
    "BagError",
    "BagRecorder",
    "DefinitionError",
    "DefinitionStore",
    "QosSpec",
    "StorageError",
    "check_bag",
    "new_bag_path",
    "offered_qos_profiles_yaml",
    "recover_bag",
]
