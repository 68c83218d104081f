"""``terrain replay``: bags through the node's pipeline offline, one line per step."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ..core.estimate import DEFAULT_SWITCH_PROBABILITY
from ..files import write_json
from .common import delays, out_file, probability, unit_interval


def add(sub: Any) -> None:
    r = sub.add_parser("replay", help="run bags through the node's pipeline offline, one line per step")
    r.add_argument("bags", nargs="+", help="bags, or folders of bags (labels.yaml or label topic give the truth)")
    r.add_argument("--model", help="model file (default: the shipped model)")
    r.add_argument("--min-confidence", type=probability, default=0.0, help="below it the class is 'unknown'")
    r.add_argument(
        "--switch-probability",
        type=unit_interval,
        default=None,
        help="the terrain filter's prior that the terrain changes from one step to the next (default: the "
        f"model's, from its training config's estimate section; {DEFAULT_SWITCH_PROBABILITY} for a model without)",
    )
    r.add_argument("--json", type=out_file, help="also write the steps and accuracy to this JSON file")
    r.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..replay import format_step, replay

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
