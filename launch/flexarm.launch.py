"""The simulator (the flexible arm and its trajectory controller) and the planner, with the
shipped parameter files: ``ros2 launch flexarm_ros flexarm.launch.py [robot:=ur5_flexible]``.

Arguments (``name:=value``): ``robot`` (a shipped robot's name or a flexible-link spec file;
both nodes model the same robot), ``preset`` (the planner's formulation), ``real_time_factor``
(the simulator's pacing; 0 = as fast as possible), ``controller_name`` (the planner delivers to
``/<name>/joint_trajectory`` and the simulator stands in for that controller; '' = the latched
``/flexarm/trajectory``), ``bag_dir`` (where both record; '' = no recording).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = "flexarm_ros"
ARGUMENTS = {
    "robot": ("paper_arm", "shipped robot (paper_arm, ur5_flexible, ...) or flexible-link spec"),
    "preset": ("full", "planner preset: full | paper | robust"),
    "real_time_factor": ("1.0", "simulator pacing; 0 = as fast as possible"),
    "controller_name": ("", "deliver to /<name>/joint_trajectory (simulator stands in for it)"),
    "bag_dir": ("bags", "directory of both nodes' bags; '' = no recording"),
}


def _arg(name: str, value_type: type) -> ParameterValue:
    return ParameterValue(LaunchConfiguration(name), value_type=value_type)


def generate_launch_description() -> LaunchDescription:
    share = FindPackageShare(PACKAGE)
    common = {"manipulator_config": _arg("robot", str), "bag_dir": _arg("bag_dir", str)}
    simulator = Node(
        package=PACKAGE, executable="simulator", name="simulator", output="screen",
        parameters=[PathJoinSubstitution([share, "config", "simulator.yaml"]), {
            **common, "real_time_factor": _arg("real_time_factor", float),
            "controller_name": _arg("controller_name", str),
            # standing in for a controller, it listens on the controller's topic only
            "trajectory_topic": ParameterValue(PythonExpression([
                "'' if '", LaunchConfiguration("controller_name"),
                "' else '/flexarm/trajectory'"]), value_type=str)}])
    planner = Node(
        package=PACKAGE, executable="planner", name="planner", output="screen",
        parameters=[PathJoinSubstitution([share, "config", "planner.yaml"]), {
            **common, "preset": _arg("preset", str),
            "controller_name": _arg("controller_name", str)}])
    return LaunchDescription([
        *[DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, text) in ARGUMENTS.items()],
        simulator, planner])
