"""Cross-validation: every model of a run trained and tested on the same folds, and the
label-fraction experiment (supervised-only, FE and FE+FT on the same splits).

Model selection (early stopping, the SVM's C) only ever sees the training folds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..data.bags import find_bags
from ..data.datasets import Examples, bags_steps, examples_from_json, examples_to_json, load_steps, merge_examples
from .config import ExperimentConfig
from .network import TerrainModel
from .protocols import PARTITION_FOLD_SEED, label_fraction_split, partition_examples, time_blocks
from .tasks import RaySettings, RunReport, Shared, Task, TaskCache, TaskOutcome, fingerprint, ray_slots, run_tasks
from .zoo import ModelChoice, fit_predict


@dataclass
class FoldOutcome:
    accuracy: float
    y_true: list[str]
    y_pred: list[str]
    seconds: float
    model: TerrainModel | None = None
    test_index: np.ndarray | None = None


def load_protocol(
    paths: list[str | Path],
    exp: ExperimentConfig,
    protocol: str,
    folds: int,
    ray: RaySettings | None = None,
    cache: TaskCache | None = None,
) -> Examples:
    """The examples of a protocol: the node's steps (grouped by recording or time block), or
    partitions. With ``ray`` or ``cache`` each bag of the grouped protocol is a task of its own."""
    if protocol == "partition":
        if exp.segmentation.mode != "fixed":  # its windows are not the steps the node cuts
            raise ValueError(
                f"--protocol partition cuts fixed 1.7 s windows (the published protocol of wheeled robots' "
                f"data), but robot {exp.spec.robot} cuts its steps at foot contacts (segmentation.mode "
                f"{exp.segmentation.mode}), so its node never sees such windows: use --protocol grouped"
            )
        return partition_examples(paths, exp.spec, label_topic=exp.data.label_topic)
    if protocol != "grouped":
        raise ValueError(f"unknown protocol {protocol!r}; known: grouped, partition")
    if ray is None and cache is None:
        steps = load_steps(paths, exp.spec, exp.segmentation, exp.data.label_topic)
    else:
        steps = _load_steps_as_tasks(paths, exp, ray, cache)
    return time_blocks(steps, folds)


def _file_stamp(path: Path) -> list[Any]:
    """Name, size and modification time of a bag's files: a changed bag is loaded again."""
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    return [[str(f), f.stat().st_size, f.stat().st_mtime_ns] for f in files]


def _load_steps_as_tasks(
    paths: list[str | Path], exp: ExperimentConfig, ray: RaySettings | None, cache: TaskCache | None
) -> Examples:
    """Every bag's steps, each bag cached under its own key; on Ray the bags not in the cache load in
    chunks, about four per worker (288 bags of 6 steps: 19.3 s as one task each, 17.3 s in 24 chunks)."""
    from dataclasses import asdict

    bags = find_bags(list(paths))
    keys = [{"task": "bag", "files": _file_stamp(Path(bag).resolve()), "label": label, "spec": exp.spec.to_dict(),
             "segmentation": asdict(exp.segmentation), "label_topic": exp.data.label_topic}
            for bag, label in bags]  # fmt: skip
    parts: dict[int, Examples] = {}
    for i, key in enumerate(keys):
        entry = cache.get(key) if cache is not None else None
        if entry is not None:
            parts[i] = examples_from_json(entry["value"])
    todo = [i for i in range(len(bags)) if i not in parts]
    chunks = [list(c) for c in np.array_split(todo, _load_chunks(len(todo), ray)) if len(c)]
    spec, seg, topic = exp.spec, exp.segmentation, exp.data.label_topic
    tasks = {f"load {bags[c[0]][0]}" + (f" (+{len(c) - 1} bags)" if len(c) > 1 else ""): c for c in chunks}

    def done(o: TaskOutcome) -> None:
        for i, part in zip(tasks[o.name], o.value if o.ok else []):
            parts[i] = part
            if cache is not None:
                cache.put(keys[i], f"load {bags[i][0]}", examples_to_json(part), o.seconds / len(tasks[o.name]))

    run = run_tasks(
        [Task(name, bags_steps, ([bags[i] for i in c], spec, seg, topic), torch=False) for name, c in tasks.items()],
        ray,
        None,
        progress=False,
        on_done=done,
    )
    steps = merge_examples(exp.spec.channels, [parts[i] for i in sorted(parts)])
    for name in run.failed:  # a bug, not a bad bag (those are skipped inside): its bags reported as skipped
        for i in tasks[name]:
            steps.report.skipped_bags[str(bags[i][0])] = run.outcomes[name].error
    return steps


