"""Learning from each run: model-based iterative learning control (ILC) of the feedforward.

The planner's trajectory cancels the vibration of the *model*; on the real arm (a plant that
differs: :mod:`flexarm_ros.execution.plant`) P misses the path by what the model got wrong.
After each run the measured error of P is known; the next feedforward keeps the planner's
decision vector x (the decisive values of the spline corrections, eq. 9) and takes the
model-based ILC step

    e_j = W (P_measured,j - P^0)        (the planner's error vector, measured)
    x_{j+1} = argmin_x |e_j + e(x) - e(x_j)|^2 + |penalty(x)|^2 + mu^2 |S (x - x_j)|^2

with e the model's error vector: the measured error is the model's corrected by what the model
got wrong at x_j. It is solved by trust-region Gauss-Newton (scipy's ``trf``: the trust region
regularises each step) with the model's sensitivity Jacobian (:meth:`Problem.jacobian`:
forward sensitivities through the integrator) as the learning matrix; mu adds a Tikhonov
term (S: the Jacobian's column norms at x_j): ``damping`` plus the share of the measured cost
the sensors' noise alone explains (with ``noise`` given), so that the steps shrink as the
error approaches the noise floor instead of learning the noise. The fixed point is where the measured
error is stationary along the model's sensitivities, whatever the model's own error. The
drive limits are kept by the planner's penalty rows (the commanded drives are known exactly).

The error has a fixed target (a :class:`Reference` of the motion): over the motion window P
against the rigid arm's path at the nominal angles (eq. 7), over the residual window P against
the path's end, where the arm must come to rest. A run whose measured error grew is not built
on: the next step goes back half-way (at most ``max_halvings`` times).

Where the model is wrong. The learning matrix must be right enough: with a model whose first
mode is ~16 % off (issue 21's plant and the spec's model) the corrections of the vibration
come with the wrong phase, and the whole step makes the arm vibrate more than before (the
halving back does not save it: 57, 94, 55 mm). With ``LearningSettings.trust`` the step is
judged by the arm: a trust region |S (x_{j+1} - x_best)| <= radius around the best run so far
(mu raised until the linearised step keeps it), its radius adapted from rho, the measured
decrease of the cost over the decrease the model predicted; a run that got worse is not built
on (the next step from the best run, a quarter as long), so the measured cost of the runs
committed to is monotone by construction. ``secant`` corrects the learning matrix by the
measured response to each step (Broyden's update: after it, (J + B) d = the measured change
of e), ``smooth`` keeps the step to slow corrections (m values per drive interpolated: a
Q-filter), which the wrong model's vibration does not spoil. That makes the fixed model's
learning monotone and keeps it from diverging; it does not make a wrong model right: where
the model's phase is wrong the loop stops short (docs/closed_loop.md). Identified first
(:mod:`flexarm_ros.identify`), it converges.

With ``LearningSettings.refit`` the learner re-linearises about what was measured: before each
step it identifies the spec's parameters again from every run so far (each run is an
experiment the fit can use, the learned ones included) and takes the step with the fitted
model's sensitivities, so that it converges from the spec's model without a
separate identification and replanning.

No ROS: :class:`Learner` takes a :class:`~flexarm_ros.execution.plant.Measurement` and gives
the next trajectory; ``flexarm learn`` and the loop in the tests use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexarm_ros.description.motion import Motion
from flexarm_ros.description.spec import ManipulatorConfig
from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.metrics import path_metrics, rest_state, trapezoid
from flexarm_ros.execution.plant import Measurement
from flexarm_ros.identify import Identification, RecordedRun, identify
from flexarm_ros.model.builder import build_model
from flexarm_ros.model.drives import drive_arrays
from flexarm_ros.model.simulate import SimulationError, simulate_drives
from flexarm_ros.planner.constrained_lsq import broyden_update
from flexarm_ros.planner.problem import Problem, Reference
from flexarm_ros.planner.settings import PlanSettings, corrected_drives
from flexarm_ros.trajectory import JointTrajectory


def motion_reference(model, motion: Motion) -> Reference:
    """``motion`` as a :class:`Reference`: its drive functions, and as the desired path the
    rigid arm at the nominal angles (eq. 7), which after t_k rests at the path's end."""
    names, rigid = tuple(model.drive_names), model.rigid

    def drives(t: np.ndarray):
        return drive_arrays(motion, t, names)

    def path(t: np.ndarray) -> np.ndarray:
        return simulate_drives(rigid, t, *drives(t), moments=False).P

    return Reference(motion.duration, drives, path)


