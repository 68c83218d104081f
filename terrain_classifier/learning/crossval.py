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

from ..data.datasets import Examples, load_steps
from .config import ExperimentConfig
from .network import TerrainModel
from .protocols import PARTITION_FOLD_SEED, label_fraction_split, partition_examples, time_blocks
from .zoo import ModelChoice, fit_predict


@dataclass
class FoldOutcome:
    accuracy: float
    y_true: list[str]
    y_pred: list[str]
    seconds: float
    model: TerrainModel | None = None
    test_index: np.ndarray | None = None


def load_protocol(paths: list[str | Path], exp: ExperimentConfig, protocol: str, folds: int) -> Examples:
    """The examples of a protocol: the node's steps (grouped by recording or time block), or partitions."""
    if protocol == "partition":
        return partition_examples(paths, exp.spec, label_topic=exp.data.label_topic)
    if protocol != "grouped":
        raise ValueError(f"unknown protocol {protocol!r}; known: grouped, partition")
    return time_blocks(load_steps(paths, exp.spec, exp.segmentation, exp.data.label_topic), folds)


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


def cross_validate(
    choices: list[ModelChoice],
    examples: Examples,
    folds: list[tuple[np.ndarray, np.ndarray]],
    channels: tuple[str, ...],
    seed: int,
    progress: bool = True,
    on_model: Callable[[str, dict[str, Any]], None] | None = None,
) -> tuple[dict[str, dict[str, Any]], dict[str, list[FoldOutcome]]]:
    """Every model on the same folds (fold k trains with seed + k); figures per model and the outcomes."""
    from tqdm import tqdm

    figures: dict[str, dict[str, Any]] = {}
    outcomes: dict[str, list[FoldOutcome]] = {}
    jobs = [(c, k) for c in choices for k in range(len(folds))]
    bar = tqdm(jobs, desc="evaluate", unit="fold", disable=not progress, leave=False)
    for choice, k in bar:
        bar.set_postfix(model=choice.name, fold=k + 1)
        tr, te = folds[k]
        outcomes.setdefault(choice.name, []).append(run_fold(choice, examples, tr, te, channels, seed + k))
        if k == len(folds) - 1:
            figures[choice.name] = summarize(outcomes[choice.name], examples.classes)
            if on_model is not None:
                on_model(choice.name, figures[choice.name])
    bar.close()
    return figures, outcomes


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


def fraction_split(
    examples: Examples, fraction: float, seed: int, exp: ExperimentConfig, progress: bool = False
) -> tuple[dict[str, float], tuple[int, int, int]]:
    """One random split at one labelled fraction: each arm's accuracy on the predicting data."""
    from .semi import PredictorConfig, pretrain
    from .training import fit

    tr, va, pred = label_fraction_split(examples.groups, [str(lab) for lab in examples.labels], fraction, seed)
    exp = replace(exp, fit=replace(exp.fit, seed=seed))
    predictor = pretrain(examples.subset(pred).unlabelled(), exp, PredictorConfig.for_experiment(exp), False).predictor
    test = examples.subset(pred)
    truth = np.asarray(test.labels)
    train, val = examples.subset(tr), examples.subset(va)
    acc = {}
    for arm, mode in zip(ARMS, ("supervised", "fe", "fe-ft")):
        pre = None if mode == "supervised" else predictor
        model = fit(train, exp, val=val, classes=examples.classes, predictor=pre, mode=mode, progress=False).model
        guess = np.asarray(model.classes)[model.predict_proba(test.columns(model.channels)).argmax(1)]
        acc[arm] = float(np.mean(guess == truth))
    return acc, (len(tr), len(va), len(pred))


def label_fraction_experiment(
    examples: Examples,
    fractions: list[float],
    repeats: int,
    exp: ExperimentConfig,
    seed: int = 0,
    progress: bool = True,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Supervised-only, FE and FE+FT at each labelled fraction, ``repeats`` random splits each.

    The groups are the recordings; a class with fewer than 5 recordings has them cut into 5 time blocks."""
    from tqdm import tqdm

    grouped = time_blocks(examples, 5)
    rows = []
    bar = tqdm(total=len(fractions) * repeats, desc="label fractions", unit="split", disable=not progress, leave=False)
    for fraction in fractions:
        runs = [fraction_split(grouped, fraction, seed + 1000 * r, exp) for r in range(repeats)]
        bar.update(repeats)
        row: dict[str, Any] = {"fraction": fraction}
        for arm in ARMS:
            values = [acc[arm] for acc, _ in runs]
            row[arm] = mean_sd(values) | {"runs": values}
        n_train, n_val, n_test = runs[0][1]
        row["steps"] = {"train": n_train, "val": n_val, "test": n_test}
        rows.append(row)
        if on_row is not None:
            on_row(row)
    bar.close()
    return rows
