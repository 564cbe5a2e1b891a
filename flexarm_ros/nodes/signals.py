"""SIGINT/SIGTERM for the node processes, installed before anything heavy is imported.

The executables start here (``python -m flexarm_ros.nodes.signals simulator``, what the
``lib/flexarm_ros`` launchers and the console scripts run): :func:`launch` installs the
handlers of a :class:`StopRequest`, then imports the node module (numpy, numba, rclpy: about a
second) and runs its ``main()``, which is :func:`flexarm_ros.nodes.process.run_node`.

During start-up a signal raises :class:`StartupInterrupt` (a ``KeyboardInterrupt``) at once.
Not ``KeyboardInterrupt`` itself: CPython remembers a ``KeyboardInterrupt`` that ends any
``exec``/``eval`` of a string (``dataclasses``, ``namedtuple`` and numba generate code that way
at import time) as "unhandled" even when it is caught later, and then ends the process by
SIGINT (exit -2) after a clean stop; it compares the exception's type by identity, so a
subclass is not remembered. Python drops an exception that
is raised inside a callback it calls from C (a weakref callback of importlib's module locks, a
ctypes callback such as llvmlite's object-cache hook during numba compilation: "Exception
ignored in ..."); that is how Ctrl-C got lost during the simulator's start-up. So a
``sys.unraisablehook`` catches our dropped ``KeyboardInterrupt`` and the signal is delivered
again :data:`RETRY_S` later, when the interpreter is elsewhere. Once the node's bag opens
(:func:`startup_is_over`) a signal only records the request: the executor stops between two
callbacks and the bag is closed at a record boundary (see :mod:`flexarm_ros.nodes.process`).
Standard library only, so that it is installed within milliseconds of the interpreter start.
"""

from __future__ import annotations

import _thread
import importlib
import signal
import sys
import threading
from typing import Any

RETRY_S = 0.02
"""Delay before a start-up signal whose KeyboardInterrupt Python dropped is delivered again."""

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

NODES = {"planner": "flexarm_ros.nodes.planner_node",
         "simulator": "flexarm_ros.nodes.simulator_node",
         "replay": "flexarm_ros.nodes.replay_node"}


class StartupInterrupt(KeyboardInterrupt):
    """The ``KeyboardInterrupt`` a stop signal raises during start-up (see the module docstring
    for why it is a subclass)."""


class StopRequest:
    """What the SIGINT/SIGTERM handler of a node process records (see the module docstring)."""

    def __init__(self) -> None:
        #: The first signal received, or None.
        self.signum: int | None = None
        #: True until the node's bag opens: a signal raises KeyboardInterrupt.
        self.in_startup = True
        #: True if the first signal arrived during the start-up.
        self.during_startup = False
        self._pending = False  # a KeyboardInterrupt raised and not (yet) known to be dropped
        self._retry: threading.Timer | None = None
        self._previous: dict[int, Any] = {}
        self._previous_hook = sys.unraisablehook

    @property
    def requested(self) -> bool:
        """True once a stop signal arrived."""
        return self.signum is not None

    def install(self) -> StopRequest:
        """Handle SIGINT/SIGTERM and dropped KeyboardInterrupts (main thread only)."""
        self._previous = {s: signal.signal(s, self.handler) for s in STOP_SIGNALS}
        self._previous_hook = sys.unraisablehook
        sys.unraisablehook = self._unraisable
        return self

    def restore(self) -> None:
        """Put the previous handlers back; cancel a pending re-delivery."""
        self.in_startup = False
        if self._retry is not None:
            self._retry.cancel()
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        sys.unraisablehook = self._previous_hook

    def handler(self, signum: int, _frame: Any) -> None:
        """The signal handler: record, and during start-up interrupt."""
        if self.signum is None:
            self.signum = signum
            self.during_startup = self.in_startup
        if self.in_startup and not self._pending:
            self._pending = True
            raise StartupInterrupt

    def startup_is_over(self) -> None:
        """From now on a signal only records the request."""
        self.in_startup = False

    def _unraisable(self, unraisable: Any) -> None:
        """Our KeyboardInterrupt dropped inside a C callback: deliver the signal again."""
        if isinstance(unraisable.exc_value, KeyboardInterrupt) and self._pending:
            self._pending = False
            if self.in_startup and self.signum is not None:
                # interrupt_main, not os.kill: it does nothing once Python no longer handles
                # the signal (interpreter shut down: SIG_DFL), where a kill would end the
                # process by the signal (exit -2) after a clean stop
                self._retry = threading.Timer(RETRY_S, _thread.interrupt_main, (self.signum,))
                self._retry.daemon = True
                self._retry.start()
            return
        self._previous_hook(unraisable)


_current: StopRequest | None = None


def install() -> StopRequest:
    """Install (once) and return the process's stop request."""
    global _current
    if _current is None:
        _current = StopRequest().install()
    return _current


def uninstall() -> None:
    """Restore the previous handlers (the end of :func:`~flexarm_ros.nodes.process.run_node`)."""
    global _current
    if _current is not None:
        _current.restore()
        _current = None


def startup_is_over() -> None:
    """A signal must no longer raise (called right before a node's bag opens); a no-op when
    the handlers are not installed (nodes made in tests)."""
    if _current is not None:
        _current.startup_is_over()


def launch(node: str, argv: list[str]) -> None:
    """Install the handlers, import the node's module, run its ``main(argv)``."""
    stop = install()
    try:
        try:
            module = importlib.import_module(NODES[node])
            if stop.requested:  # a signal during the imports whose interrupt was dropped
                raise SystemExit(0)
            module.main(argv)
        except KeyboardInterrupt:  # a start-up signal before run_node's own try
            raise SystemExit(0) from None
        except Exception:
            # the start-up interrupt turned into another error by the C code it landed in
            # (an extension module's init: "ImportError: initialization failed")
            if stop.during_startup:
                raise SystemExit(0) from None
            raise
    finally:
        uninstall()  # cancels a pending re-delivery on every way out


def main() -> None:
    """``python -m flexarm_ros.nodes.signals NODE [--ros-args ...]``."""
    if len(sys.argv) < 2 or sys.argv[1] not in NODES:
        print(f"usage: python -m flexarm_ros.nodes.signals {{{','.join(NODES)}}} [--ros-args ...]",
              file=sys.stderr)
        raise SystemExit(2)
    launch(sys.argv[1], [sys.argv[1], *sys.argv[2:]])


def planner() -> None:
    """Console script ``planner``."""
    launch("planner", [sys.argv[0], *sys.argv[1:]])


def simulator() -> None:
    """Console script ``simulator``."""
    launch("simulator", [sys.argv[0], *sys.argv[1:]])


def replay() -> None:
    """Console script ``replay``."""
    launch("replay", [sys.argv[0], *sys.argv[1:]])


if __name__ == "__main__":  # run as a script: use the importable module, whose state run_node sees
    from flexarm_ros.nodes import signals

    signals.main()