def _load_chunks(n: int, ray: RaySettings | None) -> int:
    """How many tasks load ``n`` bags: one each serially (the finest resume), else about four per
    worker of the Ray cluster."""
    if ray is None or n == 0:
        return max(n, 1)
    return min(n, 4 * ray_slots(ray))


def _recording_key(bag: str | Path) -> tuple[Any, ...]:
    """What makes two bags one recording: the same folder, or the same files of the same sizes (a copy)."""
    path = Path(bag).resolve()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    return tuple((p.name, p.stat().st_size) for p in files)


def check_apart(data: list[str | Path], test: list[str | Path]) -> None:
    """A recording is trained on or tested on, never both: ValueError naming the first in both (the
    same bag, or a copy of its files)."""
    train_bags = {_recording_key(b): b for b, _ in find_bags(list(data))}
    both = [(b, train_bags[_recording_key(b)]) for b, _ in find_bags(list(test)) if _recording_key(b) in train_bags]
    if both:
        bag, other = both[0]
        raise ValueError(
            f"--test {bag} is recording {other} of DATA ({len(both)} recording(s) in both): a recording is trained "
            "on or tested on, never both"
        )


def held_out(
    data: list[str | Path], test_bags: list[str | Path], exp: ExperimentConfig
) -> tuple[Examples, list[tuple[np.ndarray, np.ndarray]]]:
    """DATA's steps then TEST's, as the node cuts them, and the one split between them (``terrain
    evaluate --test``, ``terrain tune --test``); checked apart (:func:`check_apart`) first."""
    check_apart(data, test_bags)
    train = load_steps(list(data), exp.spec, exp.segmentation, exp.data.label_topic)
    test = load_steps(list(test_bags), exp.spec, exp.segmentation, exp.data.label_topic)
    for part, what in ((train, "DATA"), (test, "TEST")):
        if not len(part):
            raise ValueError(f"{what} gives no labelled step ({part.summary()})")
    lacking = sorted(set(test.classes) - set(train.classes))
    if lacking:
        raise ValueError(f"TEST holds {', '.join(lacking)}, which DATA has no step of: no model could name it")
    examples = merge_examples(exp.spec.channels, [train, test])
    return examples, [(np.arange(len(train)), np.arange(len(train), len(examples)))]


def fold_seed(protocol: str, seed: int | None, exp: ExperimentConfig) -> int:
    """The seed of the folds: the published protocol's fixed seed unless one is given."""
    if seed is not None:
        return seed
    return PARTITION_FOLD_SEED if protocol == "partition" else exp.fit.seed


def run_fold(
    choice: ModelChoice, examples: Examples, train: np.ndarray, test: np.ndarray, channels: tuple[str, ...], seed: int
) -> FoldOutcome:
    started = time.perf_counter()
    tested = examples.subset(test)
    y_pred, model = fit_predict(choice, examples.subset(train), tested, channels, examples.classes, seed)
    y_true = [str(lab) for lab in tested.labels]
    acc = float(np.mean(np.asarray(y_true) == np.asarray(y_pred))) if len(test) else float("nan")
    return FoldOutcome(acc, y_true, y_pred, time.perf_counter() - started, model, test)


def summarize(outcomes: list[FoldOutcome], classes: list[str]) -> dict[str, Any]:
    """The figures of one model over the folds (fractions of 1), pooled confusion and macro-F1."""
    from sklearn.metrics import confusion_matrix, f1_score

    accs = [o.accuracy for o in outcomes]
    y_true = [y for o in outcomes for y in o.y_true]
    y_pred = [y for o in outcomes for y in o.y_pred]
    return {
        "accuracy": mean_sd(accs) | {"min": float(np.min(accs)), "max": float(np.max(accs)), "folds": accs},
        "pooled_accuracy": float(np.mean(np.asarray(y_true) == np.asarray(y_pred))),
        "macro_f1": float(f1_score(y_true, y_pred, labels=classes, average="macro", zero_division=0)),
        "confusion": confusion_matrix(y_true, y_pred, labels=classes).tolist(),
        "classes": classes,
        "seconds": float(sum(o.seconds for o in outcomes)),
    }


