"""Nonlinear least squares under linear inequality constraints: the planner's search with the
drive limits as what they are, linear constraints on the decisive values.

The corrected drives are alpha^(i,0) + Delta alpha^(i) with Delta alpha a spline through the
decisive values (eq. 9): their positions, rates and accelerations at any instant are linear in
the decision vector x, so every drive limit is a row of G x <= g
(:func:`~flexarm_ros.planner.bounds.limit_constraints`). A penalty turns such a bound into a
kink in the objective (zero on one side, linear on the other), on which a Gauss-Newton search
stalls where the optimum presses against the bound -- the lift of ``two_flexible_links``
starts on its lower bound and wants to go lower. Here the constraints are kept exactly instead:

* every iterate is feasible (a start outside is projected onto the polytope first);
* each step is the Levenberg-Marquardt step of the linearised problem restricted to the
  polytope, min |J dx + r|^2 + lambda |D dx|^2 subject to G (x + dx) <= g (D: the column norms
  of J, as scipy's ``x_scale="jac"``), solved exactly by :func:`lsi` (Lawson & Hanson,
  *Solving Least Squares Problems*, 1974, ch. 23: least squares with inequality constraints
  reduced to a least-distance problem and solved by non-negative least squares);
* lambda follows the gain ratio rho = actual / predicted reduction (Nielsen's update: lambda
  x max(1/3, 1 - (2 rho - 1)^3) on a success, x nu, nu doubled, on a failure; Madsen, Nielsen
  & Tingleff, *Methods for non-linear least squares problems*, 2004, eq. 2.21), from
  ``damping`` (their tau, relative to the scaled columns' unit norms: 1e-6 for a start believed
  close to the optimum, 1e-3 otherwise);
* with ``secant``, a step the linear model predicted well (rho > :data:`SECANT_TRUST`) is not
  followed by a new Jacobian but by Broyden's rank-one update J + (r_new - r - J dx) dx^T /
  |dx|^2, which makes the model exact along the step taken (the secant condition; Madsen et al.
  sec. 3.4 combine LM and Broyden updates the same way); a new ``jac`` is taken as soon as a
  step of an updated model fails (rejected, rho below the threshold, no descent left). For the
  planner, whose Jacobian is a sensitivity pass of ~3 simulations, this saves the passes of
  the steps where the model held.

The search stops when an accepted step lowers F by less than ``ftol`` F, when the scaled step
is below ``xtol`` (|D dx| < xtol (xtol + |D x|), scipy's rule), or once it has spent
``max_nfev`` evaluations of the residuals (the rules of scipy's ``least_squares``, which this
replaces: it takes bounds on x alone, not on the drives the spline makes of x), a Jacobian
counted as ``jac_cost`` of them (the planner: what a sensitivity pass costs in simulations,
or one simulation per value for finite differences).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from flexarm_ros.errors import ConfigError


def lsi(A: np.ndarray, b: np.ndarray, G: np.ndarray, g: np.ndarray, *,
        feasible: np.ndarray | None = None) -> np.ndarray:
    """argmin |A x - b| subject to G x <= g, for A of full column rank (Lawson & Hanson ch. 23).

    With A = Q R and y = R x - Q^T b the problem is the least-distance problem min |y| subject
    to E y >= f, E = -G R^-1, f = G R^-1 Q^T b - g, whose solution is y = -(rho_1..rho_n) /
    rho_{n+1} from the residual rho = M u - e of the non-negative least squares
    min |M u - e|, u >= 0, M = [E^T; f^T], e = (0, .., 0, 1) (rho = 0: no feasible point).
    ``feasible``: a point known to satisfy the constraints; the minimum-norm y lies within
    |y(feasible)| of 0, so a constraint whose half-space holds that ball cannot be active and
    is left out of the NNLS (exactly: the solution is the same).
    """
    from scipy.optimize import nnls  # ~0.3 s to import: only where a search runs

    Q, R = np.linalg.qr(A)
    c = Q.T @ b
    x_free = np.linalg.solve(R, c)
    if G.shape[0] == 0 or np.all(G @ x_free <= g):
        return x_free
    H = np.linalg.solve(R.T, G.T).T  # G R^-1
    k = g - H @ c  # H y <= k
    if feasible is not None:
        radius = float(np.linalg.norm(R @ feasible - c))
        norms = np.linalg.norm(H, axis=1)
        near = k < radius * norms * (1.0 + 1e-9) + 1e-300
        H, k = H[near], k[near]
    # row scaling does not change the constraint set, and keeps NNLS well conditioned
    s = np.linalg.norm(H, axis=1)
    s[s == 0] = 1.0
    H, k = H / s[:, None], k / s
    M = np.vstack([-H.T, -k[None, :]])
    e = np.zeros(M.shape[0])
    e[-1] = 1.0
    u, _ = nnls(M, e, maxiter=50 * M.shape[1] + 100)
    rho = M @ u - e
    if abs(rho[-1]) < 1e-12:
        raise ConfigError("plan: the drive limits (the URDF's <limit>, plan.limits) leave no "
                          "feasible correction; check the motion against them")
    y = -rho[:-1] / rho[-1]
    return np.linalg.solve(R, y + c)


FEASIBILITY = 1e-12
"""How far (rad or m, in the constraints' units) a step may pass a constraint by rounding: the
steps of :func:`lsi` end on active constraints to round-off, which a strict ratio test would
take for a blocking one and cut to nothing."""


def _ratio_test(slack: np.ndarray, Gd: np.ndarray) -> float:
    """The largest s in [0, 1] with s G dx <= slack + FEASIBILITY (``Gd`` = G dx, ``slack`` =
    g - G x >= 0 at the feasible x): the step cut back where it would leave the polytope by
    more than rounding."""
    up = Gd > 0
    if not up.any():
        return 1.0
    return float(min(1.0, np.min((slack[up] + FEASIBILITY) / Gd[up])))


def project(x0: np.ndarray, G: np.ndarray, g: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The point of {G x <= g} nearest ``x0`` in the metric |diag(scale) (x - x0)|."""
    if G.shape[0] == 0 or np.all(G @ x0 <= g):
        return x0
    return lsi(np.diag(scale), scale * x0, G, g)


def broyden_update(A: np.ndarray, d: np.ndarray, y: np.ndarray,
                   w: np.ndarray | None = None) -> np.ndarray:
    """Broyden's rank-one increment of the linear model ``A`` after a step ``d`` whose measured
    change of the residuals is ``y``: the least change of A (in the norm weighted by ``w``,
    default ``d`` itself: the plain Frobenius norm) after which (A + increment) d = y, the
    secant condition. Used by the search's Jacobian (:func:`constrained_least_squares`) and
    the learning matrix of iterative learning (:mod:`flexarm_ros.planner.ilc`)."""
    w = d if w is None else w
    return np.outer(y - A @ d, w / float(d @ w))


SECANT_TRUST = 0.75
"""The gain ratio above which a step counts as predicted well (the trust-region methods' "very
successful" step): with ``secant``, the Jacobian is then updated (Broyden) instead of evaluated."""


def constrained_least_squares(fun: Callable[[np.ndarray], np.ndarray],
                              jac: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
                              G: np.ndarray, g: np.ndarray, *, ftol: float, xtol: float,
                              max_nfev: int, damping: float = 1e-3,
                              secant: bool = False, jac_cost: float = 0.0,
                              ) -> tuple[np.ndarray, int]:
    """min |fun(x)|^2 subject to G x <= g from ``x0`` by constrained Levenberg-Marquardt (see
    the module docstring: ``damping`` is the start of lambda, ``secant`` the Broyden updates);
    ``jac(x)`` is d fun / dx at a point ``fun`` was just evaluated at, or (``secant``) at the
    point evaluated just before that. No step is tried once the evaluations of ``fun`` and
    ``jac_cost`` per evaluation of ``jac`` reach ``max_nfev`` (0: the evaluations of ``fun``
    alone). Returns the last accepted point and the number of evaluations of ``fun``."""
    x = np.asarray(x0, dtype=float)
    nfev = 0
    calls = [0]  # evaluations of jac

    def jacobian(z: np.ndarray) -> np.ndarray:
        calls[0] += 1
        return jac(z)

    if G.shape[0] and np.any(G @ x > g):  # a start outside the limits: onto the polytope
        x = project(x, G, g, np.ones(x.size))  # first (no evaluation outside it)
    r = fun(x)
    nfev += 1
    F = float(r @ r)
    J, exact = jacobian(x), True  # exact: J is jacobian(x), not a Broyden update
    scale = _column_scale(J)
    Gs = G / scale  # the constraints on the scaled step (computed again when the scale grows)
    Rj, c = _reduced(J / scale, r)
    lam, nu = damping, 2.0
    n = x.size
    slack = np.maximum(g - G @ x, 0.0)
    while nfev + jac_cost * calls[0] < max_nfev and F > 0:
        dz = lsi(np.vstack([Rj, np.sqrt(lam) * np.eye(n)]), np.r_[-c, np.zeros(n)], Gs,
                 slack, feasible=np.zeros(n))
        dx = dz / scale
        Gd = G @ dx
        cut = _ratio_test(slack, Gd)
        dx, Gd = cut * dx, cut * Gd
        lin = r + J @ dx
        predicted = F - float(lin @ lin)
        if (np.linalg.norm(dx * scale) < xtol * (xtol + np.linalg.norm(x * scale))
                or predicted <= 0):
            if exact:
                break  # no step or no descent left in the polytope at this linearisation
            J, exact = jacobian(x), True  # an updated model may be wrong there: ask the exact one
            Rj, c = _reduced(J / scale, r)
            continue
        r_new = fun(x + dx)
        nfev += 1
        F_new = float(r_new @ r_new)
        rho = (F - F_new) / predicted
        if rho > 0:
            x, r_old, r, F_old, F = x + dx, r, r_new, F, F_new
            slack = np.maximum(slack - Gd, 0.0)
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if F_old - F < ftol * F_old and rho > 0.25:  # a trusted step that barely helped
                break
            if secant and rho > SECANT_TRUST:  # the model held: update it along the step
                J, exact = J + broyden_update(J, dx, r - r_old), False
            else:
                J, exact = jacobian(x), True
                scale = np.maximum(scale, _column_scale(J))  # the largest seen, as scipy's trf
                Gs = G / scale
            Rj, c = _reduced(J / scale, r)
        elif not exact:  # an updated model failed: the exact one at x, lambda kept
            J, exact = jacobian(x), True
            scale = np.maximum(scale, _column_scale(J))
            Gs = G / scale
            Rj, c = _reduced(J / scale, r)
        else:
            lam *= nu
            nu *= 2.0
    return x, nfev


def _reduced(Js: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R and c with |Js dz + r|^2 = |R dz + c|^2 + const for every dz: the triangle of the QR
    factorisation of [Js r] (one per linearisation; the many rows of the residuals are not
    carried into each damped step)."""
    from scipy.linalg import qr  # LAPACK's dgeqrf without forming Q: 4x numpy's qr here

    n = Js.shape[1]
    T = np.zeros((n + 1, n + 1))
    R = qr(np.column_stack([Js, r]), mode="r", check_finite=False)[0]
    T[:R.shape[0]] = R[:n + 1]
    return T[:n, :n], T[:n, n]


def _column_scale(J: np.ndarray) -> np.ndarray:
    """Column norms of J, those of zero norm set to 1 (scipy's ``x_scale="jac"``)."""
    s = np.linalg.norm(J, axis=0)
    s[s == 0] = 1.0
    return s
