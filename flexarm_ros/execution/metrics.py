"""The one vocabulary of tracking metrics: what the planner predicts (``result.json``,
``~/plan_summary``) and what the simulator measures (``~/tracking_summary``, the bag, ``flexarm
report``) are computed here, by the same functions, under the same names. No ROS.

Each key, SI units, defined once:

Path error over the motion window, of P against a desired path P^0(t) (which path is the
caller's: the planner's objective takes the rigid arm at the nominal drive angles, eq. 7, or a
task's line or arc; the simulator reports against the rigid arm at the commanded angles,
``vs_rigid_arm``, and against the nominal path, ``vs_nominal_path``):

* ``F_paper_m2``: the paper's objective, eq. 8, F = 1/t_k int (r_P - r_P^0)^2 dt (trapezoid rule;
  r the radius of the projection on X0-Y0);
* ``rms_3d_error_m``: sqrt(int |P - P^0|^2 dt / int dt);
* ``max_3d_error_m``: max |P - P^0|;
* ``max_radial_error_m``: max |r_P - r_P^0|.

After the motion (the residual window of a plan, the hold of a run), about where the arm
settles, the static equilibrium at the final drive angles (:func:`rest_state`):

* ``peak_residual_deflection_m``: max |d(t) - d_rest|, d the deflection of the end of the first
  flexible link (the paper's link 3) in its frame;
* ``peak_residual_P_vibration_m``: max |P(t) - P_rest|;
* ``final_P_offset_m`` (plans): |P_rest - P^0(end)|, where P settles against where it should.
"""

from __future__ import annotations

import numpy as np

from flexarm_ros.model.dynamics import points
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.statics import static_equilibrium

PATH_KEYS = ("F_paper_m2", "rms_3d_error_m", "max_3d_error_m", "max_radial_error_m")
RESIDUAL_KEYS = ("peak_residual_deflection_m", "peak_residual_P_vibration_m")


def trapezoid(t: np.ndarray) -> np.ndarray:
    """Trapezoid-rule weights on the nodes ``t``: they sum to t[-1] - t[0]."""
    w = np.zeros_like(t)
    if t.size > 1:
        dt = np.diff(t)
        w[:-1] += dt / 2
        w[1:] += dt / 2
    return w


def path_metrics(P: np.ndarray, P_path: np.ndarray, weights: np.ndarray) -> dict[str, float]:
    """:data:`PATH_KEYS` of P (K, 3) against the desired path ``P_path`` (K, 3) on a motion window
    whose trapezoid ``weights`` (K,) are divided by t_k (so that they sum to 1 over [0, t_k])."""
    radial = np.hypot(P[:, 0], P[:, 1]) - np.hypot(P_path[:, 0], P_path[:, 1])
    e3 = np.linalg.norm(P - P_path, axis=1)
    return {
        "F_paper_m2": float(np.sum(weights * radial**2)),
        "rms_3d_error_m": float(np.sqrt(np.sum(weights * e3**2) / np.sum(weights))),
        "max_3d_error_m": float(e3.max()),
        "max_radial_error_m": float(np.abs(radial).max()),
    }


def residual_metrics(P: np.ndarray, deflection: np.ndarray, rest: tuple[np.ndarray, np.ndarray],
                     ) -> dict[str, float]:
    """:data:`RESIDUAL_KEYS` of P and of the first flexible link's end deflection (both (K, 3),
    the samples after the motion) about ``rest`` = (P_rest, d_rest) of :func:`rest_state`."""
    P_rest, d_rest = rest
    return {
        "peak_residual_deflection_m": float(np.linalg.norm(deflection - d_rest, axis=1).max()),
        "peak_residual_P_vibration_m": float(np.linalg.norm(P - P_rest, axis=1).max()),
    }


def rest_state(model: RfeModel, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P and the deflection of the end of the first flexible link (in its frame) at rest in
    static equilibrium at the drive angles ``theta``: where the arm settles after a motion."""
    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    q0 = q.copy()
    q[model.flex_index] = static_equilibrium(model, theta)
    pts, pts0 = points(model, q), points(model, q0)
    return pts["P"], pts["R3"].T @ (pts["tip"] - pts0["tip"])


def tracking_line(summary: dict) -> str:
    """One line of a run's tracking summary (:meth:`~flexarm_ros.execution.run.Execution.summary`)
    in mm, for logs and ``flexarm report``; a summary of an older bag without these keys gives
    what it has."""
    mm = lambda v: "-" if v is None else f"{1e3 * v:.2f} mm"

    def path(name: str, label: str) -> str:
        m = summary.get(name)
        if not isinstance(m, dict):
            return ""
        return (f"{label}: RMS 3D error {mm(m.get('rms_3d_error_m'))}, max "
                f"{mm(m.get('max_3d_error_m'))}, max radial {mm(m.get('max_radial_error_m'))}; ")
    return (path("vs_nominal_path", "P vs the nominal path")
            + path("vs_rigid_arm", "vs the rigid arm at the commanded angles")
            + f"peak residual deflection {mm(summary.get('peak_residual_deflection_m'))}, "
            f"P vibration {mm(summary.get('peak_residual_P_vibration_m'))} during the "
            f"{summary.get('hold_time_s', 0):g} s hold")
