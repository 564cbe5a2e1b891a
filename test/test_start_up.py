"""What makes ``flexarm plan`` start fast must not change what it computes or draws.

The figures drawn in forked processes are the figures drawn in-process, pixel for pixel, and a
figure process that dies loses no figure; numba's start-up without scipy.linalg still binds the
BLAS of the sensitivities' kernels (their Jacobian against finite differences, from a fresh
interpreter); a kernel loaded from the cache without numba's registries, and one compiled,
compute what their Python code does; numba's scan for extensions is skipped only where
importlib.metadata finds none; the command's fast exit still delivers all of its output. Each runs in a fresh
interpreter: pytest's own process has threads, and a process with threads forks no figure
processes (by design).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

CHEAP_PLAN = textwrap.dedent("""
    from dataclasses import replace
    from flexarm_ros.description.motion import parse_motion
    from flexarm_ros.description.spec import paper_config
    from flexarm_ros.model import build_model
    from flexarm_ros.planner import PAPER, plan

    model = build_model(paper_config().with_flexible(n=2).with_integrator(step=0.01))
    motion = parse_motion({"duration": 2.0, "drives": {
        "theta1": {"law": "cycloidal", "start": 0, "end": 40},
        "theta2": {"law": "cycloidal", "start": 45, "end": 48},
        "theta4y": {"start": 135}}})
    result = plan(model, motion, replace(PAPER, knots=3, max_evaluations=40))
""")


def _python(code: str, tmp_path) -> subprocess.CompletedProcess:
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    return run


@pytest.mark.parametrize("kill", [False, True])
def test_figures_drawn_in_processes_are_those_drawn_here(tmp_path, kill):
    """Two figure processes draw the plan's four figures, identical to the in-process ones; if
    the first process is killed before its job, its figures (and its sibling's, if it had not
    forked it yet) are drawn in-process after one line per part naming it, and still every
    figure is there and identical."""
    code = CHEAP_PLAN + textwrap.dedent(f"""
        import json, os, signal
        from flexarm_ros.figure_process import draw_plan_figures, start_figure_processes
        from flexarm_ros.plots import plot_plan

        procs = start_figure_processes(2)
        assert len(procs) == 2, "a single-threaded process forks its figure processes"
        if {kill}:
            os.kill(procs[0]._pid, signal.SIGKILL)
            os.waitpid(procs[0]._pid, 0)
            procs[0]._pid = None
        paths, side = draw_plan_figures(result, "forked", procs, lambda: 42)
        here = plot_plan(result, "here")
        print(json.dumps({{"forked": [str(p) for p in paths], "here": [str(p) for p in here],
                          "side": side}}))
    """)
    run = _python(code, tmp_path)
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["side"] == 42
    names = [p.split("/")[-1] for p in out["here"]]
    assert [p.split("/")[-1] for p in out["forked"]] == names and len(names) == 4
    from matplotlib.image import imread

    for name in names:
        a, b = imread(tmp_path / "forked" / name), imread(tmp_path / "here" / name)
        assert a.shape == b.shape and np.array_equal(a, b), name
    notes = [line for line in run.stderr.splitlines() if line.startswith("figures:")]
    if kill:  # part 1's process is gone; part 2's too if it was killed before forking it
        assert "part 1 of 2 drawn in this process" in notes[0] and len(notes) in (1, 2)
        assert all("drawn in this process: the figure process failed" in n for n in notes)
    else:
        assert notes == []


def test_numba_starts_without_scipy_linalg_and_the_sensitivities_still_use_blas(tmp_path):
    """The compiled kernels run without importing scipy.linalg; the sensitivity Jacobian (its
    kernels use np.dot, bound to scipy's BLAS when they first run) computed in such a process
    matches central finite differences of the objective's residuals."""
    code = CHEAP_PLAN.split("result = plan")[0] + textwrap.dedent("""
        import json, sys
        import numpy as np
        from flexarm_ros.model.statics import static_equilibrium
        from flexarm_ros.planner.problem import Problem
        from flexarm_ros.planner.settings import PlanSettings

        static_equilibrium(model, np.radians([0, 45, 0, 0, 135, 0]))
        before = "scipy.linalg" in sys.modules
        problem = Problem(model, motion, PlanSettings(knots=3, residual_time=0.5,
                                                      tangent_interval=0.0))
        x = np.radians(np.linspace(-0.3, 0.4, problem.size))
        J = problem.jacobian(x)
        h = 1e-6
        fd = np.column_stack([(problem.residuals(x + h * e) - problem.residuals(x - h * e)) / (2 * h)
                              for e in np.eye(problem.size)])
        print(json.dumps({"scipy_linalg_at_start": before, "J": J.tolist(), "fd": fd.tolist()}))
    """)
    out = json.loads(_python(code, tmp_path).stdout.strip().splitlines()[-1])
    assert out["scipy_linalg_at_start"] is False
    J, fd = np.array(out["J"]), np.array(out["fd"])
    assert np.abs(J).max() > 0 and np.linalg.norm(J - fd) < 1e-6 * np.linalg.norm(fd)


def test_the_command_exits_fast_with_all_its_output(tmp_path):
    """``flexarm`` leaves without the interpreter's teardown: its stdout, redirected to a file
    (block-buffered), is complete, the exit code is 0, and --help and a bad option exit as
    argparse says (0, 2)."""
    out = tmp_path / "stdout.txt"
    with out.open("w") as f:
        run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "simulate", "--n", "1",
                              "--duration", "0.2"], stdout=f, stderr=subprocess.PIPE, text=True,
                             cwd=tmp_path, timeout=600)
    assert run.returncode == 0, run.stderr
    assert "max tip deflection" in out.read_text()
    helped = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "--help"],
                            capture_output=True, text=True, timeout=120)
    assert helped.returncode == 0 and helped.stdout.startswith("usage: flexarm")
    bad = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "plan", "--preset", "nope"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--preset: 'nope'" in bad.stderr


