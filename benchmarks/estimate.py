"""The terrain estimate on simulated walks the model never saw: per-step against filtered accuracy,
change-detection delay (median, p90, in steps), false changes per 100 steps, and the filter's cost;
with --novel TRAIN, also on walks onto a terrain the model was not trained on.

Each walk crosses the six terrains, --steps steps each, at each of --speeds (the shipped model was
trained at speeds 5 and 6 only, so 3 and 4 are harder), and is replayed once through the node's
pipeline; the filter (the node's own TerrainFilter) then runs on the replayed steps for every
candidate setting:

- known walks: the model (--model, default the shipped one) on the walks;
- novel walks (--novel TRAIN): for each terrain in turn, a model trained (config/train.yaml, as
  `terrain train`) on TRAIN without it, on the same walks; that terrain's steps count as right
  only where the estimate says ``unknown``.

The settings are the switching prior and the detection rate of the filter's unknown state
(P(novelty flag | unknown terrain); "off": no unknown state, each step's probabilities alone, the
filter before it had one). They are chosen on validation walks (--val-seeds) and reported on other
walks (--seeds): among the settings with at most MAX_FALSE_CHANGES false changes per 100 steps on
each kind of walk (the estimate's target, README "Status"; all settings if none has), the highest
mean filtered accuracy over the kinds of walk, ties to fewer false changes, then the shorter delay.
--cache FILE keeps the replayed steps (the slow part: 6 models trained with --novel), so that a
second run only filters.

With --real DATA (recordings with labels, e.g. Vulpi's bags), the chosen setting (and the filter
before it) is also reported on real data, chosen nothing: in each fold of the grouped 5-fold of
`terrain evaluate DATA` (the same folds and seeds), the RNN of the data's config trained on the
training runs, then the held-out runs (their held-out steps only, where a class's single run is
cut into time blocks) replayed through the node's pipeline and chained in a random order into one
walk per fold, so that the terrain changes where one run ends and the next begins.

    python benchmarks/estimate.py [--model M] [--novel TRAIN] [--real DATA] [--cache FILE] [--set k=v] --json FILE
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from terrain_classifier.core.estimate import (
    DEFAULT_DETECTION,
    UNKNOWN,
    EstimateSettings,
    TerrainFilter,
    change_figures,
    pooled_change_figures,
)
from terrain_classifier.core.modelfile import load_model_file
from terrain_classifier.data.simulate import TERRAINS, simulate_walk
from terrain_classifier.files import write_json
from terrain_classifier.replay import replay_bag
from terrain_classifier.resources import default_model_path

PRIORS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5)
DETECTIONS: tuple[float | None, ...] = (None, 0.1, 0.3, 0.5, 0.7, 0.9)  # None: no unknown state
MAX_FALSE_CHANGES = 1.0  # per 100 steps, on each kind of walk
# a kind of walk: (classes, false-flag rate or None, walks); a walk: truth (a terrain the model was
# not trained on as UNKNOWN), p (steps x classes), flags (None: no novelty check), labels
Part = list[tuple[list[str], float | None, list[dict[str, Any]]]]


def walk_of(model, steps: list[dict[str, Any]], held: str | None = None) -> dict[str, Any]:
    """A walk from replayed steps (with their truth): what the filter reads of each."""
    threshold = model.novelty.threshold if model.novelty is not None else None
    return {
        "truth": [UNKNOWN if s["truth"] == held else s["truth"] for s in steps],
        "p": [[s["probabilities"][c] for c in model.classes] for s in steps],
        "flags": [None if threshold is None else bool(s["novelty"] > threshold) for s in steps],
        "labels": [s["label"] for s in steps],
    }


def replayed(model, bags: list[Path], held: str | None = None) -> list[dict[str, Any]]:
    """Each walk replayed once through the node's pipeline (the filter runs after, on its steps)."""
    return [walk_of(model, [s for s in replay_bag(model, bag).steps if s["truth"] is not None], held) for bag in bags]


def part_of(model, bags: list[Path], held: str | None = None) -> tuple[list[str], float | None, list[dict]]:
    return list(model.classes), model.false_flag_rate, replayed(model, bags, held)


def make_filter(classes: list[str], false_flags: float | None, s: float, d: float | None) -> TerrainFilter:
    """The filter of a setting: switching prior ``s``, and the unknown state with detection ``d``
    unless ``d`` is None ("off") or the model has no novelty check (no false-flag rate): the
    node's own construction (EstimateSettings.make_filter)."""
    return EstimateSettings(s, d is not None, d or DEFAULT_DETECTION).make_filter(classes, false_flags)


