# Parameters of the simulator node: ros2 run flexarm_ros simulator --ros-args --params-file config/simulator.yaml
# SI units; angles in degrees only in parameters ending in _deg. Floats need a decimal point.
simulator:
  ros__parameters:
    manipulator_config: ""        # flexible-link spec (names its URDF); "" = config/robots/paper_arm/flexible.yaml (use the planner's)
    n: -1                         # sdes of link 3; -1 = the manipulator file's
    variant: ""                   # nonlinear | linear; "" = the manipulator file's
    trajectory_topic: /flexarm/trajectory
    trajectory_qos: both          # both (transient local + volatile subscriptions) | transient_local | volatile
    reference_topic: /flexarm/nominal_trajectory   # path the tracking summary also measures against; "" = none
    joint_states_topic: /joint_states
    publish_rate: 50.0            # Hz of simulated time
    real_time_factor: 1.0         # 0 = as fast as possible, publishing /clock (use_sim_time consumers)
    hold_time: 2.0                # s at the last point after each trajectory (residual vibration)
    initial_positions_deg: [0.0, 45.0, 0.0, 0.0, 135.0, 0.0]   # theta1, theta2, theta3, theta4x, theta4y, theta4z
    max_velocity: 0.0             # rad/s, 0 = unlimited
    max_acceleration: 0.0         # rad/s^2, 0 = unlimited
    max_duration: 600.0           # s, longest trajectory accepted
    start_tolerance_deg: 0.5      # deg; a first point at t = 0 farther from the current angles would jump: rejected
    base_frame: base
    link3_frame: link3
    bag_dir: bags                 # one bag per run in here; "" = do not record
