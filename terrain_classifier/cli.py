"""The ``terrain`` command: simulate, train, pretrain, evaluate, import, replay, play, info, convert."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from . import __version__
from .core.estimate import DEFAULT_SWITCH_PROBABILITY
from .data.bags import GROUND_TRUTH_TOPIC
from .files import finite_or_none, output_problem, overwrite_problem, write_json


def _delays(figures: dict[str, Any]) -> str:
    """The estimate's delay to a terrain change, for a person: none to time when it detected none."""
    if figures["delay_median"] is None or not math.isfinite(figures["delay_median"]):
        return "no change detected to time its delay"
    return f"delay median {figures['delay_median']:g} / p90 {figures['delay_p90']:g} steps"


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _distinct(items: list[Any], text: str) -> list[Any]:
    """``items`` parsed from ``text``, refused when empty or when one is given twice."""
    if not items:
        raise argparse.ArgumentTypeError(f"{text!r} names nothing")
    twice = sorted({str(i) for i in items if items.count(i) > 1})
    if twice:
        raise argparse.ArgumentTypeError(f"{text!r}: {', '.join(twice)} given twice")
    return items


def _names(text: str) -> list[str]:
    return _distinct(_csv(text), text)


def _topic(text: str) -> str:
    """An absolute ROS topic name (a bag's topics are fully qualified)."""
    from .core.inputs import topic_problem

    problem = topic_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return text


def _int_at_least(low: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{value} is below {low}")
        return value

    return parse


_positive, _at_least_2 = _int_at_least(1), _int_at_least(2)


def _float_in(ok: Callable[[float], bool], allowed: str) -> Callable[[str], float]:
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


_unit = _float_in(lambda v: 0.0 <= v < 1.0, "in [0, 1)")  # a probability short of certainty
_probability = _float_in(lambda v: 0.0 <= v <= 1.0, "in [0, 1]")  # as the node's min_confidence
_positive_float = _float_in(lambda v: v > 0, "> 0")
_rate = _float_in(lambda v: 0 <= v <= 1000, "in [0, 1000] (0: as fast as possible)")


def _one_of(what: str, known: list[Any], kind: Callable[[str], Any]) -> Callable[[str], list[Any]]:
    """A comma-separated list, every item one of ``known``."""

    def value(item: str) -> Any:
        try:
            return kind(item)
        except ValueError:
            return None  # not even of the right kind: unknown too

    def parse(text: str) -> list[Any]:
        items = _csv(text)
        values = [value(item) for item in items]
        bad = [item for item, v in zip(items, values) if v not in known]
        if bad or not items:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {', '.join(bad) or repr(text)}; known: {', '.join(map(str, known))}"
            )
        return _distinct(values, text)

    return parse


def _writable(folder: bool) -> Callable[[str], str]:
    """A file (or folder) path the command can write, checked before it works (:func:`output_problem`)."""

    def parse(text: str) -> str:
        if problem := output_problem(text, folder=folder):
            raise argparse.ArgumentTypeError(problem)
        return text

    return parse


_out_file, _out_folder = _writable(False), _writable(True)


def _scale_out(args: argparse.Namespace, exp) -> tuple[Any, Any]:
    """The Ray settings (or None: serial) and the task cache (or None) of an evaluate run."""
    from .learning.tasks import RaySettings, TaskCache

    ray = None
    if args.ray:
        gpus = args.ray_gpus if args.ray_gpus is not None else (0.25 if exp.fit.device == "cuda" else 0.0)
        ray = RaySettings(None if args.ray == "local" else args.ray, args.ray_cpus, gpus)
    elif args.ray_gpus is not None or args.ray_cpus != 1.0:
        raise ValueError("--ray-cpus and --ray-gpus go with --ray")
    return ray, (TaskCache(args.cache) if args.cache else None)


def _print_run(run) -> None:
    if run.reused:
        print(f"reused {run.reused} of {len(run.outcomes)} tasks from the cache")
    for name in run.failed:
        print(f"failed: {name}: {run.outcomes[name].error}", file=sys.stderr)


def _run_status(run) -> int:
    """The exit status of a run of tasks: 1, said on the last line, when any failed (the figures are
    over the tasks that ran: a script must not take them for a whole run)."""
    if not run.failed:
        return 0
    print(f"{len(run.failed)} of {len(run.outcomes)} tasks failed (named above): the figures are over the "
          "tasks that ran", file=sys.stderr)  # fmt: skip
    return 1


def cmd_simulate(args: argparse.Namespace) -> int:
    from .data.simulate import TERRAINS, simulate_dataset, simulate_walk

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


