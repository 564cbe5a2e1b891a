"""The memory a request needs, computed before anything is allocated, against a budget.

A peer may ask for a 1e4 s goal, a 1e3 s task or a 20 000-point rigid trajectory over 1e4 s;
each allocates in proportion to its samples (and a task's knots grow with its duration, so its
sensitivities grow with the square). :func:`plan_memory` counts, in float64 words (8 bytes):

* simulation: every sample of the search grid (step ``settings.step`` or the integrator's) holds
  the problem's arrays (nominal drives, desired path, spline basis: 3 nd + 3 n3 + 9 words) and
  two simulations alive at once (the search's latest and a trial; each 6 nd + 3 nf + 25 words
  at its peak: drives, rates, accelerations and moments, flexible coordinates and rates, P and
  the rigid arm's P; measured with tracemalloc: 94 words a sample for the paper arm at n = 5,
  67 at n = 2, against 106 and 79 here); the scoring halves the step down to its ``min_step``
  (:func:`~flexarm_ros.planner.problem.step_converged`, 0.25 ms: the worst case, where a
  typical plan stops at 1 ms), three simulations and a problem alive on that grid (nominal,
  executed, the one being scored);
* sensitivities (least squares with the sensitivity Jacobian): per search sample the inputs' U
  (3 nc m), dP/dx (3 m), the Jacobian rows (3 m) and the linearisations (nf (2 nf + 3 nc)), m the
  decision values (nc corrected drives x n3 knots); finite differences: ``workers`` more
  simulations instead;
* published trajectory: nominal and compensated, 5 nd words per point, at ``sample_rate``;
* bag records and messages: each published trajectory as a ROS message (about 600 bytes of
  Python objects per point plus its 4 nd numbers) and as CDR in the bag (4 nd + 2 words), for
  the trajectory, nominal, controller and feedforward topics.

A request whose total passes the budget is refused in one line (:func:`check_memory`) that says
how much each part needs and which bound to change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flexarm_ros.errors import ConfigError

WORD = 8  # bytes of a float64
MESSAGE_POINT_BYTES = 600  # a JointTrajectoryPoint as Python objects (arrays, Duration)
MIN_SCORING_STEP = 2.5e-4  # s, step_converged's min_step
DEFAULT_MEMORY_BUDGET = 1e9  # bytes: 1 GB


@dataclass(frozen=True)
class MemoryEstimate:
    """Bytes a request needs by part, and the samples behind them."""

    samples: int  # on the search grid
    scoring_samples: int  # on the finest scoring grid
    points: int  # of the published trajectory
    simulation: float
    sensitivities: float
    trajectory: float
    bag: float

    @property
    def total(self) -> float:
        return self.simulation + self.sensitivities + self.trajectory + self.bag


def _sizes(model) -> tuple[int, int]:
    """Drives and flexible coordinates."""
    return len(model.drive_names), int(model.flex_index.size)


def simulation_words(model) -> int:
    """float64 words per sample of one simulation (see the module docstring)."""
    nd, nf = _sizes(model)
    return 6 * nd + 3 * nf + 25


def _samples(duration: float, step: float) -> int:
    """Samples of a grid over ``duration`` s at ``step`` (a float: no overflow for a huge one)."""
    return int(min(duration / step, 1e15)) + 1


def plan_memory(model, settings, duration: float) -> MemoryEstimate:
    """What planning a motion or reference of ``duration`` s with ``settings`` needs (the
    approach and the residual window added), by part; see the module docstring."""
    nd, nf = _sizes(model)
    total = settings.approach_time + duration + settings.residual_time
    step = settings.step or model.config.integrator.step
    k = _samples(total, step)
    fine = _samples(total, min(step, model.config.integrator.step, MIN_SCORING_STEP))
    nc = len(settings.drives) or min(3, nd)
    m = nc * settings.knots
    problem = 3 * nd + 3 * settings.knots + 9
    sim = simulation_words(model)
    simulation = WORD * (k * (problem + 2 * sim) + fine * (problem + 3 * sim))
    if settings.method == "least-squares" and settings.jacobian == "sensitivities":
        sensitivities = WORD * k * (3 * nc * m + 6 * m + nf * (2 * nf + 3 * nc))
    elif settings.method == "least-squares":
        sensitivities = WORD * k * settings.workers * sim
    else:
        sensitivities = 0.0
    points = _samples(settings.approach_time + duration, 1.0 / settings.sample_rate)
    trajectory = WORD * points * 2 * 5 * nd
    bag = points * 4 * (MESSAGE_POINT_BYTES + WORD * (8 * nd + 2))
    return MemoryEstimate(k, fine, points, float(simulation), float(sensitivities),
                          float(trajectory), float(bag))


def simulation_memory(model, duration: float, step: float, csv_columns: int = 0
                      ) -> MemoryEstimate:
    """What ``flexarm simulate`` of ``duration`` s at ``step`` needs: one simulation, the
    rigid arm's path, and with ``csv_columns`` the CSV rows (as Python floats, ~40 bytes a
    value, while they are written)."""
    k = _samples(duration, step)
    sim = WORD * k * 2 * simulation_words(model)
    return MemoryEstimate(k, k, 0, float(sim), 0.0, float(k * csv_columns * 40), 0.0)


def check_plan(model, settings, duration: float) -> None:
    """Refuse (ConfigError, one line) a plan of a ``duration`` s motion or reference with
    ``settings`` (its drives resolved) that would pass ``settings.memory_budget``."""
    check_memory(plan_memory(model, settings, duration), settings.memory_budget, "plan",
                 f"shorten the motion ({settings.approach_time:g} s approach + {duration:g} s "
                 f"+ {settings.residual_time:g} s residual window or hold), lower knots or "
                 "sample_rate, or raise memory_budget")


def check_simulation(model, duration: float, step: float, csv: bool, budget: float) -> None:
    """``flexarm simulate``: refuse (ConfigError, one line) a run that would pass ``budget``
    (``csv``: its time histories written too, 2 nd + nf + 12 columns)."""
    nd, nf = _sizes(model)
    columns = (2 * nd + nf + 12) if csv else 0
    check_memory(simulation_memory(model, duration, step, columns), budget, "simulate",
                 "shorten --duration, give a larger --step, or raise --memory-budget")


def _mb(b: float) -> str:
    return f"{b / 1e6:.4g} MB"


def check_memory(estimate: MemoryEstimate, budget: float, what: str, fix: str) -> None:
    """Raise ConfigError (one line) if ``estimate`` passes ``budget`` bytes: ``what`` needs
    how much, of which each part, and ``fix`` says which bound to change."""
    if not math.isfinite(estimate.total) or estimate.total > budget:
        e = estimate
        raise ConfigError(
            f"{what}: needs about {_mb(e.total)}, more than the memory budget {_mb(budget)} "
            f"(memory_budget): {e.samples} samples of the simulation {_mb(e.simulation)}, "
            f"sensitivities {_mb(e.sensitivities)}, {e.points} published points "
            f"{_mb(e.trajectory)}, messages and bag records {_mb(e.bag)}; {fix}")
