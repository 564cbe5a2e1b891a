"""Dense linear solvers of the compiled kernels, in place and allocation-free: Cholesky for the
integrator's symmetric positive definite Newton matrix (:mod:`~flexarm_ros.model.newmark`), LU with
partial pivoting for the non-symmetric tangents of the static equilibrium and the sensitivities.
"""

from __future__ import annotations

import math

import numpy as np

from flexarm_ros.model.jit import JIT, njit


@njit(**JIT)
def cholesky_factor(S: np.ndarray) -> bool:
    """Cholesky factorisation S = L L^T in place for symmetric positive definite S (L in the
    lower triangle; the upper one is left as it was). Returns False if S is not positive
    definite."""
    n = S.shape[0]
    for j in range(n):
        d = S[j, j]
        for k in range(j):
            d -= S[j, k] * S[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        S[j, j] = d
        for i in range(j + 1, n):
            v = S[i, j]
            for k in range(j):
                v -= S[i, k] * S[j, k]
            S[i, j] = v / d
    return True


@njit(**JIT)
def cholesky_substitute(L: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """Solve L L^T x = b with the factor L of :func:`cholesky_factor` (two triangular
    substitutions, O(n^2): what a reused factor costs per solve)."""
    n = L.shape[0]
    for i in range(n):
        v = b[i]
        for k in range(i):
            v -= L[i, k] * x[k]
        x[i] = v / L[i, i]
    for i in range(n - 1, -1, -1):
        v = x[i]
        for k in range(i + 1, n):
            v -= L[k, i] * x[k]
        x[i] = v / L[i, i]


@njit(**JIT)
def cholesky_solve(S: np.ndarray, b: np.ndarray, x: np.ndarray) -> bool:
    """Solve S x = b for symmetric positive definite S in place (S is overwritten by its
    Cholesky factor). Returns False if S is not positive definite."""
    if not cholesky_factor(S):
        return False
    cholesky_substitute(S, b, x)
    return True


@njit(**JIT)
def lu_factor(M, piv) -> bool:
    """In-place LU factorisation with partial pivoting (M = P L U); False if singular."""
    n = M.shape[0]
    for k in range(n):
        m = k
        big = abs(M[k, k])
        for i in range(k + 1, n):
            if abs(M[i, k]) > big:
                big = abs(M[i, k])
                m = i
        if not big > 0.0:
            return False
        piv[k] = m
        if m != k:
            for c in range(n):
                M[k, c], M[m, c] = M[m, c], M[k, c]
        for i in range(k + 1, n):
            M[i, k] /= M[k, k]
            f = M[i, k]
            if f != 0.0:
                for c in range(k + 1, n):
                    M[i, c] -= f * M[k, c]
    return True


@njit(**JIT)
def lu_solve(M, piv, B) -> None:
    """Solve (P L U) X = B in place for all columns of B (n, m)."""
    n = M.shape[0]
    m = B.shape[1]
    for k in range(n):
        if piv[k] != k:
            for c in range(m):
                B[k, c], B[piv[k], c] = B[piv[k], c], B[k, c]
    for i in range(n):
        for k in range(i):
            f = M[i, k]
            if f != 0.0:
                for c in range(m):
                    B[i, c] -= f * B[k, c]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            f = M[i, k]
            if f != 0.0:
                for c in range(m):
                    B[i, c] -= f * B[k, c]
        d = M[i, i]
        for c in range(m):
            B[i, c] /= d