def _report_skips(report) -> None:
    """The bags a load left out, and those whose clock ticks at another rate, one line each (stderr)."""
    for why in report.skipped_bags.values():
        print(f"skipped bag: {why}", file=sys.stderr)
    for why in report.off_rate_bags.values():
        print(f"another rate: {why}", file=sys.stderr)


def _report_load(examples) -> None:
    _report_skips(examples.report)
    print(f"data: {examples.summary()}", file=sys.stderr)


def _provenance(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "command": f"terrain {args.command}",
        "data": [str(p) for p in args.data],
        "config": str(args.config) if args.config else None,
        "overrides": _overrides(args),
        "version": __version__,
    }


def cmd_train(args: argparse.Namespace) -> int:
    from .data.datasets import load_steps
    from .learning.network import save_model
    from .learning.training import check_fallbacks, fit, fit_fallbacks

    exp = _experiment(args)
    predictor = None
    if args.predictor or args.mode != "supervised":
        from .learning.semi import load_predictor

        if not args.predictor or args.mode == "supervised":
            raise ValueError("--predictor and --mode fe|fe-ft go together")
        predictor = load_predictor(args.predictor)
    data = load_steps(args.data, exp.spec, exp.segmentation, exp.data.label_topic)
    _report_load(data)
    provenance = _provenance(args) | {"predictor": str(args.predictor) if args.predictor else None}
    if args.fallbacks and predictor is not None:
        raise ValueError("--fallbacks trains supervised models; it does not go with --predictor")
    check_fallbacks(exp, args.fallbacks)  # before the main model trains
    result = fit(data, exp, predictor=predictor, mode=args.mode, progress=not args.quiet, provenance=provenance)
    model = result.model
    if args.fallbacks:
        model.fallbacks = fit_fallbacks(data, exp, args.fallbacks, not args.quiet, provenance)
    save_model(model, args.out)
    fallbacks = "".join(f", fallback {f.name} {f.info['val_accuracy']:.3f}" for f in model.fallbacks)
    print(
        f"saved {args.out}: {len(model.classes)} classes, best epoch {result.best_epoch}, "
        f"validation accuracy {result.val_accuracy:.3f}{fallbacks}, {result.seconds:.0f} s"
    )
    return 0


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


def _add_config_options(p: argparse.ArgumentParser, *flags: str) -> None:
    """--config, --robot, --set and the given CONFIG_FLAGS, which _experiment turns into overrides."""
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


def _overrides(args: argparse.Namespace) -> list[str]:
    overrides = list(args.set or [])
    for flag in args.config_flags:
        value = getattr(args, flag)
        if value is not None:
            overrides.append(f"{CONFIG_FLAGS[flag][0]}={value}")
    return overrides


def _experiment(args: argparse.Namespace):
    from .learning.config import experiment_for

    exp = experiment_for(args.data, args.config, _overrides(args), args.robot)
    if exp.fit.device == "cuda" and not getattr(args, "ray", None):  # before any bag is read (a cluster's
        from .learning.trainer import torch_device  # workers may have CUDA where this machine has none)

        torch_device(exp.fit)
    return exp


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .learning.tasks import ray_session
    from .learning.zoo import choose

    exp = _experiment(args)
    if args.label_fractions:
        return _label_fractions(args, exp)
    if args.walks or args.novelty:
        if args.ray or args.cache:
            raise ValueError("--ray and --cache go with k-fold and --label-fractions, not --walks or --novelty")
        return _estimate_and_novelty(args, exp)
    choices = choose(exp, args.models, args.baselines, args.grid)
    ray, cache = _scale_out(args, exp)
    with ray_session(ray):
        return _kfold(args, exp, choices, ray, cache)