def mean_sd(values: list[float]) -> dict[str, float]:
    """Mean and sample SD (0 for one value) of run figures."""
    return {"mean": float(np.mean(values)), "sd": float(np.std(values, ddof=1)) if len(values) > 1 else 0.0}


def _fold_json(o: FoldOutcome) -> dict[str, Any]:
    return {"accuracy": o.accuracy, "y_true": o.y_true, "y_pred": o.y_pred, "seconds": o.seconds}


def _fold_from_json(d: dict[str, Any]) -> FoldOutcome:
    return FoldOutcome(d["accuracy"], d["y_true"], d["y_pred"], d["seconds"])


def choice_key(choice: ModelChoice) -> dict[str, Any]:
    """What makes a model of a run what it is, for the cache."""
    return {
        "name": choice.name,
        "kind": choice.kind,
        "features": choice.features,
        "exp": choice.exp.to_dict() if choice.exp else None,
    }


def fold_tasks(
    choices: list[ModelChoice],
    examples: Examples,
    folds: list[tuple[np.ndarray, np.ndarray]],
    channels: tuple[str, ...],
    seed: int,
) -> list[Task]:
    """One task per (model, fold); fold k trains with seed + k."""
    data = Shared(examples)
    digest = fingerprint(examples.x, examples.labels, examples.groups, list(channels))
    tasks = []
    for choice in choices:
        for k, (tr, te) in enumerate(folds):
            key = {"task": "fold", "data": digest, "model": choice_key(choice), "fold": k,
                   "split": fingerprint(tr, te), "seed": seed + k}  # fmt: skip
            args = (choice, data, tr, te, channels, seed + k)
            tasks.append(
                Task(f"{choice.name} fold {k + 1}", run_fold, args, key, encode=_fold_json, decode=_fold_from_json)
            )
    return tasks


def cross_validate(
    choices: list[ModelChoice],
    examples: Examples,
    folds: list[tuple[np.ndarray, np.ndarray]],
    channels: tuple[str, ...],
    seed: int,
    progress: bool = True,
    on_model: Callable[[str, dict[str, Any]], None] | None = None,
    ray: RaySettings | None = None,
    cache: TaskCache | None = None,
) -> tuple[dict[str, dict[str, Any]], dict[str, list[FoldOutcome]], RunReport]:
    """Every model on the same folds (fold k trains with seed + k), serially or on Ray; figures per
    model (over the folds that did not fail; ``failed_folds`` names those), the outcomes, the run."""
    tasks = fold_tasks(choices, examples, folds, channels, seed)
    left = {c.name: len(folds) for c in choices}
    figures: dict[str, dict[str, Any]] = {}
    outcomes: dict[str, list[FoldOutcome]] = {}
    report = RunReport()

    def summarise(name: str) -> None:
        mine = [report.outcomes[t.name] for t in tasks if t.name.rsplit(" fold ", 1)[0] == name]
        done = [o.value for o in mine if o.ok]
        outcomes[name] = done
        figures[name] = summarize(done, examples.classes) if done else {"accuracy": None}
        figures[name]["failed_folds"] = [o.name for o in mine if not o.ok]
        figures[name]["fold_seconds"] = [o.seconds for o in mine if o.ok]
        if on_model is not None:
            on_model(name, figures[name])

    def on_done(o: TaskOutcome) -> None:
        report.outcomes[o.name] = o
        name = o.name.rsplit(" fold ", 1)[0]
        left[name] -= 1
        if left[name] == 0:
            summarise(name)

    run = run_tasks(tasks, ray, cache, progress, on_done)
    return {c.name: figures[c.name] for c in choices}, {c.name: outcomes[c.name] for c in choices}, run


def protocol_summary(examples: Examples, folds: int, seed: int, channels: tuple[str, ...]) -> dict[str, Any]:
    """What the JSON says of the protocol: its name, folds, examples, groups, classes, notes."""
    return {
        "name": examples.protocol,
        "folds": folds,
        "fold_seed": seed,
        "examples": len(examples),
        "groups": len(set(examples.groups)),
        "classes": examples.classes,
        "class_counts": {c: examples.labels.count(c) for c in examples.classes},
        "sensors": list(channels),
        "notes": examples.notes,
    }


