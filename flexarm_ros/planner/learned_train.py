"""The learned planner's training (:mod:`flexarm_ros.planner.learned`): the inputs and the
decision vectors of a library's planned motions, the metric of the objective each motion's
error is weighted in, the held-out split, and the re-simulated validation of the predictions
on the held-out motions (what ``flexarm train`` reports and docs/BENCHMARKS.md tabulates)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_ros.errors import ConfigError
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.planner.family import MotionFamily, MotionParameters, family_from_dict
from flexarm_ros.planner.learned import (
    FORMAT,
    LEARNED_VERSION,
    LearnedPlanner,
    checked_prediction,
    fit,
    score,
)
from flexarm_ros.planner.learned_check import check_problem, limit_excess
from flexarm_ros.planner.library import Library, item_model, read_columns, robot_fingerprint
from flexarm_ros.planner.library_format import parameter_columns
from flexarm_ros.planner.problem import Problem
from flexarm_ros.planner.settings import settings_from_dict


@dataclass
class TrainReport:
    """Validation of a trained planner on the held-out motions of the library."""

    train: int
    held_out: int
    degree: int
    ridge: float
    cv_loss: float  # cross-validated mean share of the optimiser's reduction lost (predicted)
    validation_rms_deg: float
    evaluated: list[dict[str, float]] = field(default_factory=list)
    held_out_rows: list[int] = field(default_factory=list)  # rows of the library's columns

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {k: getattr(self, k) for k in (
            "train", "held_out", "degree", "ridge", "cv_loss", "validation_rms_deg")}
        if self.evaluated:
            F0 = np.array([e["objective_nominal"] for e in self.evaluated])
            Fo = np.array([e["objective_optimiser"] for e in self.evaluated])
            Fl = np.array([e["objective_learned"] for e in self.evaluated])
            share = (F0 - Fl) / (F0 - Fo)
            out.update({
                "evaluated": len(self.evaluated),
                "reduction_optimiser_percent": 100 * float(np.median(1 - Fo / F0)),
                "reduction_learned_percent": 100 * float(np.median(1 - Fl / F0)),
                "share_of_optimiser_reduction_median_percent": 100 * float(np.median(share)),
                "share_of_optimiser_reduction_min_percent": 100 * float(share.min()),
                "share_of_optimiser_reduction_total_percent":
                    100 * float((F0 - Fl).sum() / (F0 - Fo).sum()),
                "better_than_no_correction": int(np.sum(Fl < F0)),
                "withheld": int(sum(e.get("withheld", 0.0) for e in self.evaluated)),
                "scaled": int(sum((e.get("scale", 1.0), e.get("fallback_scale", 0.0)) not in
                                  ((0.0, 0.0), (1.0, 0.0)) for e in self.evaluated)),
                "brought_within_limits": int(sum(e.get("beyond_limits", 0.0)
                                                 for e in self.evaluated))})
        return out

    def lines(self) -> list[str]:
        s = self.summary()
        out = [f"trained on {s['train']} motions (degree {s['degree']}, ridge {s['ridge']:g}; "
               f"cross-validated loss {s['cv_loss']:.4g}); {s['held_out']} held out: RMS error "
               f"of the decisive values {s['validation_rms_deg']:.4f} deg"]
        if self.evaluated:
            out.append(
                f"held-out motions re-simulated (step-converged): {s['evaluated']}; objective "
                f"reduced by the optimiser {s['reduction_optimiser_percent']:.1f} %, by the "
                f"learned planner {s['reduction_learned_percent']:.1f} % (medians); the learned "
                f"planner reaches {s['share_of_optimiser_reduction_median_percent']:.1f} % of the "
                f"optimiser's reduction (median; worst "
                f"{s['share_of_optimiser_reduction_min_percent']:.1f} %, total "
                f"{s['share_of_optimiser_reduction_total_percent']:.1f} %); better than no "
                f"correction on {s['better_than_no_correction']}/{s['evaluated']} (prediction "
                f"withheld, scoring worse than none, on {s['withheld']}; searched around, "
                f"falling short, on {s['scaled']}; brought within the drive limits on "
                f"{s['brought_within_limits']})")
        return out


def library_data(path: str | Path, preset: str | None = None,
                 ) -> tuple[dict[str, np.ndarray], np.ndarray, str, dict[str, Any]]:
    """The planned items of one preset of a library: its columns, the row mask, the preset and
    the library's header. ``preset`` None: the library's only one."""
    header = Library.open(path).header()
    cols = read_columns(path)
    presets = sorted(set(cols["preset"][cols["status"] == "done"].tolist()))
    if preset is None:
        if len(presets) != 1:
            raise ConfigError(f"--preset: the library has items of {presets}; name one")
        preset = presets[0]
    if preset not in presets:
        raise ConfigError(f"--preset: {preset!r} has no planned items in {path} (has {presets})")
    rows = (cols["status"] == "done") & (cols["preset"] == preset)
    return cols, rows, preset, header


def _inputs(cols: dict[str, np.ndarray], rows: np.ndarray, family: MotionFamily) -> np.ndarray:
    """The regression's inputs of the library's ``rows`` (the family's feature order)."""
    out = []
    for d in family.varied:
        start, end = (cols[k][rows] for k in parameter_columns([d]))
        out += [start, end - start]
    return np.column_stack(out + [cols["duration_s"][rows], cols["payload_kg"][rows]])


def parameters_at(cols: dict[str, np.ndarray], i: int, family: MotionFamily) -> MotionParameters:
    """The motion parameters of row ``i`` of a library's columns."""
    values = [math.radians(float(cols[k][i])) for k in parameter_columns(list(family.varied))]
    return MotionParameters(family.varied, tuple(values[0::2]), tuple(values[1::2]),
                            float(cols["duration_s"][i]), float(cols["payload_kg"][i]))


PLAIN_SHARE = 0.3
"""Weight of the plain metric in :func:`hessian_metric`: each motion's Hessian metric plus this
times its mean eigenvalue times the identity. The Gauss-Newton Hessian is the objective's
curvature at x* only: a direction it hardly sees at x* (a limit penalty not yet active, the
nonlinearity of the residual vibration at short t_k) costs at 1-2 deg off. Measured on the
paper arm's full-preset library (n = 3, held-out motions re-simulated, docs/BENCHMARKS.md):
the Hessian alone reached 88 % of the optimiser's reduction (median; 7 of 19 withheld), the plain
fit 86 % (worst -23 %); with 0.1 of the plain metric the median was 97.7 % (worst 62.7 %), with
0.3 96.5 % (worst 75.5 %) on 32 held-out motions."""


def hessian_metric(cols: dict[str, np.ndarray], idx: np.ndarray, width: int,
                   plain: float = PLAIN_SHARE) -> np.ndarray | None:
    """Each row's Gauss-Newton Hessian over its optimiser's reduction F0 - F* (step-converged;
    the metric of :mod:`flexarm_ros.planner.regression`), plus ``plain`` times its mean
    eigenvalue times the identity (:data:`PLAIN_SHARE`); None if any row has none."""
    H = cols["gauss_newton_hessian"][idx, :width, :width]
    gain = cols["objective_before"][idx] - cols["objective_after"][idx]
    if not np.all(np.isfinite(H)) or np.any(gain <= 0):
        return None
    H = 0.5 * (H + np.swapaxes(H, 1, 2)) / gain[:, None, None]
    mean = np.trace(H, axis1=1, axis2=2) / width
    return H + plain * mean[:, None, None] * np.eye(width)


def train(path: str | Path, base: RfeModel, *, preset: str | None = None,
          held_out: float = 0.2, evaluate: int | None = None, seed: int = 0,
          weighted: bool = True, progress: Callable[[str], None] | None = None,
          ) -> tuple[LearnedPlanner, TrainReport]:
    """Train on a library of ``base``'s robot (its own payload kept; each motion
    adds one at P, :func:`~flexarm_ros.planner.library.item_model`): a ``held_out``
    fraction of its planned motions (seeded) is kept out of the fit; on them the report gives the
    RMS error of the decisive
    values and, for up to ``evaluate`` of them (None: all), the objective the prediction reaches
    when its trajectory is executed (re-simulated, step-converged) next to the optimiser's and
    no correction's (the library's, scored the same way). ``weighted``: the fit in the metric of
    the objective (each item's Gauss-Newton Hessian); False, or a library without them, plain
    least squares."""
    cols, rows, preset, header = library_data(path, preset)
    if header["robot"] != robot_fingerprint(base.config):
        raise ConfigError(f"library {path}: planned for robot {header['robot']}, this robot is "
                          f"{robot_fingerprint(base.config)}; train with its --robot and --n")
    family = family_from_dict(header["family"], f"library {path}: library.json family")
    idx = np.flatnonzero(rows)
    width = int(np.max(np.sum(np.isfinite(cols["knots_rad"][idx]), axis=1)))
    X, Y = _inputs(cols, rows, family), cols["knots_rad"][idx, :width]
    H = hessian_metric(cols, idx, width) if weighted else None
    order = np.random.default_rng(seed).permutation(len(idx))
    n_out = int(round(held_out * len(idx)))
    if len(idx) - n_out < 2 or (held_out > 0 and n_out < 1):
        raise ConfigError(f"library {path}: {len(idx)} planned motions of preset {preset!r} are "
                          "too few to train and hold some out")
    test, fit_rows = order[:n_out], order[n_out:]
    planner, info = fit(X[fit_rows], Y[fit_rows], None if H is None else H[fit_rows], seed=seed)
    settings = settings_from_dict(header["settings"][preset])
    planner.meta = {"format": FORMAT, "version": LEARNED_VERSION, "robot": header["robot"],
                    "robot_source": header.get("robot_source"), "n": base.config.flexible.n,
                    "preset": preset, "settings": header["settings"][preset],
                    "family": header["family"], "features": family.feature_names(),
                    "library": str(path), "metric": "hessian" if H is not None else "plain",
                    "outputs": [f"{d}[{j}]" for d in settings.drives for j in range(settings.knots)]}
    pred = planner.predict_features(X[test]) if n_out else np.zeros((0, width))
    fallback = planner.predict_fallback(X[test]) if n_out else None
    report = TrainReport(len(fit_rows), n_out, info["degree"], info["ridge"], info["cv_loss"],
                         math.degrees(float(np.sqrt(np.mean((pred - Y[test]) ** 2))))
                         if n_out else float("nan"), held_out_rows=idx[test].tolist())
    for j, k in enumerate(test[:evaluate] if evaluate is not None else test):
        i = idx[k]
        p = parameters_at(cols, i, family)
        model, motion = item_model(base, p.payload), family.motion(p)
        check = check_problem(model, motion, settings)
        beyond = bool(limit_excess(check, [pred[j]])[0] > 0)
        x, c, _ = checked_prediction(planner, check, pred[j],
                                     None if fallback is None else fallback[j])
        withheld = not np.any(c)
        problem = Problem(model, motion, settings, rigid=model.rigid)
        m, _ = score(model, motion, settings, problem.trajectory(x))
        report.evaluated.append({"objective_nominal": float(cols["objective_before"][i]),
                                 "objective_optimiser": float(cols["objective_after"][i]),
                                 "objective_learned": m["objective"],
                                 "withheld": float(withheld),
                                 "beyond_limits": float(beyond),
                                 "scale": float(c[0]), "fallback_scale": float(c[1])})
        if progress:
            progress(f"  held-out motion {j + 1}: F nominal {cols['objective_before'][i]:.3e}, "
                     f"optimiser {cols['objective_after'][i]:.3e}, learned {m['objective']:.3e}")
    planner.meta["report"] = report.summary()
    return planner, report