def _kfold(args: argparse.Namespace, exp, choices, ray, cache) -> int:
    from .learning.crossval import cross_validate, fold_seed, load_protocol, protocol_summary
    from .learning.protocols import make_folds
    from .learning.tables import format_table

    examples = load_protocol(args.data, exp, args.protocol, args.folds, ray, cache)
    _report_skips(examples.report)
    if len(examples.classes) < 2:
        raise ValueError(f"need at least two classes to evaluate, found {examples.classes}")
    seed = exp.fit.seed  # --seed: the training seed, and with --protocol partition the fold seed too
    folds_seed = fold_seed(args.protocol, seed if args.seed is not None else None, exp)
    folds = make_folds(examples, args.folds, folds_seed)
    groups = len(set(examples.groups))
    print(f"protocol: {examples.protocol}, {args.folds} folds, {len(examples)} examples in {groups} groups")
    for note in examples.notes:
        print(f"  note: {note}")

    def show(name: str, f: dict) -> None:
        a = f["accuracy"]
        if a is None:
            print(f"{name}: every fold failed", flush=True)
        else:
            print(f"{name}: {100 * a['mean']:.2f} +/- {100 * a['sd']:.2f} % ({f['seconds']:.0f} s)", flush=True)

    figures, outcomes, run = cross_validate(
        choices, examples, folds, exp.channels, seed, not args.quiet, show, ray=ray, cache=cache
    )
    _print_run(run)
    print(format_table(figures))
    out = {"protocol": protocol_summary(examples, args.folds, folds_seed, exp.channels), "models": figures}
    if len(choices) > 1:
        from .learning.compare import against_reference, format_paired

        ref = next((c.name for c in choices if c.kind == "rnn"), choices[0].name)
        out["paired"] = against_reference(outcomes, ref, folds, examples.groups, seed)
        print(format_paired(out["paired"]))
    out["experiment"] = exp.to_dict()
    out["run"] = run.to_dict()
    if len(figures) == 1:
        out.update(next(iter(figures.values())))
    if args.json:  # before the figures: a failing plot must not cost the figures of a long run
        write_json(args.json, out)
    if args.report:
        from .learning.figures import write_report

        written = write_report(args.report, figures, outcomes, examples)
        print(f"figures: {', '.join(str(p) for p in written)}")
        for c in choices:
            if c.kind == "rnn" and outcomes[c.name] and outcomes[c.name][-1].model is None:
                print(f"no PCA figure for {c.name}: its last fold came from the cache, which keeps no model")
    return _run_status(run)


def _estimate_and_novelty(args: argparse.Namespace, exp) -> int:
    """--walks: the configured RNN trained on DATA, its filtered estimate on the walks; --novelty:
    one terrain held out of training in turn, the test bags replayed."""
    from .data.bags import check_topics, find_bags
    from .data.datasets import load_steps
    from .learning.estimation import held_out_terrain_figures, walk_figures
    from .learning.training import fit

    for bag, _ in find_bags([*(args.walks or []), *(args.novelty or [])]):  # before any training
        check_topics(bag, exp.spec)
    data = load_steps(args.data, exp.spec, exp.segmentation, exp.data.label_topic)
    _report_load(data)
    for option, bags in (("--walks", args.walks), ("--novelty", args.novelty)):
        if bags:  # their labelled steps, cut as replay will: a run that cannot score is refused before training
            test = load_steps(bags, exp.spec, exp.segmentation, exp.data.label_topic, degraded=True)
            for why in test.report.skipped_bags.values():
                print(f"skipped {option} bag: {why}", file=sys.stderr)
            lacking = sorted(set(data.classes) - set(test.labels)) if option == "--novelty" else []
            if not test.labels:
                raise ValueError(f"{option}: the bags give no step with ground truth (a label topic or labels.yaml)")
            if lacking:
                raise ValueError(
                    f"--novelty: the bags give no step of {', '.join(lacking)} (each terrain of DATA is held out "
                    "in turn and needs test steps of its own)"
                )
    out: dict[str, Any] = {"experiment": exp.to_dict()}
    if args.walks:
        out["walks"] = w = walk_figures(fit(data, exp, progress=not args.quiet).model, args.walks)
        print(
            f"walks: per-step accuracy {w['per_step_accuracy']:.3f}, filtered {w['accuracy']:.3f}; changes detected "
            f"{w['true_changes'] - w['missed_changes']} of {w['true_changes']}, {_delays(w)}; "
            f"{w['false_changes_per_100_steps']:.2f} false changes per 100 steps"
        )
    if args.novelty:

        def show(held: str, r: dict) -> None:
            flagged, known = r["held_out_flagged"], r["known_flagged"]
            estimated = f"{r['held_out_estimated_unknown']:.3f} and {r['known_estimated_unknown']:.3f}"
            print(f"novelty, {held} held out: {flagged:.3f} of its steps flagged, {known:.3f} of the others; "
                  f"estimate unknown on {estimated}")  # fmt: skip

        out["novelty"] = n = held_out_terrain_figures(data, exp, args.novelty, not args.quiet, show)
        mean = n["mean"]
        estimated = f"{mean['held_out_estimated_unknown']:.3f} and {mean['known_estimated_unknown']:.3f}"
        print(f"novelty, mean: held-out {mean['held_out_flagged']:.3f} flagged, known {mean['known_flagged']:.3f}; "
              f"estimate unknown on {estimated}")  # fmt: skip
    if args.json:
        write_json(args.json, out)
    return 0


