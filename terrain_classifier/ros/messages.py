"""The node's results as terrain_classifier_msgs messages and back: a step's ``terrain/step``
(TerrainStep), the filtered ``terrain/estimate`` (TerrainEstimate) and ``terrain/change``
(TerrainChange), each stamped with the data's time; and the readers consumers and tests use to
get plain values back (the same dicts as ``terrain replay --json``'s steps)."""

from __future__ import annotations

import math
from typing import Any

from builtin_interfaces.msg import Time
from std_msgs.msg import Header

from terrain_classifier_msgs.msg import TerrainChange, TerrainEstimate, TerrainStep

from ..core.streaming import StepResult


def stamp(t: float) -> Time:
    """Seconds (a step's start or end, from the sensors' header stamps) as a ROS time."""
    ns = round(t * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def seconds(t: Time) -> float:
    return t.sec + t.nanosec * 1e-9


def step_message(result: StepResult, classes: list[str], robot: str) -> TerrainStep:
    novel = math.isfinite(result.novelty)
    return TerrainStep(
        header=Header(stamp=stamp(result.end), frame_id=robot),
        start=stamp(result.start),
        end=stamp(result.end),
        samples=result.samples,
        terrain=result.label,
        probability=result.probability,
        classes=list(classes),
        probabilities=[result.probabilities[c] for c in classes],
        has_novelty=novel,
        novelty=result.novelty if novel else 0.0,
        model=result.model,
        degraded=result.degraded,
        silent=list(result.missing),
    )


def estimate_messages(result: StepResult, robot: str) -> tuple[TerrainEstimate, TerrainChange | None]:
    """The ``terrain/estimate`` message of a step, and its ``terrain/change`` message if it changed."""
    e = result.estimate
    assert e is not None
    header = Header(stamp=stamp(result.end), frame_id=robot)
    start, end = stamp(result.start), stamp(result.end)
    estimate = TerrainEstimate(
        header=header,
        start=start,
        end=end,
        terrain=e.label,
        probability=e.probability,
        steps_since_change=e.steps_since_change,
        property_names=[name for name, _ in e.properties],
        property_values=[value for _, value in e.properties],
    )
    if not e.changed_from:
        return estimate, None
    return estimate, TerrainChange(header=header, start=start, end=end, previous=e.changed_from, terrain=e.label)


def step_values(msg: TerrainStep) -> dict[str, Any]:
    """A ``terrain/step`` message as plain values (for consumers and tests)."""
    return {
        "label": msg.terrain,
        "probability": msg.probability,
        "start": seconds(msg.start),
        "end": seconds(msg.end),
        "stamp": seconds(msg.header.stamp),
        "samples": msg.samples,
        "novelty": msg.novelty if msg.has_novelty else float("nan"),
        "model": msg.model,
        "degraded": msg.degraded,
        "missing": list(msg.silent),
        "probabilities": dict(zip(msg.classes, msg.probabilities)),
    }


def estimate_values(msg: TerrainEstimate) -> tuple[tuple[float, float], dict[str, Any]]:
    """A ``terrain/estimate`` message: (start, end) of the step it follows, and the estimate."""
    estimate = {
        "estimate": msg.terrain,
        "estimate_probability": msg.probability,
        "steps_since_change": msg.steps_since_change,
        "properties": dict(zip(msg.property_names, msg.property_values)),
    }
    return (seconds(msg.start), seconds(msg.end)), estimate
