"""The Nelder-Mead simplex search of the paper's section 3, in numpy.

It is scipy's ``minimize(method="Nelder-Mead")`` (standard coefficients: reflection 1,
expansion 2, contraction 1/2, shrink 1/2; no bounds; stopped when the simplex is within
``xatol`` of its best vertex in every coordinate *and* its values within ``fatol`` of the best,
or after ``max_evaluations`` evaluations), step for step: the same trial points in the same
order, so the paper's reproduction finds the same decisive values (the test runs both on the
same functions and compares every evaluation). It is written out because importing
``scipy.optimize`` costs about 0.3 s of every ``flexarm plan`` (docs/BENCHMARKS.md, start-up),
and this search is all the paper's formulation needs from it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["NelderMeadResult", "nelder_mead"]

REFLECTION, EXPANSION, CONTRACTION, SHRINK = 1.0, 2.0, 0.5, 0.5


@dataclass
class NelderMeadResult:
    """The best vertex ``x`` with its value ``fun``, the number of evaluations, and whether the
    tolerances were met (False: stopped by the evaluation budget)."""

    x: np.ndarray
    fun: float
    evaluations: int
    converged: bool


class _BudgetSpentError(Exception):
    """The evaluation budget is spent."""


def nelder_mead(fun: Callable[[np.ndarray], float], simplex: np.ndarray, *, xatol: float,
                fatol: float, max_evaluations: int) -> NelderMeadResult:
    """Minimise ``fun`` from the initial ``simplex`` (N + 1 vertices of N coordinates; the
    first is the start). ``fun`` gets a copy of each trial point."""
    sim = np.array(simplex, dtype=float)
    if sim.ndim != 2 or sim.shape[0] != sim.shape[1] + 1:
        raise ValueError(f"simplex: shape {sim.shape} is not (N + 1, N)")
    n = sim.shape[1]
    calls = [0]

    def f(x: np.ndarray) -> float:
        if calls[0] >= max_evaluations:
            raise _BudgetSpentError
        calls[0] += 1
        return float(fun(np.copy(x)))

    values = np.full(n + 1, np.inf)
    try:
        for k in range(n + 1):
            values[k] = f(sim[k])
    except _BudgetSpentError:
        pass
    order = np.argsort(values)
    sim, values = sim[order], values[order]
    converged = False
    iterations, max_iterations = 1, 200 * n if max_evaluations == np.inf else np.inf
    while calls[0] < max_evaluations and iterations < max_iterations:
        try:
            if (np.max(np.abs(sim[1:] - sim[0])) <= xatol
                    and np.max(np.abs(values[0] - values[1:])) <= fatol):
                converged = True
                break
            centroid = np.add.reduce(sim[:-1], 0) / n
            worst = sim[-1]
            xr = (1 + REFLECTION) * centroid - REFLECTION * worst
            fr = f(xr)
            if fr < values[0]:  # better than the best: try going twice as far
                xe = (1 + REFLECTION * EXPANSION) * centroid - REFLECTION * EXPANSION * worst
                fe = f(xe)
                sim[-1], values[-1] = (xe, fe) if fe < fr else (xr, fr)
            elif fr < values[-2]:  # better than the second worst: keep the reflection
                sim[-1], values[-1] = xr, fr
            else:
                shrink = False
                if fr < values[-1]:  # contract outside, towards the reflected point
                    xc = (1 + CONTRACTION * REFLECTION) * centroid - CONTRACTION * REFLECTION * worst
                    fc = f(xc)
                    if fc <= fr:
                        sim[-1], values[-1] = xc, fc
                    else:
                        shrink = True
                else:  # contract inside, towards the worst point
                    xcc = (1 - CONTRACTION) * centroid + CONTRACTION * worst
                    fcc = f(xcc)
                    if fcc < values[-1]:
                        sim[-1], values[-1] = xcc, fcc
                    else:
                        shrink = True
                if shrink:  # every vertex halfway to the best
                    for j in range(1, n + 1):
                        sim[j] = sim[0] + SHRINK * (sim[j] - sim[0])
                        values[j] = f(sim[j])
            iterations += 1
        except _BudgetSpentError:
            pass
        order = np.argsort(values)
        sim, values = sim[order], values[order]
    return NelderMeadResult(x=sim[0].copy(), fun=float(values[0]), evaluations=calls[0],
                            converged=converged)