def _fractions(text: str) -> list[float]:
    try:
        fractions = [float(f) for f in _csv(text)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of fractions") from None
    if not fractions or not all(0 < f < 0.5 for f in fractions):
        raise argparse.ArgumentTypeError(f"{text!r}: every label fraction must lie in (0, 0.5)")
    return _distinct(fractions, text)


def _label_fractions(args: argparse.Namespace, exp) -> int:
    from .data.datasets import load_steps
    from .learning.crossval import label_fraction_experiment
    from .learning.tables import format_fraction_row, format_fraction_table
    from .learning.tasks import ray_session

    if args.protocol != "grouped":
        raise ValueError("--label-fractions uses its own split, grouped by recording (no --protocol partition)")
    data = load_steps(args.data, exp.spec, exp.segmentation, exp.data.label_topic)
    _report_load(data)
    print(f"label fractions {args.label_fractions}, {args.repeats} random splits each; {data.summary()}")
    ray, cache = _scale_out(args, exp)
    with ray_session(ray):
        rows, run = label_fraction_experiment(
            data, args.label_fractions, args.repeats, exp, exp.fit.seed, not args.quiet,
            lambda row: print(format_fraction_row(row), flush=True), ray=ray, cache=cache,
        )  # fmt: skip
    _print_run(run)
    print(format_fraction_table(rows))
    if args.json:
        protocol = {
            "name": "label_fractions",
            "repeats": args.repeats,
            "description": "per class ~2p of the recordings (time blocks for a class with fewer than 5) "
            "labelled, half train, half validation; the rest unlabelled for pretraining, and the test set",
        }
        out = {"protocol": protocol, "label_fractions": rows, "experiment": exp.to_dict(), "run": run.to_dict()}
        write_json(args.json, out)
    if args.report:
        from .learning.figures import label_fraction_png

        print(f"figure: {label_fraction_png(Path(args.report) / 'label_fractions.png', rows)}")
    return _run_status(run)


def cmd_import(args: argparse.Namespace) -> int:
    from .data.importers.qcat import import_qcat
    from .data.importers.wheeled import DATASET_ROBOTS, import_wheeled

    if (args.dataset == "csv") != bool(args.robot and args.columns):
        raise ValueError("--robot FILE and --columns MAP.yaml go with csv (and only with csv)")
    if args.dataset == "csv":
        from .data.importers.csvlogs import import_csv

        paths = import_csv(args.src, args.robot, args.columns, args.out, args.storage, args.label_topic)
    elif args.dataset == "qcat":
        paths = import_qcat(args.src, args.out, args.storage)
    else:
        skipped: list[str] = []
        paths = import_wheeled(args.src, args.out, args.storage, DATASET_ROBOTS[args.dataset], skipped)
        for line in skipped:
            print(f"skipped {line}", file=sys.stderr)
    print(f"wrote {len(paths)} bags and {Path(args.out) / 'labels.yaml'}")
    return 0


def cmd_pretrain(args: argparse.Namespace) -> int:
    from .data.datasets import load_steps
    from .learning.semi import PredictorConfig, pretrain, save_predictor

    exp = _experiment(args)
    data = load_steps(args.data, exp.spec, exp.segmentation, exp.data.label_topic, require_labels=False)
    _report_load(data)
    pcfg = PredictorConfig.for_experiment(exp, args.predictor_hidden)
    res = pretrain(data, exp, pcfg, not args.quiet, _provenance(args))
    save_predictor(res.predictor, args.out)
    print(
        f"saved {args.out}: validation next-sample MSE {res.val_mse:.4f} "
        f"(copying the last sample: {res.val_copy_mse:.4f}), {res.seconds:.0f} s"
    )
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from .core.modelfile import PREDICTOR_FORMAT, ModelFileError, load_model_file, read_tagged
    from .core.robots import known_robots

    path = Path(args.model)
    if path.suffix in (".yaml", ".yml") or (not path.exists() and args.model in known_robots()):
        info = _yaml_info(args.model)  # a robot file or an experiment config, as the commands would read it
        print(json.dumps(finite_or_none(info), indent=2, allow_nan=False))
        return 0
    formats = {1: "1 (torch archive; terrain convert rewrites it)", 2: "2 (safetensors)"}
    try:
        model = load_model_file(args.model)
        info = {"file_format": formats[model.format_version], **model.metadata()}
    except ModelFileError as refused:  # a predictor file (terrain pretrain) has metadata to show too
        try:
            meta, tensors, version = read_tagged(Path(args.model), "predictor", PREDICTOR_FORMAT)
        except ModelFileError:
            raise refused from None
        weights = sum(int(t.size) for t in tensors.values())
        info = {"file_format": f"predictor, {formats[version]}", "weights": weights, **meta}
    print(json.dumps(finite_or_none(info), indent=2, allow_nan=False))
    return 0


def _yaml_info(name_or_path: str) -> dict[str, Any]:
    """A robot file (a name in config/robots, or a YAML file with ``sources``) checked and resolved: its
    input spec, channels and default segmentation; else an experiment config as train would use it
    (its ``base`` applied, every key checked), with the channels it reads."""
    from .core.robots import load_robot
    from .core.yamlfile import load_yaml
    from .learning.config import load_experiment

    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and not path.is_file():
        raise ValueError(f"{path}: no such file")
    robot_file = not path.exists()  # a shipped robot's name
    if not robot_file:
        try:
            raw = load_yaml(path.read_text())
        except Exception as e:  # yaml's errors: one line
            raise ValueError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
        robot_file = isinstance(raw, dict) and "sources" in raw
    if robot_file:
        robot = load_robot(name_or_path)
        spec = robot.spec
        return {"file_format": "robot file", "path": str(robot.path), "robot": robot.name,
                "sample_rate_hz": spec.sample_rate_hz, "clock": spec.clock, "channels": list(spec.channels),
                "input_spec": spec.to_dict(), "segmentation": robot.segmentation}  # fmt: skip
    exp = load_experiment(path)
    return {"file_format": "experiment config", "path": str(path), "channels": list(exp.channels), **exp.to_dict()}


def cmd_label(args: argparse.Namespace) -> int:
    from .data.bags import label_bag

    changes = label_bag(args.bag, args.out, args.at, args.label_topic, args.absolute, args.storage)
    said = ", ".join(f"{label} from {stamp:.3f} s" for stamp, label in changes)
    print(f"wrote {args.out}: {args.bag} with its terrain on {args.label_topic} ({said}, header-stamp seconds)")
    return 0


_SECONDS = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)")  # a decimal number: no exponent, no _ between digits


