"""Bags to labelled step sequences, cut by the same StepCutter the node uses; grouped splits.

Every step remembers its recording (the bag), so splits can keep a recording on one side only.
Problems with a bag (damaged, missing topic, no labels) skip that bag and are reported; problems
with a step (too short, too long, a gap, NaN samples) skip the step and are counted.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.inputs import InputSpec, MessageDecoder
from ..core.segmentation import SegmentationConfig, StepCutter, StepEnd
from .bags import GROUND_TRUTH_TOPIC, BagError, check_topics, deserialize, find_bags, read_label_track, read_records


@dataclass
class Step:
    recording: str
    start: float
    end: float
    data: np.ndarray  # (T, len(spec.channels)) float32
    label: str | None


@dataclass
class StepSet:
    steps: list[Step] = field(default_factory=list)
    skipped_steps: Counter[str] = field(default_factory=Counter)
    dropped_samples: Counter[str] = field(default_factory=Counter)
    skipped_bags: dict[str, str] = field(default_factory=dict)

    @property
    def labels(self) -> list[str | None]:
        return [s.label for s in self.steps]

    @property
    def groups(self) -> list[str]:
        return [s.recording for s in self.steps]

    def summary(self) -> str:
        parts = [f"{len(self.steps)} steps from {len({s.recording for s in self.steps})} bags"]
        if self.skipped_steps:
            parts.append(f"skipped steps: {dict(self.skipped_steps)}")
        if self.dropped_samples:
            parts.append(f"dropped samples: {dict(self.dropped_samples)}")
        if self.skipped_bags:
            parts.append(f"skipped bags: {len(self.skipped_bags)}")
        return "; ".join(parts)


def source_messages(path: str | Path, spec: InputSpec) -> Iterator[tuple[int, float, list[float]]]:
    """(source index, header stamp, values) for each message of the spec's topics, in log-time order.

    Read from the CDR bytes where the message layout allows (as the node does), else deserialised."""
    decode = MessageDecoder(spec)
    raw_readers = {t: decode.raw_reader(t) for t in spec.topics if decode.reads_raw(t)}
    for topic, msgtype, raw in read_records(path, list(spec.topics)):
        reader = raw_readers.get(topic)
        if reader is not None:
            source, read = reader
            stamp, values = read(raw)
            yield source, stamp, values
        else:
            yield decode(topic, deserialize(path, topic, msgtype, raw))


def cut_steps(
    path: str | Path, spec: InputSpec, seg: SegmentationConfig
) -> tuple[list[tuple[StepEnd, np.ndarray]], StepCutter]:
    """All usable steps of one bag, with their samples, as the node would cut them."""
    check_topics(path, spec)
    cutter = StepCutter(spec, seg)
    steps: list[tuple[StepEnd, np.ndarray]] = []
    buf: list[np.ndarray] = []
    for source, stamp, values in source_messages(path, spec):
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
) -> StepSet:
    """Steps of every bag under ``paths``; labels from labels.yaml, else from the label topic."""
    out = StepSet()
    for bag, file_label in find_bags(list(paths)):
        name = str(bag)
        try:
            track = None if file_label is not None else read_label_track(bag, label_topic)
            if require_labels and file_label is None and track is None:
                raise BagError(f"{bag}: no label (not in labels.yaml, no {label_topic} topic)")
            steps, cutter = cut_steps(bag, spec, seg)
        except BagError as e:
            out.skipped_bags[name] = str(e)
            continue
        out.skipped_steps.update(cutter.skipped)
        out.dropped_samples.update(cutter.dropped)
        for end, data in steps:
            label = file_label if file_label is not None else (track.for_step(end.start, end.end) if track else None)
            if require_labels and label is None:
                out.skipped_steps["unlabelled"] += 1
                continue
            out.steps.append(Step(name, end.start, end.end, data, label))
    return out


def grouped_split(groups: list[str], labels: list[str], fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices (a, b) with about ``fraction`` of the recordings in b, stratified by label where possible.

    Each recording lies wholly on one side. Used for validation splits carved from training data.
    """
    from sklearn.model_selection import StratifiedGroupKFold

    n_groups = len(set(groups))
    if n_groups < 2:
        raise ValueError("a grouped split needs at least two recordings")
    k = max(2, min(n_groups, round(1 / fraction)))
    min_class = min(Counter(labels).values())
    if min_class >= 2 and k <= n_groups:
        splitter = StratifiedGroupKFold(n_splits=k, shuffle=True, random_state=seed)
        a, b = next(splitter.split(np.zeros(len(groups)), labels, groups))
    else:
        from sklearn.model_selection import GroupShuffleSplit

        splitter = GroupShuffleSplit(n_splits=1, test_size=fraction, random_state=seed)
        a, b = next(splitter.split(np.zeros(len(groups)), labels, groups))
    return np.asarray(a), np.asarray(b)
