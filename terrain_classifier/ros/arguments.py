"""ROS arguments (``--ros-args ...``) as the node and ``terrain play`` take them: rclpy's refusal of
one (a parameter file that is missing or not YAML, a remapping rule it cannot parse) in one line;
and Ctrl-C or SIGTERM as a request to stop, never an exception raised wherever the interpreter is."""

from __future__ import annotations

import re
import signal
from types import FrameType

import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation

RCLError = rclpy_implementation.RCLError
_WHERE = re.compile(r",? at /\S+:\d+")  # rcl's source locations: ", at /project/src/rcl/arguments.c:415"


def argument_problem(e: BaseException) -> str:
    """rcl's message without its source locations, on one line."""
    text = _WHERE.sub("", str(e)).replace("failed to initialize rcl: ", "")
    return " ".join(text.split())


_signalled: list[int] = []


def _note(signum: int, frame: FrameType | None) -> None:
    _signalled.append(signum)


def signalled() -> bool:
    """Whether SIGINT or SIGTERM arrived since :func:`init`."""
    return bool(_signalled)


def init(args: list[str]) -> str | None:
    """``rclpy.init(args=args)``; None, or why rcl refused the arguments.

    rclpy's own handler for SIGINT and SIGTERM shuts the context down (a spinning executor then
    raises ExternalShutdownException, a publish a RuntimeError) and then calls the handler that was
    there before it. Python's default for SIGINT raises KeyboardInterrupt at whatever line runs next,
    inside a message callback or a ``__del__`` of rclpy's ("Exception ignored ... KeyboardInterrupt"
    and a traceback on stderr: one of six SIGINTs into the node under a flood of its inputs, in a CI
    run of bef1d63 on 2026-12-22); the handler put there instead only notes the signal. A signal
    noted before rclpy's own handler was in place shut nothing down (`terrain play` would play on,
    the node spin on), so the context is shut down here, as rclpy's handler would."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _note)
    try:
        rclpy.init(args=args)
    except RCLError as e:
        return argument_problem(e)
    if signalled():
        rclpy.try_shutdown()
    return None


def before_ros_args(args: list[str]) -> list[str]:
    """The arguments that come before ``--ros-args`` (the program's own)."""
    return args[: args.index("--ros-args")] if "--ros-args" in args else list(args)
