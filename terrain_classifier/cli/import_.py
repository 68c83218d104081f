"""``terrain import``: a public dataset, or any robot's CSV logs, as rosbag2 bags plus labels.yaml."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..data.bags import GROUND_TRUTH_TOPIC
from .common import out_folder, topic_name


def add(sub: Any) -> None:
    im = sub.add_parser(
        "import",
        help="convert a public dataset, or any robot's CSV logs, to rosbag2 (one bag per run) plus labels.yaml",
    )
    im.add_argument(
        "dataset",
        choices=["qcat", "vulpi", "borealtc", "csv"],
        help="vulpi, borealtc: Husky runs, as robot husky (IMU 50 Hz) or husky_borealtc (100 Hz); "
        "csv: any layout, see --columns",
    )
    im.add_argument("src", help="the dataset's folder as downloaded (csv: every *.csv under it is one bag)")
    im.add_argument("--robot", metavar="NAME|FILE", help="csv: the robot file the bags are for")
    im.add_argument("--columns", metavar="MAP.yaml", help="csv: time, channel and label columns (docs/robots.md)")
    im.add_argument(
        "--label-topic",
        type=topic_name,
        default=GROUND_TRUTH_TOPIC,
        help=f"csv: topic for labels that change (default {GROUND_TRUTH_TOPIC})",
    )
    im.add_argument("--out", required=True, type=out_folder, help="output folder")
    im.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    im.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..data.importers.qcat import import_qcat
    from ..data.importers.wheeled import DATASET_ROBOTS, import_wheeled

    if (args.dataset == "csv") != bool(args.robot and args.columns):
        raise ValueError("--robot FILE and --columns MAP.yaml go with csv (and only with csv)")
    if args.dataset == "csv":
        from ..data.importers.csvlogs import import_csv

        report: list[str] = []
        paths = import_csv(args.src, args.robot, args.columns, args.out, args.storage, args.label_topic, report)
        for line in report:  # each recording's clock: its measured rate and its gaps
            print(line)
    elif args.dataset == "qcat":
        paths = import_qcat(args.src, args.out, args.storage)
    else:
        skipped: list[str] = []
        paths = import_wheeled(args.src, args.out, args.storage, DATASET_ROBOTS[args.dataset], skipped)
        for line in skipped:
            print(f"skipped {line}", file=sys.stderr)
    print(f"wrote {len(paths)} bags and {Path(args.out) / 'labels.yaml'}")
    return 0