def test_ctrl_c_during_a_plan_ends_it_and_its_figure_processes(tmp_path):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it) once the search runs: exit
    130 with one line, and no process of the group (the figure processes) is left."""
    import os
    import signal
    import time

    # as from a terminal: Python's SIGINT handler installed even where this test's own process
    # was started with SIGINT ignored (a background job of a shell, as CI may run it), which a
    # child would inherit
    launcher = ("import signal, runpy; signal.signal(signal.SIGINT, signal.default_int_handler); "
                "runpy.run_module('flexarm_ros.cli', run_name='__main__')")
    proc = subprocess.Popen([sys.executable, "-c", launcher, "plan", "--preset", "paper",
                             "--out", str(tmp_path / "plan")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            start_new_session=True)
    seen = []
    for line in proc.stderr:  # wait until the search has started
        seen.append(line)
        if line.startswith("planning:"):
            break
    os.killpg(proc.pid, signal.SIGINT)
    _, rest = proc.communicate(timeout=120)
    lines = (("".join(seen) + rest).strip().splitlines())
    assert proc.returncode == 130, lines[-5:]
    assert lines[-1] == "flexarm: interrupted" and not any("Traceback" in x for x in lines)

    def group() -> list[int]:  # live processes of the command's process group (Linux /proc)
        pids = []
        for entry in os.listdir("/proc"):
            try:
                if entry.isdigit() and os.getpgid(int(entry)) == proc.pid:
                    state = open(f"/proc/{entry}/stat").read().rsplit(")", 1)[1].split()[0]
                    if state != "Z":
                        pids.append(int(entry))
            except (OSError, IndexError):
                pass
        return pids

    deadline = time.monotonic() + 10
    while group() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not group(), f"processes left in the group: {group()}"


def test_a_cold_kernel_cache_is_told_before_the_command_compiles(tmp_path):
    """``kernels_cached`` reads numba's own cache index: an empty cache directory is cold, and
    the CLI's notice is then one line naming ``flexarm compile``; a cache holding the integrator
    compiled from this source (by a 0.05 s simulation here) is warm, and nothing is said."""
    import io

    from flexarm_ros.description.motion import paper_motion
    from flexarm_ros.description.spec import paper_config
    from flexarm_ros.model import build_model, simulate
    from flexarm_ros.warmup import kernels_cached, notice_if_cold

    probe = ("from flexarm_ros.warmup import kernels_cached, notice_if_cold; import sys; "
             "sys.stderr.isatty = lambda: True; "  # as on a terminal: a pipe is told nothing
             "sys.stdout.write(repr(kernels_cached())); notice_if_cold('plan')")
    cold = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cold")})
    assert cold.stdout == "False", cold.stderr
    lines = cold.stderr.strip().splitlines()
    assert len(lines) == 1 and "compiling" in lines[0] and "flexarm compile" in lines[0]

    simulate(build_model(paper_config().with_flexible(n=1)), paper_motion(), t_end=0.05)
    assert kernels_cached() is True
    told = io.StringIO()
    told.isatty = lambda: True
    notice_if_cold("plan", told)
    assert told.getvalue() == ""


def test_kernel_caches_compiled_from_other_sources_are_emptied(tmp_path):
    """numba checks a cached kernel against its own file only: a cached integrator kept the
    chain dynamics of an older kernels.py compiled in. ``drop_stale_caches`` empties every
    kernel's cache once when the kernels' sources differ from the stamp beside the cache, and
    leaves it alone while they match."""
    from types import SimpleNamespace

    from flexarm_ros.model.jit import STAMP_NAME, drop_stale_caches, kernel_dispatchers

    flushed: list[str] = []

    def kernel(name: str) -> SimpleNamespace:
        cache = SimpleNamespace(_cache_path=str(tmp_path), flush=lambda: flushed.append(name))
        return SimpleNamespace(py_func=None, _cache=cache)

    kernels = [kernel("integrate"), kernel("rnea"), SimpleNamespace(py_func=None)]  # + uncached
    assert drop_stale_caches(kernels, "sources A") == 2 and flushed == ["integrate", "rnea"]
    assert (tmp_path / STAMP_NAME).read_text() == "sources A"
    assert drop_stale_caches(kernels, "sources A") == 0 and len(flushed) == 2  # still valid
    assert drop_stale_caches(kernels, "sources B") == 2 and len(flushed) == 4  # an edit
    found = {d.py_func.__name__ for d in kernel_dispatchers()}  # the model's, looked after
    assert {"integrate", "rnea", "rnea_buffered"} <= found, found


CACHED_KERNEL = textwrap.dedent("""
    import numpy as np

    from flexarm_ros.model.jit import JIT, njit


    @njit(**JIT)
    def running_sum_of_squares(x):
        out = np.empty(x.size)  # an array: numba's runtime (NRT) allocates it
        s = 0.0
        for i in range(x.size):
            s += x[i] * x[i]
            out[i] = s
        return out
