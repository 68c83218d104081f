"""Robot description files: what a robot publishes and how its steps are cut, without code.

A robot file (config/robots/dyret.yaml, husky.yaml, or any file given as ``--robot FILE``) names
its sources (topic, message type, the fields read and the channel each becomes), named channel
subsets, the fusion clock, sample rate and staleness limit, and the default segmentation. It is the
input spec that model files carry (``InputSpec.to_dict`` plus ``segmentation``), checked when read:
every problem is one line naming the key (unknown message type, a field the type does not have, a
duplicate channel, a subset naming a missing channel, ...).
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any

from annotated_types import Gt, Le, MinLen
from rosbags.interfaces import Nodetype

from ..resources import find_shared
from .cdr import TYPESTORE
from .documents import DocumentError, read_yaml
from .inputs import InputSpec, Source, shared_topic, topic_problem
from .names import Name as RobotName
from .schema import CHECKED, SchemaError, validated
from .segmentation import SegmentationConfig

ROBOTS_DIR = "config/robots"
HEADER = "std_msgs/msg/Header"
NUMERIC = {"float32", "float64", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64", "bool"}
MAX_SEQUENCE_INDEX = 1024
MAX_RATE_HZ = 10_000.0  # a fused or source rate above this is no robot's sensor (a typo in the unit)
TESTED_TYPES = (
    "geometry_msgs/msg/WrenchStamped",
    "sensor_msgs/msg/Imu",
    "sensor_msgs/msg/JointState",
    "geometry_msgs/msg/Vector3Stamped",
)


class RobotFileError(ValueError):
    """A robot file that cannot be used; the message is one line naming the key."""


Name = Annotated[str, MinLen(1)]


@dataclass(frozen=True)
class SourceEntry:
    __pydantic_config__ = CHECKED  # unknown keys, NaN and infinities are errors when a file is read

    name: Name
    topic: Name
    msg_type: Name
    fields: tuple[Name, ...]
    channels: tuple[Name, ...]
    # where slower than sample_rate_hz: held between messages
    rate_hz: Annotated[float, Gt(0), Le(MAX_RATE_HZ)] | None = None


@dataclass(frozen=True)
class RobotEntry:
    """The file's shape (pydantic checks the types); :func:`load_robot` checks the meaning."""

    __pydantic_config__ = CHECKED  # unknown keys, NaN and infinities are errors when a file is read

    robot: RobotName
    sample_rate_hz: Annotated[float, Gt(0), Le(MAX_RATE_HZ)]
    clock: Name
    sources: Annotated[tuple[SourceEntry, ...], MinLen(1)]
    staleness_s: Annotated[float, Gt(0), Le(60)] = 0.05
    clock_fallbacks: tuple[Name, ...] = ()
    subsets: dict[Name, tuple[Name, ...]] = field(default_factory=dict)
    segmentation: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Robot:
    name: str
    spec: InputSpec
    segmentation: dict[str, Any]  # the default segmentation's keys (an experiment config may override them)
    path: Path


def known_robots() -> list[str]:
    folder = find_shared(ROBOTS_DIR)
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder else []


def is_robot_file(name_or_file: str | Path) -> bool:
    """Whether ``name_or_file`` names a robot file (a path) rather than a robot in config/robots."""
    text = str(name_or_file)
    return Path(text).suffix in (".yaml", ".yml") or "/" in text or Path(text).is_file()


def robot_path(name_or_file: str | Path) -> Path:
    """A robot file: a path as given, or a name looked up in config/robots."""
    text = str(name_or_file)
    if is_robot_file(text):
        if not Path(text).is_file():
            raise RobotFileError(f"{text}: no such robot file")
        return Path(text)
    found = find_shared(f"{ROBOTS_DIR}/{text}.yaml")
    if found is None:
        known = ", ".join(known_robots())
        raise RobotFileError(f"unknown robot {text!r}; known: {known} ({ROBOTS_DIR}), or a robot FILE.yaml")
    return found


def load_robot(name_or_file: str | Path) -> Robot:
    """The robot of a name or file, validated (one RobotFileError line per problem found first); read
    again when the file changed (the cache is keyed by its size and modification time too)."""
    path = robot_path(name_or_file).resolve()
    stat = path.stat()
    return _load(str(path), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=32)
