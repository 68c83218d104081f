"""``terrain play``: a bag published over DDS with its recorded timing."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .common import play_rate


def add(sub: Any) -> None:
    pl = sub.add_parser(
        "play",
        help="publish a bag over DDS with its recorded timing (no ros2 bag needed)",
        epilog="ROS arguments go last: terrain play BAG --ros-args -r /dyret/sensor/imu:=/xsens/imu (a topic remapped)",
    )
    pl.add_argument("bag")
    pl.add_argument("--rate", type=play_rate, default=1.0, help="speed factor (0: as fast as possible)")
    pl.add_argument(
        "--clock", action="store_true", help="also publish /clock from the log times (100 times a second of wall time)"
    )
    pl.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import rclpy

    from ..ros.arguments import init, signalled
    from ..ros.player import play

    problem = init(["terrain", *args.ros_args])  # --ros-args -r FROM:=TO: its publishers' topics remapped
    if problem:
        raise ValueError(problem)
    node = None
    sent = 0
    try:
        node = rclpy.create_node("terrain_player")
        print(f"playing {args.bag} (waiting up to 5 s for subscribers)", file=sys.stderr, flush=True)
        sent = play(node, args.bag, rate=args.rate, clock=args.clock)
    except Exception:
        if rclpy.ok() and not signalled():
            raise
        # Ctrl-C or SIGTERM: rclpy's handler shut the context down under the loop (a publish, or
        # making the node, then raises); the stop asked for, without a traceback
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    print(f"{'stopped after' if signalled() else 'played'} {sent} messages from {args.bag}")
    return 0
