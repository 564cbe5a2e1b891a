"""The physics core: RFE discretisation, equations of motion (5), drives (6), Newmark. No ROS."""

from flexarm_ros.model.builder import build_model
from flexarm_ros.model.publish import describe
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.simulate import Simulation, SimulationError, simulate, simulate_drives

__all__ = ["RfeModel", "Simulation", "SimulationError", "build_model", "describe", "simulate",
           "simulate_drives"]


def _drop_stale_kernel_caches() -> None:
    """Before any kernel runs: empty the disk caches compiled from other kernel sources
    (:func:`~flexarm_ros.model.jit.drop_stale_caches`)."""
    from flexarm_ros.model import jit

    try:
        jit.drop_stale_caches(jit.kernel_dispatchers(), jit.kernel_sources_fingerprint())
    except OSError:  # a source that cannot be read: numba's own check stays
        pass


_drop_stale_kernel_caches()