def _changes(text: str) -> list[tuple[float, str]]:
    """``--at 0=grass,12.5=sand``: (seconds, terrain) pairs, in the strict grammar T=NAME[,T=NAME...]
    with T a decimal number of seconds (``1_0`` or ``1e3`` are not read as 10 or 1000 s) and NAME a
    terrain name (:func:`~.data.bags.label_problem`); a refusal names the part it could not read."""
    from .data.bags import label_problem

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


def cmd_convert(args: argparse.Namespace) -> int:
    from .core.modelfile import load_model_file, save_model_file

    model = load_model_file(args.model)
    save_model_file(model, args.out)
    print(f"wrote {args.out} (format 2, safetensors) from {args.model} (format {model.format_version})")
    return 0


def _model(path: str | None):
    from .core.modelfile import ModelFileError, load_model_file
    from .resources import default_model_path

    path = path or default_model_path()
    if path is None:
        raise ModelFileError("no --model given and no shipped model found")
    return load_model_file(path)


def cmd_replay(args: argparse.Namespace) -> int:
    from .replay import format_step, replay

    model = _model(args.model)
    report = replay(model, args.bags, args.min_confidence, args.switch_probability)
    for s in report.steps:
        print(format_step(s))
    if report.skipped:
        print(f"skipped steps: {report.skipped}", file=sys.stderr)
    if report.dropped:
        print(f"dropped samples: {report.dropped}", file=sys.stderr)
    if report.damaged:
        print(f"damaged messages (cannot be decoded, left out): {report.damaged}", file=sys.stderr)
    if report.missing and not report.steps:  # else the degraded steps say it (and one at a bag's start is usual)
        print(f"samples without a source (degraded mode): {report.missing}", file=sys.stderr)
    for line in [*report.stamp_problems(), *report.rate_problems]:
        print(line, file=sys.stderr)
    if args.json:
        write_json(args.json, report.to_dict())
    if report.scored:
        e = report.estimate_figures()
        found = e["true_changes"] - e["missed_changes"]
        print(
            f"estimate: accuracy {e['accuracy']:.3f}; terrain changes detected {found} of {e['true_changes']}, "
            f"{_delays(e)}; "
            f"{e['false_changes_per_100_steps']:.1f} false changes per 100 steps"
        )
    if report.scored:
        print(f"accuracy {report.accuracy:.3f} over {len(report.scored)} steps")
    elif report.steps:  # a field recording: nothing to score against
        print(f"{len(report.steps)} steps classified; no ground truth to score them (a label topic or labels.yaml)")
    elif report.skipped or report.dropped or report.missing or report.off_clock:
        print("no step classified: see the skipped steps and samples above")
    else:
        print("no step classified: the segmenter cut no step from these bags")
    return 0


