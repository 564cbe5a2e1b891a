# Parameters of the simulator node: ros2 run flexarm_ros simulator --ros-args --params-file config/simulator.yaml
# SI units; angles in degrees only in parameters ending in _deg. Floats need a decimal point.
simulator:
  ros__parameters:
    manipulator_config: ""        # flexible-link spec (names its URDF); "" = config/robots/paper_arm/flexible.yaml (use the planner's)
    n: -1                         # sdes of link 3; -1 = the manipulator file's
    variant: ""                   # nonlinear | linear; "" = the manipulator file's
    trajectory_topic: /flexarm/trajectory
    trajectory_qos: both          # both (transient local + volatile subscriptions) | transient_local | volatile
    controller_name: ""           # also listen on /<name>/joint_trajectory (volatile) like that JTC; "" = no
    queue_depth: 100              # trajectory subscription depth
    reference_topic: /flexarm/nominal_trajectory   # path the tracking summary also measures against; "" = none
    joint_states_topic: /joint_states
    publish_rate: 50.0            # Hz of simulated time
    real_time_factor: 1.0         # 0 = as fast as possible, publishing /clock (use_sim_time consumers)
    hold_time: 2.0                # s at the last point after each trajectory (residual vibration), <= 60
    # initial_positions_deg: [0.0, 45.0, 0.0, 0.0, 135.0, 0.0]   # one per drive (model order: the paper
    #   arm's theta1, theta2, theta3, theta4x, theta4y, theta4z), deg; unset = the start of the robot's motion.yaml / paper_90.yaml
    max_velocity: 0.0             # rad/s, 0 = unlimited
    max_acceleration: 0.0         # rad/s^2, 0 = unlimited
    max_duration: 600.0           # s, longest trajectory accepted
    max_points: 20000             # most points per trajectory
    max_message_bytes: 8000000    # larger messages are refused before decoding
    position_min_deg: [-360.0]    # deg, one for every drive or one per drive; narrower than the URDF's limits if set
    position_max_deg: [360.0]
    velocity_tolerance: 0.01      # rad/s, velocities vs the positions' rates; 0 = not checked
    start_tolerance_deg: 0.5      # deg; a first point at t = 0 farther from the current angles would jump: rejected
    base_frame: base
    link3_frame: ""               # frame of ~/tip_deflection; "" = the first flexible link's (the paper arm: link3)
    bag_dir: bags                 # one bag per run in here; "" = do not record
    plant: ""                     # a plant (config/plants/: issue_21, ...): the arm unlike its spec, noisy sensors; "" = the spec
