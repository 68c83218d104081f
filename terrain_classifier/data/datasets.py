"""Bags to labelled examples (steps cut by the same StepCutter the node uses, or fused samples); grouped splits.

Every step remembers its recording (the bag), so splits can keep a recording on one side only.
Problems with a bag (damaged, missing topic, no labels) skip that bag and are reported; problems
with a step (too short, too long, a gap, NaN samples) skip the step and are counted.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..core.fusion import Fuser
from ..core.inputs import InputSpec
from ..core.segmentation import SegmentationConfig, StepCutter, StepEnd
from ..core.streaming import DEFAULT_SILENT_AFTER_S
from .bags import GROUND_TRUTH_TOPIC, BagError, check_topics, find_bags, read_label_track, source_messages


@dataclass
class LoadReport:
    """What loading left out: bags skipped (with the reason), steps skipped and samples dropped (counted)."""

    skipped_steps: Counter[str] = field(default_factory=Counter)
    dropped_samples: Counter[str] = field(default_factory=Counter)
    skipped_bags: dict[str, str] = field(default_factory=dict)
    off_rate_bags: dict[str, str] = field(default_factory=dict)  # bags whose clock ticks at another rate, why
    damaged_messages: Counter[str] = field(default_factory=Counter)  # per topic: records that cannot be decoded

    def summary(self) -> list[str]:
        parts = []
        if self.skipped_steps:
            parts.append(f"skipped steps: {dict(self.skipped_steps)}")
        if self.dropped_samples:
            parts.append(f"dropped samples: {dict(self.dropped_samples)}")
        if self.skipped_bags:
            parts.append(f"skipped bags: {len(self.skipped_bags)}")
        if self.off_rate_bags:
            parts.append(f"bags at another rate than the robot file's: {len(self.off_rate_bags)}")
        if self.damaged_messages:
            parts.append(f"damaged messages (cannot be decoded, left out): {dict(self.damaged_messages)}")
        return parts


@dataclass
class Examples:
    """The one container the learning half reads: arrays, labels, and the groups a split keeps whole.

    Every protocol makes these: the steps the node cuts (a group per recording, or per time block
    of a recording), the windows of the partition protocol (a group per partition).
    """

    x: list[np.ndarray]  # (T, len(channels)) float32
    labels: list[str | None]
    groups: list[str]  # a split never puts one group on both sides
    recordings: list[str]  # the bag each example comes from
    spans: list[tuple[float, float]]  # header-stamp start and end
    channels: tuple[str, ...]  # the columns of x
    report: LoadReport = field(default_factory=LoadReport)
    protocol: str = "steps"
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.x)

    @classmethod
    def empty(cls, channels: tuple[str, ...]) -> Examples:
        return cls([], [], [], [], [], channels)

    def append(
        self, x: np.ndarray, label: str | None, recording: str, span: tuple[float, float], group: str | None = None
    ) -> None:
        """One example; its group is its recording unless given."""
        self.x.append(x)
        self.labels.append(label)
        self.groups.append(recording if group is None else group)
        self.recordings.append(recording)
        self.spans.append(span)

    @property
    def classes(self) -> list[str]:
        return sorted({lab for lab in self.labels if lab is not None})

    def columns(self, channels: tuple[str, ...] | list[str]) -> list[np.ndarray]:
        """Every example's columns for ``channels`` (the one place a channel name becomes a column)."""
        missing = [c for c in channels if c not in self.channels]
        if missing:
            raise ValueError(f"channels {missing} are not in the data (it has {list(self.channels)})")
        cols = [self.channels.index(c) for c in channels]
        return [x[:, cols] for x in self.x]

    def subset(self, index: np.ndarray | list[int]) -> Examples:
        take = lambda items: [items[i] for i in index]  # noqa: E731
        return replace(
            self,
            x=take(self.x),
            labels=take(self.labels),
            groups=take(self.groups),
            recordings=take(self.recordings),
            spans=take(self.spans),
        )

    def unlabelled(self) -> Examples:
        return replace(self, labels=[None] * len(self))

    def summary(self) -> str:
        parts = [
            f"{len(self)} examples ({self.protocol}) from {len(set(self.recordings))} bags",
            *self.report.summary(),
        ]
        return "; ".join(parts)


