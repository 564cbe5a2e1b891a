"""numba for the compiled kernels: ``njit`` (the same code as plain Python where numba is missing
or disabled), the options every kernel is compiled with (:data:`JIT`: cached on disk, strict IEEE
arithmetic, GIL released) and numba's BLAS probe kept from importing scipy.linalg at start-up.

The kernels themselves: :mod:`~flexarm_ros.model.kernels` (the chain's kinematics and dynamics),
:mod:`~flexarm_ros.model.linalg`, :mod:`~flexarm_ros.model.newmark` (the integrator),
:mod:`~flexarm_ros.model.statics`, :mod:`~flexarm_ros.model.trajectory_points`,
:mod:`~flexarm_ros.model.linearisation` and :mod:`~flexarm_ros.model.sensitivities`.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any, Final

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

#: The modules whose kernels call each other's: a cached kernel holds the code of every kernel
#: it calls, compiled in (the integrator holds the chain dynamics and the articulated solve).
KERNEL_MODULES: Final = ("articulated", "kernels", "linalg", "linearisation", "newmark",
                         "sensitivities", "statics", "trajectory_points")
STAMP_NAME: Final = "flexarm_kernels.sources"


def kernel_sources_fingerprint() -> str:
    """A hash of the source of every module in :data:`KERNEL_MODULES` (and numba's version)."""
    import hashlib
    from pathlib import Path

    here = Path(__file__).resolve().parent
    digest = hashlib.sha256(getattr(sys.modules.get("numba"), "__version__", "").encode())
    for name in KERNEL_MODULES:
        digest.update(name.encode() + b"\0" + (here / f"{name}.py").read_bytes())
    return digest.hexdigest()


def drop_stale_caches(dispatchers: Iterable[Any], fingerprint: str) -> int:
    """Empty numba's disk cache of every ``dispatchers`` kernel when the kernels' sources
    changed since it was written (``fingerprint``, :func:`kernel_sources_fingerprint`, against
    the stamp kept beside the cache); returns how many caches were emptied.

    Why: numba checks a cached kernel against its own file only, so after an edit of
    ``kernels.py`` alone a cached ``newmark.integrate`` kept running the old chain dynamics
    compiled into it (issue 23: a benchmark, and a test, ran the old integrator). A reinstall
    gives every file a new time, so this matters in a checkout; a cache that cannot be read or
    written is left to numba (this is a safeguard, never an error)."""
    from pathlib import Path

    by_place: dict[str, list[Any]] = {}
    for d in dispatchers:
        try:
            by_place.setdefault(str(d._cache._cache_path), []).append(d)
        except AttributeError:  # not a caching numba dispatcher (numba missing or disabled)
            continue
    emptied = 0
    for place, group in by_place.items():
        stamp = Path(place) / STAMP_NAME
        try:
            if stamp.is_file() and stamp.read_text() == fingerprint:
                continue
            for d in group:
                d._cache.flush()
                emptied += 1
            stamp.parent.mkdir(parents=True, exist_ok=True)
            stamp.write_text(fingerprint)
        except OSError:
            continue
    return emptied


def kernel_dispatchers() -> list[Any]:
    """Every compiled kernel of :data:`KERNEL_MODULES` (imports them; nothing is compiled)."""
    import importlib

    out = []
    for name in KERNEL_MODULES:
        module = importlib.import_module(f"flexarm_ros.model.{name}")
        out += [v for v in vars(module).values() if hasattr(v, "py_func") and hasattr(v, "_cache")]
    return out
