"""``terrain replay``: bags through the node's pipeline offline, one line per step."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..core.estimate import DEFAULT_SWITCH_PROBABILITY
from ..files import write_json
from .common import delays, out_file, out_folder, probability, unit_interval


def add(sub: Any) -> None:
    r = sub.add_parser("replay", help="run bags through the node's pipeline offline, one line per step")
    r.add_argument("bags", nargs="+", help="bags, or folders of bags (labels.yaml or label topic give the truth)")
    r.add_argument("--model", help="model file (default: the shipped model)")
    r.add_argument(
        "--steps-only",
        action="store_true",
        help="no model: print the steps the robot file cuts from the bags (start, end, samples, terrain) and what "
        "was skipped, to check a new robot's segmentation before anything is trained",
    )
    r.add_argument(
        "--robot",
        metavar="NAME|FILE",
        help="with --steps-only: the robot file that cuts the steps (default: the robot recorded with the data)",
    )
    r.add_argument("--min-confidence", type=probability, default=0.0, help="below it the class is 'unknown'")
    r.add_argument(
        "--switch-probability",
        type=unit_interval,
        default=None,
        help="the terrain filter's prior that the terrain changes from one step to the next (default: the "
        f"model's, from its training config's estimate section; {DEFAULT_SWITCH_PROBABILITY} for a model without)",
    )
    r.add_argument(
        "--properties",
        metavar="TABLE",
        help="terrain properties table (YAML, config/terrain_properties.yaml): each step's estimate carries their "
        "belief-weighted values, as the node's properties_path gives",
    )
    r.add_argument("--json", type=out_file, help="also write the steps and accuracy to this JSON file")
    r.add_argument(
        "--plot",
        type=out_file,
        metavar="FILE.png",
        help="one bag: its signals, the truth, each step's class and the estimate on one time axis, as PNG, SVG or "
        "PDF by the name's ending (needs matplotlib)",
    )
    r.add_argument(
        "--plot-range",
        type=_time_range,
        metavar="START:END",
        help="--plot: only these seconds from the bag's first sample (a 600 s recording drawn whole is one dense "
        "band), e.g. 120:180",
    )
    r.add_argument(
        "--out",
        type=out_folder,
        metavar="ANNOTATED",
        help="one bag: write a copy of it (mcap) with the node's messages for it (terrain/step, terrain/estimate, "
        "terrain/change, terrain/class, terrain/probability) at each step's end, for Foxglove or PlotJuggler",
    )
    r.set_defaults(func=run)


def _time_range(text: str) -> tuple[float, float]:
    start, sep, end = text.partition(":")
    try:
        span = (float(start), float(end)) if sep else None
    except ValueError:
        span = None
    if span is None or not (0 <= span[0] < span[1] < 1e9):
        raise argparse.ArgumentTypeError(f"{text!r}: give START:END, seconds from the first sample, START < END")
    return span


def run(args: argparse.Namespace) -> int:
    from ..core.properties import load_properties
    from ..replay import format_step, replay

    labels = [b for b in args.bags if Path(b).name == "labels.yaml" and Path(b).is_file()]
    if labels and len(labels) < len(args.bags):  # TEST/*: the folder's labels are read beside its bags
        print(f"note: {labels[0]} is not a bag; the labels beside each bag are read with it", file=sys.stderr)
        args.bags = [b for b in args.bags if b not in labels]
    if args.steps_only:
        return _steps_only(args)
    if args.robot:
        raise ValueError("--robot picks the robot file of --steps-only; a replay reads the model's robot")
    model = _model(args.model)
    table = load_properties(args.properties) if args.properties else None  # its rows checked by the pipeline
    if args.plot:
        _plot_format(args.plot)
    elif args.plot_range:
        raise ValueError("--plot-range goes with --plot")
    bag = _plot_bag(args.bags) if args.plot else None
    source = _annotated_bag(args.bags, args.out) if args.out else None
    report = replay(model, args.bags, args.min_confidence, args.switch_probability, table)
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
    if bag is not None:
        print(f"figure: {_plot(args.plot, bag, model, report, args.plot_range)}")
    if source is not None:
        from ..ros.annotate import annotate

        added = annotate(source, args.out, report.results, list(model.classes), model.spec.robot)
        print(f"wrote {args.out}: {source} with {added} messages of the node on /terrain/*")
    if report.recorded:
        r = report.recorded
        print(
            f"recorded node results (terrain/step): {r['steps']}; {r['matched']} with a step of the same start and "
            f"end here, {r['same_class']} of them the same class; largest probability difference "
            f"{r['max_probability_difference']:.2e}" + (f"; {r['damaged']} damaged, left out" if r["damaged"] else "")
        )
    if report.scored:
        e = report.estimate_figures()
        found = e["true_changes"] - e["missed_changes"]
        print(
            f"estimate: accuracy {e['accuracy']:.3f}; terrain changes detected {found} of {e['true_changes']}, "
            f"{delays(e)}; "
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


def _model(path: str | None):
    from ..core.modelfile import ModelFileError, load_model_file
    from ..resources import default_model_path

    path = path or default_model_path()
    if path is None:
        raise ModelFileError("no --model given and no shipped model found")
    return load_model_file(path)


def _one_bag(bags: list[str], what: str) -> Path:
    """The one recording an option works on (``what``: "--plot draws"), or why there is not one."""
    from ..data.bags import find_bags

    found = find_bags(bags)
    if len(found) != 1:
        raise ValueError(f"{what} one bag; {len(found)} were given: replay one bag with it")
    return found[0][0]


def _plot_bag(bags: list[str]) -> Path:
    """The one recording --plot draws (with matplotlib, the offline tools' library), checked before the replay."""
    bag = _one_bag(bags, "--plot draws")
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ValueError("--plot needs matplotlib (requirements.txt: the offline tools)") from None
    return bag


def _plot_format(path: str) -> None:
    from ..learning.figures import figure_format

    figure_format(path)


def _annotated_bag(bags: list[str], out: str) -> Path:
    """The one recording --out copies, checked before the replay: a bag of its own, without node
    results on the topics the copy adds."""
    from ..data.bags import bag_topics

    bag = _one_bag(bags, "--out copies")
    if Path(out).exists():
        raise ValueError(f"--out {out} exists; refusing to overwrite a bag")
    taken = sorted(t for t in bag_topics(bag) if t.startswith("/terrain/"))
    if taken:
        raise ValueError(f"{bag} has node results on {', '.join(taken)} already; --out adds them: copy a bag without")
    return bag


def _plot(path: str, bag: Path, model: Any, report: Any, span: tuple[float, float] | None = None) -> Path:
    from ..data.datasets import fuse_bag
    from ..learning.figures import replay_png

    stamps, samples, _ = fuse_bag(bag, model.spec)
    return replay_png(path, str(bag), stamps, samples, model.spec.channels, report.steps, list(model.classes),
                      span)  # fmt: skip


def _steps_only(args: argparse.Namespace) -> int:
    """The steps the robot's segmentation cuts from the bags, as training reads them: no model."""
    from ..data.bags import recorded_robot
    from ..data.datasets import load_steps
    from ..learning.config import load_experiment

    taken = [flag for flag, given in (("--model", args.model), ("--json", args.json), ("--plot", args.plot),
                                      ("--out", args.out), ("--properties", args.properties)) if given]  # fmt: skip
    if taken:
        raise ValueError(f"--steps-only runs no model: {', '.join(taken)} needs one")
    robot = args.robot or recorded_robot(args.bags)
    if robot is None:
        raise ValueError("--steps-only needs the robot file that cuts the steps: --robot NAME|FILE")
    exp = load_experiment(None, [f"data.robot={robot}"])  # its robot file's spec and segmentation
    steps = load_steps(args.bags, exp.spec, exp.segmentation, exp.data.label_topic, require_labels=False)
    for (start, end), x, label, bag in zip(steps.spans, steps.x, steps.labels, steps.recordings):
        print(f"{Path(bag).name}  {start:.3f}-{end:.3f} s  {end - start:6.3f} s  {len(x):5d} samples  {label or '-'}")
    for line in steps.report.summary():
        print(line, file=sys.stderr)
    for bag, why in steps.report.skipped_bags.items():
        print(f"skipped {bag}: {why}", file=sys.stderr)
    lengths = [len(x) for x in steps.x]
    if lengths:
        median = sorted(lengths)[len(lengths) // 2]
        print(f"{len(lengths)} steps of {min(lengths)} to {max(lengths)} samples (median {median}) cut by robot "
              f"{exp.spec.robot}'s segmentation ({exp.segmentation.mode})")  # fmt: skip
    else:
        print(f"no step cut by robot {exp.spec.robot}'s segmentation: see the skipped steps and bags above")
    return 0