def cmd_play(args: argparse.Namespace) -> int:
    import rclpy

    from .ros.arguments import init
    from .ros.player import play

    problem = init(["terrain", *args.ros_args])  # --ros-args -r FROM:=TO: its publishers' topics remapped
    if problem:
        raise ValueError(problem)
    node = rclpy.create_node("terrain_player")
    try:
        sent = play(node, args.bag, rate=args.rate, clock=args.clock)
        print(f"played {sent} messages from {args.bag}")
    except KeyboardInterrupt:
        pass
    except Exception:
        if rclpy.ok():
            raise
        # SIGTERM: rclpy's handler shut the context down under the loop (publish then raises);
        # stop as Ctrl-C does, without a traceback
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


def _learning_parser(sub: Any, name: str, help: str, writes: str, **kwargs: Any) -> argparse.ArgumentParser:
    """A subcommand that reads bags (folders of bags with a labels.yaml, or bags) and writes a ``writes`` file."""
    p = sub.add_parser(name, help=help, **kwargs)
    p.add_argument("data", nargs="+", help="bag folders, or folders holding bags and a labels.yaml")
    if writes:
        p.add_argument("--out", required=True, type=_out_file, help=f"{writes} file to write")
    return p


def _runs(p: argparse.ArgumentParser, func: Any, quiet: bool = False) -> None:
    """The function a subcommand runs; with ``quiet``, its --quiet flag (no progress bar)."""
    if quiet:
        p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=func)


def _add_simulate(sub: Any) -> None:
    from .data.simulate import SPEEDS, TERRAINS

    s = sub.add_parser("simulate", help="write simulated DyRET rosbag2 recordings (one bag per trial)")
    s.add_argument("--out", required=True, type=_out_folder, help="output folder (or, with --walk, the bag path)")
    s.add_argument(
        "--terrains",
        type=_one_of("terrain", list(TERRAINS), str),
        help=f"comma-separated, default all: {','.join(TERRAINS)}",
    )
    s.add_argument(
        "--speeds",
        type=_one_of("speed", list(SPEEDS), int),
        help=f"comma-separated speed numbers, default all: {','.join(map(str, SPEEDS))}",
    )
    s.add_argument("--trials", type=_positive, default=10, help="trials per terrain and speed (default 10)")
    s.add_argument("--steps", type=_positive, default=8, help="steps per trial, or per terrain with --walk (default 8)")
    s.add_argument("--seed", type=_int_at_least(0), default=0)
    s.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    s.add_argument(
        "--walk",
        action="store_true",
        help="one bag walking across --terrains in turn (first --speeds value, default 5)",
    )
    _runs(s, cmd_simulate, quiet=True)


def _add_train_and_pretrain(sub: Any) -> None:
    t = _learning_parser(sub, "train", "train a model from bags (folders of bags with labels.yaml, or bags)", "model")
    _add_config_options(t, "cell", "hidden", "frontend", "norm", "epochs", "sensors", "seed")
    t.add_argument("--predictor", help="a predictor from `terrain pretrain` (semi-supervised, with --mode)")
    t.add_argument(
        "--mode",
        choices=["supervised", "fe", "fe-ft"],
        default="supervised",
        help="fe: classifier on the frozen predictor; fe-ft: then fine-tune the stack (default supervised)",
    )
    t.add_argument(
        "--fallbacks",
        type=_names,
        default=[],
        metavar="SUBSET,...",
        help="also train a model on each of these sensor subsets (e.g. imu,force4), in the same file: the node "
        "uses the best one whose inputs are there while a sensor is silent (degraded mode)",
    )
    _runs(t, cmd_train, quiet=True)

    pt = _learning_parser(
        sub, "pretrain", "train the predictor RNN (next sample) on bags, labels not needed", "predictor"
    )
    pt.add_argument(
        "--hidden", dest="predictor_hidden", type=_positive, help="predictor GRU units (default: net.hidden)"
    )
    _add_config_options(pt, "epochs", "sensors", "seed")
    _runs(pt, cmd_pretrain, quiet=True)


