"""The learned planner: a regression from the motion parameters to the decisive values of the
compensation (eq. 9), trained on a trajectory library (:mod:`flexarm_ros.planner.library`) --
the paper's closing proposal ("it can be used for training a neural network which then could be
used for control problems").

The map. Inputs: start and travel of every varied drive of the robot's motion family
(:mod:`flexarm_ros.planner.family`, by URDF joint name), the motion time t_k and the payload at
P on top of the robot's own (:meth:`~flexarm_ros.planner.family.MotionFamily.feature_names`),
scaled to [-1, 1] over the training ranges (an input the library did not vary, such as a start about
the gravity axis, is
left out). Outputs: the decision vector of the library's formulation (the decisive values of
every corrected drive at the knots, rad). The model is a polynomial of the scaled inputs fitted
in the metric of the objective (:mod:`flexarm_ros.planner.regression`: each motion's error
weighted by the Gauss-Newton Hessian of its optimum, so that the fit minimises the share of the
optimiser's reduction it loses, not the distance to an x* that wanders where the objective is
flat), degree and ridge weight chosen by cross-validation of that loss. Not a neural network:
with 100-300 optimisations (what a library of the full preset costs on a few cores) a closed-form
fit in the right metric is deterministic, needs no training schedule, evaluates in microseconds
and is stored as plain arrays; docs/BENCHMARKS.md compares it with the plain fit.

Its limits: it knows one robot (the library's fingerprint: URDF, beams, discretisation,
integrator), one formulation (the library's preset and settings), one motion family and the
ranges it was trained on; outside them it extrapolates a polynomial (a warning says which
input). A prediction is first brought within the drive limits, the optimiser's constraints
(its x* of a fast or heavy motion lies on an acceleration limit, which a regression overshoots:
on the 2000-motion library 18 of 400 held-out x* within 0.01 rad/s^2 of a limit, 6 of their
predictions beyond it, and these were its worst held-out motions), in the mean metric of the
objective over the training motions (:func:`~flexarm_ros.planner.learned_check.onto_limits`;
no simulation). :func:`answer`'s self-check simulates the prediction and no correction on a
coarse grid (:mod:`flexarm_ros.planner.learned_check`); a prediction that falls short there (the
edge of the library, where a polynomial of degree 2 overshoots) is searched around in the plane
of it and the linear fit the model also carries, and one that nothing improves is withheld: a
learned answer is never worse than no correction. ``learned+refine`` (the optimiser started from the
prediction) is the safe choice. See docs/planner.md.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_ros.description.fields import shown
from flexarm_ros.description.motion import Motion
from flexarm_ros.description.spec import ManipulatorConfig
from flexarm_ros.errors import ConfigError
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.planner.family import MotionFamily, MotionParameters, family_from_dict
from flexarm_ros.planner.files import read_npz
from flexarm_ros.planner.learned_check import check_problem, checked_decision, gauss_newton, onto_limits
from flexarm_ros.planner.library import robot_fingerprint
from flexarm_ros.planner.problem import Problem, step_converged
from flexarm_ros.planner.regression import RIDGE, design, select
from flexarm_ros.planner.search import INITIAL_SIMPLEX_STEP, PlanResult, plan
from flexarm_ros.planner.settings import PlanSettings, settings_from_dict, settings_to_dict
from flexarm_ros.trajectory import JointTrajectory

LEARNED_VERSION = 2
"""Format version of a learned-planner file; another version is refused. Version 2: the inputs
are the family's (``meta.features``, ``meta.family``)."""

FORMAT = "flexarm learned planner"


