"""The planner node's parameters: one table that declares them, gives their ranges and writes
``planner --help`` (:class:`~flexarm_ros.nodes.parameters.Param`); ``config/planner.yaml`` sets
them."""

from __future__ import annotations

from flexarm_ros.nodes.delivery import DELIVERY_PARAMETERS
from flexarm_ros.nodes.learning import LEARN_PARAMETERS
from flexarm_ros.nodes.motions import MAX_DURATION_S
from flexarm_ros.nodes.parameters import MAX_DESCRIPTION_BYTES, Param
from flexarm_ros.planner.cycle_answer import DEFAULT_RESIDUAL_BOUND
from flexarm_ros.planner.settings import DEFAULT_PRESET

PARAMETERS = (
    Param("manipulator_config", "", "flexible-link spec YAML (names its URDF); '' = the paper arm's"),
    Param("robot_description", "", "the robot's URDF text (as robot_state_publisher takes it); '' "
          "= the URDF the flexible-link spec names"),
    Param("max_description_bytes", MAX_DESCRIPTION_BYTES, "largest robot_description accepted "
          "(bytes), checked before parsing", read_only=True, low=1024, high=1 << 30),
    Param("n", -1, "number of spring-damping elements of link 3; -1 = the manipulator file's",
          low=-1, high=200),
    Param("variant", "", "'nonlinear' or 'linear' model of link 3; '' = the manipulator file's"),
    Param("motion_file", "", "motion YAML (angles in degrees); '' = the paper's motion given by "
          "theta1_start_deg .. duration"),
    Param("theta1_start_deg", 0.0, "column angle at the start (deg; when motion_file is '')"),
    Param("theta1_end_deg", 90.0, "column angle at the end (deg; when motion_file is '')"),
    Param("theta2_start_deg", 45.0, "link-2 angle at the start (deg; when motion_file is '')"),
    Param("theta2_end_deg", 50.0, "link-2 angle at the end (deg; when motion_file is '')"),
    Param("start_deg", [], "inline goal for any robot (when motion_file is ''): every drive's "
          "start, one per drive in the model's order (deg; m for a prismatic drive); with "
          "end_deg, cycloidal in duration; [] = the theta*_deg parameters (the paper arm)"),
    Param("end_deg", [], "inline goal for any robot: every drive's end (see start_deg)"),
    Param("duration", 5.0, "motion time t_k in s (when motion_file is '')", low=1e-3,
          high=MAX_DURATION_S),
    Param("preset", DEFAULT_PRESET, "planner formulation: 'full' (drives 1-3, rest-to-rest, 3D error and "
          "residual vibration, least squares) or 'paper' (section 3; its spline jumps the drive "
          "velocity at t0)"),
    Param("method", "", "'nelder-mead' or 'least-squares'; 'learned' (the learned planner of "
          "learned_model: a prediction, no optimisation; its settings, not the preset's) or "
          "'learned+refine' (the optimiser started at the prediction); '' = the preset's"),
    Param("learned_model", "", "learned-planner file (flexarm train) for method learned / "
          "learned+refine; refused if trained for another robot"),
    Param("memory_budget", 1e9, "bytes one request may need, counted before any work "
          "(planner.budget); more is refused", low=1e6, high=1e13),
    Param("drives", "", "comma-separated URDF joint names of the drives to correct (as flexarm "
          "plan --drives); '' = the preset's (the robot's first three)"),
    Param("knots", 0, "decisive values per corrected drive (n3 >= 2); 0 = the preset's",
          low=0, high=100),
    Param("max_evaluations", 0, "simulations the optimiser may run; 0 = the preset's",
          low=0, high=10_000_000),
    Param("sample_rate", 100.0, "sample rate of the published trajectory in Hz; 0 = the preset's",
          low=0.0, high=10_000.0),
    Param("max_velocity", 0.0, "drive velocity limit in rad/s; 0 = the preset's", low=0.0, high=1e6),
    Param("max_acceleration", 0.0, "drive acceleration limit in rad/s^2; 0 = the preset's",
          low=0.0, high=1e9),
    Param("minimise_time", False, "plan the shortest motion from the motion's start to its end "
          "pose that keeps the drive limits and leaves P within residual_bound after it "
          "(flexarm plan --minimise-time; the motion's own duration is ignored); the arm must "
          "rest at the motion's start"),
    Param("residual_bound", DEFAULT_RESIDUAL_BOUND, "with minimise_time: the largest peak "
          "residual vibration of P after the motion, m", low=1e-7, high=1.0),
    Param("trajectory_topic", "/flexarm/trajectory", "compensated trajectory (latched)",
          read_only=True),
    Param("nominal_topic", "/flexarm/nominal_trajectory", "uncompensated trajectory (latched)",
          read_only=True),
    Param("max_goal_bytes", 65536, "longest ~/goal text accepted, bytes", read_only=True,
          low=64, high=10_000_000),
    Param("max_goal_depth", 16, "deepest nesting of a goal's YAML/JSON", read_only=True,
          low=3, high=1000),
    Param("max_goal_aliases", 8, "most YAML aliases (*name) in a goal", read_only=True,
          low=0, high=1000),
    Param("max_file_bytes", 1 << 20, "largest motion_file read, bytes", read_only=True,
          low=64, high=1 << 30),
    Param("max_points", 20_000, "most points of a ~/rigid_trajectory or poses of a ~/path",
          read_only=True, low=2, high=10_000_000),
    Param("max_message_bytes", 8_000_000, "largest ~/rigid_trajectory or ~/path message decoded "
          "(bytes); larger ones are refused unread", read_only=True, low=1000, high=2_000_000_000),
    Param("queue_depth", 100, "depth of the ~/goal subscription and the service request queues "
          "(a burst larger than this from one sender may be dropped by the middleware)",
          read_only=True, low=1, high=100_000),
    Param("bag_dir", "bags", "directory for this run's bag; '' = do not record", read_only=True),
    Param("plan_on_start", True, "plan the parameters' motion once at start", read_only=True),
    Param("filter_hold", 2.0, "s at rest after a ~/rigid_trajectory or ~/path in the objective "
          "(residual vibration)", low=0.0, high=MAX_DURATION_S),
    Param("filter_approach_time", 2.0, "s of approach before a ~/rigid_trajectory, ~/path or "
          "~/task (the arm moves from rest to the pre-compensated start)", low=0.0,
          high=MAX_DURATION_S),
    Param("path_max_velocity", 0.5, "speed limit of P along a ~/path, m/s", low=1e-6, high=1e3),
    Param("path_max_acceleration", 0.5, "acceleration limit of P along a ~/path, m/s^2",
          low=1e-6, high=1e4),
) + DELIVERY_PARAMETERS + LEARN_PARAMETERS
