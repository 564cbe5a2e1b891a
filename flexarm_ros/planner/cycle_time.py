"""Cycle time (issue 22): the shortest rest-to-rest motion whose compensated trajectory keeps the
drive limits and leaves P vibrating by at most a residual bound r after it.

The motion from the start to the end pose of a motion file is a chain of moving-average filters
(:mod:`flexarm_ros.planner.smoother`): every drive moves as start + Delta_i s(t). The nominal at
duration t_k is the shortest chain within the drive velocity and acceleration limits that holds
a filter of k damped periods of the first mode, weighted e^{-sigma t} (:class:`Chain`: it leaves
that damped mode at rest; Biagiotti & Melchiorri 2012's frequency-domain specification, for a
damped mode), its free box stretched to t_k (:func:`mode_matched_chain`). On it the
compensation (eqs. 7-9: spline corrections of the drives, least squares with the exact
sensitivities, :mod:`~flexarm_ros.planner.cycle_solve`) cancels what the one-mode filter
misses (the higher modes, the centrifugal and gravity terms of eq. 5, the coupling of the
drives), searched on a coarse grid and defect-corrected against the published trajectory
executed at the fine (step-converged) step, the start pinned, :data:`CYCLE_SETTINGS`.

Duration is the *outer* variable: feasible(t_k) is "the published trajectory at t_k keeps every
limit and its peak residual of P, at the fine step, is <= r"; :func:`minimise_time` tries the
chain's shortest t_k, brackets upwards (steps 5, 10, 20 x ``tolerance``), bisects down to
``tolerance``, each plan warm-started from the nearest feasible plan's decisive values (the knots
sit at the same fractions of t_k), and confirms the shortest feasible one by halving the step
again (:func:`confirmed`). Why outer, not a decision variable: the bound and the limits are hard
and checked on the published, step-converged trajectory, which a gradient in t_k (through the
knot times, the grid and the nominal) sees only in the search's discretisation; the residual is
not monotone in t_k (the free box passes through multiples of the higher modes' periods), which
a bracket tolerates and a local gradient does not; the planner's limits hold at its samples,
and JTC's interpolation between them may overshoot (repeated with narrower ones,
:func:`plan_at`). The price, 4-8 coarse searches, is small against the fine scoring (one
simulation at the fine step per iterate).

Limits are per-drive arrays (:class:`DriveBounds`, from ``model.limits``: URDF velocity and
effort, the configured acceleration), checked on the published trajectory: velocities and
accelerations at its samples and on JTC's quintic between them, its feedforward moments.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from flexarm_ros.execution.metrics import rest_state
from flexarm_ros.model.dynamics import points
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.simulate import Simulation
from flexarm_ros.planner.problem import Problem, Reference
from flexarm_ros.planner.settings import PlanSettings
from flexarm_ros.planner.smoother import (
    Chain,
    limit_constants,
    mode_matched_chain,
    stretched_chain,
    time_optimal_duration,
)
from flexarm_ros.trajectory import JointTrajectory, Limits, checked_times, sample


@dataclass(frozen=True)
class DriveBounds:
    """Per-drive limits in the model's drive order (inf: none): velocity (rad/s; URDF ``<limit
    velocity>``), acceleration (rad/s^2; configured), effort (N m; URDF ``<limit effort>``), and
    jerk_time (s): the smallest filter, over which the acceleration ramps from and to zero."""

    velocity: np.ndarray
    acceleration: np.ndarray
    effort: np.ndarray
    jerk_time: float = 0.03

    def __post_init__(self) -> None:
        for name in ("velocity", "acceleration", "effort"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.ndim != 1 or np.any(~(a > 0)):
                raise ValueError(f"DriveBounds.{name}: {a} must be one value > 0 per drive")
            object.__setattr__(self, name, a)
        if not self.jerk_time > 0:
            raise ValueError(f"DriveBounds.jerk_time: {self.jerk_time} must be > 0 s")


@dataclass(frozen=True)
class PointToPoint:
    """A rest-to-rest move of every drive from ``start`` to ``end`` (rad, model drive order)."""

    start: np.ndarray
    end: np.ndarray

    @property
    def delta(self) -> np.ndarray:
        return np.asarray(self.end, dtype=float) - np.asarray(self.start, dtype=float)

    def lower_bound(self, bounds: DriveBounds) -> float:
        """T*: no motion within the velocity and acceleration limits is shorter."""
        return time_optimal_duration(self.delta, bounds.velocity, bounds.acceleration)

    def rigid_chain(self, bounds: DriveBounds) -> Chain:
        """The rigid arm's time-optimal chain at the limits (x :data:`CHAIN_MARGIN`): boxes
        (T_v, T_a, jerk_time)."""
        Tv, Ta = limit_constants(self.delta, CHAIN_MARGIN * bounds.velocity,
                                 CHAIN_MARGIN * bounds.acceleration)
        return Chain((Tv, Ta, bounds.jerk_time))

    def drives(self, chain: Chain, shaper: tuple[np.ndarray, np.ndarray] | None = None):
        """drives(t) of the ``chain`` (each drive start + its Delta times the unit
        profile; a ``shaper`` (times, amplitudes) convolves it: sum_i A_i s(t - t_i), exact)."""
        start, delta = np.asarray(self.start, dtype=float), self.delta
        times, amps = shaper if shaper is not None else (np.zeros(1), np.ones(1))

        def drives(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            t = np.asarray(t, dtype=float)
            parts = [chain.profile(t - ti, delta) for ti in times]
            pos, vel, acc = (sum(a * p[k] for a, p in zip(amps, parts)) for k in range(3))
            return start + pos, vel, acc
        return drives


def quasi_static_path(model: RfeModel, move: PointToPoint, drives, duration: float):
    """path(t) of a :class:`Reference`: P of the rigid arm at the nominal angles plus the sag of
    the flexible arm at rest, interpolated from the start's to the end's with the motion's
    progress; after the motion exactly where the flexible arm rests at the end pose (the
    objective's residual target: vibration about that rest)."""
    rigid = model.rigid
    sag = [rest_state(model, th)[0] - _rigid_P(rigid, th) for th in (move.start, move.end)]
    scale = np.abs(move.delta)
    k = int(np.argmax(scale))

    ends = [_rigid_P(rigid, th) for th in drives(np.array([-1.0, duration + 1.0]))[0]]
    cache: dict[bytes, np.ndarray] = {}  # the same grid asked again (every fine scoring)

    def path(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        key = t.tobytes()
        if key not in cache:
            theta = drives(t)[0]
            frac = np.clip((theta[:, k] - move.start[k]) / move.delta[k], 0.0, 1.0)[:, None]
            P = np.empty((t.size, 3))
            # at rest before and after the motion the drives are exactly at the end poses
            before, after = t <= 0.0, t >= duration
            P[before], P[after] = ends[0], ends[1]
            moving = ~(before | after)
            P[moving] = [_rigid_P(rigid, th) for th in theta[moving]]
            cache[key] = P + (1 - frac) * sag[0] + frac * sag[1]
            if len(cache) > 8:
                cache.pop(next(iter(cache)))
        return cache[key].copy()
    return path


def _rigid_P(rigid: RfeModel, theta: np.ndarray) -> np.ndarray:
    q = np.zeros(rigid.nq)
    q[rigid.drive_index] = theta
    return points(rigid, q)["P"]


def reference(model: RfeModel, move: PointToPoint, chain: Chain,
              shaper: tuple[np.ndarray, np.ndarray] | None = None) -> Reference:
    """The :class:`Reference` of the ``chain`` (optionally shaped) for the planner."""
    drives = move.drives(chain, shaper)
    duration = chain.duration + (float(shaper[0][-1]) if shaper is not None else 0.0)
    return Reference(duration, drives, quasi_static_path(model, move, drives, duration))


def first_mode_period(model: RfeModel, theta: np.ndarray) -> tuple[float, float]:
    """The damped period T_d (s) of the lowest mode about the rest at ``theta`` and its decay
    rate sigma = zeta omega (1/s) (:func:`~flexarm_ros.planner.shaping.first_mode`)."""
    from flexarm_ros.planner.shaping import first_mode

    omega, zeta = first_mode(model, theta)
    return 2.0 * math.pi / (omega * math.sqrt(1.0 - zeta**2)), zeta * omega


# --- scoring a published trajectory against the limits and the residual bound

LIMIT_NAMES = ("velocity", "acceleration", "effort")


def limit_ratios(traj: JointTrajectory, bounds: DriveBounds, per_segment: int = 8,
                 ) -> dict[str, float]:
    """The largest |value| / limit over the drives of the published trajectory's velocities and
    accelerations (at its samples and on the quintic between them that JTC and the simulator
    follow) and of its feedforward moments (the efforts): <= 1 keeps the limit."""
    _, vel, acc, _ = sample(traj, checked_times(traj.t, per_segment))
    return {"velocity": float(np.max(np.abs(vel) / bounds.velocity)),
            "acceleration": float(np.max(np.abs(acc) / bounds.acceleration)),
            "effort": float(np.max(np.abs(traj.efforts) / bounds.effort))}


def converged_residual(model: RfeModel, ref: Reference, settings: PlanSettings,
                       traj: JointTrajectory, *, rtol: float = 0.02, min_step: float = 1.25e-4,
                       ) -> tuple[float, float]:
    """Peak residual vibration of P (m, about its rest at the final pose, over the residual
    window) of executing ``traj`` (:meth:`Problem.execute`), the step halved from the
    configured one until it changes by < ``rtol``; returns (residual, step)."""
    return converged_execution(model, ref, settings, traj, rtol=rtol, min_step=min_step)[:2]


def converged_execution(model: RfeModel, ref: Reference, settings: PlanSettings,
                        traj: JointTrajectory, *, rtol: float = 0.02, min_step: float = 1.25e-4,
                        moments: bool = False, known: float | None = None,
                        ) -> tuple[float, float, Problem, Simulation]:
    """:func:`converged_residual` with the problem and the execution at the converged step
    (with the drive moments if ``moments``): what a scoring at that step would simulate again.
    ``known``: the residual at the starting step, already scored (halving starts below it)."""
    h = min(settings.step or math.inf, model.config.integrator.step)
    prev = known
    if known is not None:
        h /= 2
    while True:
        problem = Problem(model, ref, replace(settings, step=h), rigid=model.rigid)
        sim = problem.execute(traj, moments=moments)
        value = problem.metrics(sim)["peak_residual_P_vibration_m"]
        if prev is not None and (abs(value - prev) <= rtol * max(value, 1e-300)
                                 or h / 2 < min_step):
            return value, h, problem, sim
        prev, h = value, h / 2


@dataclass
class Candidate:
    """One duration's motion: the published trajectory, its residual (at the fine step), its
    limit ratios, feasibility; for a compensated one the decisive values by drive, the
    simulations the coarse searches ran and the residual after each defect correction."""

    duration: float
    chain: Chain
    trajectory: JointTrajectory
    residual_m: float
    residual_step_s: float
    ratios: dict[str, float]
    residual_bound_m: float
    decisive: dict[str, np.ndarray] | None = None
    evaluations: int = 0
    corrections: list[dict] | None = None
    nominal_trajectory: JointTrajectory | None = None  # the chain uncorrected (compensated ones)
    nominal_residual_m: float | None = None
    scored_on: tuple[Reference, PlanSettings] | None = None  # what its residual was scored on

    @property
    def compensated(self) -> bool:
        return self.decisive is not None

    @property
    def violated(self) -> list[str]:
        """The limits this candidate breaks ('residual' for the bound)."""
        bad = [k for k in LIMIT_NAMES if self.ratios[k] > 1.0 + 1e-9]
        return bad + (["residual"] if self.residual_m > self.residual_bound_m else [])

    @property
    def feasible(self) -> bool:
        return not self.violated

    def summary(self) -> dict:
        return {"duration_s": self.duration, "chain": self.chain.summary(),
                "peak_residual_P_vibration_m": self.residual_m,
                "residual_step_s": self.residual_step_s,
                "limit_ratios": self.ratios, "feasible": self.feasible,
                "violated": self.violated, "compensated": self.compensated,
                "corrected_drives": sorted(self.decisive) if self.decisive else [],
                "evaluations": self.evaluations,
                "defect_corrections": self.corrections or []}


# --- the search over the duration

CHAIN_MARGIN = 0.995
"""The chains (the nominal and the rigid baseline) are built for the limits times this: sampled
at 100 Hz and interpolated by JTC's quintic, a chain exactly at a limit overshoots it by ~0.1 %
between the samples."""

LIMIT_MARGIN = 0.99
"""The planner's velocity/acceleration limits (constraints at the published samples) are the
drives' times this: JTC's quintic between the samples may overshoot a little, the published
trajectory is then checked against the true limits."""


WARM_BUDGET = 3
"""A warm-started plan (from the nearest feasible one's decisive values) gets 1/this of the
least-squares budget: it starts near an optimum."""

HOPELESS = 3.0
"""If the shortest chain alone leaves more than this times the residual bound, the longer ones
are not scored alone (each scoring is a step-converged simulation): they are compensated."""


@dataclass
class CycleTime:
    """Outcome of :func:`minimise_time`: the shortest feasible candidate found (None: none up to
    ``max_duration``), every candidate tried in order, the lower bound T*, the chain's shortest
    duration and the first mode's period."""

    best: Candidate | None
    tried: list[Candidate]
    lower_bound_s: float
    shortest_chain_s: float
    period_s: float
    planning_time_s: float
    planning_cpu_s: float = float("nan")  # process CPU time (all threads): load-independent

    @property
    def active_limit(self) -> str:
        """What stops a shorter motion: the constraint the longest infeasible candidate shorter
        than the best broke (the residual bound or a drive limit), or, when the chain's shortest
        duration was feasible, the drive limit that defines that chain."""
        if self.best is None:
            return "none feasible"
        shorter = [c for c in self.tried if c.duration < self.best.duration and not c.feasible]
        if shorter:
            return ",".join(max(shorter, key=lambda c: c.duration).violated)
        return max(("velocity", "acceleration"), key=lambda k: self.best.ratios[k])

    def summary(self) -> dict:
        b = self.best
        return {"duration_s": b.duration if b else None, "active_limit": self.active_limit,
                "peak_residual_P_vibration_m": b.residual_m if b else None,
                "residual_step_s": b.residual_step_s if b else None,
                "limit_ratios": b.ratios if b else None,
                "chain": b.chain.summary() if b else None,
                "lower_bound_T_star_s": self.lower_bound_s,
                "duration_over_T_star": b.duration / self.lower_bound_s if b else None,
                "shortest_chain_s": self.shortest_chain_s, "mode_period_s": self.period_s,
                "corrected_drives": sorted(b.decisive) if b and b.decisive else None,
                "planning_time_s": self.planning_time_s,
                "planning_cpu_s": self.planning_cpu_s,
                "plans": [c.summary() for c in self.tried]}


CYCLE_SETTINGS = {"knots": 24, "residual_weight": 1e6, "tolerance": 1e-6, "max_evaluations": 3000,
                  "step": 0.0025}
"""What ``flexarm plan --minimise-time`` changes in the preset for the plans of
:func:`minimise_time`: 24 knots per drive (one per ~0.07 s of a 1.6 s motion: the paper arm's
second horizontal mode, 6.8 Hz, which only theta1 excites and cancels, has a period of 0.15 s; with
16 knots and theta1 corrected its shortest chain left 0.19 mm, with 24 0.050 mm); the residual
window weighted 1e6 (the path error during the motion is no goal of a point-to-point move; at
1e4 it still outweighed a residual of 0.6 mm); least squares to a relative change of 1e-6
within 3000 simulations; the search at h = 2.5 ms (the paper's 90-degree move at 1.635 s: 0.70
mm after a search at 10 ms, 0.23 mm at 5 ms, scored step-converged)."""


def cycle_settings(settings: PlanSettings, **given) -> PlanSettings:
    """``settings`` with :data:`CYCLE_SETTINGS`, except the fields ``given`` (not None)."""
    return replace(settings, **{**CYCLE_SETTINGS,
                                **{k: v for k, v in given.items() if v is not None}})


def inner_settings(settings: PlanSettings, bounds: DriveBounds, drives: tuple[str, ...],
                   period: float = math.inf) -> PlanSettings:
    """The compensation problem of one duration: rest-to-rest quintic corrections of ``drives``,
    the start pinned (an approach of one sample), the search's step at most 1/40 of the mode's
    ``period`` (the UR5's 6 Hz mode at the full preset's 10 ms: the search saw another residual
    than the step-converged scoring); the limits are set by :func:`plan_at`."""
    step = min(settings.step or math.inf, period / 40.0)
    return replace(settings, boundary="rest", drives=drives,
                   approach_time=1.0 / settings.sample_rate,
                   step=None if math.isinf(step) else step)


class FineGrid:
    """The fine step at which candidates are scored: found once, step-converged (halved from the
    model's configured step until the residual changes by < 2 %, :func:`converged_residual`) on
    the first compensated candidate, then reused for every candidate (one execution each: the
    published trajectory's residual and its feedforward moments); the candidate reported is
    confirmed by halving it again (:func:`confirmed`)."""

    def __init__(self) -> None:
        self.step: float | None = None

    def score(self, model: RfeModel, ref: Reference, settings: PlanSettings,
              traj: JointTrajectory, learn: bool = True) -> tuple[float, float, JointTrajectory]:
        """(residual m, step s, ``traj`` with the efforts of the execution at that step); the
        first call with ``learn`` finds the step (without: step-converged for this one)."""
        if self.step is None:  # the execution at the converged step is the scoring's
            residual, step, problem, sim = converged_execution(model, ref, settings, traj,
                                                               moments=True)
            self.step = step if learn else None
        else:
            problem = Problem(model, ref, replace(settings, step=self.step), rigid=model.rigid)
            sim = problem.execute(traj, moments=True)
            residual = problem.metrics(sim)["peak_residual_P_vibration_m"]
        return residual, float(problem.t[1]), replace(traj, efforts=sim.moments_at(traj.t))


def plan_at(model: RfeModel, move: PointToPoint, chain: Chain,
            settings: PlanSettings, bounds: DriveBounds, residual_bound: float,
            warm: dict[str, np.ndarray] | None = None, fine: FineGrid | None = None,
            retries: int = 2) -> Candidate:
    """The compensation of the ``chain`` (:mod:`~flexarm_ros.planner.cycle_solve`): least
    squares on the search's grid from the decisive values ``warm`` (by drive; a drive without:
    zero; every drive of ``settings.drives`` corrected, the one at its limit too: the limits
    are constraints, a start beyond the planner's narrower ones is projected onto them), then
    defect-corrected against the published trajectory executed at the ``fine`` step, each
    iterate scored there. The planner's limits hold at the samples only: if the
    published trajectory breaks a velocity or acceleration limit by the ratio rho, the solve is
    repeated from its own values with the planner's limits narrowed by rho^2 (at most
    ``retries`` times)."""
    from flexarm_ros.planner.cycle_solve import WeightedProblem, defect_corrected

    fine = fine or FineGrid()
    ref = reference(model, move, chain)
    warm = dict(warm or {})
    margin = LIMIT_MARGIN
    evaluations = 0
    zero = np.zeros(settings.knots)
    x = np.concatenate([warm.get(d, zero) for d in settings.drives])
    fine_settings = replace(settings, step=None)
    for attempt in range(retries + 1):
        s = replace(settings, limits=Limits(tuple(margin * bounds.velocity),
                                            tuple(margin * bounds.acceleration)))
        problem = Problem(model, ref, s, rigid=model.rigid)
        weighted = WeightedProblem(problem)
        budget = max(1, settings.max_evaluations // (problem.size + 1))
        if warm and attempt == 0:  # started near an optimum: a third of the budget
            budget = max(1, budget // WARM_BUDGET)
        x = weighted.solve(x, budget, settings.tolerance)
        scored: dict[bytes, tuple] = {}

        def score(x: np.ndarray, problem=problem, scored=scored) -> tuple[float, bool, bool]:
            if x.tobytes() not in scored:
                traj = problem.trajectory(x)
                residual, h, traj = fine.score(model, ref, fine_settings, traj)
                scored[x.tobytes()] = (residual, h, traj, limit_ratios(traj, bounds))
            residual, _, _, ratios = scored[x.tobytes()]
            kept = all(v <= 1.0 for v in ratios.values())
            return residual, kept, kept and residual <= residual_bound
        score(x)  # the coarse optimum (the first call of a search also finds the fine step)
        fine_problem = Problem(model, ref, replace(s, step=fine.step), rigid=model.rigid)
        x, history = defect_corrected(weighted, fine_problem, x, score=score,
                                      bound=residual_bound)
        evaluations += problem.evaluations
        residual, h, traj, ratios = scored[x.tobytes()]
        over = max(ratios["velocity"], ratios["acceleration"])
        if over <= 1.0 or attempt == retries or residual > residual_bound:
            break  # (narrower limits do not lower a residual already beyond the bound)
        margin /= over**2
    values = {problem.drive_names[c]: row.copy() for c, row in zip(problem.columns,
                                                                     problem.values(x))}
    return Candidate(ref.duration + settings.approach_time, chain, traj, residual, h, ratios,
                     residual_bound, values, evaluations, history,
                     scored_on=(ref, fine_settings))


def score_chain(model: RfeModel, move: PointToPoint, chain: Chain, settings: PlanSettings,
                bounds: DriveBounds, residual_bound: float, fine: FineGrid,
                shaper: tuple[np.ndarray, np.ndarray] | None = None) -> Candidate:
    """The ``chain`` alone (optionally ``shaper``-shaped; no correction, from rest:
    ``settings.approach_time`` 0) published like a plan (efforts: the drive moments of its
    execution) and scored on the ``fine`` grid (step-converged if it has no step yet)."""
    ref = reference(model, move, chain, shaper)
    problem = Problem(model, ref, settings, rigid=model.rigid)
    residual, h, traj = fine.score(model, ref, settings, problem.trajectory(
        np.zeros(problem.size)), learn=False)
    return Candidate(ref.duration, chain, traj, residual, h, limit_ratios(traj, bounds),
                     residual_bound, scored_on=(ref, settings))


def minimise_time(model: RfeModel, move: PointToPoint, bounds: DriveBounds,
                  settings: PlanSettings, residual_bound: float = 1e-4, *,
                  tolerance: float = 0.01, max_plans: int = 10, max_factor: float = 2.0,
                  progress: Callable[[str], None] | None = None) -> CycleTime:
    """The shortest duration (within ``tolerance`` s) whose compensated trajectory keeps
    ``bounds`` and leaves a peak residual of P <= ``residual_bound`` (m): the chain's shortest
    duration first, then upwards by 5, 10, 20 ... x ``tolerance`` until feasible (at most
    ``max_factor`` x T*), then bisection; at each duration the chain alone, and the
    compensation planner on it if that does not keep the bound; at most ``max_plans``
    durations (module docstring)."""
    import time

    start, cpu = time.perf_counter(), time.process_time()
    say = progress or (lambda line: None)
    period, decay = first_mode_period(model, move.start)
    base, free = mode_matched_chain(move.delta, CHAIN_MARGIN * bounds.velocity,
                                    CHAIN_MARGIN * bounds.acceleration, bounds.jerk_time,
                                    period, decay)
    candidates = settings.drives or tuple(model.drive_names[:3])
    T_star = move.lower_bound(bounds)
    tried: list[Candidate] = []
    fine = FineGrid()
    hopeless: list[Candidate] = []  # the shortest chain alone, if far beyond the bound

    def attempt(duration: float) -> Candidate:
        feasible = [c for c in tried if c.feasible]
        near = min(feasible or tried, key=lambda c: abs(c.duration - duration), default=None)
        chain = stretched_chain(base, free, duration)
        inner = inner_settings(settings, bounds, candidates, period)
        # the chain alone (from rest at the start: no approach): no plan if it keeps the bound
        alone = None if hopeless else score_chain(
            model, move, chain, replace(inner, approach_time=0.0), bounds, residual_bound, fine)
        if alone is not None and alone.residual_m > HOPELESS * residual_bound:
            hopeless.append(alone)  # stretching the chain will not bring it within the bound
        c = alone
        if c is None or not c.feasible:
            c = plan_at(model, move, chain, inner, bounds, residual_bound,
                        near.decisive if near is not None else None, fine)
            if alone is not None:
                c.nominal_trajectory, c.nominal_residual_m = alone.trajectory, alone.residual_m
        tried.append(c)
        say(f"  t = {c.duration:.3f} s ({'planned' if c.compensated else 'the chain alone'}): "
            f"residual {1e3 * c.residual_m:.4f} mm, limits "
            + ", ".join(f"{k} {v:.3f}" for k, v in c.ratios.items())
            + (" feasible" if c.feasible else f" breaks {','.join(c.violated)}"))
        return c

    def judged(duration: float) -> tuple[bool, float]:
        c = attempt(duration)
        return c.feasible, c.chain.duration

    lo_t = base.duration  # the chain's duration (a plan adds its one-sample approach)
    grow_then_bisect(judged, lo_t, 5 * tolerance, max_factor * T_star, tolerance,
                     lambda: len(tried) < max_plans)
    best = tried[0] if tried[0].feasible else confirmed(model, tried)
    return CycleTime(best, tried, T_star, lo_t, period, time.perf_counter() - start,
                     time.process_time() - cpu)


def grow_then_bisect(judged: Callable[[float], tuple[bool, float]], shortest: float,
                     first_step: float, longest: float, tolerance: float,
                     may_try: Callable[[], bool]) -> None:
    """The outer search of a shortest feasible value (a duration, or a stretch of a time law):
    ``shortest`` first; if infeasible, upwards by ``first_step``, then twice that, four times
    ... (not beyond ``longest``) until feasible, then bisection of the bracket to
    ``tolerance``, while ``may_try()``. ``judged(x)`` -> (feasible, the value it was judged
    at, which may differ from ``x``); the caller keeps what was tried."""
    feasible, lo = judged(shortest)
    if feasible:
        return
    step, hi = first_step, None
    while may_try() and lo + step <= longest:
        feasible, x = judged(lo + step)
        if feasible:
            hi = x
            break
        lo, step = x, 2 * step
    while hi is not None and hi - lo > tolerance and may_try():
        feasible, x = judged(0.5 * (lo + hi))
        lo, hi = (lo, x) if feasible else (x, hi)


def confirmed(model: RfeModel, tried: list[Candidate]) -> Candidate | None:
    """The shortest feasible candidate whose residual stays within the bound when its step is
    halved again (until it changes by < 2 %, :func:`converged_residual`): the figure reported
    is step-converged; one that fails is marked with its finer residual and the next tried."""
    for c in sorted((c for c in tried if c.feasible), key=lambda c: c.duration):
        ref, settings = c.scored_on
        c.residual_m, c.residual_step_s = converged_execution(
            model, ref, replace(settings, step=c.residual_step_s), c.trajectory,
            known=c.residual_m)[:2]
        if c.feasible:
            return c
    return None


def bounds_from_limits(limits, jerk_time: float = 0.03) -> DriveBounds:
    """:class:`DriveBounds` of a :class:`~flexarm_ros.description.limits.DriveLimits` (the
    model's URDF limits with the configured rates applied: ``limits.with_rates``)."""
    return DriveBounds(np.array(limits.velocity), np.array(limits.acceleration),
                       np.array(limits.effort), jerk_time)


def move_of(model: RfeModel, motion, settings: PlanSettings, jerk_time: float = 0.03):
    """The point-to-point move of a motion file or a :class:`Reference` (a task's PTP: its
    drives' angles at 0 and at t_k), the
    drives' limits (the model's URDF limits with the settings' configured velocity and
    acceleration: the narrower wins) and their :class:`DriveBounds`."""
    from flexarm_ros.planner.problem import nominal_drives

    names = tuple(model.drive_names)
    ends = nominal_drives(motion, np.array([0.0, motion.duration]), names)[0]
    vel, acc = settings.limits.per_drive(names)
    limits = model.limits.with_rates(vel, acc)
    return PointToPoint(ends[0], ends[1]), limits, bounds_from_limits(limits, jerk_time)