""")


def test_a_cached_kernel_loads_without_numba_registries_and_a_new_one_compiles(tmp_path):
    """A kernel that allocates an array, compiled in a fresh interpreter (numba refreshes its
    registries to compile it), then loaded from the disk cache in another (which must not
    refresh them: no numba.np.arraymath), returns in both exactly what its plain-Python code
    returns."""
    (tmp_path / "kernel_module.py").write_text(CACHED_KERNEL)
    code = textwrap.dedent("""
        import json, sys
        import numpy as np
        sys.path.insert(0, ".")
        import kernel_module as k

        x = np.linspace(-1.0, 2.0, 11)
        print(json.dumps({"jit": k.running_sum_of_squares(x).tolist(),
                          "python": k.running_sum_of_squares.py_func(x).tolist(),
                          "hits": sum(k.running_sum_of_squares.stats.cache_hits.values()),
                          "registries": "numba.np.arraymath" in sys.modules}))
    """)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    runs = []
    for _ in range(2):
        run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                             capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, run.stderr[-2000:]
        runs.append(json.loads(run.stdout.strip().splitlines()[-1]))
    compiled, cached = runs
    assert compiled["hits"] == 0 and compiled["registries"]
    assert cached["hits"] == 1 and not cached["registries"]
    assert compiled["jit"] == compiled["python"] and cached["jit"] == cached["python"]


def test_the_extension_check_agrees_with_importlib_metadata(tmp_path, monkeypatch):
    """numba's scan for extensions is skipped only where importlib.metadata finds none: the
    file check says what ``entry_points(group="numba_extensions")`` says, on this venv and
    with a distribution declaring one put on the path."""
    from importlib.metadata import entry_points

    from flexarm_ros.model.jit import _mentions_numba_extensions

    assert _mentions_numba_extensions() in (bool(entry_points(group="numba_extensions")), None)
    info = tmp_path / "fake_numba_extension-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-numba-extension\n"
                                   "Version: 1.0\n")
    (info / "entry_points.txt").write_text("[numba_extensions]\ninit = fake_ext:init\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert len(entry_points(group="numba_extensions")) >= 1
    assert _mentions_numba_extensions() is True
