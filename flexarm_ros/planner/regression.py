"""The learned planner's regression: polynomials of the scaled motion parameters fitted in the
metric of the objective.

A library item gives, besides the optimiser's decision vector x* (the decisive values of eq. 9),
the Gauss-Newton Hessian H = J^T J of the objective F = |r|^2 at x*
(:func:`flexarm_ros.planner.library.gauss_newton_hessian`). Near x*,
F(x) - F(x*) ~ (x - x*)^T H (x - x*), so the share of the optimiser's reduction F0 - F(x*)
that a prediction x loses is about (x - x*)^T H (x - x*) / (F0 - F(x*)). The fit minimises
exactly that, summed over the training motions (:func:`fit_weighted`):

    sum_i (W^T a_i - x*_i)^T Hn_i (W^T a_i - x*_i) + ridge,   Hn_i = H_i / (F0_i - F*_i),

a_i the monomials of motion i's scaled inputs up to a total degree. It is linear in the
coefficients W, so it is solved in closed form (the normal equations of vec(W): a sum of
Kronecker products a_i a_i^T (x) Hn_i). Where the objective does not see a direction of x, the
optimiser's x* wanders along it from motion to motion (the noise that kept a plain fit of the
full formulation at degree 1 and 1-2 deg of error, docs/BENCHMARKS.md); weighted so, those
directions cost nothing and the degree and ridge chosen by cross-validation of the same loss can
grow with the data. A plain least-squares fit (every Hn_i = I, :func:`fit_plain`) is the
fallback for a library without Hessians.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from flexarm_ros.errors import ConfigError

DEGREES = (1, 2, 3, 4)
RIDGE = (1e-8, 1e-6, 1e-4, 1e-2)
MAX_UNKNOWNS = 2500
"""Largest number of coefficients (terms x outputs) a weighted fit solves for (its normal
matrix is this squared: 2500 -> 50 MB, a few seconds)."""


def monomials(dim: int, degree: int, varied: np.ndarray | None = None) -> np.ndarray:
    """Exponents (P, dim) of every monomial of total degree <= ``degree``, the constant first;
    with ``varied`` (a bool mask of the inputs) only those in the varied inputs."""
    rows = [e for total in range(degree + 1)
            for e in itertools.product(range(total + 1), repeat=dim) if sum(e) == total]
    E = np.array(rows, dtype=np.int64)
    if varied is not None:
        E = E[np.all(E[:, ~np.asarray(varied, bool)] == 0, axis=1)]
    return E


def design(z: np.ndarray, exponents: np.ndarray) -> np.ndarray:
    """The monomials of the scaled inputs z (N, dim): (N, P)."""
    return np.prod(z[:, None, :] ** exponents[None, :, :], axis=2)


def ridge_plain(A: np.ndarray, Y: np.ndarray, lam: float) -> np.ndarray:
    """argmin |A W - Y|^2 + lam N |W[1:]|^2 (the constant term unpenalised), by the normal
    equations scaled to unit column norms."""
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    As = A / scale
    penalty = lam * np.eye(A.shape[1]) * len(A)
    penalty[0, 0] = 0.0
    W = np.linalg.solve(As.T @ As + penalty, As.T @ Y)
    return W / scale[:, None]


def ridge_weighted(A: np.ndarray, Y: np.ndarray, H: np.ndarray, lam: float) -> np.ndarray:
    """argmin sum_i (W^T a_i - y_i)^T H_i (W^T a_i - y_i) + lam N h |W[1:]|^2 (module
    docstring); A (N, P), Y (N, m), H (N, m, m) symmetric positive semi-definite; h the mean of
    trace(H_i)/m (the ridge in the units of the loss). Returns W (P, m)."""
    N, P = A.shape
    m = Y.shape[1]
    scale = np.linalg.norm(A, axis=0) / math.sqrt(N)
    scale[scale == 0] = 1.0
    As = A / scale
    G = np.einsum("ip,iq,ijk->pjqk", As, As, H, optimize=True).reshape(P * m, P * m)
    b = np.einsum("ip,ijk,ik->pj", As, H, Y, optimize=True).reshape(P * m)
    h = float(np.mean(np.trace(H, axis1=1, axis2=2))) / m
    penalty = np.full(P * m, lam * N * h)
    penalty[:m] = 1e-9 * N * h  # the constant term: only what no motion's objective sees
    G[np.diag_indices_from(G)] += penalty
    W = np.linalg.solve(G, b).reshape(P, m)
    return W / scale[:, None]


def loss(pred: np.ndarray, Y: np.ndarray, H: np.ndarray | None) -> np.ndarray:
    """Per motion: (pred - y)^T H (pred - y) (H None: |pred - y|^2)."""
    d = pred - Y
    return np.sum(d * d, axis=1) if H is None else np.einsum("ij,ijk,ik->i", d, H, d)


def select(Z: np.ndarray, Y: np.ndarray, H: np.ndarray | None, varied: np.ndarray, *,
           folds: int = 5, seed: int = 0, degrees: Sequence[int] = DEGREES,
           ridges: Sequence[float] = RIDGE) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The degree and ridge weight of least ``folds``-fold cross-validated :func:`loss` (in the
    metric H, or plain with H None), refitted on all motions. Z: scaled inputs (N, dim).
    Returns (exponents, coefficients, {degree, ridge, cv_loss, cv_loss_max})."""
    order = np.random.default_rng(seed).permutation(len(Z))
    parts = np.array_split(order, max(2, min(folds, len(Z))))
    best: tuple[float, int, float, float] | None = None

    def solve(A: np.ndarray, rows: np.ndarray, lam: float) -> np.ndarray:
        if H is None:
            return ridge_plain(A[rows], Y[rows], lam)
        return ridge_weighted(A[rows], Y[rows], H[rows], lam)

    for d in degrees:
        E = monomials(Z.shape[1], d, varied)
        A = design(Z, E)
        if A.shape[1] >= len(Z) * (1 - 1 / len(parts)) or (
                H is not None and A.shape[1] * Y.shape[1] > MAX_UNKNOWNS):
            continue  # more terms than a fold's motions, or a normal matrix too large
        for lam in ridges:
            losses = np.concatenate([
                loss(A[test] @ solve(A, np.concatenate([q for j, q in enumerate(parts)
                                                        if j != k]), lam), Y[test],
                     None if H is None else H[test])
                for k, test in enumerate(parts)])
            mean = float(np.mean(losses))
            if best is None or mean < best[0]:
                best = (mean, d, lam, float(np.max(losses)))
    if best is None:
        raise ConfigError(f"train: {len(Z)} motions are too few to fit even a linear map")
    mean, d, lam, worst = best
    E = monomials(Z.shape[1], d, varied)
    return E, solve(design(Z, E), np.arange(len(Z)), lam), {
        "degree": d, "ridge": lam, "cv_loss": mean, "cv_loss_max": worst}
