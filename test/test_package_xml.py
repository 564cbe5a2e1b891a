"""package.xml declares every runtime import of the package with a real rosdep key.

Independent truth: the manifest is parsed with ``catkin_pkg`` (what rosdep, colcon and bloom use),
the imports are found by parsing every module of ``flexarm_ros`` with :mod:`ast`, and a ROS
package key must be a package the ament index of this install knows (the PyPI wheels register
every ROS package there, as a ROS install does). The system keys (``python3-numpy``, ...) were
checked against rosdistro's ``rosdep/python.yaml`` and ``jazzy/distribution.yaml``; a library
without a rosdep key (``mcap``, ``ray``) must be named in the README's pip line instead.
"""

from __future__ import annotations

import ast
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "flexarm_ros"
# third-party import name -> rosdep key (python.yaml / base.yaml / jazzy/distribution.yaml)
SYSTEM_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "numba": "python3-numba",
    "urdf_parser_py": "urdfdom_py",
}
PIP_ONLY = {"mcap", "ray"}  # no rosdep key exists: the README says `pip install mcap`, `pip install ray`
# ROS packages of Jazzy (geometry2) used where installed; the PyPI wheels lack them
OPTIONAL_ROS = {"tf2_msgs", "launch", "launch_ros"}
"""ROS packages a ROS install has and the PyPI wheels lack: tf2_msgs (``/tf`` live), launch and
launch_ros (``ros2 launch flexarm_ros flexarm.launch.py``; tested in ``test_launch_file.py``)."""


def _imports() -> set[str]:
    """Top-level names of every absolute import in the package's modules."""
    names: set[str] = set()
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {"__future__", "flexarm_ros"}


def _ament_packages() -> set[str]:
    found: set[str] = set()
    for prefix in os.environ.get("AMENT_PREFIX_PATH", sys.prefix).split(os.pathsep):
        index = Path(prefix) / "share/ament_index/resource_index/packages"
        if index.is_dir():
            found.update(p.name for p in index.iterdir())
    return found


def test_every_runtime_import_is_a_declared_dependency_with_a_real_key():
    catkin_pkg = pytest.importorskip("catkin_pkg.package")
    manifest = catkin_pkg.parse_package(str(ROOT / "package.xml"))
    manifest.validate()
    exec_keys = {d.name for d in manifest.exec_depends}
    ament = _ament_packages()
    assert "rclpy" in ament, "the ament index of this install was not found (AMENT_PREFIX_PATH)"

    missing, unknown = [], []
    for name in sorted(_imports()):
        if name in PIP_ONLY:
            continue
        key = SYSTEM_KEYS.get(name, name)
        if name not in SYSTEM_KEYS and name not in ament | OPTIONAL_ROS:
            unknown.append(name)
        elif key not in exec_keys:
            missing.append(f"{name} -> <exec_depend>{key}</exec_depend>")
    assert not unknown, f"imports with no known rosdep key (add to SYSTEM_KEYS or PIP_ONLY): {unknown}"
    assert not missing, f"package.xml lacks: {missing}"

    # every declared ROS package is one the ament index knows; no key is a made-up pip alias
    ros_keys = exec_keys - set(SYSTEM_KEYS.values()) - OPTIONAL_ROS
    assert not sorted(k for k in ros_keys if k not in ament), "declared ROS packages not installed"
    assert not [k for k in exec_keys if k.endswith("-pip")], "'-pip' keys are not rosdep keys here"
    readme = (ROOT / "README.md").read_text()
    for name in PIP_ONLY:
        assert f"pip install {name}" in readme, f"README must say how to install {name} by pip"
