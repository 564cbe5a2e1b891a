"""Process lifetime (``flexarm_ros.nodes.process.run_node``): signals, start-up, one-line errors.

* SIGINT/SIGTERM at random moments of >= 50 short runs (start-up included) of a tiny recording
  node driven by the real ``run_node``, in one subprocess: every bag is complete and read by
  rosbags (strict) and mcap_ros2, with every message count consecutive (no half record);
* a signal after "ready" closes the bag cleanly (exit 0), with deadlines, no sleeps;
* the installed simulator stops on a signal at any moment of its start-up;
* invalid ROS arguments and unreadable files: one line on stderr, exit 2; ``-p bag_dir:=``
  runs without recording.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from flexarm_ros.recorder import check_bag

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import read_bag

REPO = Path(__file__).resolve().parents[1]
PREFIX = Path(sys.prefix)
EXECUTABLES = PREFIX / "lib" / "flexarm_ros"
STARTUP_TIMEOUT = 180.0  # s: a cold numba cache compiles the kernels first

TINY = """\
import os, random, signal, sys, threading, time
from pathlib import Path
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from flexarm_ros.nodes.process import run_node
from flexarm_ros.nodes.recording import NodeRecorder

root, runs, seed = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
rng = random.Random(seed)
state = {"run": 0}


class Tiny(Node):
    def __init__(self):
        if runs > 1:  # signal ourselves at a random moment: start-up or while recording
            signum = signal.SIGINT if state["run"] % 2 == 0 else signal.SIGTERM
            threading.Timer(rng.uniform(0.0, 0.15), os.kill, (os.getpid(), signum)).start()
        super().__init__("tiny")
        end = time.monotonic() + 0.02
        while time.monotonic() < end:  # start-up work before the bag opens (the model build)
            sum(range(1000))
        self.rec = NodeRecorder(self, root / f"run{state['run']:03d}")
        self.pub = self.rec.publisher(String, "~/count", QoSProfile(depth=10))
        self.count = 0
        self.create_timer(0.0005, self.tick)

    def tick(self):
        for _ in range(20):
            self.pub.publish(String(data=str(self.count)))
            self.count += 1
        if self.count == 200:
            print("ready", flush=True)

    def destroy_node(self):
        self.rec.close()
        super().destroy_node()


for state["run"] in range(runs):
    started = time.monotonic()
    run_node("tiny", "A tiny recording node.", [], Tiny, ["tiny"],
             done=lambda node: time.monotonic() - started > 20.0)
    if time.monotonic() - started > 20.0:
        print("not stopped by the signal", state["run"], flush=True)
