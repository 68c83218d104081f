"""Is the simulated data hard enough? A linear classifier on each step's per-channel mean and std
versus the GRU model, both on the same held-out simulated trials.

    python benchmarks/sim_baseline.py TRAIN_DIR TEST_DIR --model MODEL [--json FILE]
"""

from __future__ import annotations

import argparse

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from terrain_classifier.data.datasets import load_steps
from terrain_classifier.files import write_json
from terrain_classifier.learning.network import load_model


def step_stats(steps: list[np.ndarray]) -> np.ndarray:
    return np.array([np.concatenate([x.mean(0), x.std(0)]) for x in steps])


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
    clf = make_pipeline(StandardScaler(), LogisticRegression(max_iter=5000))
    clf.fit(step_stats(train.columns(model.channels)), train.labels)
    test_x = test.columns(model.channels)
    linear = float(np.mean(clf.predict(step_stats(test_x)) == np.array(test.labels)))
    pred = model.predict_proba(test_x).argmax(1)
    gru = float(np.mean(np.array(model.classes)[pred] == np.array(test.labels)))
    out = {"test_steps": len(test), "train_steps": len(train), "linear_mean_std": linear, "gru": gru}
    print(f"held-out steps: {len(test)}; linear on mean+std: {linear:.3f}; GRU model: {gru:.3f}")
    if a.json:
        write_json(a.json, out)


if __name__ == "__main__":
    main()