def estimates(walk: dict[str, Any], classes: list[str], false_flags: float | None, s: float, d: float | None):
    """The filter's label on each step of a walk with switching prior ``s`` and detection ``d``."""
    f = make_filter(classes, false_flags, s, d)
    return [f.update(p, flag).label for p, flag in zip(walk["p"], walk["flags"])]


def figures(part: Part, s: float, d: float | None) -> dict[str, float]:
    """Pooled over the part's models and walks."""
    per_walk, per_step, step_right, n, novel_right, novel_n = [], [], 0, 0, 0, 0
    for classes, false_flags, walks in part:
        for w in walks:
            est = estimates(w, classes, false_flags, s, d)
            per_walk.append(change_figures(w["truth"], est))
            per_step.append(change_figures(w["truth"], w["labels"]))  # the step labels' own changes
            step_right += sum(t == lab for t, lab in zip(w["truth"], w["labels"]))
            n += len(est)
            novel_right += sum(t == e == UNKNOWN for t, e in zip(w["truth"], est))
            novel_n += w["truth"].count(UNKNOWN)
    pooled = pooled_change_figures(per_walk)
    pooled["filtered_accuracy"] = pooled.pop("accuracy")
    steps = pooled_change_figures(per_step)["false_changes_per_100_steps"]
    out = {"per_step_accuracy": step_right / n, "per_step_false_changes_per_100_steps": steps, **pooled}
    if novel_n:
        out["novel_steps_estimated_unknown"] = novel_right / novel_n
    return out


def summary(f: dict[str, float]) -> str:
    novel = f.get("novel_steps_estimated_unknown")
    return (
        f"filtered {f['filtered_accuracy']:.3f} (per step {f['per_step_accuracy']:.3f}), "
        f"{f['false_changes_per_100_steps']:.1f} false changes / 100 steps (per step "
        f"{f['per_step_false_changes_per_100_steps']:.1f}), delay median {f['delay_median']:g} "
        f"p90 {f['delay_p90']:g}, missed {f['missed_changes']} of {f['true_changes']}"
        + (f"; the novel terrain's steps estimated unknown {novel:.3f}" if novel is not None else "")
    )


def _or_inf(x: float) -> float:
    """``x``, or infinity where it is NaN (no change detected: the longest delay)."""
    return float(x) if np.isfinite(x) else float("inf")


def setting_name(key: tuple[float, float | None]) -> str:
    return f"switch {key[0]}, detection {key[1] or 'off'}"


def rank_of(kinds: dict[str, dict[str, float]]) -> tuple[float, float, float]:
    """A setting's rank from its figures on each kind of walk: the mean filtered accuracy, then
    fewer false changes, then the shorter delay."""
    return (
        float(np.mean([f["filtered_accuracy"] for f in kinds.values()])),
        -sum(f["false_changes_per_100_steps"] for f in kinds.values()),
        -max(_or_inf(f["delay_median"]) for f in kinds.values()),
    )


def filter_cost_us(classes: list[str], false_flags: float | None, s: float, d: float | None, n: int = 20000) -> float:
    """The filter per step as the node runs it: with the unknown state, an unflagged step."""
    f = make_filter(classes, false_flags, s, d)
    p = np.random.default_rng(0).dirichlet(np.ones(len(classes)), n)
    flag = False if f.false_flag_rate is not None else None
    times = np.empty(n)
    for i, row in enumerate(p):
        t0 = time.perf_counter()
        f.update(row, flag)
        times[i] = time.perf_counter() - t0
    return 1e6 * float(np.median(times))


def replay_all(a: argparse.Namespace, model) -> dict[str, dict[str, Part]]:
    """{"val"|"test": {"known"[, "novel"]: part}}: every walk replayed by every model once."""
    speeds = [int(s) for s in a.speeds.split(",")]
    out: dict[str, dict[str, Part]] = {"val": {"known": []}, "test": {"known": []}}
    with tempfile.TemporaryDirectory() as tmp:
        bags: dict[str, list[Path]] = {}
        for part, seeds in (("val", a.val_seeds), ("test", a.seeds)):
            bags[part] = [
                simulate_walk(Path(tmp) / f"{part}_s{speed}_{seed}", list(TERRAINS), a.steps, speed, seed)
                for speed in speeds
                for seed in (int(s) for s in seeds.split(","))
            ]
            out[part]["known"].append(part_of(model, bags[part]))
        if a.novel:
            from terrain_classifier.data.datasets import load_steps
            from terrain_classifier.learning.config import experiment_for
            from terrain_classifier.learning.training import fit

            exp = experiment_for([a.novel], None, a.set)
            data = load_steps([a.novel], exp.spec, exp.segmentation, exp.data.label_topic)
            t0 = time.perf_counter()
            for held in data.classes:
                trained = fit(data.subset([i for i, lab in enumerate(data.labels) if lab != held]), exp).model
                for part in ("val", "test"):
                    out[part].setdefault("novel", []).append(part_of(trained.runtime(), bags[part], held))
                print(f"{held} held out: trained and replayed ({time.perf_counter() - t0:.0f} s)", flush=True)
    return out


