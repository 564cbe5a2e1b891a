"""Build script for flexarm_ros: an ament_python package that also installs with plain pip.

Two install routes must both let ``ros2 run flexarm_ros <exe>`` find the executables, which it
looks up as files in ``<prefix>/lib/flexarm_ros/``:

* colcon (ROS install): ``setup.cfg`` sends the console scripts to ``$base/lib/flexarm_ros``.
* pip into a venv: wheels put console scripts in ``bin/``; so the launchers in ``scripts/ros/`` are
  shipped as data files into ``lib/flexarm_ros/`` as well (a non-editable install is needed:
  ``pip install -e`` installs no data files).
"""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "flexarm_ros"
HERE = Path(__file__).parent
# ROS executables (``ros2 run flexarm_ros NAME``) -> the function that runs each.
ROS_EXECUTABLES = {
    "flexarm": "flexarm_ros.cli:run",
    "planner": "flexarm_ros.nodes.signals:planner",
    "simulator": "flexarm_ros.nodes.signals:simulator",
    "replay": "flexarm_ros.nodes.signals:replay",
}


def _files(folder: str, pattern: str = "*") -> list[str]:
    return sorted(str(p.relative_to(HERE)) for p in (HERE / folder).glob(pattern) if p.is_file())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "benchmarks"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", _files("config", "*.yaml")),
        ("share/" + PACKAGE + "/config/motions", _files("config/motions", "*.yaml")),
        ("share/" + PACKAGE + "/config/tasks", _files("config/tasks", "*.yaml")),
        ("share/" + PACKAGE + "/config/grids", _files("config/grids", "*.yaml")),
        ("share/" + PACKAGE + "/config/plants", _files("config/plants", "*.yaml")),
        *[("share/" + PACKAGE + "/" + str(d.relative_to(HERE)), _files(str(d.relative_to(HERE))))
          for d in sorted((HERE / "config" / "robots").iterdir()) if d.is_dir()],
        ("share/" + PACKAGE + "/launch", _files("launch", "*.launch.py")),
        ("lib/" + PACKAGE, [f"scripts/ros/{name}" for name in ROS_EXECUTABLES]),
    ],
    package_data={PACKAGE: ["recorder/interfaces/share/*/msg/*.msg"]},
    install_requires=["numpy", "scipy", "pyyaml", "mcap", "matplotlib", "numba", "urdf-parser-py",
                      "ray"],
    zip_safe=False,
    maintainer="flexarm_ros developers",
    maintainer_email="flexarm@example.org",
    description="Feedforward trajectories for manipulators with flexible links (RFE method).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{name} = {target}" for name, target in ROS_EXECUTABLES.items()],
    },
)
