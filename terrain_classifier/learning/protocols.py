"""Evaluation protocols: each makes examples (x, y, groups) and the folds over them.

- ``grouped`` (default, the honest one): examples are the steps the node cuts; folds are
  stratified and grouped by recording, so a recording never sits on both sides of a split. A class
  with fewer recordings than folds has its recordings cut into ``folds`` time blocks (each block a
  group), which the protocol notes report.
- ``partition`` (the published protocol of the Vulpi/BorealTC papers, for comparison): each
  recording is cut into non-overlapping ``partition_s`` partitions (tail dropped), the partitions
  are split by a shuffled stratified k-fold (seed 21), and each partition gives windows of
  ``window_s``; the stride is set per class so that every class has about as many windows as the
  class with the fewest partitions has at a ``stride_s`` stride ("homogeneous"), on the test folds
  too. Partitions of one run fall on both sides of a split, so this protocol is optimistic.
- label fractions (semi-supervised): per class a few recordings labelled, the rest the predicting
  data (:func:`label_fraction_split`).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core.inputs import InputSpec
from ..data.bags import BagError, find_bags, read_label_track
from ..data.datasets import Examples, LoadReport, fuse_bag, off_clock_reason, off_rate_reason

PROTOCOLS = ("grouped", "partition")
PARTITION_FOLD_SEED = 21  # the published protocol's


def time_blocks(examples: Examples, folds: int) -> Examples:
    """Groups by recording; a class with fewer recordings than ``folds`` has them cut into time blocks."""
    recs_of: dict[str, set[str]] = {}
    for rec, lab in zip(examples.recordings, examples.labels):
        recs_of.setdefault(str(lab), set()).add(rec)
    span: dict[str, tuple[float, float]] = {}
    for rec, (start, end) in zip(examples.recordings, examples.spans):
        a, b = span.get(rec, (np.inf, -np.inf))
        span[rec] = (min(a, start), max(b, end))
    few = {lab for lab, recs in recs_of.items() if len(recs) < folds}
    notes = [
        f"class {lab} has {len(recs_of[lab])} recording(s) for {folds} folds: "
        f"each of its recordings is cut into {folds} time blocks, held out block by block"
        for lab in sorted(few)
    ]
    groups = []
    for rec, lab, (start, _) in zip(examples.recordings, examples.labels, examples.spans):
        if str(lab) in few:
            a, b = span[rec]
            groups.append(f"{rec}#block{min(int(folds * (start - a) / max(b - a, 1e-9)), folds - 1)}")
        else:
            groups.append(rec)
    return replace(examples, groups=groups, protocol="grouped", notes=examples.notes + notes)


def _partitions(
    paths: list[str | Path], spec: InputSpec, partition_s: float, label_topic: str | None, report: LoadReport
) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(partition id, label, stamps, samples) of every whole ``partition_s`` partition of every bag."""
    parts = []
    for bag, label in find_bags(list(paths)):
        try:
            if label is None:
                track = read_label_track(bag, label_topic) if label_topic else None
                if track is None or len(set(track.labels)) != 1:
                    raise BagError(f"{bag}: the partition protocol needs one label per bag (labels.yaml)")
                label = track.labels[0]
            ts, xs, fuser = fuse_bag(bag, spec, report.damaged_messages)
        except BagError as e:
            report.skipped_bags[str(bag)] = str(e)
            continue
        report.dropped_samples.update(fuser.dropped)
        rate = off_rate_reason(bag, fuser, spec)
        if rate:  # kept, and said, as the grouped loader does
            report.off_rate_bags[str(bag)] = rate
        n = int((ts[-1] - ts[0]) // partition_s) if len(ts) else 0
        if n == 0:  # gave nothing: a reported skip, not a bag left out without a word
            span = f"{ts[-1] - ts[0]:.2f} s of samples" if len(ts) else "no sample fused"
            report.skipped_bags[str(bag)] = f"{bag}: {span}, shorter than one {partition_s:g} s partition" + (
                off_clock_reason(fuser, spec)
            )
        for i in range(n):
            lo = ts[0] + i * partition_s
            m = (ts >= lo) & (ts < lo + partition_s)
            parts.append((f"{bag}#p{i}", label, ts[m], xs[m]))
    return parts


def partition_examples(
    paths: list[str | Path],
    spec: InputSpec,
    partition_s: float = 5.0,
    window_s: float = 1.7,
    stride_s: float = 0.1,
    label_topic: str | None = None,
) -> Examples:
    """Windows of the partition protocol; each window's group is its partition."""
    out = Examples.empty(spec.channels)
    parts = _partitions(paths, spec, partition_s, label_topic, out.report)
    if not parts:
        raise ValueError("no partitions: the recordings are shorter than one partition (or none could be read)")
    count = Counter(p[1] for p in parts)
    per_partition_max = int(round((partition_s - window_s) / stride_s)) + 1
    fewest = min(count.values())
    n_windows = {c: max(1, int(round(per_partition_max * fewest / n))) for c, n in count.items()}
    for pid, label, ts, xs in parts:
        starts = np.linspace(ts[0], ts[0] + partition_s - window_s, n_windows[label])
        for s in starts if n_windows[label] > 1 else [ts[0]]:
            m = (ts >= s) & (ts < s + window_s)
            if m.sum() >= 2:
                out.append(xs[m], label, pid.rsplit("#", 1)[0], (float(s), float(s + window_s)), group=pid)
    out.protocol = "partition"
    out.notes.append(
        f"{len(parts)} partitions of {partition_s:g} s ({dict(sorted(count.items()))}), windows of {window_s:g} s; "
        f"windows per partition {dict(sorted(n_windows.items()))} (homogeneous); partitions of one run "
        "fall on both sides of a split (optimistic)"
    )
    return out


def make_folds(examples: Examples, k: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(train, test) example indices per fold; a group lies wholly on one side.

    The partition protocol folds its partitions with a stratified k-fold; every other protocol folds
    the examples with a stratified group k-fold."""
    from sklearn.model_selection import StratifiedGroupKFold

    groups = np.asarray(examples.groups)
    if examples.protocol == "partition":
        return folds_over_groups(examples, k, seed)
    n_groups = len(set(examples.groups))
    if n_groups < k:
        raise ValueError(f"{k} folds need at least {k} recordings (or time blocks); found {n_groups}")
    counts = Counter(map(str, examples.labels))
    if min(counts.values()) < k:  # a stratified fold needs every class in every fold
        cls, n = min(counts.items(), key=lambda kv: kv[1])
        raise ValueError(f"{k} folds need at least {k} steps of every class; {cls} has {n}: use --folds {n} or fewer")
    sgkf = StratifiedGroupKFold(n_splits=k, shuffle=True, random_state=seed)
    return [(np.asarray(a), np.asarray(b)) for a, b in sgkf.split(np.zeros(len(groups)), examples.labels, groups)]


def folds_over_groups(examples: Examples, k: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(train, test) example indices of a shuffled stratified k-fold over the groups themselves (each
    group's class its stratum): every seed its own split, where a group k-fold only breaks ties."""
    from sklearn.model_selection import StratifiedKFold

    groups = np.asarray(examples.groups)
    uniq = sorted(set(examples.groups))
    first = dict(zip(examples.groups, examples.labels))
    skf = StratifiedKFold(n_splits=k, shuffle=True, random_state=seed)
    out = []
    for _, te in skf.split(np.zeros(len(uniq)), [first[g] for g in uniq]):
        mask = np.isin(groups, [uniq[i] for i in te])
        out.append((np.flatnonzero(~mask), np.flatnonzero(mask)))
    return out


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
