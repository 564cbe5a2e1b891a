"""The compensation problem (eqs. 7-9): planned drive corrections and the sampled trajectory."""

from flexarm_ros.planner.compensation import PAPER, PRESETS, PlanResult, PlanSettings, plan
from flexarm_ros.planner.trajectory import JointTrajectory, Limits, TrajectoryError

__all__ = ["PAPER", "PRESETS", "JointTrajectory", "Limits", "PlanResult", "PlanSettings", "TrajectoryError",
           "plan"]
