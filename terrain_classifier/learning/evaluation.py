"""k-fold cross-validation in the paper's table format: RNNs and baselines on the same folds.

Two protocols:
- ``grouped`` (default, the honest one): examples are the steps the node would cut; folds are
  stratified and grouped by recording, so a recording never sits on both sides of a split. A
  class with fewer recordings than folds has its recordings cut into ``folds`` time blocks (each
  block a group), which is reported in the protocol notes;
- ``partition`` (the published protocol of the Vulpi/BorealTC papers, for comparison): each
  recording is cut into non-overlapping ``partition_s`` partitions (tail dropped), the partitions
  are split by a shuffled stratified k-fold (seed 21), and each partition gives windows of
  ``window_s``; the stride is set per class so that every class has about as many windows as the
  class with the fewest partitions has at a ``stride_s`` stride ("homogeneous"), on the test folds
  too. Partitions of one run fall on both sides of a split, so this protocol is optimistic.
Model selection (early stopping, SVM C) uses the training folds only.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..core.fusion import Fuser
from ..core.inputs import InputSpec
from ..core.model import NetConfig, TerrainModel
from ..core.segmentation import SegmentationConfig
from ..data.bags import BagError, find_bags, read_label_track
from ..data.datasets import Step, StepSet, source_messages
from .training import FitConfig, fit

PROTOCOLS = ("grouped", "partition")


@dataclass
class Dataset:
    """Examples for cross-validation, each with the group that must not straddle a split."""

    examples: list[np.ndarray]  # (T, spec channels)
    labels: list[str]
    groups: list[str]
    protocol: str
    notes: list[str] = field(default_factory=list)
    partition_split: bool = False  # folds over groups with StratifiedKFold (partition protocol)

    @property
    def classes(self) -> list[str]:
        return sorted(set(self.labels))


def grouped_dataset(data: StepSet, folds: int) -> Dataset:
    """Steps grouped by recording; classes with fewer recordings than folds are cut in time blocks."""
    labels = [str(s.label) for s in data.steps]
    recs_of: dict[str, set[str]] = {}
    for s, lab in zip(data.steps, labels):
        recs_of.setdefault(lab, set()).add(s.recording)
    span: dict[str, tuple[float, float]] = {}
    for s in data.steps:
        a, b = span.get(s.recording, (np.inf, -np.inf))
        span[s.recording] = (min(a, s.start), max(b, s.end))
    groups, notes = [], []
    for lab in sorted(recs_of):
        if len(recs_of[lab]) < folds:
            notes.append(
                f"class {lab} has {len(recs_of[lab])} recording(s) for {folds} folds: "
                f"each of its recordings is cut into {folds} time blocks, held out block by block"
            )
    for s, lab in zip(data.steps, labels):
        if len(recs_of[lab]) < folds:
            a, b = span[s.recording]
            block = min(int(folds * (s.start - a) / max(b - a, 1e-9)), folds - 1)
            groups.append(f"{s.recording}#block{block}")
        else:
            groups.append(s.recording)
    return Dataset([s.data for s in data.steps], labels, groups, "grouped", notes)


def fuse_bag(path: str | Path, spec: InputSpec) -> tuple[np.ndarray, np.ndarray, Counter[str]]:
    """All fused samples of a bag as (stamps, samples), and the fuser's drop counts."""
    fuser = Fuser(spec)
    ts, xs = [], []
    for source, stamp, values in source_messages(path, spec):
        for t, x in fuser.push(source, stamp, values):
            ts.append(t)
            xs.append(x)
    return np.asarray(ts), np.asarray(xs, dtype=np.float32).reshape(-1, len(spec.channels)), fuser.dropped


