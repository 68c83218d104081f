"""What the commands share: argument types that refuse in one line, the experiment config
options, and how a run reports what it skipped."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import Any

from .. import __version__
from ..files import output_problem


def delays(figures: dict[str, Any]) -> str:
    """The estimate's delay to a terrain change, for a person: none to time when it detected none."""
    if figures["delay_median"] is None or not math.isfinite(figures["delay_median"]):
        return "no change detected to time its delay"
    return f"delay median {figures['delay_median']:g} / p90 {figures['delay_p90']:g} steps"


def csv_items(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def distinct(items: list[Any], text: str) -> list[Any]:
    """``items`` parsed from ``text``, refused when empty or when one is given twice."""
    if not items:
        raise argparse.ArgumentTypeError(f"{text!r} names nothing")
    twice = sorted({str(i) for i in items if items.count(i) > 1})
    if twice:
        raise argparse.ArgumentTypeError(f"{text!r}: {', '.join(twice)} given twice")
    return items


def names(text: str) -> list[str]:
    return distinct(csv_items(text), text)


def topic_name(text: str) -> str:
    """An absolute ROS topic name (a bag's topics are fully qualified)."""
    from ..core.inputs import topic_problem

    problem = topic_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return text


def int_at_least(low: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{value} is below {low}")
        return value

    return parse


positive, at_least_2 = int_at_least(1), int_at_least(2)


def float_in(ok: Callable[[float], bool], allowed: str) -> Callable[[str], float]:
    """A number that ``ok`` accepts; the refusal says what is ``allowed``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not ok(value):  # NaN fails every comparison, so it is refused too
            raise argparse.ArgumentTypeError(f"{value} is not {allowed}")
        return value

    return parse


unit_interval = float_in(lambda v: 0.0 <= v < 1.0, "in [0, 1)")  # a probability short of certainty


probability = float_in(lambda v: 0.0 <= v <= 1.0, "in [0, 1]")  # as the node's min_confidence


positive_float = float_in(lambda v: v > 0, "> 0")


play_rate = float_in(lambda v: 0 <= v <= 1000, "in [0, 1000] (0: as fast as possible)")


def one_of(what: str, known: list[Any], kind: Callable[[str], Any]) -> Callable[[str], list[Any]]:
    """A comma-separated list, every item one of ``known``."""

    def value(item: str) -> Any:
        try:
            return kind(item)
        except ValueError:
            return None  # not even of the right kind: unknown too

    def parse(text: str) -> list[Any]:
        items = csv_items(text)
        values = [value(item) for item in items]
        bad = [item for item, v in zip(items, values) if v not in known]
        if bad or not items:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {', '.join(bad) or repr(text)}; known: {', '.join(map(str, known))}"
            )
        return distinct(values, text)

    return parse


def writable(folder: bool) -> Callable[[str], str]:
    """A file (or folder) path the command can write, checked before it works (:func:`output_problem`)."""

    def parse(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError("an empty path: give a file or folder to write")
        if problem := output_problem(text, folder=folder):
            raise argparse.ArgumentTypeError(problem)
        return text

    return parse


out_file, out_folder = writable(False), writable(True)


def scale_out(args: argparse.Namespace, exp) -> tuple[Any, Any]:
    """The Ray settings (or None: serial) and the task cache (or None) of an evaluate run."""
    from ..learning.tasks import RaySettings, TaskCache

    ray = None
    if args.ray:
        gpus = args.ray_gpus if args.ray_gpus is not None else (0.25 if exp.fit.device == "cuda" else 0.0)
        ray = RaySettings(None if args.ray == "local" else args.ray, args.ray_cpus, gpus)
    elif args.ray_gpus is not None or args.ray_cpus != 1.0:
        raise ValueError("--ray-cpus and --ray-gpus go with --ray")
    return ray, (TaskCache(args.cache) if args.cache else None)


def print_run(run) -> None:
    if run.reused:
        print(f"reused {run.reused} of {len(run.outcomes)} tasks from the cache")
    for name in run.failed:
        print(f"failed: {name}: {run.outcomes[name].error}", file=sys.stderr)


def run_status(run) -> int:
    """The exit status of a run of tasks: 1, said on the last line, when any failed (the figures are
    over the tasks that ran: a script must not take them for a whole run)."""
    if not run.failed:
        return 0
    print(f"{len(run.failed)} of {len(run.outcomes)} tasks failed (named above): the figures are over the "
          "tasks that ran", file=sys.stderr)  # fmt: skip
    return 1


def report_skips(report) -> None:
    """The bags a load left out, and those whose clock ticks at another rate, one line each (stderr)."""
    for why in report.skipped_bags.values():
        print(f"skipped bag: {why}", file=sys.stderr)
    for why in report.off_rate_bags.values():
        print(f"another rate: {why}", file=sys.stderr)


def report_load(examples) -> None:
    report_skips(examples.report)
    print(f"data: {examples.summary()}", file=sys.stderr)


def provenance(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "command": f"terrain {args.command}",
        "data": [str(p) for p in args.data],
        "config": str(args.config) if args.config else None,
        "overrides": overrides(args),
        "version": __version__,
    }


NORM_HELP = (
    "normalisation: training statistics (default), + the step's running statistics (causal), or the "
    "whole step's (the paper's; offline only: the node refuses it)"
)


# config overrides a subcommand may offer: flag -> (section.key, argparse keywords); values are
# checked with every other config value when the experiment config is read
CONFIG_FLAGS: dict[str, tuple[str, dict[str, Any]]] = {
    "cell": ("net.cell", {"help": "gru | lstm"}),
    "hidden": ("net.hidden", {"help": "RNN units"}),
    "fc": ("net.fc", {"help": "units of the fully connected layer (0: plain RNN)"}),
    "l2": ("fit.l2", {"help": "L2 weight on the weights"}),
    "dropout": ("net.dropout", {"help": "dropout before the output layer, in [0, 1)"}),
    "norm": ("net.norm", {"help": "train | causal_step | step: " + NORM_HELP}),
    "frontend": ("net.frontend", {"help": "stft (log band powers per frame, the default) | none (every sample)"}),
    "lr_drop_factor": ("fit.lr_drop_factor", {"help": "learning-rate decay on plateau, in (0, 1)"}),
    "epochs": ("fit.max_epochs", {"help": "maximum epochs"}),
    "sensors": ("data.sensors", {"help": "all | imu | force4 | force1 (husky: all | imu | wheels)"}),
    "device": ("fit.device", {"help": "auto | cpu | cuda: where RNNs train (auto: CUDA when present)"}),
    "seed": ("fit.seed", {"help": "training seed"}),
}


def add_config_options(p: argparse.ArgumentParser, *flags: str) -> None:
    """--config, --robot, --set and the given CONFIG_FLAGS, which experiment turns into overrides."""
    p.add_argument(
        "--config",
        help="experiment YAML, or a model file to retrain its experiment (default: the config of the robot "
        "recorded with the data: config/vulpi.yaml for husky, config/train.yaml for dyret and any robot FILE)",
    )
    p.add_argument(
        "--robot",
        metavar="NAME|FILE",
        help="robot: a name in config/robots (dyret, husky) or a robot file (default: recorded with the data)",
    )
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a config value")
    for flag in flags:
        p.add_argument(f"--{flag.replace('_', '-')}", dest=flag, metavar=flag.upper(), **CONFIG_FLAGS[flag][1])
    p.set_defaults(config_flags=flags)


def overrides(args: argparse.Namespace) -> list[str]:
    overrides = list(args.set or [])
    for flag in args.config_flags:
        value = getattr(args, flag)
        if value is not None:
            overrides.append(f"{CONFIG_FLAGS[flag][0]}={value}")
    return overrides


def experiment(args: argparse.Namespace):
    from ..learning.config import experiment_for

    exp = experiment_for(args.data, args.config, overrides(args), args.robot)
    if exp.fit.device == "cuda" and not getattr(args, "ray", None):  # before any bag is read (a cluster's
        from ..learning.trainer import torch_device  # workers may have CUDA where this machine has none)

        torch_device(exp.fit)
    return exp


def learning_parser(sub: Any, name: str, help: str, writes: str, **kwargs: Any) -> argparse.ArgumentParser:
    """A subcommand that reads bags (folders of bags with a labels.yaml, or bags) and writes a ``writes`` file."""
    p = sub.add_parser(name, help=help, **kwargs)
    p.add_argument("data", nargs="+", help="bag folders, or folders holding bags and a labels.yaml")
    if writes:
        p.add_argument("--out", required=True, type=out_file, help=f"{writes} file to write")
    return p


def runs(p: argparse.ArgumentParser, func: Any, quiet: bool = False) -> None:
    """The function a subcommand runs; with ``quiet``, its --quiet flag (no progress bar)."""
    if quiet:
        p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=func)
