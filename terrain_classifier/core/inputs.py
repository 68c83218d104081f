"""The input spec: which topics feed the model, which message fields, and in what channel order.

A robot's spec is read from its robot file (core/robots.py, config/robots/). One spec describes
every sensor source; the fusion turns its messages into one sample vector whose channel order is the
spec's. Models name the channels they use, so a subset (``imu``, ``force4``,
``force1``, ``all``) is a list of channel names, checked against the spec when a model is loaded.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

WRENCH = "geometry_msgs/msg/WrenchStamped"
IMU = "sensor_msgs/msg/Imu"
JOINT_STATE = "sensor_msgs/msg/JointState"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"


_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def topic_problem(topic: str) -> str | None:
    """Why ``topic`` is not an absolute ROS 2 topic name (None when it is): '/' and tokens of letters,
    digits and '_' that do not start with a digit. Bags store topics fully qualified, so a relative
    name would match no bag; the node's remapping moves an input to another name."""
    if not topic.startswith("/"):
        absolute = "/" + topic.lstrip("~/")
        also = topic_problem(absolute)
        if also is None:
            return f"{topic!r} is not absolute (bags hold fully qualified names: {absolute!r})"
        return f"{topic!r} is not absolute, and {also}"
    tokens = topic[1:].split("/")
    bad = next((t for t in tokens if not _TOKEN.fullmatch(t)), None)
    if bad is not None:
        why = "an empty token ('//' or a trailing '/')" if not bad else f"the token {bad!r}"
        return (
            f"{topic!r} is not a ROS topic name: {why} (tokens are letters, digits and '_', not starting with a digit)"
        )
    return None


def shared_topic(sources: tuple[Source, ...] | list[Source]) -> str | None:
    """The first topic that two sources share, said as a problem (each input topic feeds one source)."""
    seen: dict[str, str] = {}
    for s in sources:
        if s.topic in seen:
            return (
                f"{s.topic} is the topic of sources {seen[s.topic]} and {s.name}; give each source a topic of its own"
            )
        seen[s.topic] = s.name
    return None


@dataclass(frozen=True)
class Source:
    """One topic and the message fields read from it, as named channels."""

    name: str
    topic: str
    msg_type: str
    fields: tuple[str, ...]
    channels: tuple[str, ...]
    # the rate the source publishes at, where it is slower than the fused sample rate (its readings are
    # held between messages, so the fused samples' spectrum above rate_hz / 2 is the hold's steps);
    # None: the fused rate
    rate_hz: float | None = None

    def __post_init__(self) -> None:
        if len(self.fields) != len(self.channels):
            raise ValueError(f"source {self.name}: {len(self.fields)} fields but {len(self.channels)} channels")
        if self.rate_hz is not None and not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"source {self.name}: rate_hz must be a positive number, not {self.rate_hz!r}")

    def extractor(self) -> Callable[[Any], list[float]]:
        getters = [_field_getter(f) for f in self.fields]
        return lambda msg: [float(g(msg)) for g in getters]


def _field_getter(path: str) -> Callable[[Any], Any]:
    """A getter for a dotted path with optional indices, e.g. ``velocity[0]`` or ``wrench.force.z``."""
    steps: list[tuple[str, int | None]] = []
    for part in path.split("."):
        if part.endswith("]"):
            name, idx = part[:-1].split("[")
            steps.append((name, int(idx)))
        else:
            steps.append((part, None))

    def get(msg: Any) -> Any:
        value = msg
        for name, idx in steps:
            value = getattr(value, name)
            if idx is not None:
                value = value[idx] if len(value) > idx else math.nan
        return value

    return get


