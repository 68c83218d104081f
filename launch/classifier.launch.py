"""Start classifier_node with the package's parameter file, on a ROS 2 install (colcon):

    ros2 launch terrain_classifier classifier.launch.py [params_file:=FILE] [model_path:=MODEL]
        [use_sim_time:=true] [namespace:=NS] [autostart:=false]

``model_path`` and ``use_sim_time``, when given, override the parameter file's; ``autostart:=false``
leaves the lifecycle node unconfigured for a lifecycle manager. Topic remappings go in the parameter
file's ``topics`` (``["imu=/xsens/imu"]``). Needs ``launch`` and ``launch_ros`` (a ROS install; they
are not on PyPI, so nothing in the package or its tests imports this file).
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode

PACKAGE = "terrain_classifier"
NODE_NAME = "terrain_classifier"  # the node's name (ros/node.py), which the parameter file's key names


def _true(text: str, name: str) -> bool:
    if text.lower() not in ("true", "false"):
        raise ValueError(f"{name}:={text!r}: true or false")
    return text.lower() == "true"


def _node(context: LaunchContext) -> list[LifecycleNode]:
    """The node, with the parameter file and only the overrides given on the command line."""
    value = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    overrides: dict[str, str | bool] = {}
    if value["model_path"]:
        overrides["model_path"] = value["model_path"]
    if value["use_sim_time"]:
        overrides["use_sim_time"] = _true(value["use_sim_time"], "use_sim_time")
    return [
        LifecycleNode(
            package=PACKAGE,
            executable="classifier_node",
            name=NODE_NAME,
            namespace=value["namespace"],
            parameters=[value["params_file"], overrides] if overrides else [value["params_file"]],
            arguments=[] if _true(value["autostart"], "autostart") else ["--no-autostart"],
            output="screen",
        )
    ]


ARGUMENTS = {
    "params_file": (
        os.path.join(get_package_share_directory(PACKAGE), "config", "classifier.yaml"),
        "the node's parameter file (default: the package's config/classifier.yaml)",
    ),
    "model_path": ("", "model file; empty: the parameter file's (its default: the shipped model)"),
    "use_sim_time": ("", "true with a bag played with /clock; empty: the parameter file's"),
    "namespace": ("", "namespace of the node (and of its terrain/* topics)"),
    "autostart": ("true", "false: leave the lifecycle node unconfigured, for a lifecycle manager"),
}


def generate_launch_description() -> LaunchDescription:
    declared = [DeclareLaunchArgument(k, default_value=d, description=t) for k, (d, t) in ARGUMENTS.items()]
    return LaunchDescription([*declared, OpaqueFunction(function=_node)])
