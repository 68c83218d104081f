"""Ctrl-C and SIGTERM from a command's first line: a stop, never a traceback.

The console scripts start in entry.py, which puts the handler in place before anything heavy is
imported (rclpy, torch and scikit-learn take seconds on a busy machine, and a signal then gave
Python's KeyboardInterrupt traceback). The handler raises :class:`Interrupted`, which is not a
KeyboardInterrupt: scikit-learn's MLP takes a KeyboardInterrupt as "stop training" and goes on
("Training interrupted by user"), so a Ctrl-C during an evaluation's baselines was swallowed.
Commands that run ROS put a handler of their own in place once rclpy is up (ros/arguments.py).
"""

from __future__ import annotations

import signal
from types import FrameType

EXIT = 130  # what a shell reports for a process stopped by SIGINT


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived: raised at whatever line runs, past libraries' ``except Exception``
    and ``except KeyboardInterrupt``."""


def _raise(signum: int, frame: FrameType | None) -> None:
    raise Interrupted(signal.Signals(signum).name)


def install() -> None:
    """From now on SIGINT and SIGTERM raise :class:`Interrupted`."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _raise)
