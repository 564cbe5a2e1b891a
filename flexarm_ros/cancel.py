"""The cancel hook of long computations (no ROS): a request's work can be stopped inside them.

A node's worker runs each request under :func:`cancellable` with the request's check (it raises
once the request was cancelled or preempted: ``Job.check``). The long loops of the core --
the integration (between chunks of steps), the sensitivity pass (between ranges of steps),
the static compensation (each residual) -- call :func:`check_cancel`, so that a cancel
reaches every computation of a plan within one chunk, not only the optimiser's progress
reports. Without a hook (the CLI, the tests of the core) :func:`check_cancel` does nothing and
the integration runs in one compiled call. The hook is a context variable: each thread has its
own; :func:`carried` hands the current one to work a thread pool runs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any, TypeVar

T = TypeVar("T")

_CHECK: ContextVar[Callable[[], None] | None] = ContextVar("flexarm_cancel_check", default=None)


@contextmanager
def cancellable(check: Callable[[], None]) -> Iterator[None]:
    """Run the block with ``check`` as the cancel hook (it raises to stop the work)."""
    token = _CHECK.set(check)
    try:
        yield
    finally:
        _CHECK.reset(token)


def hooked() -> bool:
    """Whether a cancel hook is installed in this thread (then loops check it)."""
    return _CHECK.get() is not None


def check_cancel() -> None:
    """Call the cancel hook, if any: raises once the work should stop."""
    check = _CHECK.get()
    if check is not None:
        check()


def carried(fun: Callable[..., T]) -> Callable[..., T]:
    """``fun`` with this thread's cancel hook, for a pool's threads (they have none)."""
    check = _CHECK.get()
    if check is None:
        return fun

    def run(*args: Any) -> T:
        with cancellable(check):
            return fun(*args)
    return run
