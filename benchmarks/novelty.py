"""Novelty with one terrain held out of training in turn: the share of that terrain's steps the
node publishes as ``unknown``, against the share of known-terrain steps it flags.

For each terrain, a model is trained (config/train.yaml, as `terrain train`) on TRAIN without that
terrain, then TEST (all terrains, never trained on) is replayed through the node's pipeline.

    python benchmarks/novelty.py TRAIN TEST [--set section.key=value] --json FILE
"""

from __future__ import annotations

import argparse

import numpy as np

from terrain_classifier.data.datasets import load_steps
from terrain_classifier.files import write_json
from terrain_classifier.learning.config import experiment_for
from terrain_classifier.learning.training import fit
from terrain_classifier.replay import replay


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("train")
    p.add_argument("test")
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--json", required=True)
    a = p.parse_args()
    exp = experiment_for([a.train], None, a.set)
    data = load_steps([a.train], exp.spec, exp.segmentation, exp.data.label_topic)
    rows = {}
    for held in data.classes:
        model = fit(data.subset([i for i, lab in enumerate(data.labels) if lab != held]), exp, progress=False).model
        steps = replay(model, [a.test]).scored
        novel = [s["label"] == "unknown" for s in steps if s["truth"] == held]
        known = [s for s in steps if s["truth"] != held]
        rows[held] = {
            "held_out_flagged": float(np.mean(novel)),
            "known_flagged": float(np.mean([s["label"] == "unknown" for s in known])),
            "known_accuracy": float(np.mean([s["label"] == s["truth"] for s in known])),
            "threshold": model.novelty.threshold if model.novelty else float("nan"),
            "held_out_steps": len(novel),
            "known_steps": len(known),
        }
        r = rows[held]
        print(f"{held:<10} held-out steps flagged {r['held_out_flagged']:.3f}, known steps flagged "
              f"{r['known_flagged']:.3f}, known accuracy {r['known_accuracy']:.3f}", flush=True)  # fmt: skip
    mean = {k: float(np.mean([r[k] for r in rows.values()])) for k in ("held_out_flagged", "known_flagged")}
    print(f"mean: held-out flagged {mean['held_out_flagged']:.3f}, known flagged {mean['known_flagged']:.3f}")
    write_json(a.json, {"terrains": rows, "mean": mean, "quantile": exp.fit.novelty_quantile})


if __name__ == "__main__":
    main()
