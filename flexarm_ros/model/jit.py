"""numba for the compiled kernels: ``njit`` (the same code as plain Python where numba is missing
or disabled), the options every kernel is compiled with (:data:`JIT`: cached on disk, strict IEEE
arithmetic, GIL released) and numba's BLAS probe kept from importing scipy.linalg at start-up.

The kernels themselves: :mod:`~flexarm_ros.model.kernels` (the chain's kinematics and dynamics),
:mod:`~flexarm_ros.model.linalg`, :mod:`~flexarm_ros.model.newmark` (the integrator),
:mod:`~flexarm_ros.model.statics`, :mod:`~flexarm_ros.model.trajectory_points` and
:mod:`~flexarm_ros.model.sensitivities`.
"""

from __future__ import annotations

try:  # numba is optional: same code, interpreted, if it is missing or disabled
    from numba import njit
except ImportError:  # pragma: no cover - exercised only without numba

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


def _defer_numba_blas_import() -> bool:
    """Keep numba's start-up from importing scipy.linalg (about 0.2 s, a tenth of a
    ``flexarm plan``; docs/BENCHMARKS.md, start-up).

    When numba's first kernel runs, ``numba.np.arraymath`` probes once whether a BLAS exists
    for ``np.dot`` and the like, by importing ``scipy.linalg.cython_blas`` (hence all of
    scipy.linalg). Here that probe runs with an ``ensure_blas`` that finds scipy without
    importing scipy.linalg and keeps numba's own guard against a BLAS of the wrong integer
    width; numba's own function is put back right after. The BLAS itself is bound where numba
    always binds it, when a kernel that uses it (the sensitivities' ``np.dot``) first runs or
    compiles. Returns whether the probe was deferred: on any other numba (no such function,
    arraymath imported already) nothing is changed."""
    import importlib.util
    import sys

    try:
        import numba.np.linalg as numba_linalg
    except ImportError:  # pragma: no cover - without numba
        return False
    real = getattr(numba_linalg, "ensure_blas", None)
    if real is None or "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return False

    def ensure_blas() -> None:
        if importlib.util.find_spec("scipy") is None:
            raise ImportError("scipy 0.16+ is required for linear algebra")
        guard = getattr(numba_linalg, "_check_lapack_int_width", None)
        if guard is not None:
            guard()

    numba_linalg.ensure_blas = ensure_blas
    try:
        import numba.np.arraymath  # noqa: F401  (runs the probe)
    finally:
        numba_linalg.ensure_blas = real
    return True


if njit.__module__.startswith("numba"):
    _defer_numba_blas_import()


JIT = {"cache": True, "fastmath": False, "nogil": True}
