#!/usr/bin/env python3
"""Fingerprints of the shipped examples, to show that a refactoring changed no output.

Runs the ``flexarm`` command of this checkout (``python -m flexarm_ros.cli`` from its root) on the
shipped examples (plans of every preset and task, the UR5
move, a simulation, the model description, the URDF export) into a temporary directory and prints
one SHA-256 per output file as JSON. Figures (PNG) are left out (matplotlib metadata) and so are
the wall-clock fields of ``result.json`` (``*time_s``, ``*wall*``, ``*seconds*``): everything else
is hashed byte for byte. A bag written by the recorder from fixed messages is hashed too.

Usage (in the project venv)::

    python scripts/fingerprint.py > before.json      # on the base commit
    python scripts/fingerprint.py > after.json       # on the refactored tree
    diff before.json after.json                      # empty: the outputs are bit-identical
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CLOCK_WORDS = ("time_s", "wall", "seconds", "elapsed", "inference_ms", "_ms")

RUNS: dict[str, list[str]] = {
    "model_json": ["model", "--n", "5", "--json"],
    "simulate_paper": ["simulate", "--out", "{out}/run.csv"],
    "simulate_linear": ["simulate", "--motion", "config/motions/paper_180.yaml", "--n", "10",
                        "--variant", "linear", "--out", "{out}/run.csv"],
    "plan_paper": ["plan", "--preset", "paper", "--out", "{out}"],
    "plan_full": ["plan", "--preset", "full", "--out", "{out}"],
    "plan_full_180": ["plan", "--preset", "full", "--motion", "config/motions/paper_180.yaml",
                      "--max-velocity", "2", "--out", "{out}"],
    "plan_lsq": ["plan", "--preset", "paper", "--method", "least-squares", "--out", "{out}"],
    "task_line": ["plan", "--task", "config/tasks/line.yaml", "--out", "{out}"],
    "task_circ": ["plan", "--task", "config/tasks/circ.yaml", "--out", "{out}"],
    "ur5_full": ["plan", "--robot", "config/robots/ur5_flexible", "--motion",
                 "config/motions/ur5_flexible_move.yaml", "--preset", "full", "--out", "{out}"],
    "two_links_sim": ["simulate", "--robot", "config/robots/two_flexible_links/flexible.yaml",
                      "--out", "{out}/run.csv"],
    "urdf_n5": ["urdf", "--n", "5", "--out", "{out}/arm.urdf"],
    "urdf_ur5": ["urdf", "--robot", "config/robots/ur5_flexible", "--n", "2", "--out",
                 "{out}/ur5.urdf"],
}


def _scrub(value: object) -> object:
    """``value`` without the wall-clock fields (keys naming a time measurement of the run)."""
    if isinstance(value, dict):
        return {k: _scrub(v) for k, v in value.items()
                if not any(w in str(k) for w in CLOCK_WORDS)}
    if isinstance(value, list):
        return [_scrub(v) for v in value]
    return value


def _digest(path: Path, tmp: Path | None = None) -> str:
    """SHA-256 of a file, the checkout's and the run directory's paths replaced by placeholders
    (two checkouts print the same text), JSON without its wall-clock fields."""
    data = path.read_bytes()
    if tmp is not None:
        data = data.replace(str(tmp).encode(), b"<tmp>").replace(str(ROOT).encode(), b"<root>")
    if path.suffix == ".json":
        data = json.dumps(_scrub(json.loads(data)), sort_keys=True).encode()
    return hashlib.sha256(data).hexdigest()[:16]


def _bag_digest(tmp: Path) -> dict[str, str]:
    """A bag of fixed messages written by the recorder: its .mcap and metadata.yaml."""
    sys.path.insert(0, str(ROOT))  # this checkout's recorder
    from sensor_msgs.msg import JointState

    from flexarm_ros.recorder import BagRecorder

    bag = tmp / "bag"
    with BagRecorder(bag) as rec:
        rec.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        for k in range(50):
            msg = JointState(name=["a", "b"], position=[0.1 * k, -0.2 * k], velocity=[],
                             effort=[1.0, 2.0])
            msg.header.stamp.sec, msg.header.stamp.nanosec = k, 5
            rec.write_message("/joint_states", msg, log_time_ns=k * 10_000_000)
    return {f"bag/{p.name}": _digest(p) for p in sorted(bag.iterdir()) if p.is_file()}


def main() -> int:
    only = sys.argv[1:]
    out: dict[str, str] = {}
    env = dict(os.environ, MPLBACKEND="Agg")
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for name, argv in RUNS.items():
            if only and name not in only:
                continue
            d = tmp / name
            d.mkdir()
            # the checkout's own code (cwd on sys.path), whatever the venv has installed
            cmd = [sys.executable, "-m", "flexarm_ros.cli"] + [a.format(out=d) for a in argv]
            run = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
            out[f"{name}/exit"] = str(run.returncode)
            if name == "model_json":
                (d / "stdout.json").write_text(run.stdout)
            for p in sorted(d.rglob("*")):
                if p.is_file() and p.suffix != ".png":
                    out[f"{name}/{p.relative_to(d)}"] = _digest(p, tmp)
        if not only or "bag" in only:
            out.update(_bag_digest(tmp))
    json.dump(out, sys.stdout, indent=1, sort_keys=True)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
