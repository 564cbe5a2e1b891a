"""``launch/flexarm.launch.py`` without ROS's launch (not among the PyPI wheels): the file runs
against stand-ins of the launch API that record what it builds, and every name it uses must
exist in the package as installed: executables in ``<prefix>/lib/flexarm_ros``, parameters in the
node's parameter table, parameter files in the installed share (whose top-level node names must
be the launched nodes' names, else ROS ignores them), argument defaults that the nodes accept.
"""

from __future__ import annotations

import os
import runpy
import sys
import types
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "launch" / "flexarm.launch.py"


class Recorded:
    """A stand-in for a launch class: keeps its arguments."""

    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


def _stand_ins() -> dict[str, types.ModuleType]:
    classes = {
        "launch": ["LaunchDescription"],
        "launch.actions": ["DeclareLaunchArgument"],
        "launch.substitutions": ["LaunchConfiguration", "PathJoinSubstitution", "PythonExpression"],
        "launch_ros.actions": ["Node"],
        "launch_ros.parameter_descriptions": ["ParameterValue"],
        "launch_ros.substitutions": ["FindPackageShare"],
    }
    modules = {"launch_ros": types.ModuleType("launch_ros")}
    for name, names in classes.items():
        mod = modules.setdefault(name, types.ModuleType(name))
        for cls in names:
            setattr(mod, cls, type(cls, (Recorded,), {}))
    return modules


@pytest.fixture
def description(monkeypatch):
    for name, mod in _stand_ins().items():
        monkeypatch.setitem(sys.modules, name, mod)
    return runpy.run_path(str(LAUNCH))["generate_launch_description"]()


def _share() -> Path:
    return Path(sys.prefix) / "share" / "flexarm_ros"


def test_the_launch_file_is_installed():
    assert (_share() / "launch" / LAUNCH.name).read_text() == LAUNCH.read_text()


def test_it_names_only_installed_executables_parameters_and_files(description):
    from flexarm_ros.nodes import planner_node, simulator_node

    tables = {"planner": planner_node.PARAMETERS, "simulator": simulator_node.PARAMETERS}
    entities = description.args[0]
    nodes = [e for e in entities if type(e).__name__ == "Node"]
    assert sorted(n.kwargs["executable"] for n in nodes) == ["planner", "simulator"]
    arguments = {e.args[0]: e.kwargs["default_value"] for e in entities
                 if type(e).__name__ == "DeclareLaunchArgument"}
    for node in nodes:
        kw = node.kwargs
        assert kw["package"] == "flexarm_ros"
        exe = Path(sys.prefix) / "lib" / "flexarm_ros" / kw["executable"]
        assert exe.is_file() and os.access(exe, os.X_OK), exe
        names = {p.name for p in tables[kw["executable"]]}
        files = [p for p in kw["parameters"] if type(p).__name__ == "PathJoinSubstitution"]
        overrides = [p for p in kw["parameters"] if isinstance(p, dict)]
        for f in files:
            parts = f.args[0][1:]
            path = _share().joinpath(*parts)
            assert path.is_file(), path
            data = yaml.safe_load(path.read_text())
            assert list(data) == [kw["name"]], f"{path}: parameters for {list(data)}"
            assert set(data[kw["name"]]["ros__parameters"]) <= names
        for d in overrides:
            assert set(d) <= names, set(d) - names
            for value in d.values():  # every launch argument used is declared
                for sub in [value.args[0]] + list(getattr(value.args[0], "args", [[]])[0] or []):
                    if type(sub).__name__ == "LaunchConfiguration":
                        assert sub.args[0] in arguments


def test_the_argument_defaults_are_accepted(description):
    from flexarm_ros.description.paths import robot_spec
    from flexarm_ros.description.spec import load_manipulator
    from flexarm_ros.planner.settings import PRESETS

    entities = description.args[0]
    arguments = {e.args[0]: e.kwargs["default_value"] for e in entities
                 if type(e).__name__ == "DeclareLaunchArgument"}
    assert arguments["preset"] in PRESETS
    spec = robot_spec(arguments["robot"], "robot")
    assert spec is not None and spec.is_file() and load_manipulator(spec).urdf.lstrip().startswith("<")
    float(arguments["real_time_factor"])
