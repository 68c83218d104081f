"""``terrain pretrain``: the predictor RNN of the semi-supervised method, labels not needed."""

from __future__ import annotations

import argparse
from typing import Any

from .common import add_config_options, experiment, learning_parser, positive, provenance, report_load, runs


def add(sub: Any) -> None:
    pt = learning_parser(
        sub, "pretrain", "train the predictor RNN (next sample) on bags, labels not needed", "predictor"
    )
    pt.add_argument(
        "--hidden", dest="predictor_hidden", type=positive, help="predictor GRU units (default: net.hidden)"
    )
    add_config_options(pt, "epochs", "sensors", "seed")
    runs(pt, run, quiet=True)


def run(args: argparse.Namespace) -> int:
    from ..data.datasets import load_steps
    from ..learning.semi import PredictorConfig, pretrain, save_predictor

    exp = experiment(args)
    data = load_steps(args.data, exp.spec, exp.segmentation, exp.data.label_topic, require_labels=False)
    report_load(data)
    pcfg = PredictorConfig.for_experiment(exp, args.predictor_hidden)
    res = pretrain(data, exp, pcfg, not args.quiet, provenance(args))
    save_predictor(res.predictor, args.out)
    print(
        f"saved {args.out}: validation next-sample MSE {res.val_mse:.4f} "
        f"(copying the last sample: {res.val_copy_mse:.4f}), {res.seconds:.0f} s"
    )
    return 0
