"""Is the simulated data hard enough? A linear classifier on each step's per-channel mean and std
versus the GRU model, both on the same held-out simulated trials.

    python benchmarks/sim_baseline.py TRAIN_DIR TEST_DIR --model MODEL [--json FILE]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from terrain_classifier.core.model import load_model
from terrain_classifier.data.datasets import load_steps


def step_stats(steps) -> np.ndarray:
    return np.array([np.concatenate([s.data.mean(0), s.data.std(0)]) for s in steps])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("train")
    p.add_argument("test")
    p.add_argument("--model", required=True)
    p.add_argument("--json")
    a = p.parse_args()
    model = load_model(a.model)
    train = load_steps([a.train], model.spec, model.segmentation)
    test = load_steps([a.test], model.spec, model.segmentation)
    cols = model.channel_index
    clf = make_pipeline(StandardScaler(), LogisticRegression(max_iter=5000))
    clf.fit(step_stats(train.steps)[:, np.concatenate([cols, cols + len(model.spec.channels)])], train.labels)
    xt = step_stats(test.steps)[:, np.concatenate([cols, cols + len(model.spec.channels)])]
    linear = float(np.mean(clf.predict(xt) == np.array(test.labels)))
    pred = model.predict_proba([s.data[:, cols] for s in test.steps]).argmax(1)
    gru = float(np.mean(np.array(model.classes)[pred] == np.array(test.labels)))
    out = {"test_steps": len(test.steps), "train_steps": len(train.steps), "linear_mean_std": linear, "gru": gru}
    print(f"held-out steps: {len(test.steps)}; linear on mean+std: {linear:.3f}; GRU model: {gru:.3f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
