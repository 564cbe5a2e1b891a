"""The one ``main()`` of every node: help, init, spin, clean stop, one-line errors.

``--help`` prints the parameters without starting ROS; Ctrl-C, SIGTERM (rclpy's handlers) and an
external shutdown end the spin normally, and ``destroy_node()`` (which closes the node's bag)
always runs; bad parameters or bags print ``<name>: error: ...`` and exit 2. An exception raised
because a signal shut rclpy down while a callback ran ("publisher's context is invalid") is a
normal stop too.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from flexarm_ros.config import ConfigError
from flexarm_ros.nodes.parameters import Param, parameter_help, wants_help
from flexarm_ros.recorder import BagError


def run_node(name: str, doc: str, params: Sequence[Param], factory: Callable[[], Node],
             args: list[str] | None = None, spin: Callable[[Node], None] | None = None) -> None:
    """Run the node made by ``factory`` until it is stopped; see the module docstring.
    ``spin`` (default ``rclpy.spin``) lets a node end by itself (the replay)."""
    if wants_help(args):
        print(parameter_help(name, doc.split("\n\n")[0], params))
        return
    rclpy.init(args=args)
    node: Node | None = None
    try:
        node = factory()
        (spin or rclpy.spin)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, BagError, InvalidParameterTypeException,
            InvalidParameterValueException) as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    except Exception:
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
