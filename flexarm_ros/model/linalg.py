"""Dense linear solvers of the compiled kernels, in place and allocation-free: LU with partial
pivoting for the non-symmetric tangents of the static equilibrium and the sensitivities. (The
integrator's symmetric Newton matrix is solved without forming it, by the articulated-body
recursion of :mod:`~flexarm_ros.model.articulated`.)
"""

from __future__ import annotations

from flexarm_ros.model.jit import JIT, njit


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
