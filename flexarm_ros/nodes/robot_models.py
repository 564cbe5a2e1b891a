"""The planner's robot model, built once per value of its parameters and off the executor.

The robot of a request is the model of the parameters :data:`ROBOT_PARAMETERS`. Parsing a
URDF of megabytes (a ``robot_description`` up to ``max_description_bytes``) and building its
model takes seconds (measured on the shared 2-core machine, load about 6: a 3.2 MB URDF
of 20 000 links, 7.7 s to its refusal), so
:class:`RobotModels`

* builds a model once per value: requests and parameter sets that leave the robot as it is use
  the model held (an edited spec file, ``manipulator_config``, by its size or modification
  time, is read again);
* reads a new ``robot_description`` set at run time in a thread of its own
  (:meth:`RobotModels.read_later`), after the refusals that need no parsing
  (:func:`~flexarm_ros.nodes.parameters.robot_description`: text only, bounded). The set waits
  for it at most :data:`WAIT_S`: a URDF read by then (a usual one: the paper arm's 4.5 kB
  take 20 ms) is checked as before and a bad one refused at set time; a longer read is answered
  "accepted" and goes on off the executor. Until it is read, requests wait for it at most
  :data:`WAIT_S` and are then refused in one line ("still being read"); a URDF that fails
  after the set was answered is reported once (``on_done``) and refuses the requests until
  the robot parameters change.

No ROS imports here beyond what the parameters module brings.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flexarm_ros.errors import ConfigError
from flexarm_ros.model import RfeModel, build_model

ROBOT_PARAMETERS = ("manipulator_config", "robot_description", "max_description_bytes", "n",
                    "variant")
"""The parameters that make the robot's model."""

WAIT_S = 0.5
"""Longest time the executor waits for a robot being read (a parameter set, a request)."""


class _Entry:
    """The model of one key: being read (``done`` unset), read (``model``) or failed."""

    def __init__(self, key: tuple[Any, ...]) -> None:
        self.key = key
        self.done = threading.Event()
        self.model: RfeModel | None = None
        self.error: ConfigError | None = None
        self.late = False  # still being read when the set was answered: report its end


class RobotModels:
    """See the module docstring."""

    def __init__(self) -> None:
        self._lock = threading.Lock()  # the executor, the plan worker and a reading thread
        self._entry: _Entry | None = None

    def get(self, values: dict[str, Any]) -> RfeModel:
        """The model of ``values`` (built here if it is not held or being read); raises
        ConfigError naming the parameter, or saying that it is still being read."""
        key = _key(values)
        with self._lock:
            entry = self._entry if self._entry is not None and self._entry.key == key else None
        if entry is None:
            entry = _Entry(key)
            _build(entry, values)
            with self._lock:
                self._entry = entry
        if not entry.done.wait(WAIT_S):
            raise ConfigError("robot_description: the new robot is still being read (parsed "
                              "off the executor); send the request again in a moment")
        if entry.error is not None:
            raise entry.error
        return entry.model

    def read_later(self, values: dict[str, Any],
                   on_done: Callable[[ConfigError | None], None]) -> bool:
        """If ``values`` set a ``robot_description`` that is not the robot held: refuse what
        needs no parsing (raises ConfigError), read it in a thread of its own and wait up to
        :data:`WAIT_S`; True if it is still being read (``on_done(error or None)`` comes from
        that thread once it is), False if it was read by then (:meth:`get` has it, or its
        error) or there was nothing to read."""
        from flexarm_ros.nodes.parameters import robot_description

        if not robot_description(values):
            return False
        key = _key(values)
        with self._lock:
            if self._entry is not None and self._entry.key == key:
                return False
            entry = self._entry = _Entry(key)

        def read() -> None:
            _build(entry, values)
            with self._lock:
                late = entry.late
            if late:
                on_done(entry.error)

        threading.Thread(target=read, name="robot-description", daemon=True).start()
        entry.done.wait(WAIT_S)
        with self._lock:
            entry.late = not entry.done.is_set()
            return entry.late


def _build(entry: _Entry, values: dict[str, Any]) -> None:
    """Build the model of ``values`` into ``entry`` (or its one-line error) and mark it done."""
    from flexarm_ros.nodes.parameters import manipulator_from

    try:
        entry.model = build_model(manipulator_from(values))
    except ConfigError as err:
        entry.error = err
    except Exception as err:  # a URDF the model cannot take: one line, the node stays
        entry.error = ConfigError(" ".join(f"robot_description: {type(err).__name__}: "
                                           f"{err}".split())[:500])
    finally:
        entry.done.set()


def _key(values: dict[str, Any]) -> tuple[Any, ...]:
    """What identifies the robot of ``values``: its parameters and the spec file's stamp."""
    return (*(values.get(k) for k in ROBOT_PARAMETERS), _stamp(values["manipulator_config"]))


def _stamp(path: str) -> tuple[int, int] | None:
    """(size, modification ns) of the file ``path`` names, None for "" or no file."""
    try:
        st = Path(path).expanduser().stat() if path else None
    except OSError:
        return None
    return None if st is None else (st.st_size, st.st_mtime_ns)
