"""The terrain estimate on simulated walks the model never saw: per-step against filtered accuracy,
change-detection delay (median, p90, in steps), false changes per 100 steps, and the filter's cost.

The switching prior is chosen on validation walks (--val-seeds) and reported on other walks
(--seeds); each walk crosses the six terrains, --steps steps each, at each of --speeds (the shipped
model was trained at speeds 5 and 6 only, so 3 and 4 are harder). Each walk is replayed once
through the node's pipeline; the filter (the node's own TerrainFilter) then runs on the replayed
step probabilities for every candidate prior.

    python benchmarks/estimate.py [--model M] [--speeds 3,4,5] [--steps 6] --json FILE
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from terrain_classifier.core.estimate import TerrainFilter, change_figures, pooled_change_figures
from terrain_classifier.data.simulate import TERRAINS, simulate_walk
from terrain_classifier.files import write_json
from terrain_classifier.learning.network import load_model
from terrain_classifier.replay import replay_bag
from terrain_classifier.resources import default_model_path

PRIORS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3)


def walks(
    model, seeds: list[int], speeds: list[int], steps: int, folder: Path
) -> list[tuple[list[str], np.ndarray, list[str]]]:
    """(truth, step probabilities, per-step labels) of each replayed walk."""
    out = []
    for speed in speeds:
        for seed in seeds:
            bag = simulate_walk(folder / f"s{speed}_{seed}", list(TERRAINS), steps, speed=speed, seed=seed)
            scored = [s for s in replay_bag(model, bag).steps if s["truth"] is not None]
            p = np.array([[s["probabilities"][c] for c in model.classes] for s in scored])
            out.append(([s["truth"] for s in scored], p, [s["label"] for s in scored]))
    return out


def figures(model, data, prior: float) -> dict[str, float]:
    per_walk, per_step_right, n = [], 0, 0
    for truth, p, labels in data:
        f = TerrainFilter(model.classes, prior)
        per_walk.append(change_figures(truth, [f.update(row).label for row in p]))
        per_step_right += sum(t == lab for t, lab in zip(truth, labels))
        n += len(truth)
    pooled = pooled_change_figures(per_walk)
    pooled["filtered_accuracy"] = pooled.pop("accuracy")
    return {"per_step_accuracy": per_step_right / n, **pooled}


def summary(f: dict[str, float]) -> str:
    return (
        f"filtered {f['filtered_accuracy']:.3f} (per step {f['per_step_accuracy']:.3f}), "
        f"{f['false_changes_per_100_steps']:.1f} false changes / 100 steps, delay median {f['delay_median']:g}"
    )


def _or_inf(x: float) -> float:
    """``x``, or infinity where it is NaN (no change detected: the longest delay)."""
    return float(x) if np.isfinite(x) else float("inf")


def filter_cost_us(classes: list[str], n: int = 20000) -> float:
    f = TerrainFilter(classes)
    p = np.random.default_rng(0).dirichlet(np.ones(len(classes)), n)
    times = np.empty(n)
    for i, row in enumerate(p):
        t0 = time.perf_counter()
        f.update(row)
        times[i] = time.perf_counter() - t0
    return 1e6 * float(np.median(times))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=None)
    p.add_argument("--speeds", default="3,4,5")
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--val-seeds", default="101,102,103,104")
    p.add_argument("--seeds", default="201,202,203,204,205,206,207,208")
    p.add_argument("--json", required=True)
    a = p.parse_args()
    model = load_model(a.model or default_model_path())
    speeds = [int(s) for s in a.speeds.split(",")]
    with tempfile.TemporaryDirectory() as d:
        val = walks(model, [int(s) for s in a.val_seeds.split(",")], speeds, a.steps, Path(d))
        test = walks(model, [int(s) for s in a.seeds.split(",")], speeds, a.steps, Path(d))
    on_val = {prior: figures(model, val, prior) for prior in PRIORS}
    for prior, f in on_val.items():
        print(f"validation, switch {prior}: {summary(f)}")
    # the most accurate filter on validation; ties go to fewer false changes, then the shorter delay
    # (a NaN delay, no change detected, is the longest: NaN would make the order depend on PRIORS')
    best = max(
        PRIORS,
        key=lambda q: (
            on_val[q]["filtered_accuracy"],
            -on_val[q]["false_changes_per_100_steps"],
            -_or_inf(on_val[q]["delay_median"]),
        ),
    )
    reported = figures(model, test, best)
    reported_by_speed = {
        s: figures(model, test[k * len(test) // len(speeds) : (k + 1) * len(test) // len(speeds)], best)
        for k, s in enumerate(speeds)
    }
    cost = filter_cost_us(model.classes)
    print(f"chosen switch probability {best}; on the reported walks (seeds {a.seeds}, speeds {a.speeds}):")
    for k, v in reported.items():
        print(f"  {k}: {v:.3f}" if isinstance(v, float) else f"  {k}: {v}")
    for s, f in reported_by_speed.items():
        print(f"  speed {s}: {summary(f)}")
    print(f"filter cost per step: {cost:.2f} us (median)")
    out = {"validation": {str(q): f for q, f in on_val.items()}, "switch_probability": best, "reported": reported}
    out |= {"reported_by_speed": reported_by_speed, "filter_us_median": cost, "val_seeds": a.val_seeds}
    out |= {"seeds": a.seeds, "speeds": speeds, "steps_per_terrain": a.steps}
    write_json(a.json, out)


if __name__ == "__main__":
    main()