@dataclass(frozen=True)
class LearningSettings:
    """``damping``: mu of the module docstring (0: the trust region alone regularises);
    ``max_halvings``: how often :meth:`Learner.next` may halve a step back after a run that
    got worse; ``evaluations``: the most model simulations of one step; ``noise``: the
    standard deviation of the measured P (m): mu grows by the share of the measured cost
    that the noise alone explains (:meth:`Learner.noise_share`), so that near the noise floor
    the steps shrink instead of learning the noise; ``refit``: the spec's parameters
    (:data:`flexarm_ros.identify.PARAMETERS`) identified again from every run so far before
    each step, so that the learning matrix is that of the model fitted to what was measured
    (empty: the model given is kept); ``floor``: a step whose predicted decrease of the
    measured cost is less than ``floor`` times the decrease the same step would predict from
    the noise alone (:meth:`Learner.noise_decrease`, with ``noise`` given) is not taken: what is
    left to learn is below what one run can tell apart from the noise, and :meth:`Learner.next`
    gives the same decision vector again instead of learning the noise (the figures stay where
    they are: monotone); ``trust``: > 0 judges every step by what it did on the arm (a trust
    region, :meth:`Learner.next`; the module docstring's "Where the model is wrong"), the
    first step's radius this share of the measured error's norm; ``secant``: with it, the
    learning matrix is corrected after every run by the measured response to the step
    (Broyden's update); ``smooth``: with trust, the first steps within m values per drive
    linearly interpolated (a Q-filter), twice as many once they stall (:meth:`Learner._widen`);
    ``rms``: with trust, a run counts as better than the best only if its measured RMS 3D error
    of P over the motion is lower too (the committed runs then monotone in both: the cost alone
    may trade the path for the rest)."""

    damping: float = 0.0
    trust: float = 0.0  # the first step's trust radius per |e| (0: no trust region, halvings)
    secant: bool = True  # with trust > 0: the learning matrix corrected by what was measured
    smooth: int = 0  # with trust > 0: the first steps within m values per drive (0: all)
    rms: bool = False  # with trust > 0: a better run must lower the measured RMS error of P too
    max_halvings: int = 3
    evaluations: int = 40
    noise: float = 0.0  # m, the standard deviation of each measured coordinate of P
    refit: tuple[str, ...] = ()  # parameters (identify.PARAMETERS) re-identified before each step
    floor: float = 2.0  # no step that promises less than this many times what noise would


