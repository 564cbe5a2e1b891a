"""Record ROS 2 topics from inside a node into rosbag2-compatible MCAP bags (no rosbag2 needed).

One module per concern: :mod:`~flexarm_ros.recorder.writer` (:class:`BagRecorder`: the format
written, the ``serialize_message`` trailing bytes trap), :mod:`~flexarm_ros.recorder.metadata`
(QoS, ``metadata.yaml`` v9), :mod:`~flexarm_ros.recorder.checking` (what a killed process leaves
behind, :func:`recover_bag`), :mod:`~flexarm_ros.recorder.msgdefs` (``.msg`` definitions, exact
CDR), :mod:`~flexarm_ros.recorder.reader` (reading bags back), :mod:`~flexarm_ros.recorder.errors`.
"""

from __future__ import annotations

from .checking import check_bag, recover_bag
from .errors import BagError, LostMessagesError, StorageError
from .metadata import QosSpec, offered_qos_profiles_yaml
from .msgdefs import DEFAULT_STORE, DefinitionError, DefinitionStore
from .writer import BagRecorder, new_bag_path

__all__ = [
    "DEFAULT_STORE",
    "BagError",
    "BagRecorder",
    "DefinitionError",
    "DefinitionStore",
    "LostMessagesError",
    "QosSpec",
    "StorageError",
    "check_bag",
    "new_bag_path",
    "offered_qos_profiles_yaml",
    "recover_bag",
]
