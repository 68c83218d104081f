"""Accuracy of the node's RNN against every baseline, on the same folds, with wall time.

Runs, in one go: Vulpi (imported with `terrain import vulpi`) under the partition protocol and
grouped by run, and simulated DyRET grouped by recording; each with the shipped configs
(config/vulpi.yaml, config/train.yaml) unless --set changes them. Prints the paper's table per
run and writes every figure (and the seconds each model took) to JSON. ``--rnn-seeds 100,200`` trains
the RNN again from those seeds too (fold k from seed + k, as the config's own seed), on the same
folds, and prints its mean over every seed: how much of a gap to a baseline is the seed's. Under each
table, every baseline against the RNN example by example (learning/compare.py): the pooled difference
with a 95 % interval from resampling the test groups, and McNemar's exact p: how much of a gap is
which recordings were tested.

    python benchmarks/accuracy.py --vulpi V --sim SIM [--folds 5] [--set net.frontend=none]
        [--config config/train.yaml] [--imu] [--no-partition] [--rnn-seeds 100,200] --json FILE

``--config`` runs one config on every dataset (the default a new robot gets is config/train.yaml);
``--imu`` adds Vulpi grouped on its IMU alone.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from terrain_classifier.data.bags import recorded_robot
from terrain_classifier.files import write_json
from terrain_classifier.learning.compare import against_reference, format_paired
from terrain_classifier.learning.config import experiment_for
from terrain_classifier.learning.crossval import cross_validate, fold_seed, load_protocol, protocol_summary
from terrain_classifier.learning.protocols import make_folds
from terrain_classifier.learning.tables import format_table
from terrain_classifier.learning.zoo import BASELINES, rnn_choice


def run(
    name: str, data: Path, protocol: str, folds: int, overrides: list[str], rnn_seeds: list[int], config: Path | None
) -> dict:
    started = time.perf_counter()
    if config is not None:  # one config for every robot: the data's robot in it
        overrides = [f"data.robot={recorded_robot([data])}", *overrides]
    exp = experiment_for([data], config, overrides)  # else the config of the robot recorded with the data
    examples = load_protocol([data], exp, protocol, folds)
    seed = fold_seed(protocol, None, exp)
    splits = make_folds(examples, folds, seed)
    choices = [rnn_choice(exp, "rnn"), *BASELINES.values()]
    figures, outcomes, _ = cross_validate(choices, examples, splits, exp.channels, exp.fit.seed, progress=False)
    print(f"\n{name}: {protocol}, {folds} folds, {len(examples)} examples")
    print(format_table(figures))
    paired = against_reference(outcomes, "rnn", splits, examples.groups, exp.fit.seed)
    print(format_paired(paired))
    print("seconds: " + ", ".join(f"{m} {f['seconds']:.0f}" for m, f in figures.items()), flush=True)
    seeded = {exp.fit.seed: figures["rnn"]}
    for s in rnn_seeds:
        again, _, _ = cross_validate([rnn_choice(exp, "rnn")], examples, splits, exp.channels, s, progress=False)
        seeded[s] = again["rnn"]
    means = [f["accuracy"]["mean"] for f in seeded.values()]
    if rnn_seeds:
        print(f"rnn over seeds {', '.join(map(str, seeded))}: {100 * float(np.mean(means)):.2f} % "
              f"(SD {100 * float(np.std(means, ddof=1)):.2f}; each: {', '.join(f'{100 * m:.2f}' for m in means)})",
              flush=True)  # fmt: skip
    return {
        "protocol": protocol_summary(examples, folds, seed, exp.channels),
        "experiment": exp.to_dict(),
        "models": figures,
        "rnn_minus_psd_svm": figures["rnn"]["accuracy"]["mean"] - figures["psd_svm"]["accuracy"]["mean"],
        "paired_against_rnn": paired,
        "rnn_by_seed": {str(s): f for s, f in seeded.items()},
        "rnn_mean_over_seeds": float(np.mean(means)),
        "seconds": time.perf_counter() - started,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--vulpi",
        type=Path,
        help="Vulpi bags (terrain import vulpi), or BorealTC's (import borealtc: config/borealtc.yaml)",
    )
    p.add_argument("--sim", type=Path, help="simulated DyRET bags (terrain simulate)")
    p.add_argument("--config", type=Path, help="one config for every run (default: each robot's own)")
    p.add_argument("--imu", action="store_true", help="Vulpi grouped on its IMU alone too (data.sensors imu)")
    p.add_argument("--no-partition", action="store_true", help="leave out Vulpi's partition protocol")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--set", action="append", default=[], help="config override for the RNN of every run")
    p.add_argument("--rnn-seeds", default="", help="comma-separated: the RNN trained again from each")
    p.add_argument("--json", required=True)
    a = p.parse_args()
    try:
        rnn_seeds = [int(s) for s in a.rnn_seeds.split(",") if s.strip()]
    except ValueError:
        p.error(f"--rnn-seeds must be comma-separated integers, not {a.rnn_seeds!r}")
    runs = []
    if a.vulpi:
        runs += [] if a.no_partition else [("vulpi_partition", a.vulpi, "partition", [])]
        runs.append(("vulpi_grouped", a.vulpi, "grouped", []))
        if a.imu:  # the wheels' Nyquist mask has no slower source to read
            runs.append(("vulpi_imu_grouped", a.vulpi, "grouped", ["data.sensors=imu", "net.nyquist=false"]))
    if a.sim:
        runs.append(("sim_dyret_grouped", a.sim, "grouped", []))
    out = {
        name: run(name, data, protocol, a.folds, extra + a.set, rnn_seeds, a.config)
        for name, data, protocol, extra in runs
    }
    write_json(a.json, out)


if __name__ == "__main__":
    main()
