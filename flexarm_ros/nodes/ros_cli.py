"""``flexarm ros ...``: the ROS command-line verbs the README uses, for a venv of PyPI wheels,
which have no ``ros2`` command.

Each verb is the ros2cli one it stands for, with the same arguments where that makes sense:

============================================  ====================================================
``flexarm ros run planner [--ros-args ...]``  ``ros2 run flexarm_ros planner [--ros-args ...]``
``flexarm ros call SERVICE [TYPE] [VALUES]``  ``ros2 service call SERVICE TYPE [VALUES]``
``flexarm ros pub TOPIC TYPE [VALUES]``       ``ros2 topic pub --once TOPIC TYPE [VALUES]``
``flexarm ros pub TOPIC TYPE --file FILE``    the file as the message: its text in a
                                              ``std_msgs/String``'s ``data`` (a task or motion
                                              YAML), a ``trajectory.csv`` of ``flexarm plan`` as a
                                              ``trajectory_msgs/JointTrajectory``
``flexarm ros param set NODE NAME VALUE``     ``ros2 param set NODE NAME VALUE``
``flexarm ros param get NODE NAME``           ``ros2 param get NODE NAME``
``flexarm ros echo TOPIC [--count N]``        ``ros2 topic echo --once TOPIC`` (QoS matched to the
                                              publishers, so latched topics are received)
============================================  ====================================================

``VALUES`` and ``VALUE`` are YAML, parsed with ``yaml.safe_load`` as ros2cli does. Messages print
as YAML documents (``---`` between them). A peer that does not answer within ``--timeout``, an
unknown type or a field that the message does not have: one line, exit 2; a parameter change the
node refuses: its reason, exit 1.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from flexarm_ros.errors import ConfigError

NODE_EXECUTABLES = ("planner", "simulator", "replay")
MAX_FILE_BYTES = 64 << 20
"""Largest ``--file`` published (the nodes' own bounds are lower: they answer for themselves)."""


# --------------------------------------------------------------------------------------------
# Types and fields (no ROS graph needed)
# --------------------------------------------------------------------------------------------
def interface_type(name: str, kind: str = "msg") -> Any:
    """The Python class of ``pkg/msg/Type`` (or ``pkg/Type``; ``srv`` for services)."""
    parts = name.strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or parts[1] != kind or not all(parts):
        raise ConfigError(f"type: {name!r} is not a {kind} type (write pkg/{kind}/Type, "
                          f"e.g. {'std_msgs/msg/String' if kind == 'msg' else 'std_srvs/srv/Trigger'})")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{kind}"), parts[2])
    except (ImportError, AttributeError):
        raise ConfigError(f"type: {name!r} is not installed here (the PyPI wheels carry the "
                          "common interfaces: std_msgs, std_srvs, trajectory_msgs, ...)") from None


def to_plain(msg: Any) -> Any:
    """A message as plain Python (dicts in field order, lists, numbers, strings), for YAML."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {f: to_plain(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)):
        return [to_plain(v) for v in msg]
    if hasattr(msg, "tolist"):  # numpy arrays and array.array of numeric fields
        return msg.tolist()
    if isinstance(msg, bytes):
        return list(msg)
    return msg


def _element_type(msg: Any, field: str) -> Any | None:
    """The message class of the elements of a sequence-of-messages field, else None."""
    slot = dict(zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES))[field]
    value_type = getattr(slot, "value_type", None)
    namespaces = getattr(value_type, "namespaces", None)
    if not namespaces:
        return None
    return getattr(importlib.import_module(".".join(namespaces)), value_type.name)


def set_fields(msg: Any, values: Any, where: str = "") -> Any:
    """Fill ``msg`` from a YAML mapping as ``ros2 topic pub`` does; an unknown field or a
    value of the wrong kind raises ConfigError naming the field and what it takes."""
    if not isinstance(values, Mapping):
        raise ConfigError(f"{where or 'values'}: expected a mapping of fields, got "
                          f"{type(values).__name__} (e.g. \"{{data: 'text'}}\")")
    fields = msg.get_fields_and_field_types()
    for key, value in values.items():
        name = f"{where}.{key}" if where else str(key)
        if key not in fields:
            raise ConfigError(f"{name}: {type(msg).__name__} has no such field "
                              f"(fields: {', '.join(fields)})")
        current = getattr(msg, key)
        try:
            if hasattr(current, "get_fields_and_field_types"):
                set_fields(current, value, name)
                continue
            element = _element_type(msg, key)
            if element is not None:
                if not isinstance(value, list):
                    raise ConfigError(f"{name}: expected a list of {element.__name__}")
                value = [set_fields(element(), v, f"{name}[{i}]") for i, v in enumerate(value)]
            elif isinstance(current, float) and isinstance(value, int):
                value = float(value)
            elif fields[key].startswith(("sequence<double", "sequence<float", "double[", "float[")):
                value = [float(v) for v in value]
            setattr(msg, key, value)
        except (AssertionError, TypeError, ValueError) as exc:
            raise ConfigError(f"{name}: {str(value)[:80]!r} does not fit the field "
                              f"({fields[key]}): {exc}") from None
    return msg


def _yaml_values(text: str | None, what: str) -> Any:
    if text is None:
        return {}
    try:
        return yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{what}: not YAML ({str(exc).splitlines()[0]})") from None


def file_message(msg_class: Any, path: str, effort: bool) -> Any:
    """``--file``: a text file in a ``std_msgs/String``, or a ``trajectory.csv`` of ``flexarm
    plan`` as a ``trajectory_msgs/JointTrajectory`` (positions, velocities, accelerations; the
    feedforward efforts with ``effort``)."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise ConfigError(f"--file: {path!r} is not a regular file")
    if p.stat().st_size > MAX_FILE_BYTES:
        raise ConfigError(f"--file: {path!r} is larger than {MAX_FILE_BYTES >> 20} MiB")
    fields = msg_class.get_fields_and_field_types()
    if list(fields) == ["data"] and fields["data"] == "string":
        return msg_class(data=p.read_text(encoding="utf-8"))
    if f"{msg_class.__module__.split('.')[0]}/{msg_class.__name__}" == "trajectory_msgs/JointTrajectory":
        from flexarm_ros.nodes.messages import trajectory_to_msg
        from flexarm_ros.trajectory import JointTrajectory

        return trajectory_to_msg(JointTrajectory.from_csv(p), effort=effort)
    raise ConfigError(f"--file: a file becomes a std_msgs/String or a "
                      f"trajectory_msgs/JointTrajectory, not a {msg_class.__name__}; give VALUES")


# --------------------------------------------------------------------------------------------
# The verbs that talk to the graph
# --------------------------------------------------------------------------------------------
class _Session:
    """rclpy initialised with one short-lived node; closed on every way out."""

    def __enter__(self) -> Any:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"flexarm_ros_cli_{os.getpid()}")
        return self.node

    def __exit__(self, *exc: object) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown()


