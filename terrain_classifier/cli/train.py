"""``terrain train``: a model file from bags (supervised, or on a pretrained predictor)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .common import add_config_options, experiment, learning_parser, names, provenance, report_load, runs


def add(sub: Any) -> None:
    t = learning_parser(sub, "train", "train a model from bags (folders of bags with labels.yaml, or bags)", "model")
    add_config_options(t, "cell", "hidden", "frontend", "norm", "epochs", "sensors", "seed")
    t.add_argument("--predictor", help="a predictor from `terrain pretrain` (semi-supervised, with --mode)")
    t.add_argument(
        "--mode",
        choices=["supervised", "fe", "fe-ft"],
        default="supervised",
        help="fe: classifier on the frozen predictor; fe-ft: then fine-tune the stack (default supervised)",
    )
    t.add_argument(
        "--fallbacks",
        type=names,
        default=[],
        metavar="SUBSET,...",
        help="also train a model on each of these sensor subsets (e.g. imu,force4), in the same file: the node "
        "uses the best one whose inputs are there while a sensor is silent (degraded mode)",
    )
    runs(t, run, quiet=True)


def run(args: argparse.Namespace) -> int:
    from ..data.datasets import load_steps
    from ..learning.network import save_model
    from ..learning.training import check_fallbacks, fit, fit_fallbacks

    exp = experiment(args)
    predictor = None
    if args.predictor or args.mode != "supervised":
        from ..learning.semi import load_predictor

        if not args.predictor or args.mode == "supervised":
            raise ValueError("--predictor and --mode fe|fe-ft go together")
        predictor = load_predictor(args.predictor)
    data = load_steps(args.data, exp.spec, exp.segmentation, exp.data.label_topic)
    report_load(data)
    origin = provenance(args) | {"predictor": str(args.predictor) if args.predictor else None}
    if args.fallbacks and predictor is not None:
        raise ValueError("--fallbacks trains supervised models; it does not go with --predictor")
    check_fallbacks(exp, args.fallbacks)  # before the main model trains
    if not args.quiet and predictor is None:  # a line before the training: how long, at most
        import numpy as np

        from ..learning.pace import probe

        every = np.arange(len(data))
        if (pace := probe(exp, data, every, every)) is not None:
            models = 1 + len(args.fallbacks or [])
            what = "training" + (f" ({models} models with the fallbacks, each about as long)" if models > 1 else "")
            print(pace.line(models, what, of="the steps"), file=sys.stderr, flush=True)
    result = fit(data, exp, predictor=predictor, mode=args.mode, progress=not args.quiet, provenance=origin)
    model = result.model
    if args.fallbacks:
        model.fallbacks = fit_fallbacks(data, exp, args.fallbacks, not args.quiet, origin)
    save_model(model, args.out)
    fallbacks = "".join(f", fallback {f.name} {f.info['val_accuracy']:.3f}" for f in model.fallbacks)
    print(
        f"saved {args.out}: {len(model.classes)} classes, best epoch {result.best_epoch}, "
        f"validation accuracy {result.val_accuracy:.3f}{fallbacks}, {result.seconds:.0f} s"
    )
    return 0
