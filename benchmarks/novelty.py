"""Novelty with one terrain held out of training in turn: the share of that terrain's steps the
node publishes as ``unknown``, against the share of known-terrain steps it flags.

For each terrain, a model is trained (config/train.yaml, as `terrain train`) on TRAIN without that
terrain, then TEST (all terrains, never trained on) is replayed through the node's pipeline. The
same as `terrain evaluate TRAIN --novelty TEST`.

    python benchmarks/novelty.py TRAIN TEST [--set section.key=value] --json FILE
"""

from __future__ import annotations

import argparse

from terrain_classifier.data.datasets import load_steps
from terrain_classifier.files import write_json
from terrain_classifier.learning.config import experiment_for
from terrain_classifier.learning.estimation import held_out_terrain_figures


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("train")
    p.add_argument("test")
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--json", required=True)
    a = p.parse_args()
    exp = experiment_for([a.train], None, a.set)
    data = load_steps([a.train], exp.spec, exp.segmentation, exp.data.label_topic)

    def show(held: str, r: dict) -> None:
        print(f"{held:<10} held-out steps flagged {r['held_out_flagged']:.3f}, known steps flagged "
              f"{r['known_flagged']:.3f}, known accuracy {r['known_accuracy']:.3f}; estimate unknown on "
              f"{r['held_out_estimated_unknown']:.3f} and {r['known_estimated_unknown']:.3f}", flush=True)  # fmt: skip

    out = held_out_terrain_figures(data, exp, [a.test], on_terrain=show)
    mean = out["mean"]
    print(f"mean: held-out flagged {mean['held_out_flagged']:.3f}, known flagged {mean['known_flagged']:.3f}")
    write_json(a.json, out)


if __name__ == "__main__":
    main()