def _spin_until(node: Any, done: Any, timeout: float, what: str) -> None:
    import rclpy

    end = time.monotonic() + timeout
    while not done():
        left = end - time.monotonic()
        if left <= 0:
            raise ConfigError(f"{what}: nothing within {timeout:g} s (--timeout; is the node "
                              "running, with the same ROS_DOMAIN_ID and "
                              "ROS_AUTOMATIC_DISCOVERY_RANGE?)")
        rclpy.spin_once(node, timeout_sec=min(0.05, left))


def _spin_for(node: Any, seconds: float) -> None:
    import rclpy

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))


def _print_yaml(data: Any) -> None:
    print(yaml.safe_dump(data, sort_keys=False, width=100).rstrip())


def cmd_call(args: argparse.Namespace) -> int:
    """``ros2 service call``: one request, its response printed."""
    srv = interface_type(args.type, "srv")
    request = set_fields(srv.Request(), _yaml_values(args.values, "VALUES"))
    with _Session() as node:
        client = node.create_client(srv, args.service)
        _spin_until(node, lambda: client.service_is_ready(), args.timeout,
                    f"service {args.service}")
        future = client.call_async(request)
        _spin_until(node, future.done, args.timeout, f"service {args.service}")
        _print_yaml(to_plain(future.result()))
    return 0


