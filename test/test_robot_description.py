"""``robot_description`` is URDF text only, bounded, parsed once and recorded once (issue 24).

* a value that is not XML (a path, existing or not) is refused in one line that is the same
  whether the file exists or not and names none of its links: the node never reads it;
* a value beyond ``max_description_bytes`` is refused by its size: a URDF that the parser
  accepts when it fits is refused once it is one byte too long;
* the planner parses a robot_description once per value (a counter on the parse), however
  often it is set again or a request comes;
* the bag holds the text once: a set of the same text, or of another parameter, writes a
  reference (its SHA-256), and the snapshots read back in order give the text.

The truth: the shipped paper-arm URDF (its links), hashlib's SHA-256, the bag read by two
independent readers (rosbags, mcap_ros2: ``read_bag``).
"""

from __future__ import annotations

import hashlib
import json
import threading

import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from std_srvs.srv import Trigger

from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.errors import ConfigError
from flexarm_ros.nodes.parameters import robot_description
from flexarm_ros.nodes.planner_node import PlannerNode
from flexarm_ros.nodes.snapshots import INLINE_TEXT_CHARS, merged_parameters

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, only_bag, overrides, read_bag, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

URDF = (default_config_dir() / "robots" / "paper_arm" / "paper_arm.urdf").read_text()
LINKS = ("column", "wrist_z", "link4")  # link names of the paper arm's URDF


def _set(executor, client: AsyncParameterClient, name: str, value) -> tuple[bool, str]:
    future = client.set_parameters([Parameter(name, value=value)])
    spin_until(executor, future.done, 20, f"the answer to setting {name}")
    (result,) = future.result().results
    return result.successful, result.reason


def test_a_path_is_never_read_and_its_refusal_tells_nothing_of_the_file(tmp_path):
    secret = tmp_path / "secret.urdf"
    secret.write_text(URDF.replace("wrist_z", "secret_link_name"))
    refusals = set()
    for value in (str(secret), str(tmp_path / "missing.urdf"), "  relative/robot.urdf"):
        with pytest.raises(ConfigError) as info:
            robot_description({"robot_description": value})
        refusals.add(str(info.value))
    (text,) = refusals  # one text for an existing file, a missing one, any path
    assert text.startswith("robot_description: not URDF text") and "\n" not in text
    assert "secret" not in text and str(tmp_path) not in text
    assert robot_description({"robot_description": "\n  " + URDF}) == "\n  " + URDF
    assert robot_description({"robot_description": ""}) is None


def test_a_description_one_byte_beyond_the_bound_is_refused_by_its_size():
    fits = URDF.replace("</robot>", "<!-- " + "x" * 100 + "| -->\n</robot>")
    limit = len(fits.encode())
    assert robot_description({"robot_description": fits, "max_description_bytes": limit}) == fits
    longer = fits.replace("| -->", "|x -->")
    with pytest.raises(ConfigError, match=f"{limit + 1} bytes exceed max_description_bytes "
                                          f"\\({limit}\\)"):
        robot_description({"robot_description": longer, "max_description_bytes": limit})
    wide = fits.replace("x| -->", "\u00e9| -->")  # one character, two bytes: counted in bytes
    assert len(wide) == len(fits)
    with pytest.raises(ConfigError, match="bytes exceed"):
        robot_description({"robot_description": wide, "max_description_bytes": limit})


def test_the_planner_parses_a_description_once_and_records_it_once(ros_context, tmp_path,
                                                                   monkeypatch):
    import flexarm_ros.nodes.parameters as parameters
    import flexarm_ros.nodes.robot_models as robot_models

    parses = []
    real = parameters.load_manipulator

    def counted(*args, **kwargs):
        parses.append(kwargs.get("urdf"))
        return real(*args, **kwargs)

    monkeypatch.setattr(parameters, "load_manipulator", counted)
    monkeypatch.setattr(robot_models, "WAIT_S", 30.0)  # each set waits for its read (any load)
    bags = tmp_path / "bags"
    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(
        n=2, preset="paper", max_evaluations=5, plan_on_start=False, bag_dir=str(bags)))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    params = AsyncParameterClient(probe, "planner")
    rejections = Inbox(probe, String, "/planner/rejections")
    goals = probe.create_publisher(String, "/planner/goal", QoSProfile(depth=10))
    described = URDF.replace("</robot>", "<!-- " + "y" * INLINE_TEXT_CHARS + " -->\n</robot>")
    try:
        spin_until(executor, lambda: params.services_are_ready()
                   and goals.get_subscription_count() == 1, 10, "the parameter service")
        for path in (str(tmp_path / "missing.urdf"),
                     str(default_config_dir() / "robots" / "paper_arm" / "paper_arm.urdf")):
            ok, reason = _set(executor, params, "robot_description", path)
            assert not ok and reason.startswith("robot_description: not URDF text"), reason
            assert not any(link in reason for link in LINKS)
        assert _set(executor, params, "robot_description", described) == (True, "")
        assert _set(executor, params, "robot_description", described) == (True, "")
        assert _set(executor, params, "theta1_end_deg", 80.0) == (True, "")
        goals.publish(String(data="duration: 2\ndrives: {no_such_joint: 5}"))
        spin_until(executor, lambda: len(rejections) >= 1, 10, "the goal's refusal")
    finally:
        planner.destroy_node()
        probe.destroy_node()
    assert parses.count(described) == 1, len(parses)  # three sets and a goal: one parse
    snapshots = [json.loads(m.data) for m in read_bag(only_bag(bags, "planner"))["/planner/parameters"]]
    full = [s for s in snapshots if s["robot_description"] == described]
    assert len(full) == 1  # the text once; the later snapshots refer to it
    digest = hashlib.sha256(described.encode()).hexdigest()
    later = snapshots[snapshots.index(full[0]) + 1:]
    assert len(later) == 2 and all(s["robot_description"]["sha256"] == digest for s in later)
    merged: dict = {}
    for s in snapshots:
        merged = merged_parameters(merged, s)
    assert merged["robot_description"] == described and merged["theta1_end_deg"] == 80.0


