"""The kernels on a branched chain with prismatic joints, against MuJoCo.

A random kinematic tree (two branches off body 1, revolute and prismatic joints, rotated joint
frames, full inertia tensors, gravity not along an axis) is written once as a KernelModel and once
as MJCF; mass matrix, inverse dynamics and potential energy must agree to 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from flexarm_ros.model import kernels

PARENT = [-1, 0, 1, 2, 1, 4, 5]
PRISMATIC = [False, True, False, True, False, False, True]


def _random_rotation(rng) -> np.ndarray:
    Q, Rr = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(Rr))
    return Q if np.linalg.det(Q) > 0 else -Q


def _random_tree(rng) -> kernels.KernelModel:
    nj = len(PARENT)
    axis = rng.normal(size=(nj, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    inertia = []
    for _ in range(nj):
        Rb = _random_rotation(rng)
        inertia.append(Rb @ np.diag(rng.uniform(0.2, 0.3, 3)) @ Rb.T)
    Rfix = np.array([_random_rotation(rng) for _ in range(nj)])
    pfix = rng.uniform(-0.5, 0.5, (nj, 3))
    return kernels.KernelModel(
        parent=np.array(PARENT, dtype=np.int64), qidx=rng.permutation(nj).astype(np.int64),
        prismatic=np.array(PRISMATIC), axis=axis, Rfix=Rfix, pfix=pfix,
        mass=rng.uniform(0.5, 3.0, nj), com=rng.uniform(-0.2, 0.2, (nj, 3)),
        inertia=np.array(inertia), placement=kernels.placement_kinds(Rfix, pfix))


def _nums(v) -> str:
    return " ".join(f"{float(x):.17g}" for x in np.ravel(v))


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q


def _mjcf(K: kernels.KernelModel, g: np.ndarray) -> str:
    def body(j: int, indent: str) -> str:
        I = K.inertia[j]
        kind = "slide" if K.prismatic[j] else "hinge"
        lines = [f'{indent}<body name="b{j}" pos="{_nums(K.pfix[j])}" quat="{_nums(_quat_wxyz(K.Rfix[j]))}">',
                 f'{indent}  <joint name="j{j}" type="{kind}" axis="{_nums(K.axis[j])}"/>',
                 f'{indent}  <inertial pos="{_nums(K.com[j])}" mass="{K.mass[j]:.17g}" '
                 f'fullinertia="{_nums([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>']
        lines += [body(c, indent + "  ") for c in range(len(PARENT)) if PARENT[c] == j]
        return "\n".join(lines + [f"{indent}</body>"])

    return ('<mujoco><compiler angle="radian" inertiafromgeom="false"/>'
            f'<option gravity="{_nums(g)}"/><worldbody>' + body(0, "") + "</worldbody></mujoco>")


def test_tree_with_prismatic_joints_matches_mujoco():
    rng = np.random.default_rng(7)
    K = _random_tree(rng)
    g = np.array([1.0, -2.0, -9.0])
    m = mujoco.MjModel.from_xml_string(_mjcf(K, g))
    d = mujoco.MjData(m)
    nj = len(PARENT)
    order = [int(K.qidx[m.jnt_bodyid[k] - 1]) for k in range(m.njnt)]  # MuJoCo dof k -> our q index
    R, p, z = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 3))
    for _ in range(4):
        q, qd, qdd = rng.uniform(-1, 1, nj), rng.uniform(-2, 2, nj), rng.uniform(-3, 3, nj)
        d.qpos[:], d.qvel[:], d.qacc[:] = q[order], qd[order], qdd[order]
        mujoco.mj_inverse(m, d)
        M = np.zeros((nj, nj))
        mujoco.mj_fullM(m, d, M) if not hasattr(d, "qM") else mujoco.mj_fullM(m, M, d.qM)
        kernels.fk(K, q, R, p, z)
        tau, A = np.zeros(nj), np.zeros((nj, nj))
        kernels.rnea(K, q, qd, qdd, g, R, p, z, tau)
        kernels.crba(K, R, p, z, A)
        assert np.allclose(A[np.ix_(order, order)], M, rtol=1e-9, atol=1e-9 * np.abs(M).max())
        assert np.allclose(tau[order], d.qfrc_inverse, rtol=1e-9,
                           atol=1e-9 * np.abs(d.qfrc_inverse).max())
        # body origins and the potential energy -sum m g.c
        for j in range(nj):
            assert np.allclose(p[j], d.xpos[j + 1], atol=1e-12)
            assert np.allclose(R[j], d.xmat[j + 1].reshape(3, 3), atol=1e-12)
        mujoco.mj_energyPos(m, d)
        assert kernels.potential_gravity(K, R, p, g) == pytest.approx(d.energy[0], rel=1e-9)


def test_articulated_solve_matches_mujocos_mass_matrix():
    """The integrator's Newton solve (A_ff + diag(k)) x_f = b_f by the articulated-body recursion,
    on the branched tree with prismatic joints, some coordinates held (the drives), against a
    dense solve with MuJoCo's mass matrix; k = 0 too (the start's A_ff phi''_0 = -f_0)."""
    from flexarm_ros.model.articulated import articulated_data, articulated_solve

    rng = np.random.default_rng(11)
    K = _random_tree(rng)
    m = mujoco.MjModel.from_xml_string(_mjcf(K, np.zeros(3)))
    d = mujoco.MjData(m)
    nj = len(PARENT)
    order = [int(K.qidx[m.jnt_bodyid[k] - 1]) for k in range(m.njnt)]
    R, p, z = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 3))
    w = articulated_data(nj)
    for trial in range(4):
        q = rng.uniform(-1, 1, nj)
        d.qpos[:] = q[order]
        mujoco.mj_forward(m, d)
        M = np.zeros((nj, nj))
        mujoco.mj_fullM(m, d, M) if not hasattr(d, "qM") else mujoco.mj_fullM(m, M, d.qM)
        A = np.zeros((nj, nj))
        A[np.ix_(order, order)] = M  # indexed like q
        free = rng.uniform(size=nj) < 0.7
        free[rng.integers(nj)] = True
        f = np.flatnonzero(free)
        k = np.zeros(nj) if trial == 0 else rng.uniform(0.0, 2.0, nj)
        b = rng.normal(size=nj)
        x = np.full(nj, np.nan)
        kernels.fk(K, q, R, p, z)
        assert articulated_solve(K, R, p, z, free, k, b, x, w)
        expected = np.linalg.solve(A[np.ix_(f, f)] + np.diag(k[f]), b[f])
        assert np.allclose(x[f], expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
        assert np.all(np.isnan(x[~free]))  # the held coordinates are not written