def cut_steps(
    path: str | Path,
    spec: InputSpec,
    seg: SegmentationConfig,
    degraded: bool = False,
    damaged: Counter[str] | None = None,
) -> tuple[list[tuple[StepEnd, np.ndarray]], StepCutter]:
    """All usable steps of one bag, with their samples, as the node would cut them (``degraded``: in
    its degraded mode, as the node and replay run by default, a silent source's channels NaN); the
    records that cannot be decoded counted in ``damaged`` (:func:`~.bags.source_messages`)."""
    check_topics(path, spec)
    cutter = StepCutter(
        spec, seg, fill_missing=degraded, silent_after_s=DEFAULT_SILENT_AFTER_S if degraded else math.inf
    )
    steps: list[tuple[StepEnd, np.ndarray]] = []
    buf: list[np.ndarray] = []
    for source, stamp, values in source_messages(path, spec, damaged):
        for closed, sample in cutter.push(source, stamp, values):
            if closed is not None:
                if closed.ok and buf:
                    steps.append((closed, np.asarray(buf, dtype=np.float32)))
                buf = []
            if sample is not None:
                buf.append(sample)
    return steps, cutter


def load_steps(
    paths: list[str | Path],
    spec: InputSpec,
    seg: SegmentationConfig,
    label_topic: str = GROUND_TRUTH_TOPIC,
    require_labels: bool = True,
    degraded: bool = False,
) -> Examples:
    """Steps of every bag under ``paths``; labels from labels.yaml, else from the label topic."""
    bags = find_bags(list(paths))
    parts = [bag_steps(b, lab, spec, seg, label_topic, require_labels, degraded) for b, lab in bags]
    return merge_examples(spec.channels, parts)


def bag_steps(
    bag: str | Path,
    file_label: str | None,
    spec: InputSpec,
    seg: SegmentationConfig,
    label_topic: str = GROUND_TRUTH_TOPIC,
    require_labels: bool = True,
    degraded: bool = False,
) -> Examples:
    """The steps of one bag (a bag that cannot be used: none, and the reason in the report)."""
    out = Examples.empty(spec.channels)
    name = str(bag)
    try:
        track = None if file_label is not None else read_label_track(bag, label_topic)
        if require_labels and file_label is None and track is None:
            raise BagError(f"{bag}: no label (not in labels.yaml, no {label_topic} topic)")
        steps, cutter = cut_steps(bag, spec, seg, degraded, out.report.damaged_messages)
    except BagError as e:
        out.report.skipped_bags[name] = str(e)
        return out
    out.report.skipped_steps.update(cutter.skipped)
    out.report.dropped_samples.update(cutter.dropped)
    rate = off_rate_reason(bag, cutter.fuser, spec)
    if rate:  # kept (its steps are what they are), and said: a model of mixed rates learns held samples
        out.report.off_rate_bags[name] = rate
    if not steps:  # a bag that gives nothing is reported as skipped, with what its samples met
        out.report.skipped_bags[name] = f"{bag}: no step cut{_why_no_step(cutter, spec)}"
        return out
    for end, data in steps:
        label = file_label if file_label is not None else (track.for_step(end.start, end.end) if track else None)
        if require_labels and label is None:
            out.report.skipped_steps["unlabelled"] += 1
            continue
        out.append(data, label, name, (end.start, end.end))
    return out


def off_rate_reason(bag: str | Path, fuser: Fuser, spec: InputSpec) -> str:
    """Why a bag whose clock source ticks at another rate than the spec's is named ('' if it does not)."""
    rate = fuser.rate_problem(spec.source(spec.clock).topic)
    return f"{bag}: {rate}: record at that rate, or give the robot file this one" if rate else ""


def off_clock_reason(fuser: Fuser, spec: InputSpec) -> str:
    """' (sources stamped off the clock's stamps, by how much)' of a bag's fusion ('' if none)."""
    topics = {s.name: s.topic for s in spec.sources}
    off = [fuser.off_clock_problem(n, topics) for n in fuser.off_clock]
    return f" ({'; '.join(off)}: every input must stamp header.stamp from one clock)" if off else ""


