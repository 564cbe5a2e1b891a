"""The simulator node's parameters: one table that declares them, gives their ranges and writes
``simulator --help`` (:class:`~flexarm_ros.nodes.parameters.Param`); ``config/simulator.yaml``
sets them."""

from __future__ import annotations

from flexarm_ros.nodes.parameters import MAX_DESCRIPTION_BYTES, Param

PARAMETERS = (
    Param("manipulator_config", "", "flexible-link spec YAML (names its URDF); '' = the paper arm's",
          read_only=True),
    Param("robot_description", "", "the robot's URDF text (as robot_state_publisher takes it); '' "
          "= the URDF the flexible-link spec names", read_only=True),
    Param("max_description_bytes", MAX_DESCRIPTION_BYTES, "largest robot_description accepted "
          "(bytes), checked before parsing", read_only=True, low=1024, high=1 << 30),
    Param("n", -1, "number of spring-damping elements of every flexible link; -1 = the "
          "manipulator file's", read_only=True, low=-1, high=200),
    Param("variant", "", "'nonlinear' or 'linear' model of the flexible links; '' = the "
          "manipulator file's", read_only=True),
    Param("trajectory_topic", "/flexarm/trajectory", "JointTrajectory input; '' = none",
          read_only=True),
    Param("trajectory_qos", "both", "input durability: 'both' (transient local + volatile "
          "subscriptions), 'transient_local' or 'volatile'", read_only=True),
    Param("controller_name", "", "also listen on /<controller_name>/joint_trajectory (reliable, "
          "volatile) like a joint_trajectory_controller of that name; '' = no", read_only=True),
    Param("queue_depth", 100, "depth of the trajectory subscriptions (a larger burst from one "
          "sender may be dropped by the middleware)", read_only=True, low=1, high=100_000),
    Param("joint_states_topic", "/joint_states", "JointState output", read_only=True),
    Param("publish_rate", 50.0, "state messages per second of simulated time (Hz)",
          read_only=True, low=0.1, high=1000.0),
    Param("real_time_factor", 1.0, "simulated seconds per wall second; 0 = as fast as possible, "
          "with /clock", read_only=True, low=0.0, high=1000.0),
    Param("hold_time", 2.0, "s the drives are held at the end of a trajectory (residual vibration)",
          low=0.0, high=60.0),
    Param("initial_positions_deg", [], "drive positions before the first trajectory: one per "
          "drive in the model's drive order (URDF joint names, e.g. the paper arm's theta1, "
          "theta2, theta3, theta4x, theta4y, theta4z), degrees (m for a prismatic drive); [] = "
          "the start of the robot's default motion (motion.yaml beside its spec; the paper arm: "
          "paper_90.yaml, i.e. 0, 45, 0, 0, 135, 0), else the URDF's zero pose", read_only=True),
    Param("max_velocity", 0.0, "drive velocity limit in rad/s; 0 = unlimited", low=0.0, high=1e6),
    Param("max_acceleration", 0.0, "drive acceleration limit in rad/s^2; 0 = unlimited",
          low=0.0, high=1e9),
    Param("position_min_deg", [-360.0], "lower drive positions, deg (m for a prismatic drive): "
          "one for every drive, or one per drive in the model's drive order; the URDF's joint "
          "limits apply too (the narrower wins)"),
    Param("position_max_deg", [360.0], "upper drive positions, deg: one for every drive or one "
          "per drive; the URDF's apply too"),
    Param("velocity_tolerance", 0.01, "largest mismatch between a segment's mean rate from the "
          "positions and the rate its velocities imply, rad/s; 0 = not checked", low=0.0,
          high=1e3),
    Param("reference_topic", "/flexarm/nominal_trajectory", "JointTrajectory whose rigid-arm "
          "path the tracking summary also measures against (latched); '' = none", read_only=True),
    Param("max_duration", 600.0, "longest trajectory accepted, s", low=0.0, high=1e4),
    Param("max_points", 20_000, "most points per trajectory accepted", low=2, high=10_000_000),
    Param("max_message_bytes", 8_000_000, "largest trajectory message decoded (bytes); larger "
          "ones are refused unread", read_only=True, low=1000, high=2_000_000_000),
    Param("start_tolerance_deg", 0.5, "largest jump of a drive at a trajectory's first point "
          "(time 0) from the current commanded angle, deg; larger ones are rejected",
          low=0.0, high=360.0),
    Param("base_frame", "base", "frame_id of the poses (the base frame {0})", read_only=True),
    Param("link3_frame", "", "frame_id of the tip deflection (the undeformed frame of the first "
          "flexible link); '' = that link's URDF frame (the paper arm: link3)", read_only=True),
    Param("bag_dir", "bags", "directory for this run's bag; '' = do not record", read_only=True),
    Param("plant", "", "plant YAML (a path, a shipped name like issue_21, or its text): the arm "
          "as it really is, unlike its spec -- EI/GJ/damping factors, payload, n, sensor noise, "
          "command delay (docs/closed_loop.md); its text is recorded as plant_description; "
          "'' = the spec itself", read_only=True),
)
