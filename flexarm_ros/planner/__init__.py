"""The compensation problem (eqs. 7-9): settings and presets (:mod:`.settings`), the splines
(:mod:`.splines`), the problem (:mod:`.problem`), the search (:mod:`.search`), the robust objective
(:mod:`.ensemble`), input shaping (:mod:`.shaping`), tasks in space and the library."""

from flexarm_ros.planner.search import PlanResult, plan
from flexarm_ros.planner.settings import PAPER, PRESETS, PlanSettings
from flexarm_ros.trajectory import JointTrajectory, Limits, TrajectoryError

__all__ = ["PAPER", "PRESETS", "JointTrajectory", "Limits", "PlanResult", "PlanSettings",
           "TrajectoryError", "plan"]
