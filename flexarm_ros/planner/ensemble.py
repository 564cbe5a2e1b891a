"""The robust objective over several models of the arm (:class:`Ensemble`): the nominal problem plus
a weighted p-norm of the other models' residual vibration, with its exact Jacobian.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from flexarm_ros.cancel import carried
from flexarm_ros.model.simulate import Simulation
from flexarm_ros.planner.problem import Problem


def pnorm_weights(E: np.ndarray, power: float) -> tuple[np.ndarray, np.ndarray]:
    """c_i = dF/dE_i of the p-norm F = ((1/N) sum_j E_j^p)^(1/p) of the energies E (N,), and
    dc_i/dE_j (N, N). sum_i c_i E_i = F (F is homogeneous of degree 1), so least squares
    minimises F through the rows sqrt(c_i) r_i (E_i = |r_i|^2). p = 1: c = 1/N, the mean."""
    N = E.size
    scale = float(E.max())
    if not scale > 0:
        return np.full(N, 1.0 / N), np.zeros((N, N))
    e = E / scale  # c is homogeneous of degree 0: computed on E / max E
    M = float(np.mean(e**power))
    k = M ** (-(power - 1.0) / power) / N
    c = k * e ** (power - 1.0)
    dc = (power - 1.0) * k * (np.diag(e ** (power - 2.0))
                              - np.outer(e ** (power - 1.0), e ** (power - 1.0)) / (N * M))
    return c, dc / scale


class Ensemble:
    """The robust objective: the nominal problem's objective plus w times the p-norm, over
    further models of the arm, of their residual vibration energies E_i = |r_i,vib(x)|^2 (the
    residual-window part of their objective: P's distance from where *that* model settles),

        F = |r_0(x)|^2 + w ((1/N) sum_i E_i^p)^(1/p),

    as one stacked residual vector for least squares (rows sqrt(c_i) r_i,vib, c_i =
    dF/dE_i = w x :func:`pnorm_weights`; the Jacobian includes the change of c_i, so it is
    exact).
    p = 1 is the mean over the models; larger p weights the worst ones more (p -> inf: the
    worst case, minimax). The path error is left to the nominal model: a payload or a stiffness
    error moves the static sag, which no trajectory planned without knowing it can take out,
    and would otherwise dominate. The models' simulations and Jacobians run in ``workers``
    threads."""

    def __init__(self, problems: list[Problem], workers: int = 2, power: float = 1.0,
                 weight: float = 1.0) -> None:
        self.problems = problems
        self.power = float(power)
        self.weight = float(weight)
        self.workers = max(1, min(workers, len(problems)))

    def _map(self, fun: Callable, items: list) -> list:
        if self.workers == 1 or len(items) == 1:
            return [fun(i) for i in items]
        with ThreadPoolExecutor(self.workers) as pool:
            return list(pool.map(carried(fun), items))  # with the cancel hook

    def simulate(self, x: np.ndarray) -> list[Simulation]:
        return self._map(lambda p: p.simulate(x), self.problems)

    def _vibrations(self, sims: list[Simulation]) -> list[np.ndarray]:
        return [p.residual_vector(s)[p.vibration_rows] for p, s in zip(self.problems[1:], sims[1:])]

    def _weights(self, r: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """c_i = dF/dE_i and dc_i/dE_j of the weighted p-norm term."""
        c, dc = pnorm_weights(np.array([v @ v for v in r]), self.power)
        return self.weight * c, self.weight * dc

    def residual_vector(self, sims: list[Simulation]) -> np.ndarray:
        r = self._vibrations(sims)
        c, _ = self._weights(r)
        return np.concatenate([self.problems[0].residual_vector(sims[0])]
                              + [math.sqrt(ci) * v for ci, v in zip(c, r)])

    def jacobian(self, x: np.ndarray, sims: list[Simulation]) -> np.ndarray:
        J = self._map(lambda ps: ps[0].jacobian(x, ps[1]), list(zip(self.problems, sims)))
        r = self._vibrations(sims)
        Jv = [j[p.vibration_rows] for p, j in zip(self.problems[1:], J[1:])]
        c, dc = self._weights(r)
        grad_c = dc @ np.stack([2.0 * j.T @ v for j, v in zip(Jv, r)])  # (N, m): dc_i/dx
        rows = [J[0]]
        for ci, gi, v, j in zip(c, grad_c, r, Jv):
            s = math.sqrt(max(ci, 1e-300))
            rows.append(s * j + np.outer(v, gi / (2.0 * s)))
        return np.vstack(rows)