@dataclass(frozen=True)
class InputSpec:
    """All sources, the clock source whose messages set the sample times, and fusion limits."""

    sources: tuple[Source, ...]
    clock: str
    sample_rate_hz: float
    staleness_s: float = 0.05
    subsets: dict[str, tuple[str, ...]] = field(default_factory=dict)
    robot: str = ""  # the robot's name (dyret, husky); empty in model files written before it was kept
    clock_fallbacks: tuple[str, ...] = ()  # sources that can be the clock while the clock source is silent

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(c for s in self.sources for c in s.channels)

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(s.topic for s in self.sources)

    def channel_rates(self, channels: tuple[str, ...]) -> list[float | None]:
        """Per channel, its source's ``rate_hz`` where that is slower than the fused rate, else None."""
        rate_of = {c: s.rate_hz for s in self.sources for c in s.channels}
        return [r if r is not None and r < self.sample_rate_hz else None for r in (rate_of[c] for c in channels)]

    def source(self, name: str) -> Source:
        for s in self.sources:
            if s.name == name:
                return s
        raise KeyError(f"no source named {name!r} (have {[s.name for s in self.sources]})")

    def resolve_channels(self, sensors: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
        """Channel names for a subset name, or check an explicit list of channel names."""
        if isinstance(sensors, str):
            if sensors == "all":
                return self.channels
            if sensors not in self.subsets:
                raise ValueError(f"unknown sensor subset {sensors!r}; known: {['all', *self.subsets]}")
            return self.subsets[sensors]
        missing = [c for c in sensors if c not in self.channels]
        if missing:
            raise ValueError(f"channels {missing} are not in the input spec ({list(self.channels)})")
        return tuple(sensors)

    @staticmethod
    def topic_overrides(items: list[str]) -> dict[str, str]:
        """The node's ``topics`` parameter (``source=topic`` items; empty items ignored) as a dict.

        An item without ``=``, with an empty source or topic, or a source given twice is refused,
        naming it: a typo must not leave the node listening on the model's default topic."""
        out: dict[str, str] = {}
        for item in items:
            if not item:
                continue
            source, sep, topic = item.partition("=")
            source, topic = source.strip(), topic.strip()
            if not sep or not source or not topic:
                raise ValueError(f"topics item {item!r} is not source=topic (e.g. imu=/xsens/imu)")
            if source in out:
                raise ValueError(f"topics names source {source!r} twice ({out[source]!r} and {topic!r})")
            out[source] = topic
        return out

    def with_topics(self, topics: dict[str, str]) -> InputSpec:
        """The same spec with some sources moved to other topic names (keyed by source name)."""
        unknown = set(topics) - {s.name for s in self.sources}
        if unknown:
            raise ValueError(f"unknown sources {sorted(unknown)}; known: {[s.name for s in self.sources]}")
        new = tuple(replace(s, topic=topics.get(s.name, s.topic)) for s in self.sources)
        shared = shared_topic(new)
        if shared:
            raise ValueError(f"topics: {shared}")
        return replace(self, sources=new)

    def to_dict(self) -> dict[str, Any]:
        return {
            "sources": [
                {
                    "name": s.name,
                    "topic": s.topic,
                    "msg_type": s.msg_type,
                    "fields": list(s.fields),
                    "channels": list(s.channels),
                    **({"rate_hz": s.rate_hz} if s.rate_hz is not None else {}),
                }
                for s in self.sources
            ],
            "clock": self.clock,
            "sample_rate_hz": self.sample_rate_hz,
            "staleness_s": self.staleness_s,
            "subsets": {k: list(v) for k, v in self.subsets.items()},
            "robot": self.robot,
            "clock_fallbacks": list(self.clock_fallbacks),
        }


class MessageDecoder:
    """A topic's ROS message (rclpy or rosbags: same attribute names), or its CDR bytes, ->
    (source, header stamp, values).

    Sources whose message type has a fixed float64 layout (WrenchStamped, Imu) can be read straight
    from the CDR bytes (:meth:`decode_raw`; the node and replay do so); the values are the same
    doubles. A message whose fields cannot be read gives a NaN value, which the fusion drops and counts.
    """

    def __init__(self, spec: InputSpec, layouts: Callable[[str], dict[str, int] | None] | None = None) -> None:
        """``layouts``: message type -> its float64 layout (default: rosbags' definitions, cdr.layout)."""
        from .cdr import CdrFieldReader, layout, typestore

        layout_of = layouts or (lambda msgtype: layout(typestore(), msgtype))
        self._by_topic = {s.topic: (i, s.extractor()) for i, s in enumerate(spec.sources)}
        self._raw: dict[str, tuple[int, CdrFieldReader]] = {}
        for i, s in enumerate(spec.sources):
            body = layout_of(s.msg_type)
            if body is not None and all(f in body for f in s.fields):
                self._raw[s.topic] = (i, CdrFieldReader(body, s.fields))

    def reads_raw(self, topic: str) -> bool:
        return topic in self._raw

    def raw_reader(self, topic: str) -> tuple[int, Callable[[bytes | memoryview], tuple[float, tuple[float, ...]]]]:
        """(source index, CDR bytes -> (stamp, values)) for a topic that :meth:`reads_raw`."""
        return self._raw[topic]

    def decode_raw(self, topic: str, raw: bytes | memoryview) -> tuple[int, float, tuple[float, ...]]:
        source, read = self._raw[topic]
        return (source, *read(raw))

    def __call__(self, topic: str, msg: Any) -> tuple[int, float, list[float]]:
        source, extract = self._by_topic[topic]
        stamp = msg.header.stamp
        try:
            values = extract(msg)
        except (AttributeError, TypeError, ValueError):
            values = [math.nan]
        return source, stamp.sec + stamp.nanosec * 1e-9, values
