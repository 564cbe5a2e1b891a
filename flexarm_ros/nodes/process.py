"""The one ``main()`` of every node process: help, init, spin, clean stop, one-line errors.

:func:`run_node` owns the process's life:

* ``--help`` prints the parameters without starting ROS.
* **Signals.** SIGINT and SIGTERM are handled here, not by rclpy (``rclpy.init`` is called
  with ``SignalHandlerOptions.NO``): rclpy's handler chains to Python's default SIGINT handler,
  whose ``KeyboardInterrupt`` can land anywhere in the main thread, also in the middle of a bag
  write, and a half record would then be sealed into the bag's next chunk. Our handler only
  records the request; the spin loop (``spin_once`` with a 0.1 s timeout) sees it, the
  executor stops between two callbacks, and ``destroy_node()`` closes the bag from the main
  thread at a record boundary. Exit status 0.
* **Start-up.** Until the node's bag opens (:func:`flexarm_ros.nodes.signals.startup_is_over`,
  called by the recorder) a signal also raises ``KeyboardInterrupt`` at once, so a Ctrl-C
  during the imports, the model build or the numba compilation (10-20 s on a cold cache) stops
  the process there; a ``KeyboardInterrupt`` that Python drops inside a C callback is delivered
  again (:mod:`flexarm_ros.nodes.signals`, which the executables install before importing
  anything heavy). A request that arrives while the bag is open lets the start-up finish and
  the process stop without spinning.
* **Errors.** Invalid ROS arguments (a malformed ``-p`` value, a trailing ``-p``, a missing
  ``--params-file``), invalid parameters, unreadable files (a directory, ``/proc/self/mem``, a
  missing file), bad bags: ``<name>: error: <one line>`` on stderr, exit 2 (rcl's own
  "Failed to parse global arguments" line is swallowed). ``-p NAME:=`` with nothing after
  ``:=`` means the empty string (rcl alone refuses it), so ``-p bag_dir:=`` turns recording off.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from flexarm_ros.errors import ConfigError
from flexarm_ros.nodes import signals
from flexarm_ros.nodes.parameters import Param, parameter_help, wants_help
from flexarm_ros.recorder import BagError

SPIN_PERIOD_S = 0.1
"""Longest time between a signal and the executor noticing it (``spin_once`` timeout)."""


RCLError = rclpy_implementation.RCLError


def run_node(name: str, doc: str, params: Sequence[Param], factory: Callable[[], Node],
             args: list[str] | None = None,
             done: Callable[[Node], bool] | None = None) -> None:
    """Run the node made by ``factory`` until a signal (or ``done(node)``, e.g. the replay
    having played its bag); see the module docstring. Exits 2 with one line on bad input."""
    argv = _empty_values_as_strings(list(sys.argv if args is None else args))
    if wants_help(argv):
        print(parameter_help(name, doc.split("\n\n")[0], params))
        return
    stop = signals.install()  # already installed by the launcher, before the heavy imports
    node: Node | None = None
    try:
        if stop.requested:  # a signal during the imports whose KeyboardInterrupt was dropped
            return
        try:
            with _stderr_kept_on_success():
                rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        except RCLError as err:
            _fail(name, f"invalid ROS arguments: {_rcl_reason(err)}; see `{name} --help`")
        node = factory()
        stop.startup_is_over()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.requested and rclpy.ok() and not (done is not None and done(node)):
            executor.spin_once(timeout_sec=SPIN_PERIOD_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, BagError, InvalidParameterTypeException,
            InvalidParameterValueException, RCLError) as err:
        _fail(name, str(err))
    except (OSError, UnicodeDecodeError) as err:
        _fail(name, f"cannot read a file: {err}")
    finally:
        stop.startup_is_over()
        try:
            if node is not None:
                node.destroy_node()
        finally:
            rclpy.try_shutdown()
            signals.uninstall()


def _fail(name: str, reason: str) -> None:
    """Print ``<name>: error: <reason>`` as one line and exit 2."""
    print(f"{name}: error: {' '.join(reason.split())}", file=sys.stderr)
    raise SystemExit(2) from None


def _rcl_reason(err: Exception) -> str:
    """rcl's error text without its source locations."""
    text = re.sub(r",? at /\S+:\d+", "", str(err))
    return text.removeprefix("failed to initialize rcl: ")


def _empty_values_as_strings(argv: list[str]) -> list[str]:
    """``-p NAME:=`` (nothing after ``:=``) -> ``-p NAME:=''``: the empty string, which rcl
    accepts only quoted."""
    out = list(argv)
    for i in range(1, len(out)):
        if out[i - 1] in ("-p", "--param") and re.fullmatch(r"[^:=\s]+:=", out[i]):
            out[i] += "''"
    return out


@contextmanager
def _stderr_kept_on_success() -> Iterator[None]:
    """Hold back what C code writes to stderr (fd 2) inside the block; pass it on only if the
    block succeeds (rcl logs its own line before rclpy raises)."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        ok = False
        try:
            yield
            ok = True
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            if ok:
                held.seek(0)
                if text := held.read():
                    os.write(2, text)
