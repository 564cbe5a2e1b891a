"""The ROS 2 node layer: the ``planner`` and ``simulator`` nodes and their glue.

* :mod:`.convert`: ROS messages and parameters <-> the core (``flexarm_ros.config``,
  ``flexarm_ros.planner``, ``flexarm_ros.model``), including the validation of incoming
  ``trajectory_msgs/JointTrajectory`` messages.
* :mod:`.recording`: records everything a node publishes and receives into one rosbag2 bag.
* :mod:`.planner_node`, :mod:`.simulator_node`: the nodes (``ros2 run flexarm_ros planner`` and
  ``ros2 run flexarm_ros simulator``).

The nodes only translate between ROS and the core; all physics and planning live in the core.
"""
