"""What one request to the planner node is and how it runs, without ROS.

A :class:`PlanRequest` is fixed when it is requested (the parameters of that moment); the
node's job queue (:mod:`flexarm_ros.execution.jobs`) runs it with :func:`run_request` in its
worker. The learned planner of ``learned_model`` is read once per file and robot
(:class:`LearnedPlanners`). The summaries the node publishes on ``~/plan_summary`` are built
here (:func:`done_summary`, :func:`learned_summary`, :func:`stopped_summary`), one key set
each, so that the node only sends them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from flexarm_ros.description.motion import Motion
from flexarm_ros.description.spec import ManipulatorConfig
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import RfeModel, build_model
from flexarm_ros.planner import PlanSettings, plan
from flexarm_ros.planner.library import robot_fingerprint
from flexarm_ros.planner.settings import settings_with_overrides

Progress = Callable[[int, float, float], None]


@dataclass(frozen=True)
class PlanRequest:
    """Everything one plan needs, fixed when it is requested."""

    model: RfeModel  # built once for the request: its config, payload and rigid variants
    motion: Motion
    label: str
    settings: PlanSettings
    source: str
    spatial: Any = None  # (model, progress) -> (PlanResult, summary extras): a task or filter job
    learned: Any = None  # (LearnedPlanner, method, payload kg) for method learned / learned+refine
    residual_bound: float | None = None  # m: minimise the duration (issue 22) within this bound

    @property
    def predicts(self) -> bool:
        """Method ``learned``: the answer is the learned planner's prediction, no PlanResult."""
        return self.learned is not None and self.learned[1] != "learned+refine"


@dataclass
class Delivery:
    """The latest finished plan and whether the controller has had it."""

    number: int
    result: Any  # a PlanResult, or a LearnedAnswer (method learned): both have .trajectory
    delivered: bool = False


class LearnedPlanners:
    """The learned planner of the last ``learned_model`` file and robot asked for: a bad file
    is refused in one line and the planner read before stays."""

    def __init__(self) -> None:
        self._cache: tuple[tuple[str, str], Any] | None = None
        self._warm = False

    def load(self, path: str, cfg: ManipulatorConfig) -> Any:
        """Read ``path`` now (a parameter set: the file may have changed) and keep it; raises
        ConfigError naming ``learned_model`` (the planner read before stays)."""
        from flexarm_ros.planner.learned import LearnedPlanner

        planner = LearnedPlanner.load(path, cfg, where="learned_model")
        self._cache, self._warm = ((path, robot_fingerprint(cfg)), planner), False
        return planner

    def get(self, values: dict[str, Any], cfg: ManipulatorConfig, motion: Motion,
            ) -> tuple[Any, str, float]:
        """(planner, method, payload kg) for the parameter ``values``, checked against the
        robot and the motion (one of its family); raises ConfigError."""
        from flexarm_ros.planner.learned import answer
        from flexarm_ros.planner.library import item_model, payload_mass

        path = values["learned_model"]
        if not path:
            raise ConfigError(f"learned_model: method {values['method']!r} needs a model file "
                              "(flexarm train)")
        payload = payload_mass(cfg, motion.payload)  # kg at P on top of the own
        if self._cache is None or self._cache[0] != (path, robot_fingerprint(cfg)):
            self.load(path, cfg)
        planner = self._cache[1]
        planner.family.parameters_of(motion, payload)  # refuse a motion outside the family now
        if not self._warm:  # one answer now loads the compiled kernels (~0.4 s): requests warm
            answer(planner, item_model(build_model(cfg), payload), motion,
                   payload)
            self._warm = True
        return planner, values["method"], payload


def spatial_settings(values: dict[str, Any], reference: Any, hold: float,
                     task_limits: tuple[float, float] | None = None) -> PlanSettings:
    """The task preset for ``reference`` (a task in space or filter job) with the node
    parameters ``values`` that are set (drive limits: the task's, else the node's, else the
    preset's)."""
    from flexarm_ros.nodes.parameters import set_value
    from flexarm_ros.planner.path_compensation import TASK_SETTINGS, task_settings

    vel, acc = task_limits or (0.0, 0.0)
    vel = vel if 0 < vel < float("inf") else values["max_velocity"]
    acc = acc if 0 < acc < float("inf") else values["max_acceleration"]
    base = settings_with_overrides(TASK_SETTINGS, {
        "approach_time": float(values["filter_approach_time"]),
        "max_velocity": vel if vel > 0 else None, "max_acceleration": acc if acc > 0 else None,
        "max_evaluations": set_value(values, "max_evaluations"),
        "sample_rate": set_value(values, "sample_rate"), "memory_budget": values["memory_budget"]})
    return settings_with_overrides(task_settings(reference, hold, base),
                                   {"knots": set_value(values, "knots")})


def run_request(req: PlanRequest, progress: Progress, warn: Callable[[str], None]) -> Any:
    """Plan ``req``: (PlanResult, path metrics) for a task or filter job, the LearnedAnswer
    for method ``learned``, else the PlanResult. ``progress`` may raise to stop the plan;
    ``warn`` gets the learned model's extrapolation warnings. Whatever made it, the trajectory
    to publish passes the one limits check (:func:`publishable`) or the request fails with the
    violation (nothing is published)."""
    out = _planned(req, progress, warn)
    publishable(req.model, out[0] if req.spatial is not None else out)
    return out