def _load(path: str, _mtime_ns: int = 0, _size: int = 0) -> Robot:
    where = Path(path).name
    try:
        raw = read_yaml(path, where)
    except DocumentError as e:
        raise RobotFileError(str(e)) from None
    entry = _typed(raw, where)
    spec = _spec(entry, where)
    seg = dict(entry.segmentation)
    _check_segmentation(seg, spec, where)
    return Robot(entry.robot, spec, seg, Path(path))


def robot_spec(name_or_file: str | Path) -> InputSpec:
    """The input spec of a robot by name (``dyret``, ``husky``) or robot file."""
    return load_robot(name_or_file).spec


def _typed(raw: Any, where: str, strict: bool = False) -> RobotEntry:
    if not isinstance(raw, dict):
        raise RobotFileError(f"{where}: expected a mapping with robot, sample_rate_hz, clock, sources")
    try:
        return validated(RobotEntry, raw, strict=strict)
    except SchemaError as e:
        raise RobotFileError(f"{where}: {e}") from None


def spec_from_dict(d: Any, where: str) -> InputSpec:
    """The input spec a model or predictor file records (``InputSpec.to_dict``), checked as a robot
    file is, strictly (the package wrote it as JSON: a number as text is refused). A file written
    before the robot's name was kept gets the name of the shipped robot whose spec it equals."""
    if not isinstance(d, dict):
        raise RobotFileError(f"{where}: expected a mapping with robot, sample_rate_hz, clock, sources")
    unnamed = not d.get("robot")
    spec = _spec(_typed({**d, "robot": "unnamed"} if unnamed else d, where, strict=True), where)
    if not unnamed:
        return spec
    spec = replace(spec, robot="")

    def bare(s: InputSpec) -> dict[str, Any]:  # files before the name was kept have neither
        sources = [{k: v for k, v in src.items() if k != "rate_hz"} for src in s.to_dict()["sources"]]
        return {**s.to_dict(), "sources": sources, "robot": "", "clock_fallbacks": []}

    for name in known_robots():
        with contextlib.suppress(RobotFileError):
            if bare(robot_spec(name)) == bare(spec):
                return replace(spec, robot=name)
    return spec


def _spec(entry: RobotEntry, where: str) -> InputSpec:
    names: set[str] = set()
    owner: dict[str, str] = {}
    sources = []
    for s in entry.sources:
        key = f"{where}: sources[{s.name}]"
        if s.name in names:
            raise RobotFileError(f"{key}.name: duplicate source name {s.name!r}")
        names.add(s.name)
        problem = _type_problem(s.msg_type)
        if problem:
            raise RobotFileError(f"{key}.msg_type: {problem}")
        problem = topic_problem(s.topic)
        if problem:
            raise RobotFileError(f"{key}.topic: {problem}")
        if len(s.fields) != len(s.channels):
            raise RobotFileError(f"{key}: {len(s.fields)} fields but {len(s.channels)} channels (one per field)")
        for f in s.fields:
            problem = field_problem(s.msg_type, f)
            if problem:
                raise RobotFileError(f"{key}.fields: {problem}")
        for c in s.channels:
            if c in owner:
                raise RobotFileError(f"{key}.channels: duplicate channel {c!r} (also in source {owner[c]})")
            owner[c] = s.name
        if s.rate_hz is not None and s.rate_hz > entry.sample_rate_hz:
            raise RobotFileError(
                f"{key}.rate_hz: {s.rate_hz:g} Hz is above the fused sample_rate_hz ({entry.sample_rate_hz:g} Hz); "
                "give it only for a source slower than the fused rate"
            )
        sources.append(Source(s.name, s.topic, s.msg_type, tuple(s.fields), tuple(s.channels), s.rate_hz))
    shared = shared_topic(sources)
    if shared:
        raise RobotFileError(f"{where}: sources: {shared}")
    if entry.clock not in names:
        raise RobotFileError(f"{where}: clock {entry.clock!r} is not a source (sources: {', '.join(names)})")
    for fallback in entry.clock_fallbacks:
        if fallback not in names or fallback == entry.clock:
            raise RobotFileError(f"{where}: clock_fallbacks: {fallback!r} is not another source")
    for subset, chans in entry.subsets.items():
        if subset == "all":
            raise RobotFileError(f"{where}: subsets.all: 'all' is every channel already; name the subset otherwise")
        if not chans:
            raise RobotFileError(f"{where}: subsets.{subset}: no channels (a subset names the channels a model reads)")
        missing = [c for c in chans if c not in owner]
        if missing:
            raise RobotFileError(f"{where}: subsets.{subset}: {missing[0]!r} is not a channel of this robot")
    return InputSpec(
        tuple(sources),
        entry.clock,
        entry.sample_rate_hz,
        entry.staleness_s,
        dict(entry.subsets),
        entry.robot,
        tuple(entry.clock_fallbacks),
    )