@dataclass
class LearnedPlanner:
    """A trained model (see the module docstring) and what it was trained for (``meta``:
    format, version, robot fingerprint and source, preset, settings, training report)."""

    coefficients: np.ndarray  # (P, outputs)
    exponents: np.ndarray  # (P, inputs)
    low: np.ndarray  # training ranges of the inputs (meta["features"])
    high: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    fallback_coefficients: np.ndarray | None = None  # the linear fit (checked_decision)
    fallback_exponents: np.ndarray | None = None
    metric: np.ndarray | None = None  # (outputs, outputs): the limits' metric (onto_limits)

    @property
    def family(self) -> MotionFamily:
        """The motion family the library was planned for (what a prediction is for)."""
        return family_from_dict(self.meta["family"], "--model: meta.family")

    @property
    def settings(self) -> PlanSettings:
        """The formulation the library was planned with (what a prediction is a solution of)."""
        return settings_from_dict(self.meta["settings"])

    def scaled(self, X: np.ndarray) -> np.ndarray:
        """The inputs scaled to [-1, 1] over the training ranges (0 for an input the library
        did not vary: the model knows nothing of it, and warns if it differs)."""
        span = self.high - self.low
        varied = span > 0
        z = 2.0 * (np.atleast_2d(X) - self.low) / np.where(varied, span, 1.0) - 1.0
        return np.where(varied, z, 0.0)

    def predict_features(self, X: np.ndarray) -> np.ndarray:
        """Decision vectors (N, outputs) for the inputs X (N, inputs)."""
        return design(self.scaled(X), self.exponents) @ self.coefficients

    def predict(self, p: MotionParameters) -> np.ndarray:
        """The decision vector (rad) for one motion."""
        return self.predict_features(p.features())[0]

    def predict_fallback(self, X: np.ndarray) -> np.ndarray | None:
        """Decision vectors (N, outputs) of the linear fit for the inputs X (N, inputs); None
        for a model without one."""
        if self.fallback_coefficients is None or self.fallback_exponents is None:
            return None
        return design(self.scaled(X), self.fallback_exponents) @ self.fallback_coefficients

    def onto_limits(self, problem: Problem, *xs: np.ndarray | None) -> list[np.ndarray | None]:
        """The predictions ``xs`` (None: none) brought within the drive limits of ``problem``
        (the optimiser's constraints) in the mean metric of the objective over the training
        motions (:func:`~flexarm_ros.planner.learned_check.onto_limits`; a model file without
        one: the identity)."""
        given = [x for x in xs if x is not None]
        inside = iter(onto_limits(problem, given, self.metric))
        return [None if x is None else next(inside) for x in xs]

    def extrapolation(self, p: MotionParameters) -> list[str]:
        """One message per input outside the training range (empty inside)."""
        x = p.features()
        tol = 1e-9 * np.maximum(1.0, np.abs(self.high))
        return [f"{name} = {v:g} outside the training range [{lo:g}, {hi:g}]"
                for name, v, lo, hi, t in zip(self.meta["features"], x, self.low, self.high, tol)
                if v < lo - t or v > hi + t]

    def save(self, path: str | Path) -> Path:
        """Write the model as a numpy ``.npz`` (plain arrays and a JSON ``meta``; no pickles)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with open(p, "wb") as fh:
            fallback = {} if self.fallback_coefficients is None else {
                "fallback_coefficients": self.fallback_coefficients,
                "fallback_exponents": self.fallback_exponents}
            if self.metric is not None:
                fallback["limit_metric"] = self.metric
            np.savez(fh, coefficients=self.coefficients, exponents=self.exponents, low=self.low,
                     high=self.high, meta=np.array(json.dumps(self.meta)), **fallback)
        return p

    @classmethod
    def load(cls, path: str | Path, robot: ManipulatorConfig | None = None, *,
             where: str = "--model") -> LearnedPlanner:
        """Read a model file; refuse with one :class:`ConfigError` line (``where``, the file,
        the field, the fix) anything that is not one: not a regular file (a FIFO does not
        block), larger than :data:`MAX_MODEL_BYTES` on disk or inflated, corrupt, of another
        format version, any field of the wrong type, shape or value (:func:`checked_model`),
        or -- with ``robot`` -- trained for another robot. No other exception escapes for a
        bad file: a caller may keep its previous model on this error."""
        p = Path(path)
        fix = "make one with flexarm train"
        arrays = read_npz(p, f"{where} {p}", MAX_MODEL_BYTES, fix)
        model = checked_model(arrays, f"{where} {p}")
        meta = model.meta
        if robot is not None and meta["robot"] != robot_fingerprint(robot):
            raise ConfigError(f"{where} {p}: trained for robot {meta['robot']} "
                              f"({meta.get('robot_source')}, n = {meta.get('n')}), this robot is "
                              f"{robot_fingerprint(robot)} ({robot.urdf_source}, n = "
                              f"{robot.flexible.n}); train it on a library of this robot")
        return model


MAX_MODEL_BYTES = 4 * 2**20
"""Largest learned-model file, on disk and inflated (bytes). A model of degree 4 for 60
outputs is 126 x 60 coefficients, about 60 kB."""

MAX_EXPONENT = 16
"""Largest exponent of a monomial in a model file (the degrees tried go to 4)."""

_ARRAYS = {"coefficients": 2, "exponents": 2, "low": 1, "high": 1, "meta": 0}


def checked_model(arrays: dict[str, np.ndarray], where: str) -> LearnedPlanner:
    """The :class:`LearnedPlanner` of a model file's arrays, every field checked first: the
    arrays present with their dimensions, ``meta`` a JSON object of this format and version
    with ``settings`` that are a valid formulation, a ``robot`` and a ``preset``; finite float
    coefficients (P, outputs) with outputs = corrected drives x knots of those settings;
    integer exponents (P, inputs) in [0, :data:`MAX_EXPONENT`]; finite ranges low <= high of
    the inputs (``meta.features``, as many as the family's). Raises one :class:`ConfigError`
    line naming the field."""
    retrain = "retrain it with flexarm train"
    for name, ndim in _ARRAYS.items():
        if name not in arrays:
            raise ConfigError(f"{where}: no {name!r} array; not a learned-planner file, make one "
                              "with flexarm train")
        if arrays[name].ndim != ndim:
            raise ConfigError(f"{where}: {name}: shape {arrays[name].shape}, expected {ndim} "
                              f"dimension(s); {retrain}")
    meta = _checked_meta(arrays["meta"], where)
    settings = settings_from_dict(meta["settings"])
    coefficients, exponents = arrays["coefficients"], arrays["exponents"]
    low, high = arrays["low"], arrays["high"]
    outputs = len(settings.drives) * settings.knots
    for name, a in (("coefficients", coefficients), ("low", low), ("high", high)):
        if a.dtype.kind not in "iuf":
            raise ConfigError(f"{where}: {name}: dtype {a.dtype} is not numeric; {retrain}")
        if not np.all(np.isfinite(a)):
            raise ConfigError(f"{where}: {name}: {int(np.sum(~np.isfinite(a)))} values are NaN "
                              f"or infinite; {retrain}")
    if exponents.dtype.kind not in "iu":
        raise ConfigError(f"{where}: exponents: dtype {exponents.dtype} is not integer; {retrain}")
    if exponents.size and not 0 <= exponents.min() <= exponents.max() <= MAX_EXPONENT:
        raise ConfigError(f"{where}: exponents: range [{exponents.min()}, {exponents.max()}], "
                          f"must be in [0, {MAX_EXPONENT}]; {retrain}")
    dim = len(meta["features"])
    for name, a, shape in (("exponents", exponents, (len(coefficients), dim)),
                           ("coefficients", coefficients, (len(exponents), outputs)),
                           ("low", low, (dim,)), ("high", high, (dim,))):
        if a.shape != shape or not a.size:
            raise ConfigError(f"{where}: {name}: shape {a.shape}, expected {shape} (features "
                              f"{dim}, outputs {outputs} = drives x knots of meta.settings); "
                              f"{retrain}")
    if np.any(low > high):
        raise ConfigError(f"{where}: low/high: a training range has low > high; {retrain}")
    fallback: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
    if "fallback_coefficients" in arrays or "fallback_exponents" in arrays:
        alone = {**arrays, "coefficients": arrays.get("fallback_coefficients", np.zeros(0)),
                 "exponents": arrays.get("fallback_exponents", np.zeros(0))}
        checked = checked_model({k: v for k, v in alone.items() if not k.startswith("fall")},
                                f"{where}: fallback")
        fallback = (checked.coefficients, checked.exponents)
    return LearnedPlanner(coefficients.astype(float), exponents.astype(np.int64),
                          low.astype(float), high.astype(float), meta, *fallback,
                          _checked_metric(arrays, outputs, where))


def _checked_metric(arrays: dict[str, np.ndarray], outputs: int, where: str,
                    ) -> np.ndarray | None:
    """A model file's optional ``limit_metric``: finite, symmetric positive definite (outputs,
    outputs); None when absent (a file of before it: the limits' projection in the identity)."""
    if "limit_metric" not in arrays:
        return None
    M = arrays["limit_metric"]
    fix = "retrain it with flexarm train"
    if M.shape != (outputs, outputs) or M.dtype.kind != "f" or not np.all(np.isfinite(M)):
        raise ConfigError(f"{where}: limit_metric: shape {M.shape}, dtype {M.dtype}, expected "
                          f"finite floats ({outputs}, {outputs}); {fix}")
    M = M.astype(float)
    if not np.allclose(M, M.T, rtol=1e-9, atol=0.0):
        raise ConfigError(f"{where}: limit_metric: not symmetric; {fix}")
    try:
        np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        raise ConfigError(f"{where}: limit_metric: not positive definite; {fix}") from None
    return M


def _checked_meta(array: np.ndarray, where: str) -> dict[str, Any]:
    """A model file's ``meta``: a JSON object of :data:`FORMAT` and :data:`LEARNED_VERSION`
    with valid ``settings``, ``robot`` and ``preset`` strings and, if present, a numeric
    ``report.validation_rms_deg``."""
    if array.dtype.kind != "U":
        raise ConfigError(f"{where}: meta: dtype {array.dtype}, expected JSON text; not a "
                          "learned-planner file, make one with flexarm train")
    try:
        meta = json.loads(str(array))
    except (ValueError, RecursionError) as exc:
        raise ConfigError(f"{where}: meta: not JSON ({type(exc).__name__}: {exc}); retrain it "
                          "with flexarm train") from None
    if not isinstance(meta, dict):
        raise ConfigError(f"{where}: meta: a JSON {type(meta).__name__}, expected an object; "
                          "retrain it with flexarm train")
    if meta.get("format") != FORMAT:
        raise ConfigError(f"{where}: meta.format: {shown(meta.get('format'))}, not a "
                          "learned-planner file; make one with flexarm train")
    if meta.get("version") != LEARNED_VERSION:
        raise ConfigError(f"{where}: format version {shown(meta.get('version'))}, this "
                          f"flexarm reads version {LEARNED_VERSION}; retrain with flexarm train")
    for name in ("robot", "preset"):
        if not isinstance(meta.get(name), str):
            raise ConfigError(f"{where}: meta.{name}: {shown(meta.get(name))}, expected a "
                              "string; retrain it with flexarm train")
    family = family_from_dict(meta.get("family") if isinstance(meta.get("family"), dict)
                              else {}, f"{where}: meta.family")
    if meta.get("features") != family.feature_names():
        raise ConfigError(f"{where}: meta.features: {shown(meta.get('features'))}, expected "
                          f"{family.feature_names()} (its family's); retrain it with flexarm "
                          "train")
    if not isinstance(meta.get("settings"), dict):
        raise ConfigError(f"{where}: meta.settings: {shown(meta.get('settings'))}, expected an "
                          "object (the library's settings); retrain it with flexarm train")
    try:
        settings_from_dict(meta["settings"])
    except (ConfigError, TypeError, ValueError, KeyError, AttributeError) as exc:
        raise ConfigError(f"{where}: meta.settings: not a valid formulation "
                          f"({type(exc).__name__}: {exc}); retrain it with flexarm train") from None
    report = meta.get("report", {})
    if not isinstance(report, dict):
        raise ConfigError(f"{where}: meta.report: {shown(report)}, expected an object; retrain "
                          "it with flexarm train")
    rms = report.get("validation_rms_deg")
    if rms is not None and (isinstance(rms, bool) or not isinstance(rms, (int, float))):
        raise ConfigError(f"{where}: meta.report.validation_rms_deg: {shown(rms)}, expected a "
                          "number; retrain it with flexarm train")
    return meta


def fit(X: np.ndarray, Y: np.ndarray, H: np.ndarray | None = None, *, folds: int = 5,
        seed: int = 0, **choices: Any) -> tuple[LearnedPlanner, dict[str, Any]]:
    """Fit the polynomial to inputs X (N, inputs) and decision vectors Y (N, m), in the metric
    H (N, m, m; each motion's Gauss-Newton Hessian over its optimiser's reduction, None: plain
    least squares): degree and ridge weight of least ``folds``-fold cross-validated loss
    (:func:`flexarm_ros.planner.regression.select`; ``choices``: its ``degrees``/``ridges``),
    then refitted on all of X. Returns the model and {degree, ridge, cv_loss, cv_loss_max,
    fit_rms_rad (on the training motions)}."""
    low, high = X.min(axis=0), X.max(axis=0)
    model = LearnedPlanner(np.zeros((1, Y.shape[1])), np.zeros((1, X.shape[1]), np.int64),
                           low, high)
    Z = model.scaled(X)
    E, W, info = select(Z, Y, H, high > low, folds=folds, seed=seed, **choices)
    model.exponents, model.coefficients = E, W
    if info["degree"] > 1:  # the linear fit, what checked_decision searches towards
        model.fallback_exponents, model.fallback_coefficients, _ = select(
            Z, Y, H, high > low, folds=folds, seed=seed, degrees=(1,),
            ridges=choices.get("ridges", RIDGE))
    if H is not None:  # the metric a prediction is brought within the drive limits in
        model.metric = H.mean(axis=0)
    info["fit_rms_rad"] = float(np.sqrt(np.mean((design(Z, E) @ W - Y) ** 2)))
    return model, info


@dataclass
class LearnedAnswer:
    """A learned plan: the published trajectory of the predicted decision vector, the nominal
    one, the decisive values, the inference time (prediction + trajectory) and the warnings
    (extrapolation). Efforts are zero: the feedforward moments need a simulation (see
    :func:`score`)."""

    trajectory: JointTrajectory
    problem: Problem  # on a coarse grid: what samples the trajectories
    decision: np.ndarray
    knot_times: np.ndarray
    decisive_values: dict[str, np.ndarray]
    inference_time: float
    warnings: list[str]
    settings: PlanSettings
    check: tuple[float, float] | None = None  # (F predicted, F no correction), search's grid
    withheld: bool = False  # the prediction scored worse than none: none is published
    scale: float = 1.0  # the factor of the prediction published (checked_decision)
    fallback_scale: float = 0.0  # the factor of the linear fit's prediction added to it

    @cached_property
    def nominal_trajectory(self) -> JointTrajectory:
        """The uncompensated trajectory, sampled as the compensated one (when first asked:
        the prediction itself does not need it)."""
        return self.problem.trajectory(np.zeros(self.problem.size))

    def summary(self) -> dict[str, Any]:
        return {"method": "learned", "inference_time_s": self.inference_time,
                "warnings": self.warnings, "knot_times_s": self.knot_times.tolist(),
                "check_objectives": list(self.check) if self.check else None,
                "prediction_withheld": self.withheld, "prediction_scale": self.scale,
                "fallback_scale": self.fallback_scale,
                "decisive_values_deg": {d: np.degrees(v).tolist()
                                        for d, v in self.decisive_values.items()},
                "settings": settings_to_dict(self.settings)}


def answer(planner: LearnedPlanner, model: RfeModel, motion: Motion, payload: float = 0.0, *,
           check: bool = True) -> LearnedAnswer:
    """The learned plan of ``motion`` (one of the family, carrying ``payload`` kg at P on top of
    the robot's own payload, :func:`~flexarm_ros.planner.library.payload_mass`) on
    ``model`` (the robot the planner was trained for): predict the decisive values and sample
    the trajectory the optimiser's result would be published as (:meth:`Problem.trajectory`).
    The prediction is brought within the drive limits first (:meth:`LearnedPlanner.onto_limits`:
    the optimiser's constraints). ``check``: it is simulated against no correction on a coarse
    grid and, when it falls short, searched around in the plane of it and the linear fit
    (:func:`checked_prediction`, 2 simulations, 4 for one that falls short); it is withheld,
    with a warning, when it and every point searched score worse than none: a learned plan is
    never worse than none there."""
    start = time.perf_counter()
    p = planner.family.parameters_of(motion, payload)
    x = planner.predict(p)
    s = planner.settings
    warnings = planner.extrapolation(p)
    checked, factors = None, np.array([1.0, 0.0])
    # the published trajectory depends on the problem's time grid only through its end: the
    # check's grid, or without a check a coarse one (10 steps), skips the search's set-up (the
    # desired path on the fine grid)
    if check:
        problem = check_problem(model, motion, s)
        fallback = planner.predict_fallback(p.features())
        x, factors, checked = checked_prediction(planner, problem, x,
                                                 None if fallback is None else fallback[0])
    else:
        coarse = replace(s, step=(s.approach_time + motion.duration + s.residual_time) / 10)
        problem = Problem(model, motion, coarse, rigid=model.rigid)
        (x,) = planner.onto_limits(problem, x)
    withheld = not np.any(factors)
    return LearnedAnswer(problem.trajectory(x), problem, x, problem.knot_times,
                         problem.decisive_values(x),
                         time.perf_counter() - start, warnings, s, checked, withheld,
                         float(factors[0]), float(factors[1]))


def checked_prediction(planner: LearnedPlanner, problem: Problem, x: np.ndarray,
                       fallback: np.ndarray | None) -> tuple[np.ndarray, np.ndarray,
                                                             tuple[float, float]]:
    """What a checked learned answer publishes of the prediction ``x`` and the linear fit's
    ``fallback`` (None: none): both brought within the drive limits
    (:meth:`LearnedPlanner.onto_limits`), then the self-check and the search around
    (:func:`checked_decision` on ``problem``, the self-check's grid). Returns (the decision
    vector published, its factors on [x, fallback], (F(x), F(0)) on that grid)."""
    x, alt = planner.onto_limits(problem, x, fallback)
    factors, checked, _ = checked_decision(problem, x, alt)
    return factors[0] * x + (factors[1] * alt if alt is not None else 0.0), factors, checked


def score(model: RfeModel, motion: Motion, settings: PlanSettings, traj: JointTrajectory,
          ) -> tuple[dict[str, float], JointTrajectory]:
    """Objective and metrics of executing ``traj``, step-converged as :func:`plan` scores its
    results, and ``traj`` with the drive moments of that execution as efforts."""
    m, sim = step_converged(model, motion, settings, traj, rigid=model.rigid)
    return m, JointTrajectory(traj.t, traj.positions, traj.velocities, traj.accelerations,
                              sim.moments_at(traj.t), traj.joint_names)


def warm_simplex_step(planner: LearnedPlanner) -> float:
    """The edge (rad) of Nelder-Mead's initial simplex around a prediction: twice the RMS error
    of the decisive values on the held-out motions (how far a prediction typically is from the
    optimum), at most the cold start's :data:`INITIAL_SIMPLEX_STEP`."""
    rms_deg = planner.meta.get("report", {}).get("validation_rms_deg")
    if not rms_deg or not math.isfinite(rms_deg):
        return INITIAL_SIMPLEX_STEP
    return min(INITIAL_SIMPLEX_STEP, 2.0 * math.radians(rms_deg))


def refine(planner: LearnedPlanner, model: RfeModel, motion: Motion, payload: float = 0.0, *,
           settings: PlanSettings | None = None,
           progress: Callable[[int, float, float], None] | None = None,
           ) -> tuple[PlanResult, LearnedAnswer]:
    """``learned+refine``: the optimiser (:func:`plan`, ``settings`` default the planner's)
    started from the prediction instead of its cold start: for least squares after
    :func:`gauss_newton` steps from it (no longer than a few times the model's held-out
    RMS error; their simulations counted in the result's evaluations
    and history; converged, :func:`plan` publishes their point without simulating it or no
    correction on the search's grid again: its step-converged scoring keeps none when that is
    better), for Nelder-Mead with a simplex the size of the prediction's error
    (:func:`warm_simplex_step`). The result's ``jacobians`` and search and wall times count
    the steps' sensitivity passes and time too."""
    a = answer(planner, model, motion, payload, check=False)
    s = settings or planner.settings
    start = a.decision.copy()
    pre: Problem | None = None
    converged, passes, cpu, wall = False, 0, time.process_time(), time.perf_counter()
    if s.method != "nelder-mead":
        pre = Problem(model, motion, s, rigid=model.rigid)
        rms_deg = planner.meta.get("report", {}).get("validation_rms_deg")
        start, converged, passes = gauss_newton(pre, start, error=math.radians(rms_deg) if (
            rms_deg and math.isfinite(rms_deg)) else math.inf)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    # converged: published as it is, judged against no correction by plan()'s step-converged
    # scoring (which publishes none when that is better); otherwise the optimiser goes on
    result = plan(model, motion, s, progress=progress, initial=lambda problem: start.copy(),
                  initial_step=warm_simplex_step(planner), converged_start=converged)
    if pre is not None and pre.history:
        k, best, elapsed = pre.history[-1]
        result = replace(result, evaluations=result.evaluations + k, history=list(pre.history) + [
            (e + k, min(b, best), t + elapsed) for e, b, t in result.history],
            jacobians=result.jacobians + passes, search_cpu_time=result.search_cpu_time + cpu,
            search_time=result.search_time + wall, wall_time=result.wall_time + wall)
    return result, a
