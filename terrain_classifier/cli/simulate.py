"""``terrain simulate``: simulated DyRET recordings, one bag per trial (or one walk)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .common import int_at_least, one_of, out_folder, positive, runs


def add(sub: Any) -> None:
    from ..data.simulate import SPEEDS, TERRAINS

    s = sub.add_parser("simulate", help="write simulated DyRET rosbag2 recordings (one bag per trial)")
    s.add_argument("--out", required=True, type=out_folder, help="output folder (or, with --walk, the bag path)")
    s.add_argument(
        "--terrains",
        type=one_of("terrain", list(TERRAINS), str),
        help=f"comma-separated, default all: {','.join(TERRAINS)}",
    )
    s.add_argument(
        "--speeds",
        type=one_of("speed", list(SPEEDS), int),
        help=f"comma-separated speed numbers, default all: {','.join(map(str, SPEEDS))}",
    )
    s.add_argument("--trials", type=positive, default=10, help="trials per terrain and speed (default 10)")
    s.add_argument("--steps", type=positive, default=8, help="steps per trial, or per terrain with --walk (default 8)")
    s.add_argument("--seed", type=int_at_least(0), default=0)
    s.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    s.add_argument(
        "--walk",
        action="store_true",
        help="one bag walking across --terrains in turn (first --speeds value, default 5)",
    )
    runs(s, run, quiet=True)


def run(args: argparse.Namespace) -> int:
    from ..data.simulate import TERRAINS, simulate_dataset, simulate_walk

    terrains = args.terrains or list(TERRAINS)
    if args.walk:
        path = Path(args.out)
        simulate_walk(
            path, terrains, args.steps, speed=args.speeds[0] if args.speeds else 5, seed=args.seed, storage=args.storage
        )
        print(f"wrote {path} ({len(terrains)} terrains x {args.steps} steps, labels on its ground-truth topic)")
        return 0
    paths = simulate_dataset(
        args.out, terrains, args.speeds, args.trials, args.steps, args.seed, args.storage, progress=not args.quiet
    )
    print(f"wrote {len(paths)} bags and {Path(args.out) / 'labels.yaml'}")
    return 0
