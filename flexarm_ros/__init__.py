"""flexarm_ros: feedforward trajectories for manipulators with flexible links (RFE method).

Layout: ``model`` (physics core, no ROS), ``planner`` (compensation problem, eqs. 7-9),
``recorder`` (rosbag2 MCAP bags), ``nodes`` (rclpy shells), ``cli`` (the ``flexarm`` command).

One BLAS thread unless the environment says otherwise (set before numpy loads its BLAS): the
linear algebra here is on small matrices (the least-squares Jacobians, a few thousand x 36),
where BLAS threads only contend with the compiled simulations and with other processes; on a
loaded 2-core machine an SVD of such a Jacobian took 0.28 s with two OpenBLAS threads against
0.01 s with one (docs/BENCHMARKS.md).
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