def _type_problem(msg_type: str) -> str | None:
    try:
        fields = TYPESTORE.get_msgdef(msg_type).fields
    except KeyError:
        return f"unknown message type {msg_type!r} (a ROS 2 Jazzy type, e.g. {', '.join(TESTED_TYPES)})"
    if not fields or fields[0][1] != (Nodetype.NAME, HEADER):
        return f"{msg_type} has no std_msgs/Header first: its messages carry no time stamp to fuse by"
    return None


def field_problem(msg_type: str, path: str) -> str | None:
    """Why ``path`` (``a.b``, ``effort[2]``) is not a numeric field of the message type, or None."""
    problem, _ = _field(msg_type, path)
    return problem


def field_type(msg_type: str, path: str) -> str:
    """The ROS base type of a numeric field (``float64``, ``int32``, ``bool``...; ValueError if none)."""
    problem, kind = _field(msg_type, path)
    if problem:
        raise ValueError(problem)
    return kind


def _field(msg_type: str, path: str) -> tuple[str | None, str]:
    """(why ``path`` is not a numeric field of the type or None, its base type)."""
    defs = TYPESTORE.get_msgdef(msg_type).fields
    at = msg_type
    parts = path.split(".")
    for i, part in enumerate(parts):
        name, _, index = part.partition("[")
        kinds = dict(defs)
        if name not in kinds:
            return f"{path!r} is not a field of {msg_type} ({at} has: {', '.join(kinds)})", ""
        kind, spec = kinds[name]
        last = i == len(parts) - 1
        if index:
            if kind not in (Nodetype.ARRAY, Nodetype.SEQUENCE) or not index.endswith("]"):
                return f"{path!r}: {name} of {at} is not an array to index", ""
            try:
                k = int(index[:-1])
            except ValueError:
                return f"{path!r}: index {index[:-1]!r} is not a whole number", ""
            if k < 0 or (kind == Nodetype.ARRAY and k >= spec[1]):
                return f"{path!r}: index {k} is outside {name} of {at}", ""
            if k >= MAX_SEQUENCE_INDEX:  # the CSV importer writes a sequence as long as its highest index
                return f"{path!r}: index {k} is beyond the {MAX_SEQUENCE_INDEX} elements a robot file reads", ""
            kind, spec = spec[0]
        if kind == Nodetype.NAME:
            if last:
                return f"{path!r} is a {spec} message, not a number: name one of its fields", ""
            defs, at = TYPESTORE.get_msgdef(spec).fields, spec
        elif kind == Nodetype.BASE and spec[0] in NUMERIC:
            if not last:
                return f"{path!r}: {name} of {at} is a number, it has no fields", ""
            base = spec[0]
        else:
            return f"{path!r} is not a number (an array needs an index: {name}[0])", ""
    return None, base


def _check_segmentation(seg: dict[str, Any], spec: InputSpec, where: str) -> None:
    try:
        cfg = validated(SegmentationConfig, seg, "segmentation")
    except SchemaError as e:
        raise RobotFileError(f"{where}: {e}") from None
    if cfg.mode == "contact" and cfg.channel not in spec.channels:
        raise RobotFileError(
            f"{where}: segmentation.channel {cfg.channel!r} is not a channel of this robot (contact mode needs one)"
        )
    for c in cfg.fallback_channels:
        if c not in spec.channels:
            raise RobotFileError(f"{where}: segmentation.fallback_channels: {c!r} is not a channel of this robot")
