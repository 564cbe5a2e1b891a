"""The chain kernels one by one, timed in compiled loops of 2000 calls: forward kinematics at the
rigid arm (phi = 0, as the rigid P and the linear variant evaluate it) and deformed, the
allocation-free RNEA and the articulated-body solve of the integrator's Newton step, paper arm
n = 5 and 20; least process CPU time of 15 loops (the figure that survives the shared machine's
load; state ``uptime``). Uses the ``flexarm_ros`` first on the path, to compare trees:

    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=TREE python benchmarks/bench_kernels.py
"""

from __future__ import annotations

import os
import time

import numpy as np
from numba import njit

import flexarm_ros
from flexarm_ros.description.spec import paper_config
from flexarm_ros.model import build_model, kernels
from flexarm_ros.model.articulated import articulated_data, articulated_solve


@njit
def _fk(K, q, R, p, z, n):
    for _ in range(n):
        kernels.fk(K, q, R, p, z)


@njit
def _rnea(K, q, qd, qdd, g, R, p, z, tau, work, n):
    for _ in range(n):
        kernels.rnea_buffered(K, q, qd, qdd, g, R, p, z, tau, work)


@njit
def _aba(K, R, p, z, free, k, b, x, w, n):
    for _ in range(n):
        articulated_solve(K, R, p, z, free, k, b, x, w)


def _least(loop, *args, calls: int = 2000, repeats: int = 15) -> float:
    """Least CPU time per call (s) of ``repeats`` compiled loops of ``calls`` calls."""
    loop(*args, 10)
    best = np.inf
    for _ in range(repeats):
        c0 = time.process_time()
        loop(*args, calls)
        best = min(best, time.process_time() - c0)
    return best / calls


def main() -> None:
    print(f"flexarm_ros from {os.path.dirname(flexarm_ros.__file__)}; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("| n (flexible coordinates) | fk, rigid arm | fk, deformed | RNEA | articulated solve |")
    print("|---|---|---|---|---|")
    for n in (5, 20):
        m = build_model(paper_config().with_flexible(n=n))
        K = m.kernel
        nj = K.qidx.shape[0]
        R, p, z = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 3))
        rng = np.random.default_rng(0)
        rigid = np.zeros(m.nq)
        rigid[m.drive_index] = rng.uniform(-1, 1, m.drive_index.size)
        q = rigid.copy()
        q[m.flex_index] = rng.normal(size=m.flex_index.size) * 1e-2
        qd, qdd = rng.normal(size=m.nq), rng.normal(size=m.nq)
        free = np.zeros(m.nq, dtype=np.bool_)
        free[m.flex_index] = True
        k = np.zeros(m.nq)
        k[m.flex_index] = 1e-3 * m.stiffness
        b, x = rng.normal(size=m.nq), np.zeros(m.nq)
        t = [_least(_fk, K, rigid, R, p, z), _least(_fk, K, q, R, p, z),
             _least(_rnea, K, q, qd, qdd, m.gravity, R, p, z, np.zeros(m.nq),
                    np.empty((5, nj, 3))),
             _least(_aba, K, R, p, z, free, k, b, x, articulated_data(nj))]
        print(f"| {n} ({m.flex_index.size}) | " + " | ".join(f"{v * 1e6:.2f} µs" for v in t) + " |")


if __name__ == "__main__":
    main()
