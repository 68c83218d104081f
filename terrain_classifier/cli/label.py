"""``terrain label``: a copy of a recording with its terrain on the label topic."""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from ..data.bags import GROUND_TRUTH_TOPIC
from .common import out_folder


def add(sub: Any) -> None:
    lb = sub.add_parser(
        "label",
        help="copy a recording in which the terrain changes, with its terrain on the label topic",
        description="Copy a bag, adding its terrain on the label topic (std_msgs/Header per change: stamp = "
        "where the terrain starts, frame_id = the terrain), so train, evaluate and replay score each step by the "
        "terrain at its middle. Times are seconds from the bag's first header stamp (--absolute: header-stamp "
        "seconds, as terrain replay prints a step's start and end).",
    )
    lb.add_argument("bag", help="a recording without the label topic")
    lb.add_argument("--at", type=_changes, required=True, metavar="T=TERRAIN,...", help="e.g. 0=grass,12.5=sand")
    lb.add_argument("--out", required=True, type=out_folder, help="the new bag (a folder that must not exist)")
    lb.add_argument(
        "--label-topic",
        help="default the robot's own, /ROBOT/ground_truth/step, ROBOT named by the labels.yaml beside the bag "
        f"(dyret without one: {GROUND_TRUTH_TOPIC}), as a config reads it by default; config/vulpi.yaml: "
        "/terrain/label",
    )
    lb.add_argument("--absolute", action="store_true", help="the times are header-stamp seconds")
    lb.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    lb.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..data.bags import ground_truth_topic, label_bag, recorded_robot

    if args.label_topic is None:
        args.label_topic = ground_truth_topic(recorded_robot([Path(args.bag).parent]) or "dyret")
    changes = label_bag(args.bag, args.out, args.at, args.label_topic, args.absolute, args.storage)
    said = ", ".join(f"{label} from {stamp:.3f} s" for stamp, label in changes)
    print(f"wrote {args.out}: {args.bag} with its terrain on {args.label_topic} ({said}, header-stamp seconds)")
    return 0


_SECONDS = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)")  # a decimal number: no exponent, no _ between digits


def _changes(text: str) -> list[tuple[float, str]]:
    """``--at 0=grass,12.5=sand``: (seconds, terrain) pairs, in the strict grammar T=NAME[,T=NAME...]
    with T a decimal number of seconds (``1_0`` or ``1e3`` are not read as 10 or 1000 s) and NAME a
    terrain name (:func:`~.data.bags.label_problem`); a refusal names the part it could not read."""
    from ..data.bags import label_problem

    out = []
    for item in text.split(","):
        t, sep, label = item.partition("=")
        if not sep or not _SECONDS.fullmatch(t.strip()):
            raise argparse.ArgumentTypeError(f"{item!r} is not SECONDS=TERRAIN (e.g. 0=grass,12.5=sand)")
        if problem := label_problem(label):
            raise argparse.ArgumentTypeError(f"{item!r}: {problem}")
        out.append((float(t), label))
    times = [t for t, _ in out]
    close = next((b for a, b in zip(times, times[1:]) if b - a < 1e-6), None)
    if close is not None:
        raise argparse.ArgumentTypeError(
            f"the changes must come in increasing time, at least 1 microsecond apart (at {close:g} s)"
        )
    return out
