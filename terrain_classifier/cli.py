"""The ``terrain`` command: simulate, train, info (replay, play, evaluate build on the same core)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import __version__


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def cmd_simulate(args: argparse.Namespace) -> int:
    from .simulate import TERRAINS, simulate_dataset, simulate_walk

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


def cmd_train(args: argparse.Namespace) -> int:
    from .config import load_train_config
    from .datasets import load_steps
    from .inputs import dyret_spec
    from .model import save_model
    from .training import fit

    overrides = list(args.set or [])
    for flag, key in (
        ("cell", "net.cell"),
        ("hidden", "net.hidden"),
        ("epochs", "fit.max_epochs"),
        ("seed", "fit.seed"),
        ("sensors", "data.sensors"),
    ):
        value = getattr(args, flag)
        if value is not None:
            overrides.append(f"{key}={value}")
    cfg = load_train_config(args.config, overrides)
    spec = dyret_spec()
    channels = spec.resolve_channels(cfg.sensors)
    data = load_steps(args.data, spec, cfg.segmentation, cfg.label_topic)
    for why in data.skipped_bags.values():
        print(f"skipped bag: {why}", file=sys.stderr)
    print(f"data: {data.summary()}", file=sys.stderr)
    result = fit(
        data,
        spec,
        cfg.segmentation,
        channels,
        cfg.net,
        cfg.fit,
        progress=not args.quiet,
        info={
            "provenance": {
                "command": "terrain train",
                "data": [str(p) for p in args.data],
                "config": cfg.raw,
                "version": __version__,
            }
        },
    )
    save_model(result.model, args.out)
    print(
        f"saved {args.out}: {len(result.model.classes)} classes, best epoch {result.best_epoch}, "
        f"validation accuracy {result.val_accuracy:.3f}, {result.seconds:.0f} s"
    )
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from .model import load_model

    model = load_model(args.model)
    print(json.dumps(model.metadata(), indent=2))
    return 0


def _model(path: str | None):
    from .model import ModelFileError, load_model
    from .resources import default_model_path

    path = path or default_model_path()
    if path is None:
        raise ModelFileError("no --model given and no shipped model found")
    return load_model(path)


def cmd_replay(args: argparse.Namespace) -> int:
    from .replay import format_step, replay

    model = _model(args.model)
    report = replay(model, args.bags, args.min_confidence)
    for s in report.steps:
        print(format_step(s))
    if report.skipped:
        print(f"skipped steps: {report.skipped}", file=sys.stderr)
    if args.json:
        _write_json(args.json, report.to_dict())
    print(f"accuracy {report.accuracy:.3f} over {len(report.scored)} steps")
    return 0


def _write_json(path: str, data: object) -> None:
    import os
    import tempfile

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=1)
    os.replace(tmp, p)


def cmd_play(args: argparse.Namespace) -> int:
    import rclpy

    from .player import play

    rclpy.init()
    node = rclpy.create_node("terrain_player")
    try:
        sent = play(node, args.bag, rate=args.rate, clock=args.clock)
        print(f"played {sent} messages from {args.bag}")
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .simulate import SPEEDS, TERRAINS

    p = argparse.ArgumentParser(prog="terrain", description="Terrain classification for the DyRET quadruped.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="write simulated DyRET rosbag2 recordings (one bag per trial)")
    s.add_argument("--out", required=True, help="output folder (or, with --walk, the bag path)")
    s.add_argument("--terrains", type=_csv, help=f"comma-separated, default all: {','.join(TERRAINS)}")
    s.add_argument(
        "--speeds",
        type=lambda t: [int(v) for v in _csv(t)],
        help=f"comma-separated speed numbers, default all: {','.join(map(str, SPEEDS))}",
    )
    s.add_argument("--trials", type=int, default=10, help="trials per terrain and speed (default 10)")
    s.add_argument("--steps", type=int, default=8, help="steps per trial, or per terrain with --walk (default 8)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    s.add_argument(
        "--walk",
        action="store_true",
        help="one bag walking across --terrains in turn (first --speeds value, default 5)",
    )
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_simulate)

    t = sub.add_parser("train", help="train a model from bags (folders of bags with labels.yaml, or bags)")
    t.add_argument("data", nargs="+", help="bag folders, or folders holding bags and a labels.yaml")
    t.add_argument("--out", required=True, help="model file to write")
    t.add_argument("--config", help="training YAML (default: config/train.yaml)")
    t.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a config value")
    t.add_argument("--cell", choices=["gru", "lstm"])
    t.add_argument("--hidden", type=int)
    t.add_argument("--epochs", type=int, help="maximum epochs")
    t.add_argument("--sensors", help="all | imu | force4 | force1")
    t.add_argument("--seed", type=int)
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train)

    r = sub.add_parser("replay", help="run bags through the node's pipeline offline, one line per step")
    r.add_argument("bags", nargs="+", help="bags, or folders of bags (labels.yaml or label topic give the truth)")
    r.add_argument("--model", help="model file (default: the shipped model)")
    r.add_argument("--min-confidence", type=float, default=0.0, help="below it the class is 'unknown'")
    r.add_argument("--json", help="also write the steps and accuracy to this JSON file")
    r.set_defaults(func=cmd_replay)

    pl = sub.add_parser("play", help="publish a bag over DDS with its recorded timing (no ros2 bag needed)")
    pl.add_argument("bag")
    pl.add_argument("--rate", type=float, default=1.0, help="speed factor (0: as fast as possible)")
    pl.add_argument("--clock", action="store_true", help="also publish /clock from the log times")
    pl.set_defaults(func=cmd_play)

    i = sub.add_parser("info", help="print a model file's metadata as JSON")
    i.add_argument("model")
    i.set_defaults(func=cmd_info)
    return p


def main(argv: list[str] | None = None) -> int:
    from .bags import BagError
    from .model import ModelFileError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (BagError, ModelFileError, ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"terrain {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"terrain {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
