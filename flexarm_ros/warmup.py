"""The model's compiled kernels, ahead of the first real command.

numba compiles every kernel (:mod:`flexarm_ros.model.jit`) on its first call and caches the
machine code on disk (``__pycache__`` beside the installed modules, or ``NUMBA_CACHE_DIR``); the
first ``flexarm`` command after an install would otherwise spend one to three minutes compiling
in silence (docs/BENCHMARKS.md, start-up). ``flexarm compile`` (which the set-up command runs)
does it at once, by running each kind of command on the smallest model: a simulation, a
least-squares plan with the sensitivities (the ``full`` preset), a Nelder-Mead plan (``paper``)
and a task in space. :func:`kernels_cached` lets every other command say when it has to compile.
"""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
import time
from collections.abc import Callable

WARM_UP_COMMANDS = (
    ["simulate", "--n", "1", "--duration", "0.05"],
    ["plan", "--n", "1", "--preset", "full", "--knots", "2", "--max-evaluations", "2",
     "--no-baseline"],
    ["plan", "--n", "1", "--preset", "paper", "--max-evaluations", "3", "--no-baseline"],
    ["plan", "--n", "1", "--task", "line", "--max-evaluations", "2"],
)
"""The commands (``flexarm`` arguments) whose kernels together are every kernel a command uses."""


def kernels_cached() -> bool | None:
    """Whether numba's disk cache holds the integrator kernel compiled from the current source
    (True), nothing usable (False), or it cannot tell (None: numba missing or disabled, or
    another numba whose cache internals differ)."""
    try:
        from flexarm_ros.model import newmark

        return bool(newmark.integrate._cache._cache_file._load_index())
    except Exception:  # private numba API: any failure only means "cannot tell"
        return None


def cache_location() -> str:
    """Where the compiled kernels are cached ('' if unknown)."""
    try:
        from flexarm_ros.model import newmark

        return str(newmark.integrate._cache._cache_path)
    except Exception:
        return ""


def warm_up(run: Callable[[list[str]], int], log: Callable[[str], None]) -> float:
    """Run :data:`WARM_UP_COMMANDS` through ``run`` (``flexarm``'s ``main``), quietly, in a
    temporary directory; returns the wall time. A command that fails raises RuntimeError."""
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as out:
        for argv in WARM_UP_COMMANDS:
            log(f"  {' '.join(argv[:3])} ...")
            extra = ["--out", f"{out}/plan"] if argv[0] == "plan" else []
            sink = io.StringIO()
            with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
                code = run([*argv, *extra])
            if code:
                raise RuntimeError(f"compile: flexarm {' '.join(argv)} failed: "
                                   f"{sink.getvalue().strip()[-300:]}")
    return time.perf_counter() - start


def compile_command(force: bool, run: Callable[[list[str]], int]) -> int:
    """``flexarm compile [--force]``: the warm-up unless the cache is warm already."""
    if kernels_cached() and not force:
        print(f"kernels ready (cached in {cache_location()})")
        return 0
    print("compiling the model's kernels for this machine (once after an install; 1-3 min) ...",
          flush=True)
    wall = warm_up(run, lambda line: print(line, flush=True))
    print(f"kernels ready in {wall:.0f} s (cached in {cache_location() or 'numba cache'})")
    return 0


def notice_if_cold(command: str, stream=None) -> None:
    """One line on a terminal's stderr before a command that will compile the kernels first
    (a pipe or a log gets nothing: a command's output stays what it is, one line on error)."""
    stream = sys.stderr if stream is None else stream
    if stream.isatty() and kernels_cached() is False:
        print(f"flexarm {command}: compiling the model's kernels first (once after an install, "
              "1-3 min; `flexarm compile` does it ahead; cached in "
              f"{cache_location() or 'numba cache'})", file=stream, flush=True)