# --- semi-supervised: the label-fraction experiment --------------------------------------------

ARMS = ("supervised", "fe", "fe_ft")


def _fraction_data(examples: Examples, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return label_fraction_split(examples.groups, [str(lab) for lab in examples.labels], fraction, seed)


def pretrain_task(examples: Examples, fraction: float, seed: int, exp: ExperimentConfig) -> Any:
    """The predictor of one split, pretrained on its predicting data (unlabelled)."""
    from .semi import PredictorConfig, pretrain

    _, _, pred = _fraction_data(examples, fraction, seed)
    exp = replace(exp, fit=replace(exp.fit, seed=seed))
    return pretrain(examples.subset(pred).unlabelled(), exp, PredictorConfig.for_experiment(exp), False).predictor


def arm_task(
    examples: Examples, fraction: float, seed: int, exp: ExperimentConfig, arm: str, predictor: Any = None
) -> float:
    """One arm of one split: its accuracy on the predicting data."""
    from .training import fit

    tr, va, pred = _fraction_data(examples, fraction, seed)
    exp = replace(exp, fit=replace(exp.fit, seed=seed))
    test = examples.subset(pred)
    mode = {"supervised": "supervised", "fe": "fe", "fe_ft": "fe-ft"}[arm]
    model = fit(examples.subset(tr), exp, val=examples.subset(va), classes=examples.classes, predictor=predictor,
                mode=mode, progress=False).model  # fmt: skip
    guess = np.asarray(model.classes)[model.predict_proba(test.columns(model.channels)).argmax(1)]
    return float(np.mean(guess == np.asarray(test.labels)))


def label_fraction_experiment(
    examples: Examples,
    fractions: list[float],
    repeats: int,
    exp: ExperimentConfig,
    seed: int = 0,
    progress: bool = True,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    ray: RaySettings | None = None,
    cache: TaskCache | None = None,
) -> tuple[list[dict[str, Any]], RunReport]:
    """Supervised-only, FE and FE+FT at each labelled fraction, ``repeats`` random splits each; each
    (fraction, repeat, arm) a task, FE and FE+FT after the split's pretraining (its own task).

    The groups are the recordings; a class with fewer than 5 recordings has them cut into 5 time blocks.
    Every arm trains one network (``fit.ensemble`` 1: a predictor's stack is not merged) and reads
    every band (``net.nyquist`` off: the predictor's front-end does); with ``fit.retrain_all`` every
    arm trains again on the labelled training and validation steps for the epochs its runs chose. So
    the arms are compared on equal terms. An arm whose every repeat failed has mean and SD None (the
    table says ``failed``)."""
    exp = replace(exp, net=replace(exp.net, nyquist=False), fit=replace(exp.fit, ensemble=1))
    grouped = time_blocks(examples, 5)
    data = Shared(grouped)
    digest = fingerprint(grouped.x, grouped.labels, grouped.groups)
    tasks = []
    for fraction in fractions:
        for r in range(repeats):
            s = seed + 1000 * r
            pre = f"pretrain {fraction:g} #{r + 1}"
            tasks.append(Task(pre, pretrain_task, (data, fraction, s, exp)))
            for arm in ARMS:
                key = {
                    "task": "label_fraction",
                    "data": digest,
                    "exp": exp.to_dict(),
                    "fraction": fraction,
                    "seed": s,
                    "arm": arm,
                }
                deps = () if arm == "supervised" else (pre,)
                tasks.append(Task(f"{arm} {fraction:g} #{r + 1}", arm_task, (data, fraction, s, exp, arm), key, deps))
    run = run_tasks(tasks, ray, cache, progress)
    rows = []
    for fraction in fractions:
        row: dict[str, Any] = {"fraction": fraction}
        for arm in ARMS:
            mine = [run.outcomes[f"{arm} {fraction:g} #{r + 1}"] for r in range(repeats)]
            values = [o.value for o in mine if o.ok]
            row[arm] = (mean_sd(values) if values else {"mean": None, "sd": None}) | {"runs": values}
            row[arm]["failed"] = [o.name for o in mine if not o.ok]
        n_train, n_val, n_test = (len(i) for i in _fraction_data(grouped, fraction, seed))
        row["steps"] = {"train": n_train, "val": n_val, "test": n_test}
        rows.append(row)
        if on_row is not None:
            on_row(row)
    return rows, run