class Learner:
    """The ILC of one motion on one model with the planner's settings (see the module
    docstring). ``x`` vectors are the planner's decision vectors (:class:`Problem`)."""

    def __init__(self, model, motion: Motion, settings: PlanSettings,
                 learning: LearningSettings | None = None, *,
                 spec: ManipulatorConfig | None = None) -> None:
        from dataclasses import replace

        settings = replace(settings, drives=corrected_drives(model, settings))
        self.model, self.motion, self.settings = model, motion, settings
        self.learning = learning or LearningSettings()
        if self.learning.refit and spec is None:
            raise ConfigError("learning.refit: give the spec the parameters are identified in")
        self.spec = spec
        self.problem = Problem(model, motion_reference(model, motion), settings)
        self.history: list[tuple[np.ndarray, float]] = []  # (x, measured cost) of every run
        self.runs: list[RecordedRun] = []  # every run's trajectory and measurement, oldest first
        self.identified: Identification | None = None  # the last refit

    # --- what was run
    def trajectory(self, x: np.ndarray) -> JointTrajectory:
        """The published trajectory of the decision vector ``x`` (efforts: zero)."""
        return self.problem.trajectory(x)

    def decision_vector(self, traj: JointTrajectory, tolerance: float = 1e-6) -> np.ndarray:
        """The decision vector whose trajectory is ``traj`` (a linear least-squares fit of its
        positions to the spline basis; raises ConfigError if ``traj`` is not one of this
        problem's trajectories, e.g. planned with other settings or for another motion)."""
        p = self.problem
        traj = traj.reordered(p.drive_names)
        if abs(traj.duration - p.t_end) > 1e-6:
            raise ConfigError(f"trajectory: {traj.duration:g} s, but the motion with the preset's "
                              f"approach lasts {p.t_end:g} s; give the motion and --preset it "
                              "was planned with")
        nominal = p.nominal(traj.t)[0]  # with the approach from settings.approach_from
        s = self.settings
        blend = 0.0 if s.boundary == "rest" else s.blend_time  # as Problem.trajectory samples
        B = p._basis(traj.t, s.boundary, blend)[0]  # (K, n3): the values' basis
        n3 = self.settings.knots
        A = np.zeros((len(traj.t) * len(p.drive_names), p.size))
        for c, col in enumerate(p.columns):
            A[col::len(p.drive_names), c * n3:(c + 1) * n3] = B
        b = (traj.positions - nominal).ravel()
        x, *_ = np.linalg.lstsq(A, b, rcond=None)
        misfit = float(np.abs(A @ x - b).max())
        if misfit > tolerance:
            raise ConfigError(f"trajectory: not a correction of this motion by the preset's "
                              f"spline (misfit {misfit:.2e} rad); give the motion and --preset "
                              "it was planned with")
        return x

    # --- what was measured
    def measured_P(self, m: Measurement) -> np.ndarray:
        """The measured P on the problem's grid (linear interpolation of the samples; held
        at the last sample after the end of the measurement)."""
        t = self.problem.t
        if m.t[-1] < t[-1] - 1e-6:
            raise ConfigError(f"measurement: {m.t[-1]:g} s recorded, the learning needs "
                              f"{t[-1]:g} s (the trajectory and the residual window: hold at "
                              f"least {self.settings.residual_time:g} s)")
        return np.column_stack([np.interp(t, m.t, c) for c in m.P.T])

    def errors(self, m: Measurement) -> np.ndarray:
        """The planner's error vector with the measured P (whose squared norm is the objective
        the learning minimises, without the limit penalties)."""
        from types import SimpleNamespace

        return self.problem.errors(SimpleNamespace(P=self.measured_P(m)))

    def cost(self, m: Measurement) -> float:
        e = self.errors(m)
        return float(e @ e)

    def measured_path_error(self, m: Measurement) -> np.ndarray:
        """P measured minus the desired path over the motion window (K, 3), m."""
        p = self.problem
        return (self.measured_P(m) - p.P_path)[p.motion_mask]

    def noise_share(self, m: Measurement) -> float:
        """The expected cost of the noise alone, sigma^2 sum(w_i^2) (e = W (P - target)),
        over the measured cost, at most 1."""
        if not self.learning.noise > 0:
            return 0.0
        from types import SimpleNamespace

        P = self.measured_P(m)
        dw = self.problem.errors(SimpleNamespace(P=P + 1.0)) - self.errors(m)
        return min(1.0, self.learning.noise**2 * float(dw @ dw) / max(self.cost(m), 1e-300))

    def remember(self, x: np.ndarray, m: Measurement) -> None:
        """Record an earlier run (decision vector ``x``, measured ``m``), oldest first: the
        run :meth:`next` compares the latest with."""
        self.history.append((np.asarray(x, float).copy(), self.cost(m)))
        self.runs.append(RecordedRun(self.trajectory(x), m))

    def refit(self) -> None:
        """Identify ``learning.refit`` from every run so far (:func:`identify`, from the spec)
        and make the fitted model the learning's: its sensitivities become the learning matrix."""
        start = self.identified.values if self.identified is not None else None
        self.identified = identify(self.spec, self.runs, self.learning.refit, start=start)
        self.model = build_model(self.identified.config)
        self.problem = Problem(self.model, motion_reference(self.model, self.motion),
                               self.settings)

    # --- the learning step
    def next(self, x: np.ndarray, m: Measurement) -> np.ndarray:
        """The decision vector of the next run after running ``x`` and measuring ``m`` (see the
        module docstring), or -- if the measured cost grew against the previous run -- the
        previous run's step halved (up to ``max_halvings`` times), or ``x`` itself if the run
        is at the noise floor (``learning.floor``). With ``learning.trust`` > 0: the trust
        region judged by the measurement (:meth:`trusted_next`)."""
        if self.learning.trust > 0:
            return self.trusted_next(x, m)
        cost = self.cost(m)
        self.runs.append(RecordedRun(self.trajectory(x), m))
        self.halved = bool(self.history and cost > self.history[-1][1]
                           and self._halvings < self.learning.max_halvings
                           and not np.array_equal(x, self.history[-1][0]))  # a repeat: noise
        if self.halved:
            x_prev, _ = self.history[-1]
            self._halvings += 1
            return x_prev + 0.5 * (x - x_prev)
        self._halvings = 0
        x = np.asarray(x, float).copy()
        self.history.append((x, cost))
        if self.learning.refit:
            self.refit()
        z = self.step(x, self.errors(m), self.learning.damping + self.noise_share(m))
        self.at_floor = bool(self.learning.noise > 0 and self.predicted_decrease
                             < self.learning.floor * self.noise_decrease(m))
        return x if self.at_floor else z

    # --- where the model is wrong: a trust region judged by the measurement
    def trusted_next(self, x: np.ndarray, m: Measurement) -> np.ndarray:
        """The decision vector of the next run after running ``x`` and measuring ``m``, the
        step judged by what it did on the arm (every run is a real one: only the measurement
        decides). The run is compared with the best one so far (the committed, ``best``), from
        which the step came (better: a lower measured cost, and with ``learning.rms`` a lower
        measured RMS error of P): its measured decrease of the cost against the decrease the model
        predicted, rho. A run whose measured cost did not fall is not built on (``reverted``):
        the next step goes from the best run again, its radius a quarter of the step that
        failed; rho < 1/4 halves the radius, rho > 3/4 doubles it when the step reached it.
        With ``learning.secant`` the learning matrix is corrected by the measured response to
        every step (:meth:`secant`), the rejected ones included: they tell most where the model
        is wrong. The next step then comes from the best run (:meth:`trusted_step`); at the
        noise floor the best run's decision vector again."""
        x = np.asarray(x, float).copy()
        cost, e = self.cost(m), self.errors(m)
        self.runs.append(RecordedRun(self.trajectory(x), m))
        best, self.reverted = self.best, False
        if best is not None and not np.array_equal(x, best[0]):
            d = x - best[0]
            length = float(np.linalg.norm(self.scale * d))
            self.rho = (best[1] - cost) / max(self.predicted_decrease, 1e-300)
            if self.learning.secant:
                self.secant(d, e - best[2])
            if not (cost < best[1] and (not self.learning.rms or self._rms(m) < self._best_rms)):
                self.reverted, self.radius = True, 0.25 * length
                self._widen()
            elif self.rho < 0.25:
                self.radius = 0.5 * length
            elif self.rho > 0.75 and length > 0.95 * self.radius:
                self.radius = 2.0 * self.radius
        if not self.reverted and (best is None or not np.array_equal(x, best[0])):
            self.best, self._best_rms = (x, cost, e), self._rms(m)
            self.history.append((x, cost))
        if self.learning.refit:
            self.refit()
        xb, cb, eb = self.best
        z = self.trusted_step(xb, eb, self.learning.damping + self.noise_share(m))
        self.at_floor = bool(self.learning.noise > 0 and self.predicted_decrease
                             < self.learning.floor * self.noise_decrease(m))
        return xb.copy() if self.at_floor else z

    def _widen(self) -> None:
        """After the radius fell below 1/16 of where it started, the slow corrections
        (``learning.smooth``) have given what they can: the step may take twice as many values
        per drive (all once that reaches the knots), from the first radius again."""
        if not (self.smooth and self.radius < self._radius0 / 16):
            return
        self.smooth = 0 if 2 * self.smooth >= self.settings.knots else 2 * self.smooth
        self.radius = self.learning.trust * float(np.linalg.norm(self.best[2]))
        self._radius0 = self.radius

    def _rms(self, m: Measurement) -> float:
        """The measured RMS 3D error of P over the motion window (noise included)."""
        return float(np.sqrt(np.mean(np.sum(self.measured_path_error(m) ** 2, axis=1))))

    def secant(self, d: np.ndarray, y: np.ndarray) -> None:
        """Broyden's update of the learning matrix's correction B (error rows): the least
        change (in the scaled norm |S .|) after which (J + B) d = y, the measured change y of
        the error vector after the step d (J: the model's Jacobian where the step was taken)."""
        J = self._jacobian_at_base
        B = self.correction if self.correction is not None else np.zeros_like(J)
        w = self.scale**2 * d
        self.correction = B + broyden_update(J + B, d, y, w)

    def trusted_step(self, x: np.ndarray, measured: np.ndarray, mu: float) -> np.ndarray:
        """The regularised Gauss-Newton step of :meth:`step` (with the learning matrix's
        correction B) from ``x``, its mu raised until the linearised step stays within the
        trust radius |S (z - x)| <= radius (the first radius: ``learning.trust`` |measured|),
        then cut back onto the radius if the nonlinear one went past it."""
        p = self.problem
        sim = p.simulate(x)
        J = p.jacobian(x, sim)
        ne = measured.size
        if self.scale is None:
            self.scale = np.linalg.norm(J[:ne], axis=0)
        if self.radius is None:
            self.radius = self.learning.trust * float(np.linalg.norm(measured))
            self._radius0, self.smooth = self.radius, self.learning.smooth
        B = self.correction if self.correction is not None else np.zeros((ne, x.size))
        self._jacobian_at_base = J[:ne]
        A = np.vstack([J[:ne] + B, J[ne:]])
        r = np.r_[measured, p.limit_penalty(sim)]
        Q = self.smooth_basis()
        Aq, SQ = A @ Q, self.scale[:, None] * Q

        def solve(mu: float) -> np.ndarray:
            return Q @ np.linalg.solve(Aq.T @ Aq + mu**2 * SQ.T @ SQ, -Aq.T @ r)

        def length(mu: float) -> float:
            return float(np.linalg.norm(self.scale * solve(mu)))

        if length(mu) > self.radius:  # bisection in log mu: the step shrinks as mu grows
            lo, hi = max(mu, 1e-9), 1e3
            for _ in range(50):
                mid = np.sqrt(lo * hi)
                lo, hi = (mid, hi) if length(mid) > self.radius else (lo, mid)
            mu = hi
        if self.smooth:
            z, self._linear = x + solve(mu), (Aq[:ne], mu * SQ)
        else:
            z = self.step(x, measured, mu, correction=B)
        d = z - x
        reach = float(np.linalg.norm(self.scale * d))
        if reach > self.radius:
            z = x + d * (self.radius / reach)
        moved = p.errors(p.simulate(z)) - p.errors(sim) + measured + B @ (z - x)
        self.predicted_decrease = float(measured @ measured - moved @ moved)
        return z

    def smooth_basis(self) -> np.ndarray:
        """Q (size, columns): the decision vectors a step may take. With ``learning.smooth`` = m:
        each drive's knot values linearly interpolated between m values spread evenly over
        them (a low-pass on the update, a Q-filter: the corrections the wrong model's
        vibration would not follow stay out; m doubles once they are learned, :meth:`_widen`);
        else the identity."""
        n3, m = self.settings.knots, self.smooth
        if not m or m >= n3:
            return np.eye(self.problem.size)
        anchors = np.linspace(0.0, n3 - 1.0, m)
        block = np.column_stack([np.interp(np.arange(n3), anchors, np.eye(m)[k])
                                 for k in range(m)])
        return np.kron(np.eye(self.problem.size // n3), block)

    def step(self, x: np.ndarray, measured: np.ndarray, mu: float | None = None, *,
             correction: np.ndarray | None = None) -> np.ndarray:
        """argmin_z |measured + e(z) - e(x) + B (z - x)|^2 + |penalty(z)|^2 + mu^2 |S (z - x)|^2
        on the model (e: its error vector; S: the column norms of its Jacobian at x, or the
        trust region's scale; B: the learning matrix's ``correction``, default 0), by
        trust-region Gauss-Newton with the sensitivity Jacobian: the measured error is the
        model's error corrected by what the model got wrong at x."""
        from scipy.optimize import least_squares

        p = self.problem
        mu = self.learning.damping if mu is None else mu
        latest: dict[bytes, object] = {}

        def simulate(z: np.ndarray):
            key = z.tobytes()
            if key not in latest:
                latest.clear()
                latest[key] = p.simulate(z)
            return latest[key]

        base = p.errors(simulate(x))
        offset = measured - base
        J0 = p.jacobian(x, simulate(x))[:base.size]
        scale = np.linalg.norm(J0, axis=0) if self.scale is None else self.scale
        B = np.zeros_like(J0) if correction is None else correction
        J0 = J0 + B

        size = base.size + p.limit_penalty(simulate(x)).size + x.size

        def residuals(z: np.ndarray) -> np.ndarray:
            try:
                sim = simulate(z)
            except SimulationError:  # a trial step the integrator cannot follow: worse than
                return np.full(size, 1e3)  # anything simulated, so the trust region shrinks
            return np.r_[p.errors(sim) + offset + B @ (z - x), p.limit_penalty(sim),
                         mu * scale * (z - x)]

        def jacobian(z: np.ndarray) -> np.ndarray:
            Jz = p.jacobian(z, simulate(z))
            Jz[:base.size] += B
            return np.vstack([Jz, mu * np.diag(scale)])

        res = least_squares(residuals, x, jac=jacobian, method="trf", x_scale="jac",
                            ftol=1e-6, xtol=1e-8, gtol=1e-12,
                            max_nfev=self.learning.evaluations)
        self.predicted_decrease = float(measured @ measured - res.fun[:base.size] @ res.fun[:base.size])
        self._linear = (J0, np.diag(mu * scale))
        return res.x

    def noise_decrease(self, m: Measurement, draws: int = 16) -> float:
        """The decrease of the measured cost that the last :meth:`step` would predict from the
        noise alone: the mean over ``draws`` seeded draws of tracker noise n (``learning.noise``
        on every sample of ``m``, carried through the interpolation onto the problem's grid and
        the error vector: dn) of dn^T (2H - H^2) dn, with H = J (J^T J + mu^2 S^2)^-1 J^T the
        regularised step's hat matrix at its start."""
        from dataclasses import replace

        J, reg = self._linear  # the step's columns and regularisation rows
        Minv = np.linalg.pinv(J.T @ J + reg.T @ reg)
        rng, base, out = np.random.default_rng(0), self.errors(m), []
        for _ in range(draws):
            dn = self.errors(replace(m, P=m.P + rng.normal(0.0, self.learning.noise, m.P.shape)))
            y = J.T @ (dn - base)
            u = Minv @ y
            out.append(2.0 * y @ u - float(np.sum((J @ u) ** 2)))
        return float(np.mean(out))

    _halvings = 0
    halved = False  # whether the last :meth:`next` halved a step back
    # the trust region (learning.trust > 0): the best run (x, measured cost, measured errors),
    # the radius in |S dx|, S, the learning matrix's correction, the last run's rho
    best: tuple[np.ndarray, float, np.ndarray] | None = None
    radius: float | None = None
    scale: np.ndarray | None = None
    correction: np.ndarray | None = None
    rho = float("nan")
    smooth = 0  # the values per drive a step may take now (0: all), from learning.smooth
    _radius0 = float("inf")  # the radius the present resolution started from
    _best_rms = float("inf")  # the best run's measured RMS error of P (learning.rms)
    reverted = False  # whether the last run got worse: the step went from the best run again
    _jacobian_at_base: np.ndarray | None = None
    at_floor = False  # whether the last :meth:`next` found the run at the noise floor
    predicted_decrease = 0.0  # of the measured cost by the last :meth:`step`, on the model


def plant_metrics(model, motion: Motion, traj: JointTrajectory, sim, *,
                  approach: float | None = None, motion_end: float | None = None,
                  ) -> dict[str, float]:
    """The figures of one run judged on the plant's truth ``sim`` (a noise-free simulation of
    the plant ``model`` executing ``traj``, which ends with ``motion`` after an approach; its
    own grid): RMS and max 3D error of P against the desired path over the motion window, the
    peak residual vibration of P about where the *plant* settles at the final angles
    (:func:`rest_state` of the plant) over the hold, and how far that rest is from the path's
    end."""
    ref = motion_reference(model, motion)
    ta = traj.duration - motion.duration
    if ta < -1e-9:
        raise ConfigError(f"trajectory: {traj.duration:g} s is shorter than the motion "
                          f"({motion.duration:g} s); give the motion it executes")
    t = sim.t
    path = ref.path(t - ta)
    motion_window = (t >= ta - 1e-9) & (t <= ta + motion.duration + 1e-9)
    w = trapezoid(t[motion_window]) / motion.duration
    out = path_metrics(sim.P[motion_window], path[motion_window], w)
    hold = t > (ta + motion.duration if motion_end is None else motion_end) + 1e-9
    P_rest, _ = rest_state(model, sim.theta[-1])
    out["peak_residual_P_vibration_m"] = float(np.linalg.norm(sim.P[hold] - P_rest, axis=1).max())
    out["final_P_offset_m"] = float(np.linalg.norm(P_rest - path[-1]))
    return out