def _qos(args: argparse.Namespace) -> Any:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if args.latched
                      else DurabilityPolicy.VOLATILE)


def cmd_pub(args: argparse.Namespace) -> int:
    """``ros2 topic pub --once``: waits for ``--wait-subscribers`` subscriptions, publishes
    one message and waits until every reliable subscriber acknowledged it."""
    msg_class = interface_type(args.type)
    if args.file is not None:
        if args.values is not None:
            raise ConfigError("VALUES and --file: give one of them")
        msg = file_message(msg_class, args.file, args.effort)
    else:
        msg = set_fields(msg_class(), _yaml_values(args.values, "VALUES"))
    with _Session() as node:
        pub = node.create_publisher(msg_class, args.topic, _qos(args))
        _spin_until(node, lambda: pub.get_subscription_count() >= args.wait_subscribers,
                    args.timeout, f"topic {args.topic} (waiting for {args.wait_subscribers} "
                    "subscriber(s); --wait-subscribers 0 publishes at once)")
        pub.publish(msg)
        if not pub.wait_for_all_acked(_duration(args.timeout)):
            raise ConfigError(f"topic {args.topic}: not acknowledged within {args.timeout:g} s")
        if args.latched:  # late joiners of a latched topic get it while this process lives
            _spin_for(node, args.hold)
    print(f"published 1 {msg_class.__name__} on {args.topic}")
    return 0


def _duration(seconds: float) -> Any:
    from rclpy.duration import Duration

    return Duration(nanoseconds=int(seconds * 1e9))


def _publisher_qos(node: Any, topic: str) -> Any:
    """A subscription QoS every current publisher of ``topic`` is compatible with, as
    ``ros2 topic echo`` chooses it: transient local only if all publishers are, reliable only
    if all are."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    infos = node.get_publishers_info_by_topic(topic)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                  for i in infos)
    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def _topic_type(node: Any, topic: str, timeout: float) -> str:
    found: dict[str, list[str]] = {}

    def known() -> bool:
        found.update(dict(node.get_topic_names_and_types()))
        return topic in found and bool(node.get_publishers_info_by_topic(topic))
    _spin_until(node, known, timeout, f"topic {topic} (no publisher; give TYPE with --type "
                "to wait for one)")
    return found[topic][0]


def cmd_echo(args: argparse.Namespace) -> int:
    """``ros2 topic echo --once`` (``--count N``): the next N messages as YAML documents."""
    received: list[Any] = []
    with _Session() as node:
        name = args.type or _topic_type(node, args.topic, args.timeout)
        msg_class = interface_type(name)
        if args.type:
            _spin_until(node, lambda: bool(node.get_publishers_info_by_topic(args.topic)),
                        args.timeout, f"topic {args.topic} (no publisher)")
        node.create_subscription(msg_class, args.topic, received.append,
                                 _publisher_qos(node, args.topic))
        _spin_until(node, lambda: len(received) >= args.count, args.timeout,
                    f"topic {args.topic} ({len(received)} of {args.count} message(s))")
    for i, msg in enumerate(received[:args.count]):
        if i:
            print("---")
        _print_yaml(to_plain(msg))
    return 0


def cmd_param(args: argparse.Namespace) -> int:
    """``ros2 param set`` / ``get`` through the node's parameter services."""
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.parameter import Parameter, parameter_value_to_python

    node_name = "/" + args.node.strip("/")
    with _Session() as node:
        if args.action == "set":
            value = _yaml_values(args.value, "VALUE") if args.value.strip() else ""
            srv, request = SetParameters, SetParameters.Request()
            try:
                request.parameters = [Parameter(args.name, value=value).to_parameter_msg()]
            except TypeError as exc:
                raise ConfigError(f"VALUE: {args.value!r} is not a parameter value ({exc})") from None
        else:
            srv, request = GetParameters, GetParameters.Request(names=[args.name])
        client = node.create_client(srv, f"{node_name}/{args.action}_parameters")
        _spin_until(node, client.service_is_ready, args.timeout, f"node {node_name}")
        future = client.call_async(request)
        _spin_until(node, future.done, args.timeout, f"node {node_name}")
        result = future.result()
    if args.action == "get":
        value = parameter_value_to_python(result.values[0]) if result.values else None
        if value is None:
            print(f"{node_name}: parameter {args.name!r} is not set", file=sys.stderr)
            return 1
        print(yaml.safe_dump(list(value) if hasattr(value, "tolist") else value,
                             default_flow_style=True).strip().removesuffix("...").strip())
        return 0
    outcome = result.results[0]
    if not outcome.successful:
        print(f"{node_name}: setting {args.name} failed: {outcome.reason}", file=sys.stderr)
        return 1
    print(f"{node_name}: {args.name} set")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """``ros2 run flexarm_ros NODE ...``: this interpreter runs the node (never returns)."""
    argv = [sys.executable, "-m", "flexarm_ros.nodes.signals", args.executable, *args.ros_args]
    sys.stdout.flush()
    os.execv(sys.executable, argv)
    return 0  # pragma: no cover