def _add_evaluate_instead(e: argparse.ArgumentParser) -> None:
    """The experiments `terrain evaluate` runs instead of k-fold cross-validation."""
    e.add_argument(
        "--label-fractions",
        type=_fractions,
        metavar="P,P,...",
        help="the semi-supervised experiment instead: supervised-only, FE and FE+FT at these labelled fractions",
    )
    e.add_argument("--repeats", type=_positive, default=3, help="random splits per label fraction (default 3)")
    e.add_argument(
        "--walks",
        nargs="+",
        metavar="BAG",
        help="instead of k-fold: train on DATA, report the filtered estimate on these walks (accuracy, "
        "change delay, false changes)",
    )
    e.add_argument(
        "--novelty",
        nargs="+",
        metavar="BAG",
        help="instead of k-fold: hold each terrain out of training in turn, report how many of its steps "
        "in these test bags are flagged unknown, and how many known ones",
    )


def _add_evaluate(sub: Any) -> None:
    e = _learning_parser(
        sub,
        "evaluate",
        "k-fold cross-validation of RNNs and baselines (the paper's tables)",
        "",
        description="k-fold cross-validation; prints Mean/SD/Min/Max % of accuracy over the folds and macro-F1, "
        "then each model's pooled accuracy with a 95 % interval over the test groups and every other model "
        "against the RNN on the same examples (difference, interval, McNemar's p).",
    )
    e.add_argument("--folds", type=_at_least_2, default=5, help="number of folds (default 5; the paper uses 10)")
    e.add_argument(
        "--protocol",
        choices=["grouped", "partition"],
        default="grouped",
        help="grouped: folds hold out whole recordings (default, honest); partition: the Vulpi/BorealTC "
        "protocol (5 s partitions, stratified folds over partitions, seed 21, 1.7 s windows)",
    )
    e.add_argument(
        "--models",
        type=_names,
        default=["rnn"],
        help="comma-separated: rnn (the configured RNN), fft_svm, fft_mlp, stats_svm, psd_svm (default rnn)",
    )
    e.add_argument("--baselines", action="store_true", help="add every baseline (fft_svm, fft_mlp, stats_svm, psd_svm)")
    e.add_argument("--grid", choices=["paper"], help="add the paper's grid: GRU/LSTM x 50/100/350, L2, RNN+FCL")
    _add_evaluate_instead(e)
    _add_config_options(
        e,
        "cell",
        "hidden",
        "frontend",
        "fc",
        "l2",
        "dropout",
        "norm",
        "lr_drop_factor",
        "epochs",
        "sensors",
        "device",
        "seed",
    )
    e.add_argument("--json", type=_out_file, help="write every figure to this JSON file")
    e.add_argument(
        "--report", type=_out_folder, help="folder for PNG figures (confusion matrices, PCA of the GRU state)"
    )
    _add_scale_out(e)
    _runs(e, cmd_evaluate, quiet=True)


def _add_scale_out(e: argparse.ArgumentParser) -> None:
    g = e.add_argument_group("scale-out and resume (k-fold and --label-fractions)")
    g.add_argument(
        "--ray",
        nargs="?",
        const="local",
        metavar="ADDRESS",
        help="run every (model, fold) and (fraction, repeat, arm) as a Ray task: on a Ray started here "
        "(no ADDRESS), or on a running cluster (ADDRESS: host:port of `ray start --head`, or auto)",
    )
    g.add_argument("--ray-cpus", type=_positive_float, default=1.0, help="CPUs per task (default 1; torch threads too)")
    g.add_argument(
        "--ray-gpus",
        type=_positive_float,
        help="GPU fraction per task (default 0.25 with --device cuda, else 0)",
    )
    g.add_argument(
        "--cache",
        metavar="DIR",
        type=_out_folder,
        help="keep each finished task's result here; a rerun runs only what is missing (keyed on the data, "
        "config, fold, seed and the code's fingerprint: after an upgrade or an edit every task runs again)",
    )


