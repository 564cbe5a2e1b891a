"""Every command line of the README names what exists: a checked list of each ``bash`` block.

* ``flexarm ...`` lines parse with the real ``flexarm`` parser, and every shipped file they name
  (``config/...`` or a shipped name) is found the way the command finds it.
* ``ros2 run flexarm_ros EXE``, the bare executables of the venv and ``flexarm ros run``: EXE is
  an installed executable, every ``-p NAME:=...`` a parameter of that node, every
  ``--params-file`` a shipped file; ``ros2 launch`` names the shipped launch file and its
  arguments; ``ros2 param set`` a parameter; service and topic names are the node's.
* Every ros2cli verb the README uses has its ``flexarm ros`` form in the README.
The ``bash scripts/*.sh`` lines exist. (The README's ros2cli task line is checked against
``yaml.safe_load`` in ``test_ros_cli.py``; the commands themselves run in the tests of each.)
"""

from __future__ import annotations

import ast
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
NODES = {"planner": "planner_node", "simulator": "simulator_node", "replay": "replay_node"}
ROS2_TO_FLEXARM = {("run",): "run", ("service", "call"): "call", ("topic", "pub"): "pub",
                   ("param", "set"): "param", ("topic", "echo"): "echo"}


def commands() -> list[list[str]]:
    """The README's shell commands, split as bash would (comments dropped; a quoted argument
    may span lines; ``\\`` continues a line)."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", README, re.S):
        pending = ""
        for line in block.replace("\\\n", " ").splitlines():
            pending = f"{pending}\n{line}" if pending else line
            try:
                words = shlex.split(pending, comments=True)
            except ValueError:  # an open quote: the argument goes on
                continue
            pending = ""
            if words and words[-1] == "&":
                words = words[:-1]
            if words:
                out.append(words)
    return out


def _parameters(node: str) -> set[str]:
    import importlib

    module = importlib.import_module(f"flexarm_ros.nodes.{NODES[node]}")
    return {p.name for p in module.PARAMETERS}


def _node_source(node: str) -> str:
    return (ROOT / "flexarm_ros" / "nodes" / f"{NODES[node]}.py").read_text()


def _check_node_args(exe: str, args: list[str]) -> None:
    assert exe in NODES, f"{exe}: not an executable of flexarm_ros ({list(NODES)})"
    names = _parameters(exe)
    for i, a in enumerate(args):
        if a == "-p":
            name = args[i + 1].split(":=")[0]
            assert name in names, f"{exe} has no parameter {name!r}"
        if a == "--params-file":
            assert (ROOT / args[i + 1]).is_file(), args[i + 1]


def _check_name(name: str) -> None:
    """``/planner/replan`` etc.: the node creates ``~/replan`` (or the absolute name)."""
    parts = name.strip("/").split("/")
    if parts[0] in NODES and len(parts) == 2:
        assert f'"~/{parts[1]}"' in _node_source(parts[0]), f"{name}: not a name of {parts[0]}"


def _check_flexarm(words: list[str]) -> None:
    from flexarm_ros.cli import build_parser
    from flexarm_ros.description.paths import shipped

    args = build_parser().parse_args(words[1:])
    kinds = {"robot": "robots", "flexible": "robots", "motion": "motions", "task": "tasks",
             "grid": "grids", "file": "tasks"}
    for attr, kind in kinds.items():
        value = getattr(args, attr, None)
        if isinstance(value, str) and (value.startswith("config/") or "/" not in value) \
                and not value.startswith("my_"):
            assert shipped(value, kind, f"--{attr}").exists(), f"{' '.join(words)}: {value}"
    if words[1:3] == ["ros", "run"]:
        _check_node_args(words[3], words[4:])
    elif words[1] == "ros" and len(words) > 3:
        if words[2] == "param":
            assert words[5] in _parameters(words[4].strip("/")), words
        else:
            _check_name(words[3])


def _check_launch(words: list[str]) -> None:
    assert words[2] == "flexarm_ros" and (ROOT / "launch" / words[3]).is_file(), words
    tree = ast.parse((ROOT / "launch" / words[3]).read_text())
    arguments = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                     and getattr(n.targets[0], "id", "") == "ARGUMENTS")
    for a in words[4:]:
        assert a.split(":=")[0] in arguments, f"{a}: not an argument of {words[3]}"


def test_every_readme_command_names_what_exists():
    cmds = commands()
    assert len(cmds) > 30
    ros2_verbs = set()
    for words in cmds:
        head = words[0]
        if head == "flexarm":
            _check_flexarm(words)
        elif head == "bash":
            assert (ROOT / words[1]).is_file(), words
        elif head in NODES:
            _check_node_args(head, words[1:])
        elif head == "ros2":
            verb = tuple(words[1:3]) if words[1] in ("service", "topic", "param") else (words[1],)
            ros2_verbs.add(verb)
            if verb == ("run",):
                assert words[2] == "flexarm_ros", words
                _check_node_args(words[3], words[4:])
            elif verb == ("launch",):
                _check_launch(words)
            elif verb == ("param", "set"):
                assert words[4] in _parameters(words[3].strip("/")), words
            else:
                _check_name(next(w for w in words[3:] if w.startswith("/")))
        else:
            pytest.fail(f"README command of an unknown kind: {' '.join(words)}")
    flexarm_verbs = {w[2] for w in cmds if w[:2] == ["flexarm", "ros"]}
    if any(w[0] in NODES for w in cmds):  # the venv's executables are its `ros2 run`
        flexarm_verbs.add("run")
    for verb in ros2_verbs - {("launch",)}:
        assert ROS2_TO_FLEXARM[verb] in flexarm_verbs, f"ros2 {' '.join(verb)}: no flexarm ros form"
