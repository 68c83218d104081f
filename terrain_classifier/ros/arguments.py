"""ROS arguments (``--ros-args ...``) as the node and ``terrain play`` take them: rclpy's refusal of
one (a parameter file that is missing or not YAML, a remapping rule it cannot parse) in one line."""

from __future__ import annotations

import re

import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation

RCLError = rclpy_implementation.RCLError
_WHERE = re.compile(r",? at /\S+:\d+")  # rcl's source locations: ", at /project/src/rcl/arguments.c:415"


def argument_problem(e: BaseException) -> str:
    """rcl's message without its source locations, on one line."""
    text = _WHERE.sub("", str(e)).replace("failed to initialize rcl: ", "")
    return " ".join(text.split())


def init(args: list[str]) -> str | None:
    """``rclpy.init(args=args)``; None, or why rcl refused the arguments."""
    try:
        rclpy.init(args=args)
    except RCLError as e:
        return argument_problem(e)
    return None


def before_ros_args(args: list[str]) -> list[str]:
    """The arguments that come before ``--ros-args`` (the program's own)."""
    return args[: args.index("--ros-args")] if "--ros-args" in args else list(args)
