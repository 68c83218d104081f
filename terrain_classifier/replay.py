"""Offline replay: a bag through the node's own pipeline (StepClassifier), without DDS."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .core.estimate import change_figures, pooled_change_figures
from .core.modelfile import ModelFile
from .core.properties import PropertyTable
from .core.streaming import StepClassifier, StepResult
from .data.bags import (
    BagError,
    check_topics,
    find_bags,
    ground_truth_topic,
    read_label_track,
    recorded_robot,
    recorded_steps,
)
from .data.datasets import source_messages


@dataclass
class ReplayReport:
    steps: list[dict[str, Any]] = field(default_factory=list)  # StepResult.to_dict() + bag, truth
    skipped: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    held: dict[str, int] = field(default_factory=dict)  # clock ticks filled in with held values (core/fusion.py)
    missing: dict[str, int] = field(default_factory=dict)  # samples given without a source (degraded mode)
    # per input topic: messages stamped more than the fusion's wait from the clock's stamps, the last offset
    off_clock: dict[str, dict[str, float]] = field(default_factory=dict)
    clock_topic: str = ""  # the model's clock source, and the fusion's wait (what off_clock is measured by)
    wait_s: float = 0.0
    rate_problems: list[str] = field(default_factory=list)  # bags whose clock ticks at another rate than the model's
    damaged: dict[str, int] = field(default_factory=dict)  # per topic: records that cannot be decoded, left out
    # the node's results recorded in the bags (terrain/step), against this replay's: how many there
    # were, how many have a step of the same start and end here, and of those how many of the same
    # class, with the largest difference in a class's probability
    recorded: dict[str, float] = field(default_factory=dict)
    results: list[StepResult] = field(default_factory=list, repr=False)  # the steps as the pipeline gave them

    @property
    def scored(self) -> list[dict[str, Any]]:
        return [s for s in self.steps if s["truth"] is not None]

    @property
    def accuracy(self) -> float:
        scored = self.scored
        return sum(s["label"] == s["truth"] for s in scored) / len(scored) if scored else float("nan")

    def estimate_figures(self) -> dict[str, Any]:
        """The filtered estimate against the truth, bag by bag (the filter starts afresh in each):
        accuracy, change-detection delays in steps (median, p90), false changes per 100 steps."""
        per_bag: dict[str, list[dict[str, Any]]] = {}
        for s in self.scored:
            per_bag.setdefault(s["bag"], []).append(s)
        return pooled_change_figures(
            [change_figures([s["truth"] for s in st], [s["estimate"] for s in st]) for st in per_bag.values()]
        )

    def by_model(self) -> dict[str, dict[str, Any]]:
        """Steps and accuracy per model that classified them (primary, a fallback, none)."""
        out: dict[str, dict[str, Any]] = {}
        for s in self.scored:
            row = out.setdefault(s["model"], {"steps": 0, "correct": 0})
            row["steps"] += 1
            row["correct"] += s["label"] == s["truth"]
        return {m: {"steps": r["steps"], "accuracy": r["correct"] / r["steps"]} for m, r in sorted(out.items())}

    def to_dict(self) -> dict[str, Any]:
        return {
            "steps": self.steps,
            "accuracy": self.accuracy,
            "scored_steps": len(self.scored),
            "by_model": self.by_model(),
            "estimate": self.estimate_figures(),
            "skipped": self.skipped,
            "dropped": self.dropped,
            "held": self.held,
            "missing": self.missing,
            "off_clock": self.off_clock,
            "rate_problems": self.rate_problems,
            "damaged": self.damaged,
            "recorded": self.recorded,
        }

    def stamp_problems(self) -> list[str]:
        """One line per input topic stamped off the clock source's stamps: what a bag of sensors on
        different clocks (or a driver that leaves header.stamp 0) gives, seen otherwise only as samples
        dropped or without that source."""
        lines = []
        for topic, e in sorted(self.off_clock.items()):
            off = e["offset_s"]
            side = "behind" if off < 0 else "ahead of"
            lines.append(
                f"{topic}: {int(e['messages'])} messages stamped more than {self.wait_s:g} s from {self.clock_topic}'s "
                f"newest stamp (the last {abs(off):.3f} s {side} it): every input must stamp header.stamp "
                "from one clock"
            )
        return lines


def model_label_topic(model: ModelFile) -> str:
    """The label topic the model was trained with (its experiment's ``data.label_topic``), else its
    robot's own (/ROBOT/ground_truth/step; DyRET's for a model that names no robot)."""
    data = model.info.get("experiment", {}).get("data", {})
    topic = data.get("label_topic") if isinstance(data, dict) else None
    return topic if isinstance(topic, str) and topic else ground_truth_topic(model.spec.robot or "dyret")


def replay_bag(
    model: ModelFile,
    bag: str | Path,
    label: str | None = None,
    min_confidence: float = 0.0,
    label_topic: str | None = None,  # None: the model's (model_label_topic)
    report: ReplayReport | None = None,
    switch_probability: float | None = None,  # None: the model's (its estimate settings)
    properties: PropertyTable | None = None,
) -> ReplayReport:
    """Run one bag as the node would see it; truth from ``label`` or the bag's label topic."""
    report = report or ReplayReport()
    label_topic = label_topic or model_label_topic(model)
    pipeline = StepClassifier(model, model.spec, min_confidence, switch_probability, properties=properties)
    check_topics(bag, pipeline.spec)
    track = read_label_track(bag, label_topic) if label is None else None
    results: list[StepResult] = []
    push = pipeline.push
    damaged: Counter[str] = Counter()
    for source, stamp, values in source_messages(bag, pipeline.spec, damaged):
        closed = push(source, stamp, values)
        if closed:  # most messages close no step
            results += [r for r in closed if r.ok]
    for r in results:
        truth = label if label is not None else (track.for_step(r.start, r.end) if track else None)
        report.steps.append({"bag": str(bag), "truth": truth, **r.to_dict()})
    report.results += results
    _compare_recorded(report, bag, results)
    for k, v in damaged.items():
        report.damaged[k] = report.damaged.get(k, 0) + v
    for k, v in pipeline.results.items():
        if k.startswith("skipped_"):
            report.skipped[k[8:]] = report.skipped.get(k[8:], 0) + v
    for k, v in pipeline.cutter.dropped.items():
        report.dropped[k] = report.dropped.get(k, 0) + v
    fuser = pipeline.cutter.fuser
    for k, v in fuser.held.items():
        report.held[k] = report.held.get(k, 0) + v
    for k, v in fuser.missing.items():
        report.missing[k] = report.missing.get(k, 0) + v
    topics = {s.name: s.topic for s in pipeline.spec.sources}
    for k, v in fuser.off_clock.items():
        entry = report.off_clock.setdefault(topics[k], {"messages": 0, "offset_s": 0.0})
        entry["messages"] += v
        entry["offset_s"] = fuser.off_clock_s[k]
    report.clock_topic, report.wait_s = topics[pipeline.spec.clock], fuser.wait_s
    problem = fuser.rate_problem(report.clock_topic)
    if problem:
        report.rate_problems.append(
            f"{bag}: {problem}: set the sensor to that rate, or use a model trained at this one"
        )
    return report


