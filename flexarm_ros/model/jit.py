"""numba for the compiled kernels: ``njit`` (the same code as plain Python where numba is missing
or disabled), the options every kernel is compiled with (:data:`JIT`: cached on disk, strict IEEE
arithmetic, GIL released), and numba's start-up cut to what cached kernels need: no coverage.py,
no refresh of numba's registries before a cached kernel is loaded, no scan for extensions
where none is installed, and numba's BLAS probe kept from importing scipy.linalg where a kernel
is compiled.

The kernels themselves: :mod:`~flexarm_ros.model.kernels` (the chain's kinematics and dynamics),
:mod:`~flexarm_ros.model.linalg`, :mod:`~flexarm_ros.model.newmark` (the integrator),
:mod:`~flexarm_ros.model.statics`, :mod:`~flexarm_ros.model.trajectory_points`,
:mod:`~flexarm_ros.model.linearisation` and :mod:`~flexarm_ros.model.sensitivities`.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any, Final


def _import_numba_without_coverage() -> Any:
    """``numba.njit``, imported without coverage.py where no coverage runs (about 0.05 s of
    ``flexarm plan``'s start-up; docs/BENCHMARKS.md, start-up).

    numba's compiler imports coverage.py if it is installed (a development venv has it, for
    pytest-cov), to report the lines it compiles to a coverage run, and only does so with
    ``NUMBA_JIT_COVERAGE=1`` while a run is active. A process that has not imported coverage
    has no active run: there, numba is imported as without coverage installed. Under coverage
    (already imported) or with ``NUMBA_JIT_COVERAGE`` set, nothing is changed."""
    import os

    block = "coverage" not in sys.modules and not os.environ.get("NUMBA_JIT_COVERAGE")
    if block:
        sys.modules["coverage"] = None  # type: ignore[assignment]  # import coverage: ImportError
    try:
        from numba import njit as numba_njit
    finally:
        if block and sys.modules.get("coverage", 0) is None:
            del sys.modules["coverage"]  # a later ``import coverage`` works as usual
    return numba_njit


try:  # numba is optional: same code, interpreted, if it is missing or disabled
    njit = _import_numba_without_coverage()
except ImportError:  # pragma: no cover - exercised only without numba

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


def _defer_numba_blas_import() -> bool:
    """Keep numba's contexts' first refresh from importing scipy.linalg (about 0.2 s; it
    once cost every ``flexarm plan`` that, docs/BENCHMARKS.md, start-up; now that cached kernels
    load without a refresh, :func:`_load_cached_kernels_without_registries`, only a process
    that compiles a kernel refreshes).

    At the first refresh, ``numba.np.arraymath`` probes once whether a BLAS exists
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


def _load_cached_kernels_without_registries() -> bool:
    """Load a kernel from numba's disk cache without refreshing numba's contexts first (0.15 s
    of ``flexarm plan``'s start-up, the most of numba's own; docs/BENCHMARKS.md, start-up).

    Before numba loads a cached kernel it refreshes its typing and target contexts: it imports
    some forty modules of implementations (``numba.np.*``, ``numba.cpython.*``, the typed
    containers ...) and installs their registries, which only the compiler reads. A cached
    kernel is machine code: what it needs at run time is numba's runtime (NRT), for the arrays
    it allocates, which the refresh initialises first. Here ``Cache.load_overload`` does just
    that, then numba's own loading. A kernel that is not cached is compiled as always: numba's
    compiler refreshes the contexts itself before typing (``CompilerBase.__init__``), and the
    first refresh of a process runs :func:`_defer_numba_blas_import` before it. Returns whether
    numba was changed: on a numba without these internals nothing is."""
    try:
        from numba.core import caching, cpu
        from numba.core.runtime import rtsys
    except ImportError:  # pragma: no cover - without numba, or another numba
        return False
    cache, context = caching.Cache, cpu.CPUContext
    if not all(hasattr(cache, a) for a in ("load_overload", "_load_overload",
                                           "_guard_against_spurious_io_errors")) \
            or not hasattr(context, "load_additional_registries") \
            or not hasattr(rtsys, "initialize"):
        return False
    registries = context.load_additional_registries

    def load_overload(self: Any, sig: Any, target_context: Any) -> Any:
        rtsys.initialize(target_context)  # what the refresh did first; idempotent
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    def load_additional_registries(self: Any) -> None:
        _defer_numba_blas_import()  # once: a no-op after numba.np.arraymath is imported
        registries(self)

    cache.load_overload = load_overload
    context.load_additional_registries = load_additional_registries
    return True


def _mentions_numba_extensions() -> bool | None:
    """Whether an installed distribution on ``sys.path`` declares an entry point of numba's
    group ``numba_extensions`` (its ``entry_points.txt`` names the group), read as plain files;
    None if it cannot tell (a zip on the path, or a distribution finder besides Python's)."""
    import importlib.machinery
    import os

    finders = [f for f in sys.meta_path if hasattr(f, "find_distributions")]
    if any(f is not importlib.machinery.PathFinder for f in finders):
        return None
    for entry in sys.path:
        entry = entry or "."
        if not os.path.isdir(entry):
            if os.path.exists(entry):
                return None  # a zip or an egg file: importlib.metadata would look inside
            continue
        try:
            with os.scandir(entry) as listing:
                found = [d.path for d in listing if d.name.endswith((".dist-info", ".egg-info"))]
        except OSError:
            return None
        for info in found:
            try:
                with open(os.path.join(info, "entry_points.txt"), "rb") as f:
                    if b"numba_extensions" in f.read():
                        return True
            except OSError:
                continue  # no entry points (the common case)
    return False


def _skip_the_extension_scan_where_there_are_none() -> bool:
    """Spare numba its scan of every installed distribution's metadata for extensions where
    there are none (0.02-0.04 s of the first kernel's call with ~190 distributions installed;
    docs/BENCHMARKS.md, start-up).

    At its first dispatch numba runs every ``numba_extensions`` entry point named ``init``,
    found through ``importlib.metadata.entry_points()``, which parses the metadata of every
    distribution. Reading the ``entry_points.txt`` files for the group's name takes a tenth
    of that; where none names it, numba's scan would find nothing, and numba is told its
    extensions are initialised. Where one does, or this cannot tell, numba scans as always.
    Returns whether the scan was skipped."""
    try:
        from numba.core import entrypoints
    except ImportError:  # pragma: no cover - without numba
        return False
    if getattr(entrypoints, "_already_initialized", None) is not False:
        return False  # another numba, or initialised already
    if _mentions_numba_extensions() is not False:
        return False
    entrypoints._already_initialized = True
    return True


if njit.__module__.startswith("numba"):
    _load_cached_kernels_without_registries()
    _skip_the_extension_scan_where_there_are_none()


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
