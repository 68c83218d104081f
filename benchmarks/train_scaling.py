"""Training time against data size: config/train.yaml's RNN trained on simulated DyRET data at 1x,
4x and 16x a base set, the epochs fixed (no early stop), so the time per epoch is what grows; and
the profile's top entries at the largest size (cProfile, by own time). With ``--data``, a real
dataset instead (its config: ``--config``, default the one evaluate picks), repeated 1x, 4x, 16x
(each copy of a recording a recording of its own: the same windows, so only the cost can change).

    python benchmarks/train_scaling.py [--sizes 1,4,16] [--trials 2] [--epochs 5] [--json FILE]
    python benchmarks/train_scaling.py --data VULPI --config config/vulpi.yaml [--sizes 1,4]

Prints one line per size (examples, seconds, seconds per epoch, ratio to 1x) and writes them with
the profile to --json. The target (issue: a new robot in an afternoon): training time at 16x the
data at most 16x the time at 1x.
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
from terrain_classifier.learning.config import experiment_for, load_experiment
from terrain_classifier.learning.training import fit


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="1,4,16", help="multiples of the base set (default 1,4,16)")
    p.add_argument("--trials", type=int, default=4, help="base set: trials per terrain (6 terrains, speed 5)")
    p.add_argument("--epochs", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", type=Path)
    p.add_argument("--data", nargs="+", help="a real dataset (bag folders) in place of the simulated one")
    p.add_argument("--config", help="with --data: its experiment config (default: the one evaluate picks)")
    args = p.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    exp = experiment_for(args.data, args.config, []) if args.data else load_experiment()  # config/train.yaml
    exp = replace(exp, fit=replace(exp.fit, max_epochs=args.epochs, patience=args.epochs + 1, threads=args.threads))
    rows, profile = [], []
    with tempfile.TemporaryDirectory() as tmp:
        real = load_steps(args.data, exp.spec, exp.segmentation, exp.data.label_topic) if args.data else None
        if real is not None:  # torch's first calls (its kernels, the thread pool) timed in no size
            fit(real, replace(exp, fit=replace(exp.fit, max_epochs=1)), progress=False)
        else:
            warm = Path(tmp) / "warm-up"
            simulate_dataset(warm, None, [5], trials=1, steps=4, seed=99, progress=False)
            fit(load_steps([warm], exp.spec, exp.segmentation, exp.data.label_topic), exp, progress=False)
        for size in sizes:
            if real is not None:
                data = merge_examples(real.channels, [_copy(real, i) for i in range(size)])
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
            rows.append({"size": size, "examples": len(data), "seconds": seconds, "epochs": epochs,
                         "seconds_per_epoch": seconds / epochs})  # fmt: skip
            print(f"{size:>3}x: {len(data)} examples, {seconds:.1f} s, {seconds / epochs:.2f} s per epoch")
            if prof is not None:
                stats = pstats.Stats(prof).sort_stats("tottime")
                for (file, line, name), (_, calls, own, cum, _) in list(stats.stats.items()):
                    profile.append({"function": f"{Path(file).name}:{line}:{name}", "calls": calls, "own_s": own,
                                    "cumulative_s": cum})  # fmt: skip
                profile = sorted(profile, key=lambda r: -r["own_s"])[:12]
    base = rows[0]["seconds"]
    for r in rows:
        r["ratio_to_1x"] = r["seconds"] / base
        r["data_ratio"] = r["examples"] / rows[0]["examples"]
    last = rows[-1]
    print(f"{last['size']}x the data: {last['ratio_to_1x']:.2f}x the time (target <= {last['data_ratio']:.1f}x)")
    print("profile at the largest size, by own time:")
    for r in profile[:8]:
        print(f"  {r['own_s']:7.2f} s  {r['calls']:>8}  {r['function']}")
    if args.json:
        args.json.write_text(json.dumps({"sizes": rows, "profile": profile, "epochs": args.epochs}, indent=1))


def _copy(examples: Examples, i: int) -> Examples:
    """The examples again as recordings of their own (``name~i``): a split treats each copy apart."""
    if i == 0:
        return examples
    return replace(examples, groups=[f"{g}~{i}" for g in examples.groups],
                   recordings=[f"{r}~{i}" for r in examples.recordings])  # fmt: skip


if __name__ == "__main__":
    main()
