"""Training and evaluation time against data size: config/train.yaml's RNN trained on simulated DyRET
data at 1x, 4x and 16x a base set, the epochs fixed (no early stop), so the time per epoch is what
grows; and the profile's top entries at the largest size (cProfile, by own time). With ``--data``, a
real dataset instead (its config: ``--config``, default the one evaluate picks), repeated 1x, 4x,
16x (each copy of a recording a recording of its own: the same windows, so only the cost can change).

``--evaluate``: at each size, also the RNN's grouped k-fold evaluation (``--folds``, default 5) as
``terrain evaluate`` runs it, timed whole. Copies of a recording share its group, so no fold tests a
window it trained on; the accuracy printed beside the time is that of the repeated set.
``--epochs 0`` keeps the config's own epochs and early stopping (what a user's run does).

    python benchmarks/train_scaling.py [--sizes 1,4,16] [--trials 2] [--epochs 5] [--json FILE]
    python benchmarks/train_scaling.py --data VULPI --config config/vulpi.yaml [--sizes 1,4]
    python benchmarks/train_scaling.py --data VULPI --sizes 1,29 --epochs 0 --evaluate \\
        --config config/vulpi.yaml --set data.sensors=imu --json FILE

Prints one line per size (examples, seconds, seconds per epoch, ratio to 1x; with --evaluate the
evaluation's seconds and accuracy) and writes them with the profile to --json. The targets (issue:
a new robot in an afternoon): training time at 16x the data at most 16x the time at 1x; the default
RNN's 5-fold grouped evaluation of about 14,000 windows in at most 15 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from terrain_classifier.data.datasets import Examples, load_steps, merge_examples
from terrain_classifier.data.simulate import simulate_dataset
from terrain_classifier.learning.config import ExperimentConfig, experiment_for, load_experiment
from terrain_classifier.learning.crossval import cross_validate, load_protocol
from terrain_classifier.learning.protocols import make_folds
from terrain_classifier.learning.tasks import RaySettings
from terrain_classifier.learning.training import fit
from terrain_classifier.learning.zoo import rnn_choice


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="1,4,16", help="multiples of the base set (default 1,4,16)")
    p.add_argument("--trials", type=int, default=4, help="base set: trials per terrain (6 terrains, speed 5)")
    p.add_argument("--epochs", type=int, default=5, help="epochs per training, fixed; 0: the config's own")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", type=Path)
    p.add_argument("--data", nargs="+", help="a real dataset (bag folders) in place of the simulated one")
    p.add_argument("--config", help="with --data: its experiment config (default: the one evaluate picks)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a config override")
    p.add_argument("--evaluate", action="store_true", help="also time the RNN's grouped k-fold evaluation")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--ray", action="store_true", help="--evaluate: the folds as tasks on a local Ray, a CPU each")
    args = p.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    exp = experiment_for(args.data, args.config, args.set) if args.data else load_experiment(None, args.set)
    fixed = {"max_epochs": args.epochs, "patience": args.epochs + 1} if args.epochs else {}
    exp = replace(exp, fit=replace(exp.fit, threads=args.threads, **fixed))
    rows, profile = [], []
    with tempfile.TemporaryDirectory() as tmp:
        real = None
        if args.data:
            real = load_protocol(args.data, exp, "grouped", args.folds)  # its groups: recordings or time blocks
            fit(real, replace(exp, fit=replace(exp.fit, max_epochs=1)), progress=False)  # torch's first calls
        else:
            warm = Path(tmp) / "warm-up"
            simulate_dataset(warm, None, [5], trials=1, steps=4, seed=99, progress=False)
            fit(load_steps([warm], exp.spec, exp.segmentation, exp.data.label_topic), exp, progress=False)
        for size in sizes:
            if real is not None:
                data = merge_examples(real.channels, [_copy(real, i) for i in range(size)])
                data.protocol = real.protocol
            else:
                data_dir = Path(tmp) / f"x{size}"
                simulate_dataset(data_dir, None, [5], trials=args.trials * size, steps=4, seed=size, progress=False)
                data = load_steps([data_dir], exp.spec, exp.segmentation, exp.data.label_topic)
            prof = cProfile.Profile() if size == sizes[-1] else None
            started = time.perf_counter()
            if prof is not None:
                prof.enable()
            result = fit(data, exp, progress=False)
            if prof is not None:
                prof.disable()
            seconds = time.perf_counter() - started
            epochs = len(result.history)
            row = {"size": size, "examples": len(data), "recordings": len(set(data.recordings)),
                   "seconds": seconds, "epochs": epochs, "seconds_per_epoch": seconds / epochs}  # fmt: skip
            line = f"{size:>3}x: {len(data)} examples, train {seconds:.1f} s, {seconds / epochs:.2f} s per epoch"
            if args.evaluate:
                row["evaluation"] = _evaluate(data, exp, args.folds, RaySettings() if args.ray else None)
                ev = row["evaluation"]
                line += f"; {args.folds}-fold evaluation {ev['seconds']:.0f} s, accuracy {100 * ev['accuracy']:.2f} %"
            rows.append(row)
            print(line, flush=True)
            if prof is not None:
                stats = pstats.Stats(prof).sort_stats("tottime")
                for (file, line_no, name), (_, calls, own, cum, _) in list(stats.stats.items()):
                    profile.append({"function": f"{Path(file).name}:{line_no}:{name}", "calls": calls, "own_s": own,
                                    "cumulative_s": cum})  # fmt: skip
                profile = sorted(profile, key=lambda r: -r["own_s"])[:12]
    base = rows[0]["seconds"]
    for r in rows:
        r["ratio_to_1x"] = r["seconds"] / base
        r["data_ratio"] = r["examples"] / rows[0]["examples"]
    last = rows[-1]
    print(f"{last['size']}x the data: {last['ratio_to_1x']:.2f}x the time (target <= {last['data_ratio']:.1f}x)")
    print("profile of one training at the largest size, by own time:")
    for r in profile[:8]:
        print(f"  {r['own_s']:7.2f} s  {r['calls']:>8}  {r['function']}")
    if args.json:
        args.json.write_text(json.dumps({"sizes": rows, "profile": profile, "epochs": args.epochs,
                                         "experiment": exp.to_dict()}, indent=1))  # fmt: skip


def _evaluate(data: Examples, exp: ExperimentConfig, folds: int, ray: RaySettings | None) -> dict:
    """The RNN's grouped k-fold evaluation (``terrain evaluate``'s folds and seeds), timed whole."""
    splits = make_folds(data, folds, exp.fit.seed)
    started = time.perf_counter()
    rnn = [rnn_choice(exp, "rnn")]
    figures, _, _ = cross_validate(rnn, data, splits, exp.channels, exp.fit.seed, progress=False, ray=ray)
    rnn_figures = figures["rnn"]
    return {"seconds": time.perf_counter() - started, "folds": folds, "ray": ray is not None,
            "accuracy": rnn_figures["accuracy"]["mean"], "fold_seconds": rnn_figures["fold_seconds"],
            "failed_folds": rnn_figures["failed_folds"]}  # fmt: skip


def _copy(examples: Examples, i: int) -> Examples:
    """The examples again as recordings of their own (``name~i``) in their recordings' groups: every
    split (the folds, the validation split, the refit's) keeps a recording's copies on one side."""
    if i == 0:
        return examples
    return replace(examples, recordings=[f"{r}~{i}" for r in examples.recordings])


if __name__ == "__main__":
    main()
