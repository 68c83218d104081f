"""Accuracy of the node's RNN against every baseline, on the same folds, with wall time.

Runs, in one go: Vulpi (imported with `terrain import vulpi`) under the partition protocol and
grouped by run, and simulated DyRET grouped by recording; each with the shipped configs
(config/vulpi.yaml, config/train.yaml) unless --set changes them. Prints the paper's table per
run and writes every figure (and the seconds each model took) to JSON.

    python benchmarks/accuracy.py --vulpi V --sim SIM [--folds 5] [--set net.frontend=none] --json FILE
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from terrain_classifier.files import write_json
from terrain_classifier.learning.config import experiment_for
from terrain_classifier.learning.crossval import cross_validate, fold_seed, load_protocol, protocol_summary
from terrain_classifier.learning.protocols import make_folds
from terrain_classifier.learning.tables import format_table
from terrain_classifier.learning.zoo import BASELINES, rnn_choice


def run(name: str, data: Path, protocol: str, folds: int, overrides: list[str]) -> dict:
    started = time.perf_counter()
    exp = experiment_for([data], None, overrides)  # the config of the robot recorded with the data
    examples = load_protocol([data], exp, protocol, folds)
    seed = fold_seed(protocol, None, exp)
    splits = make_folds(examples, folds, seed)
    choices = [rnn_choice(exp, "rnn"), *BASELINES.values()]
    figures, _, _ = cross_validate(choices, examples, splits, exp.channels, exp.fit.seed, progress=False)
    print(f"\n{name}: {protocol}, {folds} folds, {len(examples)} examples")
    print(format_table(figures))
    print("seconds: " + ", ".join(f"{m} {f['seconds']:.0f}" for m, f in figures.items()), flush=True)
    return {
        "protocol": protocol_summary(examples, folds, seed, exp.channels),
        "experiment": exp.to_dict(),
        "models": figures,
        "rnn_minus_psd_svm": figures["rnn"]["accuracy"]["mean"] - figures["psd_svm"]["accuracy"]["mean"],
        "seconds": time.perf_counter() - started,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vulpi", type=Path, help="Vulpi bags (terrain import vulpi)")
    p.add_argument("--sim", type=Path, help="simulated DyRET bags (terrain simulate)")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--set", action="append", default=[], help="config override for the RNN of every run")
    p.add_argument("--json", required=True)
    a = p.parse_args()
    runs = []
    if a.vulpi:
        runs += [("vulpi_partition", a.vulpi, "partition"), ("vulpi_grouped", a.vulpi, "grouped")]
    if a.sim:
        runs.append(("sim_dyret_grouped", a.sim, "grouped"))
    out = {name: run(name, data, protocol, a.folds, a.set) for name, data, protocol in runs}
    write_json(a.json, out)


if __name__ == "__main__":
    main()
