# Parameters of the planner node: ros2 run flexarm_ros planner --ros-args --params-file config/planner.yaml
# SI units; angles in degrees only in parameters ending in _deg. Floats need a decimal point.
planner:
  ros__parameters:
    manipulator_config: ""        # flexible-link spec (names its URDF); "" = config/robots/paper_arm/flexible.yaml
    n: -1                         # sdes of link 3; -1 = the manipulator file's
    variant: ""                   # nonlinear | linear; "" = the manipulator file's
    motion_file: ""               # motion YAML (e.g. config/motions/paper_180.yaml); "" = the inline motion below
    theta1_start_deg: 0.0         # inline motion (paper, section 2): cycloidal theta1 and theta2,
    theta1_end_deg: 90.0          #   theta3 = 0, theta4 = (0, 135, 0) deg
    theta2_start_deg: 45.0
    theta2_end_deg: 50.0
    duration: 5.0                 # s, motion time t_k
    preset: full                  # full (drives 1-3, rest-to-rest, 3D error + residual vibration) | paper (section 3)
    method: ""                    # nelder-mead | least-squares | learned | learned+refine; "" = the preset's
    learned_model: ""             # learned-planner file (flexarm train) for method learned / learned+refine
    knots: 0                      # decisive values per corrected drive; 0 = the preset's
    max_evaluations: 0            # simulations the optimiser may run; 0 = the preset's
    sample_rate: 100.0            # Hz, samples of the published trajectory; 0 = the preset's
    max_velocity: 0.0             # rad/s drive limit; 0 = the preset's (full: 2.0, paper: none)
    max_acceleration: 0.0         # rad/s^2 drive limit; 0 = the preset's (full: 3.0, paper: none)
    minimise_time: false          # plan the shortest motion to the motion's end pose within the limits and residual_bound (flexarm plan --minimise-time)
    residual_bound: 0.0001        # m, with minimise_time: peak residual vibration of P after the motion
    trajectory_topic: /flexarm/trajectory
    nominal_topic: /flexarm/nominal_trajectory
    controller_name: ""           # joint_trajectory_controller: /<name>/joint_trajectory to every subscriber, new ones while the arm rests at the plan's start; "" = none
    include_effort: false         # effort in the controller's message (only for the effort command interface)
    feedforward_topic: /flexarm/feedforward   # moments alone (effort only), with every controller delivery
    max_goal_bytes: 65536         # ~/goal text longer than this is refused
    max_goal_depth: 16            # deeper YAML/JSON nesting is refused
    max_goal_aliases: 8           # more YAML aliases (*name) are refused
    max_file_bytes: 1048576       # motion_file larger than this is refused
    max_points: 20000             # most points of a ~/rigid_trajectory / poses of a ~/path
    max_message_bytes: 8000000    # larger ~/rigid_trajectory / ~/path messages are refused unread
    queue_depth: 100              # ~/goal and service request queues
    bag_dir: bags                 # one bag per run in here; "" = do not record
    plan_on_start: true
    filter_hold: 2.0              # s at rest after a ~/rigid_trajectory or ~/path (residual vibration window)
    filter_approach_time: 2.0     # s of approach before a ~/rigid_trajectory, ~/path or ~/task
    path_max_velocity: 0.5        # m/s, speed of P along a ~/path (nav_msgs/Path)
    path_max_acceleration: 0.5    # m/s^2, acceleration of P along a ~/path
    joint_states_topic: /joint_states   # the arm's state: every request is planned from there; "" = from the motion's start
    rest_velocity: 0.001          # rad/s (m/s): faster, the arm is moving and a request is refused
    start_tolerance_deg: 0.5      # deg (mm): farther from a plan's start, ~/execute plans it again from the arm's pose
    measured_pose_topic: /simulator/end_effector_pose   # measured P (PoseStamped, base frame) ~/learn learns from; "" = no ~/learn
    learn_noise: 0.0001           # m, the tracker's noise of P: near this floor ~/learn repeats the trajectory
    learn_refit: "ei,damping,payload"   # re-identified from the runs before each ~/learn step ('' = the spec's model)
