"""The ROS 2 node layer: the ``planner`` and ``simulator`` nodes and their glue.

* :mod:`.messages`: ROS messages <-> the core's objects (times, trajectories, states, JSON).
* :mod:`.parameters`: node parameters (declaration, ``--help``) -> core objects.
* :mod:`.motions`: motions from goal text and motion files (no ROS imports).
* :mod:`.recording`: records everything a node publishes and receives into one rosbag2 bag.
* :mod:`.guards`: callbacks whose exceptions become one-line refusals.
* :mod:`.snapshots`: the bag's parameter snapshots (a long text once per value; no ROS).
* :mod:`.plan_requests`: what one planner request is, how it runs, its summaries (no ROS).
* :mod:`.robot_state`: the simulator as robot_state_publisher (URDF, /tf, /tf_static).
* :mod:`.planner_node`, :mod:`.simulator_node`: the nodes (``ros2 run flexarm_ros planner`` and
  ``ros2 run flexarm_ros simulator``).

The nodes only translate between ROS and the core; all physics, planning and trajectory
execution (:mod:`flexarm_ros.execution`) live in the core.
"""
