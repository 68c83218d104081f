"""``terrain evaluate``: k-fold cross-validation of RNNs and baselines (the paper's tables), or instead
the estimate on walks, novelty, or the semi-supervised label fractions."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..files import write_json
from .common import (
    add_config_options,
    at_least_2,
    csv_items,
    delays,
    distinct,
    experiment,
    learning_parser,
    names,
    out_file,
    out_folder,
    positive,
    positive_float,
    print_run,
    report_load,
    report_skips,
    run_status,
    runs,
    scale_out,
)


def add(sub: Any) -> None:
    e = learning_parser(
        sub,
        "evaluate",
        "k-fold cross-validation of RNNs and baselines (the paper's tables)",
        "",
        description="k-fold cross-validation; prints Mean/SD/Min/Max % of accuracy over the folds and macro-F1, "
        "then each model's pooled accuracy with a 95 % interval over the test groups and every other model "
        "against the RNN on the same examples (difference, interval, McNemar's p).",
    )
    e.add_argument("--folds", type=at_least_2, default=5, help="number of folds (default 5; the paper uses 10)")
    e.add_argument(
        "--protocol",
        choices=["grouped", "partition"],
        default="grouped",
        help="grouped: folds hold out whole recordings (default, honest); partition: the Vulpi/BorealTC "
        "protocol (5 s partitions, stratified folds over partitions, seed 21, 1.7 s windows)",
    )
    e.add_argument(
        "--models",
        type=names,
        default=["rnn"],
        help="comma-separated: rnn (the configured RNN), fft_svm, fft_mlp, stats_svm, psd_svm, minirocket, "
        "multirocket (aeon's, with a ridge classifier) (default rnn)",
    )
    e.add_argument(
        "--baselines", action="store_true", help="add every baseline (fft_svm, fft_mlp, stats_svm, psd_svm, minirocket)"
    )
    e.add_argument("--grid", choices=["paper"], help="add the paper's grid: GRU/LSTM x 50/100/350, L2, RNN+FCL")
    e.add_argument(
        "--test",
        nargs="+",
        metavar="TEST",
        help="train every model on DATA and score it on these recordings (bags or folders of bags), in place of "
        "k-fold: the same table, baselines and paired comparison; a recording in both is refused",
    )
    _add_evaluate_instead(e)
    add_config_options(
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
    e.add_argument("--json", type=out_file, help="write every figure to this JSON file")
    e.add_argument(
        "--report", type=out_folder, help="folder for PNG figures (confusion matrices, PCA of the GRU state)"
    )
    _add_scale_out(e)
    runs(e, run, quiet=True)


def run(args: argparse.Namespace) -> int:
    from ..learning.tasks import ray_session
    from ..learning.zoo import choose

    exp = experiment(args)
    if args.label_fractions:
        return _label_fractions(args, exp)
    if args.walks or args.novelty:
        if args.ray or args.cache:
            raise ValueError("--ray and --cache go with k-fold and --label-fractions, not --walks or --novelty")
        return _estimate_and_novelty(args, exp)
    choices = choose(exp, args.models, args.baselines, args.grid)
    ray, cache = scale_out(args, exp)
    with ray_session(ray):
        return _kfold(args, exp, choices, ray, cache)


def _kfold(args: argparse.Namespace, exp, choices, ray, cache) -> int:
    from ..learning.crossval import cross_validate, fold_seed, load_protocol, protocol_summary
    from ..learning.protocols import make_folds
    from ..learning.tables import format_table

    seed = exp.fit.seed  # --seed: the training seed, and with --protocol partition the fold seed too
    if args.test:
        from ..learning.crossval import held_out

        if args.protocol != "grouped":
            raise ValueError("--test scores whole recordings: it goes with --protocol grouped")
        examples, folds = held_out(args.data, args.test, exp)
        folds_seed = seed
        report_skips(examples.report)
        print(f"held out: trained on {len(folds[0][0])} examples of DATA, tested on {len(folds[0][1])} of TEST")
    else:
        examples = load_protocol(args.data, exp, args.protocol, args.folds, ray, cache)
        report_skips(examples.report)
        folds_seed = fold_seed(args.protocol, seed if args.seed is not None else None, exp)
        folds = make_folds(examples, args.folds, folds_seed)
        groups = len(set(examples.groups))
        print(f"protocol: {examples.protocol}, {args.folds} folds, {len(examples)} examples in {groups} groups")
    if len(examples.classes) < 2:
        raise ValueError(f"need at least two classes to evaluate, found {examples.classes}")
    for note in examples.notes:
        print(f"  note: {note}")

    rnns = [c for c in choices if c.kind == "rnn" and c.exp is not None]
    if rnns and not args.quiet and ray is None and cache is None:  # a line before the run: how long, at most
        from ..learning.pace import probe

        if (pace := probe(rnns[0].exp, examples, *folds[0])) is not None:
            others = f"; {len(choices) - len(rnns)} other models take far less" if len(choices) > len(rnns) else ""
            what = f"the RNN's {len(folds)} fold(s)" + (f" x {len(rnns)} RNNs" if len(rnns) > 1 else "")
            print(pace.line(len(folds) * len(rnns), what) + others, file=sys.stderr, flush=True)

    def show(name: str, f: dict) -> None:
        a = f["accuracy"]
        if a is None:
            print(f"{name}: every fold failed", flush=True)
        else:
            print(f"{name}: {100 * a['mean']:.2f} +/- {100 * a['sd']:.2f} % ({f['seconds']:.0f} s)", flush=True)

    figures, outcomes, run = cross_validate(
        choices, examples, folds, exp.channels, seed, not args.quiet, show, ray=ray, cache=cache
    )
    print_run(run)
    print(format_table(figures))
    out = {"protocol": protocol_summary(examples, len(folds), folds_seed, exp.channels), "models": figures}
    if len(choices) > 1:
        from ..learning.compare import against_reference, format_paired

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
        from ..learning.figures import write_report

        written = write_report(args.report, figures, outcomes, examples)
        print(f"figures: {', '.join(str(p) for p in written)}")
        for c in choices:
            if c.kind == "rnn" and outcomes[c.name] and outcomes[c.name][-1].model is None:
                print(f"no PCA figure for {c.name}: its last fold came from the cache, which keeps no model")
    return run_status(run)


def _estimate_and_novelty(args: argparse.Namespace, exp) -> int:
    """--walks: the configured RNN trained on DATA, its filtered estimate on the walks; --novelty:
    one terrain held out of training in turn, the test bags replayed."""
    from ..data.bags import check_topics, find_bags
    from ..data.datasets import load_steps
    from ..learning.estimation import held_out_terrain_figures, walk_figures
    from ..learning.training import fit

    for bag, _ in find_bags([*(args.walks or []), *(args.novelty or [])]):  # before any training
        check_topics(bag, exp.spec)
    data = load_steps(args.data, exp.spec, exp.segmentation, exp.data.label_topic)
    report_load(data)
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
            f"{w['true_changes'] - w['missed_changes']} of {w['true_changes']}, {delays(w)}; "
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
        fractions = [float(f) for f in csv_items(text)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of fractions") from None
    if not fractions or not all(0 < f < 0.5 for f in fractions):
        raise argparse.ArgumentTypeError(f"{text!r}: every label fraction must lie in (0, 0.5)")
    return distinct(fractions, text)


def _label_fractions(args: argparse.Namespace, exp) -> int:
    from ..data.datasets import load_steps
    from ..learning.crossval import label_fraction_experiment
    from ..learning.tables import format_fraction_row, format_fraction_table
    from ..learning.tasks import ray_session

    if args.protocol != "grouped":
        raise ValueError("--label-fractions uses its own split, grouped by recording (no --protocol partition)")
    data = load_steps(args.data, exp.spec, exp.segmentation, exp.data.label_topic)
    report_load(data)
    print(f"label fractions {args.label_fractions}, {args.repeats} random splits each; {data.summary()}")
    ray, cache = scale_out(args, exp)
    with ray_session(ray):
        rows, run = label_fraction_experiment(
            data, args.label_fractions, args.repeats, exp, exp.fit.seed, not args.quiet,
            lambda row: print(format_fraction_row(row), flush=True), ray=ray, cache=cache,
        )  # fmt: skip
    print_run(run)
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
        from ..learning.figures import label_fraction_png

        print(f"figure: {label_fraction_png(Path(args.report) / 'label_fractions.png', rows)}")
    return run_status(run)


def _add_evaluate_instead(e: argparse.ArgumentParser) -> None:
    """The experiments `terrain evaluate` runs instead of k-fold cross-validation."""
    e.add_argument(
        "--label-fractions",
        type=_fractions,
        metavar="P,P,...",
        help="the semi-supervised experiment instead: supervised-only, FE and FE+FT at these labelled fractions",
    )
    e.add_argument("--repeats", type=positive, default=3, help="random splits per label fraction (default 3)")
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
    g.add_argument("--ray-cpus", type=positive_float, default=1.0, help="CPUs per task (default 1; torch threads too)")
    g.add_argument(
        "--ray-gpus",
        type=positive_float,
        help="GPU fraction per task (default 0.25 with --device cuda, else 0)",
    )
    g.add_argument(
        "--cache",
        metavar="DIR",
        type=out_folder,
        help="keep each finished task's result here; a rerun runs only what is missing (keyed on the data, "
        "config, fold, seed and the code's fingerprint: after an upgrade or an edit every task runs again)",
    )