def _add_import_replay_play_info(sub: Any) -> None:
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
    im.add_argument(
        "--columns", metavar="MAP.yaml", help="csv: time, channel and label columns (README: Importing CSV logs)"
    )
    im.add_argument(
        "--label-topic",
        type=_topic,
        default=GROUND_TRUTH_TOPIC,
        help=f"csv: topic for labels that change (default {GROUND_TRUTH_TOPIC})",
    )
    im.add_argument("--out", required=True, type=_out_folder, help="output folder")
    im.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    im.set_defaults(func=cmd_import)

    r = sub.add_parser("replay", help="run bags through the node's pipeline offline, one line per step")
    r.add_argument("bags", nargs="+", help="bags, or folders of bags (labels.yaml or label topic give the truth)")
    r.add_argument("--model", help="model file (default: the shipped model)")
    r.add_argument("--min-confidence", type=_probability, default=0.0, help="below it the class is 'unknown'")
    r.add_argument(
        "--switch-probability",
        type=_unit,
        default=None,
        help="the terrain filter's prior that the terrain changes from one step to the next (default: the "
        f"model's, from its training config's estimate section; {DEFAULT_SWITCH_PROBABILITY} for a model without)",
    )
    r.add_argument("--json", type=_out_file, help="also write the steps and accuracy to this JSON file")
    r.set_defaults(func=cmd_replay)

    pl = sub.add_parser(
        "play",
        help="publish a bag over DDS with its recorded timing (no ros2 bag needed)",
        epilog="ROS arguments go last: terrain play BAG --ros-args -r /dyret/sensor/imu:=/xsens/imu (a topic remapped)",
    )
    pl.add_argument("bag")
    pl.add_argument("--rate", type=_rate, default=1.0, help="speed factor (0: as fast as possible)")
    pl.add_argument(
        "--clock", action="store_true", help="also publish /clock from the log times (100 times a second of wall time)"
    )
    pl.set_defaults(func=cmd_play)

    i = sub.add_parser(
        "info",
        help="print a model or predictor file's metadata as JSON, or a robot file or experiment config, checked",
    )
    i.add_argument(
        "model",
        metavar="FILE",
        help="a model or predictor file; a robot file (or a robot's name: dyret, husky) or an experiment "
        "config (.yaml), checked and printed as the commands read it",
    )
    i.set_defaults(func=cmd_info)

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
    lb.add_argument("--out", required=True, type=_out_folder, help="the new bag (a folder that must not exist)")
    lb.add_argument(
        "--label-topic",
        default=GROUND_TRUTH_TOPIC,
        help=f"default {GROUND_TRUTH_TOPIC} (config/train.yaml's data.label_topic; config/vulpi.yaml's /terrain/label)",
    )
    lb.add_argument("--absolute", action="store_true", help="the times are header-stamp seconds")
    lb.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    lb.set_defaults(func=cmd_label)
    c = sub.add_parser("convert", help="rewrite a model file as format 2 (safetensors, readable without torch)")
    c.add_argument("model", help="a model file of either format")
    c.add_argument("out", type=_out_file, help="the new file")
    c.set_defaults(func=cmd_convert)


# the options that name what a command reads and what it writes (the output guard compares them)
INPUT_OPTIONS = ("data", "bags", "bag", "src", "model", "config", "robot", "predictor", "columns", "walks", "novelty")
OUTPUT_OPTIONS = ("out", "json", "report", "cache")


def _outputs(args: argparse.Namespace) -> dict[str, str]:
    return {f"--{name}": getattr(args, name) for name in OUTPUT_OPTIONS if getattr(args, name, None)}


def _inputs(args: argparse.Namespace) -> list[Path]:
    """Every file and folder a run reads: the paths its options name, the labels.yaml beside a bag
    given alone, the robot file of a robot's name, a config's bases and robot files, the shipped model
    that replay runs by default."""
    from .core.robots import RobotFileError, is_robot_file, robot_path
    from .data.bags import LABELS_FILE, is_bag
    from .resources import default_model_path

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
        from .learning.config import config_files

        paths += config_files(args.config)
    if args.command == "replay" and not args.model and (shipped := default_model_path()):
        paths.append(shipped)
    return paths


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="terrain", description="Terrain classification for the DyRET quadruped.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    _add_simulate(sub)
    _add_train_and_pretrain(sub)
    _add_evaluate(sub)
    _add_import_replay_play_info(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from .core.modelfile import ModelFileError
    from .data.bags import BagError

    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index("--ros-args") :] if "--ros-args" in argv else []  # ROS's own: rclpy reads them
    parser = build_parser()
    args = parser.parse_args(argv[: len(argv) - len(ros_args)])
    if ros_args and args.command != "play":
        print(f"terrain {args.command}: error: --ros-args go with terrain play only", file=sys.stderr)
        return 2
    args.ros_args = ros_args
    try:
        if problem := overwrite_problem(_outputs(args), _inputs(args)):
            raise ValueError(problem)
        return int(args.func(args) or 0)
    except (BagError, ModelFileError, ValueError, OSError) as e:  # OSError: a full disk, a folder gone
        print(f"terrain {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"terrain {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
