"""The simulator's clock: simulated time, when a trajectory received now starts, its stamps (no ROS).

Two modes (the ``real_time_factor`` parameter):

* paced (factor > 0): simulated time = wall time since start x factor. A trajectory starts after
  a lead of three times its predicted integration time plus :data:`LEAD_MARGIN_S` (wall), so
  that the worker has integrated it by then; the prediction is the integration wall time per
  step, calibrated at start and following the last runs (fast to rise, slow to fall);
* as fast as possible (factor 0): simulated time = frames / rate, one frame per tick; a
  trajectory starts at the next frame (the clock waits for its integration).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from flexarm_ros.execution.run import ArmState, simulate_run, simulated_steps
from flexarm_ros.trajectory import JointTrajectory

LEAD_MARGIN_S = 0.05
"""Wall time added to the predicted integration time before a paced trajectory starts (s)."""


def seconds_per_step(model: Any, rest: ArmState, steps: int = 200) -> float:
    """Integration wall time per step (s), from a short run at rest (also compiles)."""
    h = model.config.integrator.step
    drives = tuple(model.drive_names)
    zero = np.zeros((2, len(drives)))
    still = JointTrajectory(np.array([0.0, steps * h]), np.tile(rest.theta, (2, 1)),
                            zero, zero, zero, drives)
    sim = simulate_run(model, still, 0.0, rest)
    return sim.wall_time / len(sim.t)


class SimClock:
    """Simulated time at ``rate`` frames per simulated second with ``real_time_factor``;
    ``step_s``: the predicted integration wall time per step (see the module docstring)."""

    def __init__(self, rate: float, real_time_factor: float, step_s: float) -> None:
        self.rate = rate
        self.rtf = real_time_factor
        self.ticks = 0  # frames published with real_time_factor 0
        self.step_s = step_s
        self._mono0 = time.monotonic()
        self._stamp_offset: float | None = None  # paced: node clock - simulated time / factor

    @property
    def fast(self) -> bool:
        """True with real_time_factor 0 (the simulated clock follows the frames)."""
        return self.rtf == 0

    def now(self) -> float:
        """Simulated time in s: ticks / rate (real_time_factor 0) or wall time * factor."""
        if self.fast:
            return self.ticks / self.rate
        return (time.monotonic() - self._mono0) * self.rtf

    def upcoming(self) -> float:
        """The simulated time of the frame about to be published."""
        return (self.ticks + 1) / self.rate if self.fast else self.now()

    def stamp_seconds(self, sim_time: float, wall_now_s: Callable[[], float]) -> float:
        """The header stamp (s) of the frame at ``sim_time``; ``wall_now_s``: reads the node
        clock's time now (paced mode stamps with the node's clock; it is read once, at the
        first paced stamp). Paced, the node clock's offset
        from the simulated time is taken at the first call and kept: every stamp is then the
        same function of the simulated time, so a state is the run at its own stamp and the
        stamps rise with it (read afresh each frame, the two clocks' readings were apart by
        whatever the scheduler did between them: under load stamps jittered by milliseconds
        and two frames 20 ms apart came out of order)."""
        if self.fast:
            return sim_time
        if self._stamp_offset is None:
            self._stamp_offset = wall_now_s() - self.now() / self.rtf
        return self._stamp_offset + sim_time / self.rtf

    def start_time(self, model: Any, duration: float, hold: float) -> float:
        """When a trajectory received now starts (simulated time): the next frame, or (paced)
        after a lead of three times its predicted integration time plus LEAD_MARGIN_S."""
        if self.fast:
            return (self.ticks + 1) / self.rate
        predicted = simulated_steps(model, duration, hold) * self.step_s
        return self.now() + max(1.0 / self.rate, (3.0 * predicted + LEAD_MARGIN_S) * self.rtf)

    def observe(self, wall_time: float, steps: int) -> None:
        """Follow the integration time of a run (fast to rise, slow to fall)."""
        self.step_s = max(0.5 * self.step_s, wall_time / steps)