def publishable(model: RfeModel, result: Any) -> None:
    """Raise ConfigError unless ``result.trajectory`` (a PlanResult or a LearnedAnswer) keeps
    the robot's URDF limits (``model.limits``) and the limits it was planned with
    (``result.settings.limits``): :func:`~flexarm_ros.execution.validation.check_limits`."""
    from flexarm_ros.execution.validation import plan_limits, within_limits

    within_limits(result.trajectory, plan_limits(model.limits, result.settings.limits),
                  "refused to publish the planned trajectory")


def _planned(req: PlanRequest, progress: Progress, warn: Callable[[str], None]) -> Any:
    """The work of :func:`run_request`."""
    if req.spatial is not None:  # a task in space or a rigid trajectory to compensate
        return req.spatial(req.model, progress)
    if req.residual_bound is not None:  # minimise_time
        from flexarm_ros.planner.cycle_answer import minimum_time_plan

        return minimum_time_plan(req.model, req.motion, req.settings, req.residual_bound,
                                 progress=progress)
    if req.learned is None:
        return plan(req.model, req.motion, req.settings, progress=progress)
    from flexarm_ros.planner.learned import answer, refine
    from flexarm_ros.planner.library import item_model

    planner, method, payload = req.learned
    model = item_model(build_model(req.model.config), payload)
    if method == "learned+refine":
        result, a = refine(planner, model, req.motion, payload, progress=progress)
    else:
        result = a = answer(planner, model, req.motion, payload)
    for w in a.warnings:
        warn(f"learned model extrapolates: {w}")
    if a.withheld:
        warn(f"learned prediction withheld: it scores F {a.check[0]:.4e} > {a.check[1]:.4e} "
             "without correction; none published (use method learned+refine)")
    return result


def minimum_time_task(model: RfeModel, reference: Any, values: dict[str, Any], pose: Any,
                      task_limits: tuple[float, float], residual_bound: float,
                      progress: Progress) -> tuple[Any, dict]:
    """A task's ``minimise_time`` (one PTP, :mod:`~flexarm_ros.planner.cycle_answer`): the
    shortest motion from its start to its goal within the task's drive limits (else the node's,
    else the preset's), from rest at the start (the arm must rest there). Returns (the answer,
    its search summary as the task's extras)."""
    from flexarm_ros.nodes.arm_state import approach_settings, start_of
    from flexarm_ros.nodes.parameters import set_value
    from flexarm_ros.planner.cycle_answer import minimum_time_plan

    vel, acc = task_limits
    vel = vel if 0 < vel < float("inf") else values["max_velocity"]
    acc = acc if 0 < acc < float("inf") else values["max_acceleration"]
    settings = settings_with_overrides(values["preset"], {
        "max_velocity": vel if vel > 0 else None, "max_acceleration": acc if acc > 0 else None,
        "sample_rate": set_value(values, "sample_rate"), "memory_budget": values["memory_budget"]})
    start = start_of(reference, model.drive_names)
    if approach_settings(settings, start, pose, model.drive_names,
                         model.prismatic_drives) is not settings:
        raise ConfigError("task.minimise_time: plans from rest at the task's start, and the arm "
                          "rests elsewhere; start the task where the arm is")
    answer = minimum_time_plan(model, reference, settings, residual_bound, progress=progress)
    return answer, {"minimise_time": answer.search}


def done_summary(number: int, req: PlanRequest, result: Any, topics: dict[str, str | None],
                 extras: dict | None = None) -> dict[str, Any]:
    """The summary of finished plan ``number``: the result's figures, the request, the topics
    it went out on (``trajectory_topic``, ``nominal_topic``, ``controller_topic``) and, for a
    task or filter job, its ``path_metrics``."""
    summary = result.summary()
    summary.update({"plan": number, "ok": True, "status": "done", "source": req.source,
                    "motion": req.label, "duration_s": result.trajectory.duration,
                    "points": len(result.trajectory.t), **topics})
    if extras is not None:
        summary["path_metrics"] = extras
    return summary


def learned_summary(number: int, req: PlanRequest, a: Any, trajectory_topic: str,
                    ) -> dict[str, Any]:
    """The summary of the prediction ``a`` (method ``learned``)."""
    return {**a.summary(), "plan": number, "ok": True, "status": "done",
            "source": req.source, "motion": req.label, "preset": req.learned[0].meta["preset"],
            "duration_s": a.trajectory.duration, "points": len(a.trajectory.t),
            "trajectory_topic": trajectory_topic}


def stopped_summary(number: int, req: PlanRequest, status: str, reason: str) -> dict[str, Any]:
    """The summary of a plan that did not finish: ``status`` and why (``error`` if failed)."""
    return {"plan": number, "ok": False, "status": status, "source": req.source,
            "motion": req.label, ("error" if status == "failed" else "reason"): reason}
