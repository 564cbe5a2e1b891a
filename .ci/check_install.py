"""Check that ``ros2 run flexarm_ros <exe>`` would find every executable.

ros2run resolves a package through the ament index (a marker file
``<prefix>/share/ament_index/resource_index/packages/flexarm_ros`` on AMENT_PREFIX_PATH) and then
takes executable files in ``<prefix>/lib/flexarm_ros/``. This script does that lookup for a pip
install (``--prefix``, a venv) and, with ``--colcon``, for a fresh ``colcon build`` of the source
tree, and runs each found executable with ``--help``.
"""

from __future__ import annotations

import argparse
import ast
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "flexarm_ros"


def executables() -> list[str]:
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "ROS_EXECUTABLES":
            return [k.value for k in node.value.keys]
    raise SystemExit("setup.py: ROS_EXECUTABLES not found")


def check_prefix(prefix: Path, env: dict[str, str]) -> list[str]:
    errors = []
    marker = prefix / "share/ament_index/resource_index/packages" / PACKAGE
    if not marker.is_file():
        errors.append(f"{prefix}: ament index marker {marker} missing")
    for exe in executables():
        path = prefix / "lib" / PACKAGE / exe
        if not (path.is_file() and os.access(path, os.X_OK)):
            errors.append(f"{prefix}: {path} missing or not executable")
            continue
        run = subprocess.run([str(path), "--help"], env=env, capture_output=True, text=True,
                             timeout=120)
        if run.returncode != 0:
            errors.append(f"{path} --help exited {run.returncode}: {run.stderr.strip()[-400:]}")
        else:
            print(f"ok: ros2 run {PACKAGE} {exe} -> {path}")
    # and the installed package really works from there: shipped config found, kernels run
    flexarm = prefix / "lib" / PACKAGE / "flexarm"
    if flexarm.is_file():
        # from a directory that is neither the source tree nor the prefix, shipped data by
        # name and by the README's repository paths, found in the installed share
        for args in (["--n", "1"], ["--robot", "two_flexible_links", "--n", "1"],
                     ["--robot", "config/robots/paper_arm", "--motion", "paper_180", "--n", "1"]):
            with tempfile.TemporaryDirectory() as elsewhere:
                run = subprocess.run([str(flexarm), "simulate", *args, "--duration", "0.2"],
                                     env=env, capture_output=True, text=True, timeout=300,
                                     cwd=elsewhere)
            if run.returncode != 0 or "max tip deflection" not in run.stdout:
                errors.append(f"{flexarm} simulate {' '.join(args)} failed: "
                              f"{run.stderr.strip()[-600:]}")
            else:
                print(f"ok: {flexarm} simulate {' '.join(args)} -> "
                      f"{run.stdout.strip().splitlines()[-1][:70]}")
    return errors


def colcon_prefix(work: Path) -> Path:
    cmd = ["colcon", "build", "--base-paths", str(ROOT), "--build-base", str(work / "build"),
           "--install-base", str(work / "install")]
    run = subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=600)
    if run.returncode != 0:
        raise SystemExit(f"colcon build failed:\n{run.stdout[-2000:]}\n{run.stderr[-2000:]}")
    return work / "install" / PACKAGE


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prefix", type=Path, help="a pip install prefix (venv) to check")
    ap.add_argument("--colcon", action="store_true", help="also colcon-build and check that")
    args = ap.parse_args()
    errors: list[str] = []
    env = dict(os.environ)
    if args.prefix:
        errors += check_prefix(args.prefix, env)
    if args.colcon:
        with tempfile.TemporaryDirectory() as tmp:
            prefix = colcon_prefix(Path(tmp))
            site = next((prefix / "lib").glob("python3*/site-packages"))
            cenv = dict(env, PYTHONPATH=f"{site}{os.pathsep}{env.get('PYTHONPATH', '')}",
                        AMENT_PREFIX_PATH=f"{prefix}{os.pathsep}{env.get('AMENT_PREFIX_PATH', '')}",
                        PATH=f"{Path(sys.executable).parent}{os.pathsep}{env['PATH']}")
            errors += check_prefix(prefix, cenv)
    for e in errors:
        print("FAIL:", e, file=sys.stderr)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