print("finished", runs, flush=True)
"""


def _tiny(tmp_path: Path, runs: int, seed: int = 1) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    return subprocess.Popen([sys.executable, "-c", TINY, str(tmp_path / "bags"), str(runs),
                             str(seed)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _line(proc: subprocess.Popen[str], timeout: float) -> str:
    """The next stdout line of ``proc``, or fail after ``timeout`` s."""
    out: list[str] = []
    reader = threading.Thread(target=lambda: out.append(proc.stdout.readline()), daemon=True)
    reader.start()
    reader.join(timeout)
    assert out, f"no output line within {timeout:g} s"
    return out[0].strip()


def _assert_clean(bag: Path) -> int:
    """The bag is complete, every record valid, read by both readers, counts consecutive."""
    check = check_bag(bag)
    assert check.complete, f"{bag}: {check.defect}"
    counts = [int(m.data) for m in read_bag(bag).get("/tiny/count", [])]
    assert counts == list(range(len(counts))), bag
    return len(counts)


def test_signals_at_random_moments_leave_readable_bags(tmp_path: Path) -> None:
    runs = 60
    proc = _tiny(tmp_path, runs, seed=8)
    try:
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, err[-3000:]
    assert out.split()[-2:] == ["finished", str(runs)], out + err[-3000:]
    assert "not stopped" not in out and "Traceback" not in err, out + err[-3000:]
    bags = sorted((tmp_path / "bags").glob("run*/tiny_*"))
    interrupted_in_startup = runs - len(bags)  # signalled before the bag opened: no bag
    recorded = [_assert_clean(bag) for bag in bags]
    assert sum(n > 0 for n in recorded) >= runs // 10, recorded  # stops while writing
    assert interrupted_in_startup >= 1, "no signal landed in the start-up"


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_closes_the_bag_cleanly(tmp_path: Path, signum: int) -> None:
    proc = _tiny(tmp_path, 1)
    try:
        assert _line(proc, 60) == "ready"
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert out.split() == ["finished", "1"], out + err
    (bag,) = sorted((tmp_path / "bags").glob("run*/tiny_*"))
    assert _assert_clean(bag) >= 200


# -- the installed executables -------------------------------------------------------------------

needs_install = pytest.mark.skipif(
    not all(os.access(EXECUTABLES / name, os.X_OK) for name in ("planner", "simulator")),
    reason=f"launchers not installed in {EXECUTABLES}; run `pip install --no-deps "
           "--force-reinstall .` first")


def _start(name: str, cwd: Path, *ros_args: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("PYTHONPATH", None)
    return subprocess.Popen([str(EXECUTABLES / name), *ros_args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


@needs_install
@pytest.mark.parametrize("delay", [0.5, 1.0, 2.0, 4.0])
def test_a_signal_during_start_up_stops_the_simulator(tmp_path: Path, delay: float) -> None:
    proc = _start("simulator", tmp_path, "--ros-args", "-p", "n:=2", "-p",
                  f"bag_dir:={tmp_path / 'bags'}")
    try:
        time.sleep(delay)  # the moment of the signal (the deadline is the wait below)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=STARTUP_TIMEOUT)
    finally:
        proc.kill()
    # the launcher installs the handler within ~0.1 s of the interpreter's start; a signal
    # before that (possible only at the first delay, on a loaded machine) gets Python's default:
    # a KeyboardInterrupt traceback and exit -SIGINT. Never lost (the communicate() deadline).
    early = delay < 1.0 and proc.returncode == -signal.SIGINT and "KeyboardInterrupt" in err
    assert early or (proc.returncode == 0 and "Traceback" not in err), (proc.returncode,
                                                                         err[-3000:])
    for bag in (tmp_path / "bags").glob("simulator_*"):
        assert check_bag(bag).complete
        read_bag(bag)


def test_a_start_up_interrupt_inside_generated_code_still_exits_0() -> None:
    # CPython marks a KeyboardInterrupt that ends an exec() of a string (what dataclasses and
    # numba do at import time) as unhandled, and kills the process by SIGINT at exit even when
    # it was caught; the start-up interrupt must not be marked (the -2 exits of the simulator)
    code = textwrap.dedent("""\
        import os, signal
        from flexarm_ros.nodes import signals
        signals.install()
        try:
            exec("os.kill(os.getpid(), signal.SIGINT)\\nimport time\\ntime.sleep(5)",
                 {"os": os, "signal": signal})
        except KeyboardInterrupt:
            print("stopped")
        signals.uninstall()
        """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert (proc.returncode, proc.stdout.strip()) == (0, "stopped"), proc.stderr[-2000:]


@needs_install
@pytest.mark.parametrize("args", [
    ["-p", "knots:=[1,"], ["-p"], ["--params-file", "/nonexistent/planner.yaml"],
    ["-p", "n:=x:y"]], ids=["bad-list", "trailing-p", "missing-params-file", "bad-type"])
def test_bad_ros_arguments_give_one_line_and_exit_2(tmp_path: Path, args: list[str]) -> None:
    proc = _start("planner", tmp_path, "--ros-args", *args, "-p", "plan_on_start:=false")
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("planner: error: "), err


@needs_install
@pytest.mark.parametrize("path", ["/proc/self/mem", "DIR", "/nonexistent/manipulator.yaml"],
                         ids=["proc-mem", "directory", "missing"])
def test_unreadable_files_give_one_line_and_exit_2(tmp_path: Path, path: str) -> None:
    path = str(tmp_path) if path == "DIR" else path
    proc = _start("simulator", tmp_path, "--ros-args", "-p", f"manipulator_config:={path}",
                  "-p", f"bag_dir:={tmp_path / 'bags'}")
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("simulator: error: "), err
    assert path in lines[0] or "Input/output error" in lines[0]  # read() errors name no file


@needs_install
def test_empty_bag_dir_means_no_recording(tmp_path: Path) -> None:
    proc = _start("simulator", tmp_path, "--ros-args", "-p", "n:=2", "-p", "bag_dir:=")
    try:
        deadline = time.monotonic() + STARTUP_TIMEOUT
        seen = ""
        while "simulator ready" not in seen:
            assert time.monotonic() < deadline and proc.poll() is None, seen
            seen += _line_err(proc, deadline - time.monotonic())
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, seen + err
    assert list(tmp_path.iterdir()) == []  # no bags/ directory


def _line_err(proc: subprocess.Popen[str], timeout: float) -> str:
    out: list[str] = []
    reader = threading.Thread(target=lambda: out.append(proc.stderr.readline()), daemon=True)
    reader.start()
    reader.join(max(timeout, 0.0))
    assert out, f"no stderr line within {timeout:g} s"
    return out[0]


def test_tiny_script_is_valid_python() -> None:
    compile(textwrap.dedent(TINY), "tiny", "exec")


@needs_install
def test_replay_refuses_a_bag_with_a_flipped_byte(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from std_msgs.msg import String

    from flexarm_ros.recorder import BagRecorder

    with BagRecorder(tmp_path / "rec") as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String")
        for i in range(20):
            bag.write_message("/chatter", String(data=f"hello {i}"), log_time_ns=10 + i)
    with bag.mcap_path.open("rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes  # the first message alone, the rest
    chunk = max(chunks, key=lambda c: c.chunk_start_offset)
    data = bytearray(bag.mcap_path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 20] ^= 0x20  # inside a message's data
    bag.mcap_path.write_bytes(bytes(data))
    proc = _start("replay", tmp_path, "--ros-args", "-p", f"bag:={bag.path}")
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, out + err
    lines = err.strip().splitlines()
    last = f"chunk {len(chunks)} of {len(chunks)} at byte"
    assert len(lines) == 1 and last in lines[0] and "CRC" in lines[0], err
