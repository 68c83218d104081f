"""Where the console scripts start (setup.py): the signal handler first (interrupt.py), then the
command's imports, so no moment of a command's life ends in a traceback."""

from __future__ import annotations

import sys

from .interrupt import EXIT, Interrupted, install


def terrain() -> None:
    """The ``terrain`` command."""
    install()
    try:
        from .cli import main

        code = main()
    except Interrupted:  # before the command's own handling (while importing, parsing)
        print("terrain: interrupted", file=sys.stderr)
        code = EXIT
    sys.exit(code)


def classifier_node() -> None:
    """The ``classifier_node`` executable."""
    install()
    try:
        from .ros.node import main

        code = main()
    except Interrupted:  # before rclpy's handler is in place (while importing, reading arguments)
        print("classifier_node: interrupted before it started", file=sys.stderr)
        code = EXIT
    sys.exit(code)
