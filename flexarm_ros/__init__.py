"""flexarm_ros: feedforward trajectories for manipulators with flexible links (RFE method).

Layout: ``model`` (physics core, no ROS), ``planner`` (compensation problem, eqs. 7-9),
``recorder`` (rosbag2 MCAP bags), ``nodes`` (rclpy shells), ``cli`` (the ``flexarm`` command).
"""

__version__ = "0.1.0"