def add_parser(sub: Any) -> None:
    """The ``ros`` subcommand and its verbs, on ``flexarm``'s subparsers."""
    ros = sub.add_parser("ros", help="ROS verbs without ros2cli: run, call, pub, param, echo",
                         description=__doc__.split("\n\n")[0])
    verbs = ros.add_subparsers(dest="verb", required=True)

    def timeout(p: argparse.ArgumentParser, default: float = 10.0) -> None:
        p.add_argument("--timeout", type=_positive, default=default,
                       help=f"seconds to wait for the peer (default {default:g})")

    r = verbs.add_parser("run", help="run a node: ros2 run flexarm_ros NODE [--ros-args ...]")
    r.add_argument("executable", choices=NODE_EXECUTABLES)
    r.add_argument("ros_args", nargs=argparse.REMAINDER, help="--ros-args -p name:=value ...")
    r.set_defaults(func=cmd_run)

    c = verbs.add_parser("call", help="call a service: ros2 service call")
    c.add_argument("service")
    c.add_argument("type", nargs="?", default="std_srvs/srv/Trigger")
    c.add_argument("values", nargs="?", help="the request's fields as YAML")
    timeout(c)
    c.set_defaults(func=cmd_call)

    p = verbs.add_parser("pub", help="publish one message: ros2 topic pub --once")
    p.add_argument("topic")
    p.add_argument("type")
    p.add_argument("values", nargs="?", help="the message's fields as YAML, e.g. \"{data: hi}\"")
    p.add_argument("--file", help="a text file as std_msgs/String data, or a trajectory.csv "
                   "as trajectory_msgs/JointTrajectory")
    p.add_argument("--effort", action="store_true", help="with a trajectory.csv: the efforts too")
    p.add_argument("--latched", action="store_true", help="transient-local durability")
    p.add_argument("--hold", type=float, default=0.0, help="with --latched: seconds to stay")
    p.add_argument("--wait-subscribers", type=int, default=1, metavar="N",
                   help="subscriptions to wait for before publishing (default 1)")
    timeout(p)
    p.set_defaults(func=cmd_pub)

    pa = verbs.add_parser("param", help="set or get a parameter: ros2 param set/get")
    pa.add_argument("action", choices=("set", "get"))
    pa.add_argument("node")
    pa.add_argument("name")
    pa.add_argument("value", nargs="?", default="", help="YAML (set only)")
    timeout(pa)
    pa.set_defaults(func=cmd_param)

    e = verbs.add_parser("echo", help="print the next message(s) of a topic: ros2 topic echo --once")
    e.add_argument("topic")
    e.add_argument("--type", help="pkg/msg/Type (default: the publishers')")
    e.add_argument("--count", type=int, default=1)
    timeout(e)
    e.set_defaults(func=cmd_echo)


def _positive(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number of seconds")
    return value
