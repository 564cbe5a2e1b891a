"""The compensation of one duration in the cycle-time search (issue 22): least squares on the
search's coarse grid, then corrected for what the coarse grid gets wrong (defect correction).

Why: a rest-to-rest move near T* leaves P vibrating by centimetres (the paper arm's rigid
S-curve at 1.49 s: 331 mm), and the bound asks for 0.1 mm, a cancellation to ~3e-4. The HHT
integrator's error at the search's step (2.5 ms) is larger than that (the paper move at 1.635 s:
0.70 mm after a search at 10 ms, 0.23 mm at 5 ms, scored step-converged), so a search at a
coarse step stops at a residual floor set by the step, not by the physics, and searching at the
converged step costs 8-16 x per simulation. Defect correction (the multigrid idea; e.g.
Hackbusch, *Multi-grid methods*, 1985, ch. 15) keeps the coarse search and its exact Jacobian
and moves the target instead: with r_c(x) the coarse residual vector (eq. 8's errors, the
residual window; the drive limits are linear constraints of every solve, G x <= g:
:mod:`~flexarm_ros.planner.constrained_lsq`) and r_f(x) the same errors of the *published* trajectory
executed at the fine (converged) step,

    x_{j+1} = argmin_x || r_c(x) + d_j ||^2,    d_j = r_f(x_j) - r_c(x_j),

whose fixed point has J_c^T r_f = 0: the fine problem's optimum up to the difference of the two
Jacobians (small: the step changes the vibration's phase and amplitude by a little). Each
correction costs one fine execution and a warm-started coarse solve of a few iterations. d also
carries the difference between the optimised spline and the published trajectory (sampled at
``sample_rate``, interpolated by JTC's quintic).

For a point-to-point move the path during the motion is no goal: its rows (eq. 8 over
[0, t_k]) are weighted ``motion_weight`` (1e-2), so that the residual window and the limits
decide. The paper's 90-degree move: at 1.578 s (theta1 at its limit, not corrected)
it changes the residual by < 1 %; with theta1 corrected, 1e-2 left 0.072 mm at 1.728 s within the
limits, 1.0 0.157 mm and broke the acceleration limit (runs of 2026-12-25; the second also with
a larger budget of the defect correction).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexarm_ros.model.simulate import Simulation, SimulationError
from flexarm_ros.planner.problem import Problem
from flexarm_ros.trajectory import JointTrajectory, commanded

MOTION_WEIGHT = 1e-2
"""Weight of the motion window's rows (the path error during the move) relative to the plan's:
the residual window and the limits decide a point-to-point move (module docstring)."""


STOP_MARGIN = 0.8
"""A defect-corrected solve ends once its predicted peak residual is below this times the
bound: the prediction is the fine residual to first order (the two grids' Jacobians differ)."""


class WeightedProblem:
    """``problem``'s residual vector and Jacobian with the motion rows scaled by ``motion_weight``
    and a constant ``offset`` added (the defect d_j), the latest simulation reused for the
    Jacobian (least squares asks for it at the point it has just evaluated)."""

    def __init__(self, problem: Problem, motion_weight: float = MOTION_WEIGHT) -> None:
        self.problem = problem
        self.offset: np.ndarray | float = 0.0
        self._latest: tuple[bytes, Simulation] | None = None
        self._size = 0
        self.motion_weight = motion_weight
        self._limits: tuple[np.ndarray, np.ndarray] | None = None  # G, g: built at the first solve
        self.stop_at: float | None = None  # m: end a solve once the predicted peak is below

    def predicted_peak(self, r: np.ndarray) -> float:
        """The peak residual of P (m) that the weighted vector ``r`` (offset included) says:
        the largest distance from the rest over the residual window's rows, unweighted (with
        the defect as offset, the fine grid's to first order); inf for the radial objective,
        whose rows are not the distance."""
        p = self.problem
        if p.settings.objective == "radial":
            return float("inf")
        sr = np.sqrt(p.settings.residual_weight * p.residual_weights)
        e = r[p.vibration_rows].reshape(-1, 3) / sr[:, None]
        return float(np.linalg.norm(e, axis=1).max())

    def weights(self, size: int) -> np.ndarray:
        w = np.ones(size)
        w[:self.problem.vibration_rows.start] = self.motion_weight
        return w

    def raw(self, sim: Simulation) -> np.ndarray:
        """The weighted residual vector of ``sim`` without the offset."""
        r = self.problem.residual_vector(sim)
        return self.weights(r.size) * r

    def residuals(self, x: np.ndarray) -> np.ndarray:
        try:
            sim = self.problem.simulate(x)
        except SimulationError:  # a wild trial step: worse than anything simulated
            if not self._size:
                raise
            return np.full(self._size, 1e3)
        self._latest = (x.tobytes(), sim)
        r = self.raw(sim) + self.offset
        self._size = r.size
        self.problem.record(float(r @ r), x)
        if self.stop_at is not None and self.predicted_peak(r) <= self.stop_at:
            raise _EarlyStopError(x.copy())  # good enough: the fine scoring decides
        return r

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        sim = self._latest[1] if self._latest and self._latest[0] == x.tobytes() else None
        J = self.problem.jacobian(x, sim)
        return self.weights(J.shape[0])[:, None] * J

    def solve(self, x0: np.ndarray, max_nfev: int, tolerance: float) -> np.ndarray:
        """Levenberg-Marquardt from ``x0`` with the drive limits as linear constraints (as the
        planner's least squares): every iterate keeps them at the published samples, so the
        correction may use a drive's slack up to its limit (a penalty kept a margin free)."""
        from flexarm_ros.planner.bounds import limit_constraints
        from flexarm_ros.planner.constrained_lsq import constrained_least_squares

        self.problem.penalised = False
        if self._limits is None:  # the same problem for the solve and its defect corrections
            self._limits = limit_constraints(self.problem)
        G, g = self._limits
        self._size = 0
        try:
            x, _ = constrained_least_squares(self.residuals, self.jacobian, x0, G, g,
                                             ftol=tolerance, xtol=1e-9, max_nfev=max(1, max_nfev))
        except _EarlyStopError as met:  # every point the search evaluates keeps G x <= g
            x = met.x
        return x


class _EarlyStopError(Exception):
    """Raised by :meth:`WeightedProblem.residuals` at a point whose predicted peak residual is
    below ``stop_at``: the solve ends there (an early stop, not an error)."""

    def __init__(self, x: np.ndarray) -> None:
        super().__init__("the residual bound is met")
        self.x = x


def on_grid(coarse: Problem, traj: JointTrajectory, fine: Simulation) -> Simulation:
    """The fine execution ``fine`` of ``traj`` seen on the coarse problem's grid: P interpolated
    (the fine grid is a refinement; P is smooth), the drives as JTC commands them there: what
    :meth:`Problem.residual_vector` reads (P, the drive angles, rates and accelerations)."""
    t = coarse.t
    P = np.column_stack([np.interp(t, fine.t, fine.P[:, k]) for k in range(3)])
    pos, vel, acc = commanded(traj, t)
    return replace(fine, t=t, theta=pos, theta_d=vel, theta_dd=acc, P=P, P_rigid=None,
                   tip_deflection=None, phi=fine.phi[:0], phi_d=fine.phi_d[:0])


def defect_corrected(weighted: WeightedProblem, fine: Problem, x: np.ndarray, *,
                     score, iterations: int = 2, max_nfev: int = 30, tolerance: float = 1e-8,
                     bound: float | None = None, stop_margin: float = STOP_MARGIN,
                     ) -> tuple[np.ndarray, list[dict]]:
    """Module docstring: up to ``iterations`` corrections of ``x`` (the coarse optimum).
    ``score(x) -> (residual m, within the limits, within the bound too)`` scores a decision
    vector on the fine grid (the published trajectory, executed there); the best kept is the
    first that keeps both, else the least residual of those within the limits, else the least
    residual. With the residual ``bound`` (m) given, a corrected solve ends as soon as its
    predicted peak (the coarse residual plus the defect) is below ``stop_margin`` x ``bound``
    (the fine scoring decides; a converged solve costs 2-3 x more), and the corrections end
    when the last one gained less than the residual still above the bound (the next, gaining
    as much, would not reach it: the candidate is infeasible). Returns (x, the history)."""
    coarse = weighted.problem
    rank = lambda s: (s[2], s[1], -s[0])  # feasible, within the limits, the least residual
    best_x, best = x, score(x)
    history = [{"residual_m": best[0], "within_limits": best[1]}]
    for _ in range(iterations):
        if best[2]:
            break
        traj = coarse.trajectory(x)
        r_f = weighted.raw(on_grid(coarse, traj, fine.execute(traj, moments=False)))
        weighted.offset = 0.0
        r_c = weighted.raw(coarse.simulate(x))
        weighted.offset = r_f - r_c
        weighted.stop_at = None if bound is None else stop_margin * bound
        try:
            x = weighted.solve(x, max_nfev, tolerance)
        finally:
            weighted.offset, weighted.stop_at = 0.0, None
        previous = best[0]
        s = score(x)
        history.append({"residual_m": s[0], "within_limits": s[1]})
        if rank(s) > rank(best):
            best_x, best = x, s
        else:
            break  # no progress: the Jacobians differ too much here, or the limits bind
        if bound is not None and s[0] > bound and previous - s[0] < s[0] - bound:
            break  # too slow to reach the bound
    return best_x, history
