"""Callbacks that cannot kill a node: whatever a peer sends becomes one line naming the field.

rclpy lets an exception raised in a subscription, service, timer or parameter callback leave
``spin_once`` and so end the node. The nodes register their callbacks through these wrappers:
an exception the callback did not turn into a refusal itself (a :class:`ConfigError` is
already one line naming its field; anything else -- an ``OverflowError`` of a number beyond a
float, a ``TypeError`` of mixed keys, a ``MemoryError`` -- is a bug we have not met yet) becomes
one line ``<field>: <Type>: <text>`` handed to the node's refusal (a ``~/rejections`` message,
a service answer with ``success: false``, a refused parameter set, a log line), and the node
spins on. ``KeyboardInterrupt``/``SystemExit`` pass (they are the process's, not the peer's).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import SetParametersResult

from flexarm_ros.errors import FlexarmError

MAX_REASON_CHARS = 500
"""Longest refusal line (a longer one is cut with "...")."""


def one_line(err: BaseException, field: str, limit: int = MAX_REASON_CHARS) -> str:
    """The refusal text of ``err``: a project error's own text (it names its field), else
    ``field: Type: text``; whitespace folded to single spaces, at most ``limit`` characters."""
    text = " ".join(str(err).split())
    if not isinstance(err, FlexarmError):
        text = f"{field}: {type(err).__name__}" + (f": {text}" if text else "")
    return text if len(text) <= limit else text[:limit] + "..."


def guarded(callback: Callable[..., Any], field: str,
            refuse: Callable[[str, tuple[Any, ...]], Any]) -> Callable[..., Any]:
    """``callback`` for a topic or timer: an exception it raises becomes
    ``refuse(one line, args)`` (e.g. a rejection naming the topic ``field``)."""
    @functools.wraps(callback)
    def run(*args: Any) -> Any:
        try:
            return callback(*args)
        except Exception as err:
            return refuse(one_line(err, field), args)
    return run


def guarded_service(callback: Callable[[Any, Any], Any], field: str,
                    log: Callable[[str], None]) -> Callable[[Any, Any], Any]:
    """``callback(request, response)`` for a service with ``success``/``message`` (e.g.
    ``std_srvs/Trigger``): an exception it raises answers ``success: false`` with the one line
    (and logs it)."""
    @functools.wraps(callback)
    def run(request: Any, response: Any) -> Any:
        try:
            return callback(request, response)
        except Exception as err:
            reason = one_line(err, field)
            log(f"~/{field} refused: {reason}")
            response.success, response.message = False, reason
            return response
    return run


def guarded_parameters(check: Callable[[list[Any]], SetParametersResult],
                       ) -> Callable[[list[Any]], SetParametersResult]:
    """An on-set-parameters callback whose exception refuses the set in one line naming the
    parameters being set (the node keeps its values)."""
    @functools.wraps(check)
    def run(params: list[Any]) -> SetParametersResult:
        try:
            return check(params)
        except Exception as err:
            return SetParametersResult(successful=False, reason=one_line(err, names(params)))
    return run


def names(params: Sequence[Any]) -> str:
    """The names of the parameters of a set, for a refusal: ``"a, b"``."""
    return ", ".join(str(getattr(p, "name", p)) for p in params) or "parameters"


def quoted_input(args: tuple[Any, ...]) -> str:
    """What a refused callback was given, for the rejection's ``data``: a text message's
    text, else the message type's name."""
    if not args:  # a timer
        return ""
    data = getattr(args[0], "data", None)
    return data if isinstance(data, str) else type(args[0]).__name__
