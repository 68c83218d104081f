"""The ``terrain`` command: one module per verb (``add`` builds its parser, ``run`` runs it), as
ros2cli does; this module parses, guards the run's inputs against its outputs, and turns refusals
into one line and exit 2."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from .. import __version__
from ..files import link_loop, overwrite_problem
from ..interrupt import EXIT, Interrupted
from . import convert, evaluate, import_, info, label, play, pretrain, replay, simulate, train, tune

# the options that name what a command reads and what it writes (the output guard compares them)
INPUT_OPTIONS = (
    "data", "bags", "bag", "src", "model", "config", "robot", "predictor", "columns", "walks", "novelty", "properties",
    "test",
)  # fmt: skip
OUTPUT_OPTIONS = ("out", "json", "report", "cache", "plot")


def _outputs(args: argparse.Namespace) -> dict[str, str]:
    """Every path a run writes: the output options, and the files derived from them (tune's journal)."""
    outputs = {f"--{name}": getattr(args, name) for name in OUTPUT_OPTIONS if getattr(args, name, None) is not None}
    if args.command == "tune" and args.out:
        from ..learning.tuning import journal_path

        outputs["--out's study journal"] = str(journal_path(args.out))
    return outputs


def _inputs(args: argparse.Namespace) -> list[Path]:
    """Every file and folder a run reads: the paths its options name, the labels.yaml beside a bag
    given alone, the robot file of a robot's name, a config's bases and robot files, the shipped model
    that replay runs by default."""
    from ..core.robots import RobotFileError, is_robot_file, robot_path
    from ..data.bags import LABELS_FILE, is_bag
    from ..resources import default_model_path

    named: list[str] = []
    for name in INPUT_OPTIONS:
        value = getattr(args, name, None)
        named.extend(value if isinstance(value, list) else [value] if value else [])
    paths = [Path(p) for p in named]
    paths += [p.parent / LABELS_FILE for p in paths if is_bag(p)]
    robot = getattr(args, "robot", None)
    if robot and not is_robot_file(robot):
        with contextlib.suppress(RobotFileError):
            paths.append(robot_path(robot))
    if getattr(args, "config", None):
        from ..learning.config import config_files

        paths += config_files(args.config)
    if args.command == "replay" and not args.model and (shipped := default_model_path()):
        paths.append(shipped)
    return paths


VERBS = (simulate, train, pretrain, evaluate, tune, import_, replay, play, info, label, convert)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="terrain", description="Terrain classification for the DyRET quadruped.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for verb in VERBS:
        verb.add(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from ..core.modelfile import ModelFileError
    from ..data.bags import BagError

    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index("--ros-args") :] if "--ros-args" in argv else []  # ROS's own: rclpy reads them
    parser = build_parser()
    args = parser.parse_args(argv[: len(argv) - len(ros_args)])
    if ros_args and args.command != "play":
        print(f"terrain {args.command}: error: --ros-args go with terrain play only", file=sys.stderr)
        return 2
    args.ros_args = ros_args
    try:
        inputs = _inputs(args)
        if loop := next((p for p in inputs if link_loop(p)), None):
            raise ValueError(f"{loop}: a loop of symbolic links (it leads back to itself)")
        if problem := overwrite_problem(_outputs(args), inputs):
            raise ValueError(problem)
        return int(args.func(args) or 0)
    except (BagError, ModelFileError, ValueError, OSError) as e:  # OSError: a full disk, a folder gone
        print(f"terrain {args.command}: error: {e}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Interrupted):
        print(f"terrain {args.command}: interrupted", file=sys.stderr)
        return EXIT