def held_out_walk(examples, test: np.ndarray, model, order: np.random.Generator) -> dict[str, Any]:
    """The steps ``test`` of ``examples`` as the node classifies them with ``model`` (their bags
    replayed, only those steps kept), their runs in a random order: one walk."""
    held = {(examples.recordings[i], round(examples.spans[i][0], 6)): examples.labels[i] for i in test}
    runs = sorted({rec for rec, _ in held})
    steps = []
    for i in order.permutation(len(runs)):
        for step in replay_bag(model, runs[i], label="-").steps:  # the truth: the example's label
            truth = held.get((runs[i], round(step["start"], 6)))
            if truth is not None:
                steps.append({**step, "truth": truth})
    return {**walk_of(model, steps), "runs": len(runs)}


def real_walks(data: str, overrides: list[str], folds: int = 5, inner: int = 3) -> dict[str, Part]:
    """{"test": one walk per grouped fold of ``data`` (its held-out runs, the fold's RNN), "val": one
    walk per inner ``inner``-fold of each fold's training runs (module docstring)."""
    from terrain_classifier.learning.config import experiment_for
    from terrain_classifier.learning.crossval import fold_seed, load_protocol, run_fold
    from terrain_classifier.learning.protocols import make_folds, time_blocks
    from terrain_classifier.learning.zoo import rnn_choice

    exp = experiment_for([data], None, overrides)
    examples = load_protocol([data], exp, "grouped", folds)
    seed, order, t0 = fold_seed("grouped", None, exp), np.random.default_rng(0), time.perf_counter()
    out: dict[str, Part] = {"val": [], "test": []}

    def walk_of(part, train: np.ndarray, test: np.ndarray, k: int, name: str) -> None:
        outcome = run_fold(rnn_choice(exp, "rnn"), part, train, test, exp.channels, exp.fit.seed + k)
        model = outcome.model.runtime()
        walk = held_out_walk(part, test, model, order)
        out["test" if name.startswith("fold") else "val"].append((list(model.classes), model.false_flag_rate, [walk]))
        argmax = [model.classes[int(np.argmax(p))] for p in walk["p"]]
        print(
            f"{name}: {len(walk['truth'])} of {len(test)} held-out steps replayed from {walk['runs']} runs; "
            f"per step {np.mean([t == lab for t, lab in zip(walk['truth'], walk['labels'])]):.4f} "
            f"({np.mean([bool(f) for f in walk['flags']]):.3f} flagged unknown; the best class "
            f"{np.mean([t == a for t, a in zip(walk['truth'], argmax)]):.4f}, the fold's batch figure "
            f"{outcome.accuracy:.4f}); {time.perf_counter() - t0:.0f} s",
            flush=True,
        )

    for k, (train, test) in enumerate(make_folds(examples, folds, seed)):
        walk_of(examples, train, test, k, f"fold {k + 1}")
        part = time_blocks(examples.subset(train), inner)
        for j, (tr, te) in enumerate(make_folds(part, inner, seed)):
            walk_of(part, tr, te, j, f"  fold {k + 1}, inner {j + 1}")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=None)
    p.add_argument("--novel", default=None, help="training data: also walks onto a terrain held out of it")
    p.add_argument("--speeds", default="3,4,5")
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--val-seeds", default="101,102,103,104")
    p.add_argument("--seeds", default="201,202,203,204,205,206,207,208")
    p.add_argument("--set", action="append", default=[], help="config overrides for --novel's training")
    p.add_argument("--real", default=None, help="labelled recordings: also their held-out runs, chained")
    p.add_argument("--cache", default=None, help="JSON of the replayed steps: read if it exists, else written")
    p.add_argument("--json", required=True)
    a = p.parse_args()
    if a.real:  # before the walks' slow replays: a path that holds no bag is one line
        from terrain_classifier.data.bags import BagError, find_bags

        try:
            find_bags([a.real])
        except BagError as e:
            p.error(f"--real: {e}")
    model = load_model_file(a.model or default_model_path())
    speeds = [int(s) for s in a.speeds.split(",")]
    if a.cache and Path(a.cache).exists():
        parts = json.loads(Path(a.cache).read_text())
    else:
        parts = replay_all(a, model)
        if a.cache:
            write_json(a.cache, parts)
    if a.real and "real" not in parts:
        parts["real"] = {kind: {"known": walks} for kind, walks in real_walks(a.real, a.set).items()}
        if a.cache:
            write_json(a.cache, parts)
    grid = [(s, d) for s in PRIORS for d in DETECTIONS]
    on_val = {(s, d): {k: figures(part, s, d) for k, part in parts["val"].items()} for s, d in grid}
    for (s, d), kinds in on_val.items():
        for kind, f in kinds.items():
            print(f"validation, switch {s}, detection {d or 'off'}, {kind} walks: {summary(f)}")

    def rank(key: tuple[float, float | None]) -> tuple[float, float, float]:
        return rank_of(on_val[key])

    steady = [k for k in grid if all(f["false_changes_per_100_steps"] <= MAX_FALSE_CHANGES for f in on_val[k].values())]
    best = max(steady or grid, key=rank)
    before = (0.02, None)  # the node's filter before its unknown state (2026-12-21, 0c3b0fe)
    rows = dict.fromkeys([best, (best[0], None), before])
    reported = {k: {kind: figures(part, *k) for kind, part in parts["test"].items()} for k in rows}
    known = parts["test"]["known"][0][2]
    per = len(known) // len(speeds)
    by_speed = {
        speed: figures([(model.classes, parts["test"]["known"][0][1], known[i * per : (i + 1) * per])], *best)
        for i, speed in enumerate(speeds)
    }
    cost = filter_cost_us(list(model.classes), model.false_flag_rate, *best)
    print(f"chosen: switch {best[0]}, detection {best[1] or 'off'}; on the reported walks (seeds {a.seeds}):")
    for (s, d), kinds in reported.items():
        for kind, f in kinds.items():
            print(f"  switch {s}, detection {d or 'off'}, {kind} walks: {summary(f)}")
    for speed, f in by_speed.items():
        print(f"  chosen, known walks at speed {speed}: {summary(f)}")
    real_out: dict[str, Any] = {}
    if a.real:  # the same rule, on the real data's inner folds only; reported on its outer folds
        real_val = {k: figures(parts["real"]["val"]["known"], *k) for k in grid}
        for (s, d), f in real_val.items():
            print(f"real ({a.real}), inner folds, switch {s}, detection {d or 'off'}: {summary(f)}")
        real_steady = [k for k in grid if real_val[k]["false_changes_per_100_steps"] <= MAX_FALSE_CHANGES]
        real_best = max(real_steady or grid, key=lambda k: rank_of({"real": real_val[k]}))
        real_rows = dict.fromkeys([real_best, (real_best[0], None), best, before])
        on_real = {k: figures(parts["real"]["test"]["known"], *k) for k in real_rows}
        print(f"chosen on {a.real}'s inner folds: switch {real_best[0]}, detection {real_best[1] or 'off'}; "
              "on its outer folds (held-out runs chained):")  # fmt: skip
        for (s, d), f in on_real.items():
            print(f"  switch {s}, detection {d or 'off'}: {summary(f)}")
        real_out = {"data": a.real, "switch_probability": real_best[0], "detection": real_best[1]}
        real_out |= {"validation": {setting_name(k): v for k, v in real_val.items()}}
        real_out |= {"reported": {setting_name(k): v for k, v in on_real.items()}}
    print(f"filter cost per step: {cost:.2f} us (median)")
    label = {k: setting_name(k) for k in [*grid, *rows]}
    out: dict[str, Any] = {"validation": {label[k]: v for k, v in on_val.items()}}
    out |= {"switch_probability": best[0], "detection": best[1], "max_false_changes": MAX_FALSE_CHANGES}
    out |= {"steady_on_validation": [label[k] for k in steady], "reported": {label[k]: v for k, v in reported.items()}}
    out |= {"reported_known_by_speed": by_speed, "filter_us_median": cost, "val_seeds": a.val_seeds}
    out |= {"seeds": a.seeds, "speeds": speeds, "steps_per_terrain": a.steps}
    if real_out:
        out["real_heldout_runs_chained"] = real_out
    write_json(a.json, out)


if __name__ == "__main__":
    main()
