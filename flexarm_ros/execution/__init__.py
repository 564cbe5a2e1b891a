"""Executing joint trajectories on the model, the way a trajectory controller does (no ROS).

Split as ``joint_trajectory_controller`` splits it:

* :mod:`.validation`: which rule an incoming ``JointTrajectory`` message breaks (reads the
  message's fields; no ROS import), and its conversion to the core's trajectory;
* :mod:`.run`: one accepted trajectory executed on the RFE model — the drives' interpolation,
  the simulation over the trajectory and the hold, the state at any instant, tracking metrics;
* :mod:`.clock`: the simulated time and when a trajectory received now starts (the lead);
* :mod:`.jobs`: the one worker queue of both nodes (newest preempts, one outcome per job).

The ``simulator`` node (:mod:`flexarm_ros.nodes.simulator_node`) only wires these to topics.
"""