def _why_no_step(cutter: StepCutter, spec: InputSpec) -> str:
    """What a bag's samples met, for the bag that gave no step: sources stamped off the clock's
    stamps (core/fusion.py), else the samples dropped and steps skipped by reason."""
    off = off_clock_reason(cutter.fuser, spec)
    if off:
        return off
    parts = [f"samples dropped: {dict(cutter.dropped)}"] if cutter.dropped else []
    parts += [f"steps skipped: {dict(cutter.skipped)}"] if cutter.skipped else []
    return f" ({'; '.join(parts)})" if parts else ""


def bags_steps(
    bags: list[tuple[Path, str | None]], spec: InputSpec, seg: SegmentationConfig, label_topic: str
) -> list[Examples]:
    """:func:`bag_steps` of several bags (a loading task; this module does not import torch)."""
    return [bag_steps(bag, label, spec, seg, label_topic) for bag, label in bags]


def merge_examples(channels: tuple[str, ...], parts: list[Examples]) -> Examples:
    """Examples of several bags, in order, one report."""
    out = Examples.empty(channels)
    for part in parts:
        for x, lab, group, rec, span in zip(part.x, part.labels, part.groups, part.recordings, part.spans):
            out.append(x, lab, rec, span, group)
        out.report.skipped_steps.update(part.report.skipped_steps)
        out.report.dropped_samples.update(part.report.dropped_samples)
        out.report.skipped_bags.update(part.report.skipped_bags)
        out.report.off_rate_bags.update(part.report.off_rate_bags)
        out.report.damaged_messages.update(part.report.damaged_messages)
    return out


def examples_to_json(e: Examples) -> dict:
    """A bag's examples for the task cache (the arrays stay arrays: the cache stores them as .npz)."""
    r = e.report
    return {"x": list(e.x), "labels": e.labels, "groups": e.groups, "recordings": e.recordings,
            "spans": [list(s) for s in e.spans], "channels": list(e.channels), "skipped_steps": dict(r.skipped_steps),
            "dropped_samples": dict(r.dropped_samples), "skipped_bags": r.skipped_bags,
            "off_rate_bags": r.off_rate_bags, "damaged_messages": dict(r.damaged_messages)}  # fmt: skip


def examples_from_json(d: dict) -> Examples:
    report = LoadReport(
        Counter(d["skipped_steps"]),
        Counter(d["dropped_samples"]),
        dict(d["skipped_bags"]),
        dict(d["off_rate_bags"]),
        Counter(d.get("damaged_messages", {})),
    )
    spans = [(float(a), float(b)) for a, b in d["spans"]]
    return Examples(list(d["x"]), d["labels"], d["groups"], d["recordings"], spans, tuple(d["channels"]), report)


def fuse_bag(
    path: str | Path, spec: InputSpec, damaged: Counter[str] | None = None
) -> tuple[np.ndarray, np.ndarray, Fuser]:
    """All fused samples of a bag as (stamps, samples), and the fuser (its drop, off-clock and rate
    figures); the records that cannot be decoded counted in ``damaged``."""
    check_topics(path, spec)
    fuser = Fuser(spec)
    ts, xs = [], []
    for source, stamp, values in source_messages(path, spec, damaged):
        for t, x in fuser.push(source, stamp, values):
            ts.append(t)
            xs.append(x)
    return np.asarray(ts), np.asarray(xs, dtype=np.float32).reshape(-1, len(spec.channels)), fuser


def grouped_split(
    groups: list[str], fraction: float, seed: int, labels: list[str | None] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Indices (a, b) with about ``fraction`` of the groups in b, stratified by label when labels are given.

    Each group lies wholly on one side. Used for validation splits carved from training data.
    """
    from sklearn.model_selection import GroupShuffleSplit, StratifiedGroupKFold

    n_groups = len(set(groups))
    if n_groups < 2:
        raise ValueError("a grouped split needs at least two recordings")
    y = np.zeros(len(groups)) if labels is None else np.asarray(labels, dtype=object)
    k = max(2, min(n_groups, round(1 / fraction)))
    counts = Counter(y.tolist()).values()
    if min(counts) >= 2 and max(counts) >= k:  # StratifiedGroupKFold refuses when every class has fewer than k
        splitter = StratifiedGroupKFold(n_splits=k, shuffle=True, random_state=seed)
    else:
        splitter = GroupShuffleSplit(n_splits=1, test_size=fraction, random_state=seed)
    a, b = next(splitter.split(np.zeros(len(groups)), y, groups))
    return np.asarray(a), np.asarray(b)
