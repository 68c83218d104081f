"""The node's results as ROS messages and back: a step's ``terrain/step`` record, the
``terrain/estimate`` and ``terrain/change`` records (diagnostic_msgs/DiagnosticStatus, every value
as text under a key), and the readers consumers and tests use to get the numbers back."""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from ..core.estimate import UNKNOWN
from ..core.streaming import StepResult


def step_status(result: StepResult, classes: list[str]) -> DiagnosticStatus:
    values = [
        KeyValue(key="class", value=result.label),
        KeyValue(key="probability", value=repr(result.probability)),
        KeyValue(key="start", value=repr(result.start)),
        KeyValue(key="end", value=repr(result.end)),
        KeyValue(key="samples", value=str(result.samples)),
        KeyValue(key="novelty", value=repr(result.novelty)),
        KeyValue(key="model", value=result.model),
        KeyValue(key="degraded", value=str(result.degraded).lower()),
        KeyValue(key="missing", value=",".join(result.missing)),
    ]
    values += [KeyValue(key=f"p/{c}", value=repr(result.probabilities[c])) for c in classes]
    level = DiagnosticStatus.OK if result.label != UNKNOWN and not result.degraded else DiagnosticStatus.WARN
    return DiagnosticStatus(level=level, name="terrain_classifier/step", message=result.label, values=values)


def estimate_statuses(result: StepResult) -> tuple[DiagnosticStatus, DiagnosticStatus | None]:
    """The ``terrain/estimate`` message of a step, and its ``terrain/change`` message if it changed."""
    e = result.estimate
    assert e is not None
    span = [KeyValue(key="start", value=repr(result.start)), KeyValue(key="end", value=repr(result.end))]
    values = [
        KeyValue(key="class", value=e.label),
        KeyValue(key="probability", value=repr(e.probability)),
        KeyValue(key="steps_since_change", value=str(e.steps_since_change)),
        *span,
    ]
    level = DiagnosticStatus.WARN if e.label == UNKNOWN else DiagnosticStatus.OK  # as terrain/step's
    estimate = DiagnosticStatus(level=level, name="terrain_classifier/estimate", message=e.label, values=values)
    if not e.changed_from:
        return estimate, None
    values = [KeyValue(key="from", value=e.changed_from), KeyValue(key="to", value=e.label), *span]
    message = f"{e.changed_from} -> {e.label}"
    return estimate, DiagnosticStatus(
        level=DiagnosticStatus.OK, name="terrain_classifier/change", message=message, values=values
    )


def parse_step_status(status: DiagnosticStatus) -> dict[str, Any]:
    """The content of a ``terrain/step`` message as plain values (for consumers and tests)."""
    kv = {v.key: v.value for v in status.values}
    return {
        "label": kv["class"],
        "probability": float(kv["probability"]),
        "start": float(kv["start"]),
        "end": float(kv["end"]),
        "samples": int(kv["samples"]),
        "novelty": float(kv.get("novelty", "nan")),
        "model": kv.get("model", ""),
        "degraded": kv.get("degraded") == "true",
        "missing": [m for m in kv.get("missing", "").split(",") if m],
        "probabilities": {k[2:]: float(v) for k, v in kv.items() if k.startswith("p/")},
    }


def parse_estimate_status(status: DiagnosticStatus) -> tuple[tuple[float, float], dict[str, Any]]:
    """A ``terrain/estimate`` message: (start, end) of the step it follows, and the estimate."""
    kv = {v.key: v.value for v in status.values}
    estimate = {
        "estimate": kv["class"],
        "estimate_probability": float(kv["probability"]),
        "steps_since_change": int(kv["steps_since_change"]),
    }
    return (float(kv["start"]), float(kv["end"])), estimate