def partition_dataset(
    paths: list[str | Path],
    spec: InputSpec,
    partition_s: float = 5.0,
    window_s: float = 1.7,
    stride_s: float = 0.1,
    label_topic: str | None = None,
) -> tuple[Dataset, StepSet]:
    """Windows of the partition protocol; each window's group is its partition."""
    parts: list[tuple[str, str, np.ndarray, np.ndarray]] = []  # (partition id, label, stamps, samples)
    report = StepSet()
    for bag, label in find_bags(list(paths)):
        try:
            if label is None:
                track = read_label_track(bag, label_topic) if label_topic else None
                if track is None or len(set(track.labels)) != 1:
                    raise BagError(f"{bag}: the partition protocol needs one label per bag (labels.yaml)")
                label = track.labels[0]
            ts, xs, dropped = fuse_bag(bag, spec)
        except BagError as e:
            report.skipped_bags[str(bag)] = str(e)
            continue
        report.dropped_samples.update(dropped)
        if len(ts) == 0:
            continue
        for i in range(int((ts[-1] - ts[0]) // partition_s)):
            lo = ts[0] + i * partition_s
            m = (ts >= lo) & (ts < lo + partition_s)
            parts.append((f"{bag}#p{i}", label, ts[m], xs[m]))
    if not parts:
        raise ValueError("no partitions: the recordings are shorter than one partition")
    count = Counter(p[1] for p in parts)
    per_partition_max = int(round((partition_s - window_s) / stride_s)) + 1
    fewest = min(count.values())
    n_windows = {c: max(1, int(round(per_partition_max * fewest / n))) for c, n in count.items()}
    examples, labels, groups = [], [], []
    for pid, label, ts, xs in parts:
        starts = np.linspace(ts[0], ts[0] + partition_s - window_s, n_windows[label])
        for s in starts if n_windows[label] > 1 else [ts[0]]:
            w = xs[(ts >= s) & (ts < s + window_s)]
            if len(w) >= 2:
                examples.append(w)
                labels.append(label)
                groups.append(pid)
    notes = [
        f"{len(parts)} partitions of {partition_s:g} s ({dict(sorted(count.items()))}), windows of {window_s:g} s; "
        f"windows per partition {dict(sorted(n_windows.items()))} (homogeneous); partitions of one run "
        "fall on both sides of a split (optimistic)"
    ]
    return Dataset(examples, labels, groups, "partition", notes, partition_split=True), report


def make_folds(ds: Dataset, k: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(train, test) example indices per fold; a group lies wholly on one side."""
    from sklearn.model_selection import StratifiedGroupKFold, StratifiedKFold

    groups = np.asarray(ds.groups)
    if ds.partition_split:
        uniq = sorted(set(ds.groups))
        first = {g: lab for g, lab in zip(ds.groups, ds.labels)}
        skf = StratifiedKFold(n_splits=k, shuffle=True, random_state=seed)
        out = []
        for _, te in skf.split(np.zeros(len(uniq)), [first[g] for g in uniq]):
            test_groups = {uniq[i] for i in te}
            mask = np.array([g in test_groups for g in groups])
            out.append((np.flatnonzero(~mask), np.flatnonzero(mask)))
        return out
    n_groups = len(set(ds.groups))
    if n_groups < k:
        raise ValueError(f"{k} folds need at least {k} recordings (or time blocks); found {n_groups}")
    sgkf = StratifiedGroupKFold(n_splits=k, shuffle=True, random_state=seed)
    return [(np.asarray(a), np.asarray(b)) for a, b in sgkf.split(np.zeros(len(groups)), ds.labels, groups)]


# --- models -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class ModelChoice:
    """One model of a comparison: an RNN (net + fit settings) or a baseline on fixed features."""

    name: str
    kind: str  # "rnn", "svm", "mlp"
    features: str = ""  # for svm/mlp: fft, psd, stats
    net: NetConfig | None = None
    fit: FitConfig | None = None


BASELINES = {
    "fft_svm": ModelChoice("fft_svm", "svm", "fft"),
    "fft_mlp": ModelChoice("fft_mlp", "mlp", "fft"),
    "stats_svm": ModelChoice("stats_svm", "svm", "stats"),
    "psd_svm": ModelChoice("psd_svm", "svm", "psd"),
}


def paper_grid(net: NetConfig, fit_cfg: FitConfig) -> list[ModelChoice]:
    """The paper's grid: GRU and LSTM at 50, 100, 350 units, without and with L2, and RNN+FCL."""
    out = []
    for cell in ("gru", "lstm"):
        for hidden in (50, 100, 350):
            for l2 in (0.0, 0.005):
                n = replace(net, cell=cell, hidden=hidden, fc=0)
                out.append(
                    ModelChoice(f"{cell}{hidden}{'_l2' if l2 else ''}", "rnn", net=n, fit=replace(fit_cfg, l2=l2))
                )
            n = replace(net, cell=cell, hidden=hidden, fc=100)
            out.append(ModelChoice(f"{cell}{hidden}_fcl_l2", "rnn", net=n, fit=replace(fit_cfg, l2=0.005)))
    return out


def _classical(choice: ModelChoice, seed: int) -> Any:
    from sklearn.model_selection import GridSearchCV, StratifiedKFold
    from sklearn.neural_network import MLPClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    if choice.kind == "svm":
        inner = StratifiedKFold(3, shuffle=True, random_state=seed)
        return GridSearchCV(make_pipeline(StandardScaler(), SVC()), {"svc__C": [1.0, 10.0, 100.0]}, cv=inner)
    if choice.kind == "mlp":
        mlp = MLPClassifier((100,), early_stopping=True, max_iter=500, random_state=seed)
        return make_pipeline(StandardScaler(), mlp)
    raise ValueError(f"unknown model kind {choice.kind!r}")


@dataclass
class FoldOutcome:
    accuracy: float
    y_true: list[str]
    y_pred: list[str]
    seconds: float
    model: TerrainModel | None = None
    test_index: np.ndarray | None = None


def run_fold(
    choice: ModelChoice,
    ds: Dataset,
    train: np.ndarray,
    test: np.ndarray,
    spec: InputSpec,
    seg: SegmentationConfig,
    channels: tuple[str, ...],
    seed: int,
    progress: bool = False,
) -> FoldOutcome:
    started = time.perf_counter()
    cols = [spec.channels.index(c) for c in channels]
    y_true = [ds.labels[i] for i in test]
    if choice.kind == "rnn":
        assert choice.net is not None and choice.fit is not None
        steps = StepSet([Step(ds.groups[i], 0.0, 0.0, ds.examples[i], ds.labels[i]) for i in train])
        res = fit(steps, spec, seg, channels, choice.net, replace(choice.fit, seed=seed), ds.classes, progress)
        proba = res.model.predict_proba([ds.examples[i][:, cols] for i in test])
        y_pred = [res.model.classes[j] for j in proba.argmax(1)]
        model = res.model
    else:
        from .features import feature_matrix

        clf = _classical(choice, seed)
        x_train = feature_matrix([ds.examples[i][:, cols] for i in train], choice.features)
        clf.fit(x_train, [ds.labels[i] for i in train])
        y_pred = list(clf.predict(feature_matrix([ds.examples[i][:, cols] for i in test], choice.features)))
        model = None
    acc = float(np.mean(np.asarray(y_true) == np.asarray(y_pred))) if len(test) else float("nan")
    return FoldOutcome(acc, y_true, [str(p) for p in y_pred], time.perf_counter() - started, model, test)


def summarize(outcomes: list[FoldOutcome], classes: list[str]) -> dict[str, Any]:
    """The figures of one model over the folds (fractions of 1), pooled confusion and macro-F1."""
    from sklearn.metrics import confusion_matrix, f1_score

    accs = [o.accuracy for o in outcomes]
    y_true = [y for o in outcomes for y in o.y_true]
    y_pred = [y for o in outcomes for y in o.y_pred]
    return {
        "accuracy": {
            "mean": float(np.mean(accs)),
            "sd": float(np.std(accs, ddof=1)) if len(accs) > 1 else 0.0,
            "min": float(np.min(accs)),
            "max": float(np.max(accs)),
            "folds": accs,
        },
        "pooled_accuracy": float(np.mean(np.asarray(y_true) == np.asarray(y_pred))),
        "macro_f1": float(f1_score(y_true, y_pred, labels=classes, average="macro", zero_division=0)),
        "confusion": confusion_matrix(y_true, y_pred, labels=classes).tolist(),
        "classes": classes,
        "seconds": float(sum(o.seconds for o in outcomes)),
    }


def cross_validate(
    choices: list[ModelChoice],
    ds: Dataset,
    folds: list[tuple[np.ndarray, np.ndarray]],
    spec: InputSpec,
    seg: SegmentationConfig,
    channels: tuple[str, ...],
    seed: int,
    progress: bool = True,
    on_model: Callable[[str, dict[str, Any]], None] | None = None,
) -> tuple[dict[str, dict[str, Any]], dict[str, list[FoldOutcome]]]:
    """Every model on the same folds; returns figures per model and the fold outcomes."""
    from tqdm import tqdm

    figures: dict[str, dict[str, Any]] = {}
    outcomes: dict[str, list[FoldOutcome]] = {}
    jobs = [(c, k) for c in choices for k in range(len(folds))]
    bar = tqdm(jobs, desc="evaluate", unit="fold", disable=not progress, leave=False)
    for choice, k in bar:
        bar.set_postfix(model=choice.name, fold=k + 1)
        tr, te = folds[k]
        outcomes.setdefault(choice.name, []).append(run_fold(choice, ds, tr, te, spec, seg, channels, seed + k))
        if k == len(folds) - 1:
            figures[choice.name] = summarize(outcomes[choice.name], ds.classes)
            if on_model is not None:
                on_model(choice.name, figures[choice.name])
    bar.close()
    return figures, outcomes


def format_table(figures: dict[str, dict[str, Any]]) -> str:
    """The paper's table layout: Mean %, SD %, Min %, Max % over the folds, plus macro-F1."""
    lines = [f"{'model':<16} {'Mean %':>7} {'SD %':>6} {'Min %':>6} {'Max %':>6} {'macro-F1':>8}"]
    for name, f in figures.items():
        a = f["accuracy"]
        lines.append(
            f"{name:<16} {100 * a['mean']:7.2f} {100 * a['sd']:6.2f} {100 * a['min']:6.2f} "
            f"{100 * a['max']:6.2f} {f['macro_f1']:8.3f}"
        )
    return "\n".join(lines)


# --- semi-supervised: the label-fraction protocol ----------------------------------------------


def label_fraction_split(
    groups: list[str], labels: list[str], fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices (train, val, predicting) for labelled fraction ``fraction``, grouped by recording.

    Per class, about 2 x fraction of its recordings (at least two) are the classifying data, split
    2-fold into train and validation; the rest is the predicting data: unlabelled for pretraining,
    and the test set.
    """
    if not 0 < fraction < 0.5:
        raise ValueError(f"a label fraction must lie in (0, 0.5), not {fraction}")
    rng = np.random.default_rng(seed)
    recs: dict[str, list[str]] = {}
    for g, lab in zip(groups, labels):
        if g not in recs.setdefault(lab, []):
            recs[lab].append(g)
    train_g, val_g = set(), set()
    for lab in sorted(recs):
        r = sorted(recs[lab])
        if len(r) < 3:
            raise ValueError(f"class {lab} has {len(r)} recordings; the protocol needs 3 (train, val, test)")
        rng.shuffle(r)
        n = min(max(2, int(round(2 * fraction * len(r)))), len(r) - 1)
        train_g.update(r[: (n + 1) // 2])
        val_g.update(r[(n + 1) // 2 : n])
    g = np.asarray(groups)
    train = np.flatnonzero(np.isin(g, list(train_g)))
    val = np.flatnonzero(np.isin(g, list(val_g)))
    pred = np.flatnonzero(~np.isin(g, list(train_g | val_g)))
    return train, val, pred


def label_fraction_experiment(
    data: StepSet,
    fractions: list[float],
    repeats: int,
    spec: InputSpec,
    seg: SegmentationConfig,
    channels: tuple[str, ...],
    net: NetConfig,
    fit_cfg: FitConfig,
    predictor_cfg: Any,
    seed: int = 0,
    progress: bool = True,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Supervised-only, FE and FE+FT at each labelled fraction, ``repeats`` random splits each."""
    from tqdm import tqdm

    from .semi import pretrain

    classes = sorted({str(s.label) for s in data.steps})
    # recordings are the groups; a class with fewer than 5 recordings has them cut into 5 time blocks
    grouped = grouped_dataset(data, 5)
    groups, labels = grouped.groups, grouped.labels
    cols = [spec.channels.index(c) for c in channels]
    rows = []
    jobs = [(f, r) for f in fractions for r in range(repeats)]
    acc: dict[tuple[float, str], list[float]] = {}
    sizes: dict[float, list[tuple[int, int, int]]] = {}
    bar = tqdm(jobs, desc="label fractions", unit="split", disable=not progress, leave=False)
    for fraction, r in bar:
        split_seed = seed + 1000 * r
        tr, va, pred = label_fraction_split(groups, labels, fraction, split_seed)
        sizes.setdefault(fraction, []).append((len(tr), len(va), len(pred)))
        sub = lambda idx: StepSet([data.steps[i] for i in idx])  # noqa: E731
        test_x = [data.steps[i].data[:, cols] for i in pred]
        test_y = np.array([labels[i] for i in pred])
        cfg = replace(fit_cfg, seed=split_seed)
        unlabelled = StepSet([replace(data.steps[i], label=None) for i in pred])
        predictor = pretrain(unlabelled, spec, seg, channels, predictor_cfg, cfg, progress=False).predictor
        for name, kwargs in (
            ("supervised", {}),
            ("fe", {"predictor": predictor, "mode": "fe"}),
            ("fe_ft", {"predictor": predictor, "mode": "fe-ft"}),
        ):
            model = fit(sub(tr), spec, seg, channels, net, cfg, classes, False, val_data=sub(va), **kwargs).model
            p = np.asarray(model.classes)[model.predict_proba(test_x).argmax(1)]
            acc.setdefault((fraction, name), []).append(float(np.mean(p == test_y)))
        if r == repeats - 1:
            row: dict[str, Any] = {"fraction": fraction}
            for name in ("supervised", "fe", "fe_ft"):
                v = acc[(fraction, name)]
                row[name] = {
                    "mean": float(np.mean(v)),
                    "sd": float(np.std(v, ddof=1)) if len(v) > 1 else 0.0,
                    "runs": v,
                }
            row["steps"] = {"train": sizes[fraction][0][0], "val": sizes[fraction][0][1], "test": sizes[fraction][0][2]}
            rows.append(row)
            if on_row is not None:
                on_row(row)
    bar.close()
    return rows


def format_fraction_table(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'labels %':>8} {'supervised %':>14} {'FE %':>14} {'FE+FT %':>14}"]
    for r in rows:
        cells = [f"{100 * r[k]['mean']:6.2f} +/- {100 * r[k]['sd']:4.1f}" for k in ("supervised", "fe", "fe_ft")]
        lines.append(f"{100 * r['fraction']:8.1f} " + " ".join(f"{c:>14}" for c in cells))
    return "\n".join(lines)
