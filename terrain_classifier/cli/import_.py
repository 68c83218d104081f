"""``terrain import``: a public dataset, or any robot's CSV logs, as rosbag2 bags plus labels.yaml."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .common import out_folder, positive_float, topic_name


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
        help="csv: topic for labels that change (default the robot's own, /ROBOT/ground_truth/step, which a "
        "config reads by default)",
    )
    im.add_argument(
        "--split-gaps",
        type=positive_float,
        metavar="SECONDS",
        help="csv: cut a log where its time column jumps by more than this, into bags NAME_part01, NAME_part02, ... "
        "(the import names each log's gaps either way)",
    )
    im.add_argument("--out", required=True, type=out_folder, help="output folder")
    im.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    im.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..data.importers.qcat import import_qcat
    from ..data.importers.wheeled import DATASET_ROBOTS, import_wheeled

    if (args.dataset == "csv") != bool(args.robot and args.columns):
        raise ValueError("--robot FILE and --columns MAP.yaml go with csv (and only with csv)")
    if args.split_gaps is not None and args.dataset != "csv":
        raise ValueError("--split-gaps goes with csv")
    if args.dataset == "csv":
        from ..data.importers.csvlogs import import_csv

        report: list[str] = []
        from ..core.robots import load_robot
        from ..data.bags import ground_truth_topic

        topic = args.label_topic or ground_truth_topic(load_robot(args.robot).name)
        paths = import_csv(args.src, args.robot, args.columns, args.out, args.storage, topic, report, args.split_gaps)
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
