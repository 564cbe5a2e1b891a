"""The physics core: RFE discretisation, equations of motion (5), drives (6), Newmark. No ROS."""

from flexarm_ros.model.builder import build_model
from flexarm_ros.model.publish import describe
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.simulate import Simulation, SimulationError, simulate, simulate_drives

__all__ = ["RfeModel", "Simulation", "SimulationError", "build_model", "describe", "simulate",
           "simulate_drives"]