def test_a_robot_description_is_read_off_the_executor(ros_context, monkeypatch):
    """The parse of a new robot_description blocked (an event) until the test lets it go: the
    set is answered, the executor serves a service call meanwhile, a goal is refused as "still
    being read"; the URDF then fails (a joint names a link it lacks: two roots): one rejection naming
    robot_description, and requests are refused with it. A small bad URDF is refused at set
    time, as before."""
    from flexarm_ros.nodes import parameters, robot_models

    entered, release = threading.Event(), threading.Event()
    real = parameters.manipulator_from
    broken = URDF.replace('<child link="link4"/>', '<child link="no_such_link"/>')
    assert broken != URDF
    broken_big = broken.replace("</robot>", "<!-- " + "z" * 10_000 + " -->\n</robot>")

    def held(values):  # the parse of broken_big waits for the test
        if values.get("robot_description") == broken_big:
            entered.set()
            assert release.wait(20)
        return real(values)

    monkeypatch.setattr(parameters, "manipulator_from", held)
    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(
        n=2, preset="paper", max_evaluations=5, plan_on_start=False, bag_dir=""))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    params = AsyncParameterClient(probe, "planner")
    rejections = Inbox(probe, String, "/planner/rejections")
    cancel = probe.create_client(Trigger, "/planner/cancel")
    goals = probe.create_publisher(String, "/planner/goal", QoSProfile(depth=10))
    try:
        spin_until(executor, lambda: params.services_are_ready() and cancel.service_is_ready()
                   and goals.get_subscription_count() == 1, 10, "the services")
        with monkeypatch.context() as m:  # a small URDF is read within WAIT_S (here: surely)
            m.setattr(robot_models, "WAIT_S", 30.0)
            ok, reason = _set(executor, params, "robot_description", broken)
        assert not ok and reason.startswith("robot_description") and "Multiple roots" in reason
        assert _set(executor, params, "robot_description", broken_big) == (True, "")
        assert entered.is_set() and not release.is_set()  # answered while the parse waits
        future = cancel.call_async(Trigger.Request())
        spin_until(executor, future.done, 10, "~/cancel during the parse")
        goals.publish(String(data="duration: 2\ndrives: {theta1: 5}"))
        spin_until(executor, lambda: len(rejections) >= 1, 10, "the goal's refusal")
        assert "still being read" in json.loads(rejections.last.data)["reason"]
        release.set()
        spin_until(executor, lambda: len(rejections) >= 2, 10, "the URDF's refusal")
        refusal = json.loads(rejections.last.data)
        assert refusal["source"] == "robot_description" and "Multiple roots" in refusal["reason"]
        ok, reason = _set(executor, params, "theta1_end_deg", 80.0)
        assert not ok and "Multiple roots" in reason  # the robot is bad until it is set again
        with monkeypatch.context() as m:  # the good URDF: waited for, whatever the load
            m.setattr(robot_models, "WAIT_S", 30.0)
            assert _set(executor, params, "robot_description", URDF) == (True, "")
            assert _set(executor, params, "theta1_end_deg", 80.0) == (True, "")
    finally:
        release.set()
        planner.destroy_node()
        probe.destroy_node()


def test_a_urdf_the_model_cannot_take_is_one_config_error_line():
    """urdf_parser_py asserts on a URDF with two roots (a joint's child renamed away): the
    simulator's start and the planner's reads give one ConfigError line, not a traceback."""
    from flexarm_ros.nodes.robot_models import RobotModels

    broken = URDF.replace('<child link="link4"/>', '<child link="no_such_link"/>')
    values = {"manipulator_config": "", "robot_description": broken,
              "max_description_bytes": 1 << 20, "n": 2, "variant": ""}
    with pytest.raises(ConfigError) as info:
        RobotModels().get(values)
    text = str(info.value)
    assert text.startswith("robot_description: ") and "Multiple roots" in text
    assert "\n" not in text


def test_a_manipulator_config_naming_another_kind_of_yaml_quotes_none_of_it(tmp_path):
    """``manipulator_config`` may name any file on the host: a YAML mapping of another kind (a
    credentials file, /etc/shadow parsed as YAML) is refused in one line that names the
    parameter's field and quotes none of its keys; a spec with one misspelt key still names it."""
    from flexarm_ros.nodes.robot_models import RobotModels

    secret = tmp_path / "secrets.yaml"
    secret.write_text("password: hunter2\nroot:$6$salt$hash:19000:0:99999:7::: x\napi_key: abc\n")
    values = {"manipulator_config": str(secret), "robot_description": "",
              "max_description_bytes": 1 << 20, "n": 2, "variant": ""}
    with pytest.raises(ConfigError) as info:
        RobotModels().get(values)
    text = str(info.value)
    assert "\n" not in text and "not this kind of file" in text, text
    for leaked in ("password", "hunter2", "root", "salt", "api_key"):
        assert leaked not in text, text

    import shutil

    from flexarm_ros.description.paths import robot_spec

    robot = shutil.copytree(robot_spec("paper_arm", "manipulator_config").parent, tmp_path / "arm")
    typo = robot / "flexible.yaml"
    typo.write_text(typo.read_text().replace("flexible_links:", "flexble_links:", 1))
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['flexble_links'\]"):
        RobotModels().get({**values, "manipulator_config": str(typo)})