def _compare_recorded(report: ReplayReport, bag: str | Path, results: list[StepResult]) -> None:
    """The node's terrain/step results recorded in ``bag`` (if any) against this replay's, matched by
    start and end to the microsecond (a TerrainStep's times are nanoseconds)."""
    recorded, damaged = recorded_steps(bag)
    if not recorded and not damaged:
        return
    ours = {(round(r.start, 6), round(r.end, 6)): r for r in results}
    r = report.recorded
    if not r:
        r.update(steps=0, matched=0, same_class=0, damaged=0, max_probability_difference=0.0)
    r["steps"] += len(recorded)
    r["damaged"] += damaged
    for step in recorded:
        mine = ours.get((round(step["start"], 6), round(step["end"], 6)))
        if mine is None:
            continue
        r["matched"] += 1
        r["same_class"] += int(mine.label == step["label"])
        diffs = [abs(p - mine.probabilities[c]) for c, p in step["probabilities"].items() if c in mine.probabilities]
        r["max_probability_difference"] = max(r["max_probability_difference"], *diffs, 0.0)


def replay(
    model: ModelFile,
    paths: list[str | Path],
    min_confidence: float = 0.0,
    switch_probability: float | None = None,  # None: the model's (its estimate settings)
    properties: PropertyTable | None = None,
) -> ReplayReport:
    """Every bag under ``paths``; bags recorded by another robot than the model's are refused."""
    recorded = recorded_robot(list(paths))
    if recorded and model.spec.robot and recorded != model.spec.robot:
        raise BagError(
            f"the bags were recorded by robot {recorded} (labels.yaml) but the model reads {model.spec.robot}'s "
            f"inputs: pass a --model trained on {recorded} data"
        )
    report = ReplayReport()
    for bag, label in find_bags(list(paths)):
        replay_bag(model, bag, label, min_confidence, report=report, switch_probability=switch_probability,
                   properties=properties)  # fmt: skip
    return report


def format_step(s: dict[str, Any]) -> str:
    truth = s["truth"] if s["truth"] is not None else "-"
    change = f" (changed from {s['changed_from']})" if s["changed_from"] else ""
    degraded = f" degraded: model {s['model']} ({','.join(s['missing']) or 'inputs'} silent)" if s["degraded"] else ""
    properties = "".join(f" {k}={v:.3g}" for k, v in s.get("properties", {}).items())
    return (
        f"{s['start']:.3f} {s['end']:.3f} truth={truth} predicted={s['label']} p={s['probability']:.3f} "
        f"estimate={s['estimate']} p={s['estimate_probability']:.3f}{properties}{change}{degraded}"
    )
