"""rosbag2 reading and writing with rosbags (mcap and sqlite3), labels.yaml, and label topics.

Labels for a bag come from ``labels.yaml`` in its folder (bag name -> terrain) or, when it has none,
from a label topic recorded in the bag: ``std_msgs/msg/Header`` (stamp = when the terrain starts,
frame_id = terrain; the simulator's ground truth) or ``std_msgs/msg/String`` (log time, data).
"""

from __future__ import annotations

import binascii
import bisect
import math
import mmap
import shutil
import struct
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import StoragePlugin, Writer

from ..core.cdr import TYPESTORE
from ..core.documents import DocumentError, read_yaml
from ..core.inputs import IMU, JOINT_STATE, WRENCH, InputSpec, MessageDecoder, topic_problem
from ..core.names import name_problem
from ..core.streaming import UNKNOWN
from ..files import write_text_atomic

LABELS_FILE = "labels.yaml"


def ground_truth_topic(robot: str) -> str:
    """The label topic a robot's bags carry their terrain on, unless a config says otherwise."""
    return f"/{robot}/ground_truth/step"


GROUND_TRUTH_TOPIC = ground_truth_topic("dyret")  # DyRET's (the simulator writes it)
HEADER = "std_msgs/msg/Header"
STRING = "std_msgs/msg/String"
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


class BagError(ValueError):
    """A bag that cannot be read or lacks what is asked of it, with the reason."""


def _T(name: str) -> Any:
    return TYPESTORE.types[name]


def stamp_of(t: float) -> Any:
    sec = int(np.floor(t))
    nsec = min(int(round((t - sec) * 1e9)), 999_999_999)
    return _T("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec)


def header(t: float, frame: str = "") -> Any:
    return _T(HEADER)(stamp=stamp_of(t), frame_id=frame)


def to_seconds(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def wrench_msg(t: float, force: np.ndarray, frame: str) -> Any:
    v3 = _T("geometry_msgs/msg/Vector3")
    wrench = _T("geometry_msgs/msg/Wrench")(
        force=v3(x=float(force[0]), y=float(force[1]), z=float(force[2])), torque=v3(x=0.0, y=0.0, z=0.0)
    )
    return _T(WRENCH)(header=header(t, frame), wrench=wrench)


_COV = np.zeros(9, dtype=np.float64)
_NO_ORIENTATION = np.array([-1.0] + [0.0] * 8)


def imu_msg(t: float, ori: np.ndarray | None, gyro: np.ndarray, acc: np.ndarray, frame: str = "imu") -> Any:
    v3 = _T("geometry_msgs/msg/Vector3")
    q = _T("geometry_msgs/msg/Quaternion")
    if ori is None:
        quat, ori_cov = q(x=0.0, y=0.0, z=0.0, w=1.0), _NO_ORIENTATION
    else:
        quat, ori_cov = q(x=float(ori[0]), y=float(ori[1]), z=float(ori[2]), w=float(ori[3])), _COV
    return _T(IMU)(
        header=header(t, frame),
        orientation=quat,
        orientation_covariance=ori_cov,
        angular_velocity=v3(x=float(gyro[0]), y=float(gyro[1]), z=float(gyro[2])),
        angular_velocity_covariance=_COV,
        linear_acceleration=v3(x=float(acc[0]), y=float(acc[1]), z=float(acc[2])),
        linear_acceleration_covariance=_COV,
    )


def joint_state_msg(t: float, names: list[str], velocity: np.ndarray, effort: np.ndarray) -> Any:
    return _T(JOINT_STATE)(
        header=header(t),
        name=list(names),
        position=np.zeros(0, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64),
    )


_DTYPES = {
    "float32": np.float32,
    "float64": np.float64,
    "int8": np.int8,
    "int16": np.int16,
    "int32": np.int32,
    "int64": np.int64,
    "uint8": np.uint8,
    "uint16": np.uint16,
    "uint32": np.uint32,
    "uint64": np.uint64,
    "bool": np.bool_,
}


def build_message(msgtype: str, t: float, values: dict[str, float]) -> Any:
    """A message of any header-first type: its header stamped ``t``, the fields named in ``values``
    (paths as robot files write them: ``wrench.force.x``, ``effort[2]``) set, every other field zero or
    empty; a sequence is as long as the highest index given (what the CSV importer writes)."""
    from rosbags.interfaces import Nodetype

    def make(typename: str, prefix: str) -> Any:
        kwargs: dict[str, Any] = {}
        for name, (kind, spec) in TYPESTORE.get_msgdef(typename).fields:
            path = prefix + name
            if kind == Nodetype.NAME:
                kwargs[name] = header(t) if spec == HEADER and not prefix else make(spec, path + ".")
            elif kind == Nodetype.BASE:
                kwargs[name] = "" if spec[0] == "string" else _DTYPES[spec[0]](values.get(path, 0)).item()
            else:  # ARRAY (fixed length) or SEQUENCE
                (inner_kind, inner), length = spec
                if kind == Nodetype.SEQUENCE:
                    given = [int(k[len(path) + 1 : -1]) for k in values if k.startswith(path + "[")]
                    length = max(given, default=-1) + 1
                if inner_kind == Nodetype.BASE and inner[0] in _DTYPES:
                    array = np.zeros(length, dtype=_DTYPES[inner[0]])
                    for i in range(length):
                        array[i] = values.get(f"{path}[{i}]", 0)
                    kwargs[name] = array
                elif inner_kind == Nodetype.BASE:
                    kwargs[name] = [""] * length
                else:
                    kwargs[name] = [make(inner, f"{path}[{i}].") for i in range(length)]
        return TYPESTORE.types[typename](**kwargs)

    return make(msgtype, "")


class BagWriter:
    """Writes messages to a new bag; the bag appears only when complete: written as
    ``.NAME.partial/NAME`` beside it and moved into place, so its storage file is ``NAME.mcap``
    (rosbags names it after the folder it writes), not the hidden name of the folder aside."""

    def __init__(self, path: str | Path, storage: str = "mcap") -> None:
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {sorted(STORAGES)}, not {storage!r}")
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"{self.path} exists; refusing to overwrite a bag")
        self._tmp = self.path.with_name(f".{self.path.name}.partial")
        shutil.rmtree(self._tmp, ignore_errors=True)
        self._tmp.mkdir(parents=True)
        self._writer = Writer(self._tmp / self.path.name, version=9, storage_plugin=STORAGES[storage])
        self._connections: dict[str, Any] = {}
        self._pending: list[tuple[int, int, str, bytes]] = []

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def add(self, topic: str, log_time: float, msg: Any) -> None:
        """Queue one message; messages are written in log-time order on close."""
        self.add_raw(topic, msg.__msgtype__, log_time, TYPESTORE.serialize_cdr(msg, msg.__msgtype__))

    def add_raw(self, topic: str, msgtype: str, log_time: float, data: bytes) -> None:
        """Queue one message given as its CDR bytes."""
        if not log_time >= 0:
            raise ValueError(f"log time {log_time} of a message on {topic} is negative or NaN")
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE)
        self._pending.append((int(round(log_time * 1e9)), len(self._pending), topic, data))

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        try:
            if exc_type is None:
                self._pending.sort()
                for ts, _, topic, data in self._pending:
                    self._writer.write(self._connections[topic], ts, data)
            self._writer.close()
            mcap = self._tmp / self.path.name / f"{self.path.name}.mcap"  # rosbags names it after the folder
            if exc_type is None and mcap.is_file():
                sign_mcap_chunks(mcap)
        except BaseException:
            shutil.rmtree(self._tmp, ignore_errors=True)
            raise
        if exc_type is None:
            (self._tmp / self.path.name).rename(self.path)
        shutil.rmtree(self._tmp, ignore_errors=True)


def sign_mcap_chunks(path: Path) -> int:
    """Write each uncompressed chunk's CRC-32 into an mcap file, in place; the number signed.

    rosbags writes every chunk's CRC as 0 (none given), so a bit flipped inside a chunk of a bag this
    package wrote was read as a message 16,777,216 s off without a word; with the CRC, rosbags'
    reader refuses the chunk ("Chunk checksum mismatch") and the bag is reported damaged. Only the
    4 bytes of each chunk's CRC field change (MCAP spec: a Chunk record is start, end, uncompressed
    size (uint64 each), CRC (uint32), compression (string), size (uint64), records)."""
    signed = 0
    with open(path, "r+b") as f, mmap.mmap(f.fileno(), 0) as mm:
        i, end = 8, len(mm) - 8  # the leading and trailing magic
        while i + 9 <= end:
            op, size = mm[i], struct.unpack_from("<Q", mm, i + 1)[0]
            body = i + 9
            if op == 0x06 and size >= 40:
                (n,) = struct.unpack_from("<I", mm, body + 28)
                compression = bytes(mm[body + 32 : body + 32 + n])
                (length,) = struct.unpack_from("<Q", mm, body + 32 + n)
                start = body + 40 + n
                if not compression and start + length <= body + size:
                    struct.pack_into("<I", mm, body + 24, binascii.crc32(mm[start : start + length]))
                    signed += 1
            i = body + size
        mm.flush()
    return signed


def refuse_taken_names(out: Path, names: list[str], what: str = "write to another --out") -> None:
    """Every bag name free under ``out``, checked before the first bag is written: a run that stopped
    at the first taken name left the bags before it, without labels.yaml."""
    taken = [n for n in names if (out / n).exists()]
    if taken:
        more = f" and {len(taken) - 1} more exist" if len(taken) > 1 else " exists"
        raise FileExistsError(f"{out / taken[0]}{more}; refusing to overwrite bags ({what})")


@dataclass
class BagMessage:
    topic: str
    log_time: float  # s
    msgtype: str
    msg: Any
    raw: bytes = b""  # the CDR bytes, when asked for (raw=True)


def is_bag(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def bag_topics(path: str | Path) -> dict[str, str]:
    """Topic -> message type of a bag."""
    with open_bag(path) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


class open_bag:
    """``with open_bag(path) as reader``: an AnyReader, or BagError saying why the bag cannot be opened."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def __enter__(self) -> AnyReader:
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        if self.path.is_dir() and not (self.path / "metadata.yaml").exists():
            inner = sorted(d for d in self.path.iterdir() if (d / "metadata.yaml").is_file())
            if inner:  # a dataset folder where one bag is wanted (terrain play)
                raise BagError(f"{self.path}: a folder of {len(inner)} bags, not one bag: give one, e.g. {inner[0]}")
        try:
            self.reader = AnyReader([self.path], default_typestore=TYPESTORE)
            self.reader.open()
        except (AnyReaderError, OSError, ValueError, KeyError, TypeError, AttributeError, MemoryError) as e:
            # MemoryError: a damaged size field asks for more bytes than there are (nothing was allocated)
            raise BagError(f"{self.path}: cannot open bag ({type(e).__name__}: {e})") from e
        problem = _metadata_problem(self.reader)
        if problem:
            self.reader.close()
            raise BagError(f"{self.path}: cannot open bag: metadata.yaml: {problem}")
        return self.reader

    def __exit__(self, *_: Any) -> None:
        self.reader.close()


def _metadata_problem(reader: AnyReader) -> str | None:
    """What rosbags read from a bag's metadata.yaml without checking it: each topic a topic name and
    each type a message type name, the times whole numbers."""
    for c in reader.connections:
        if not isinstance(c.topic, str) or topic_problem(c.topic):
            return f"topic {c.topic!r} is not a topic name"
        if not isinstance(c.msgtype, str) or c.msgtype.count("/") != 2:
            return f"topic {c.topic}'s type {c.msgtype!r} is not a message type name"
    if not all(isinstance(t, int) for t in (reader.start_time, reader.end_time)):
        return f"start and end times {reader.start_time!r}, {reader.end_time!r} are not whole nanoseconds"
    return None


def read_messages(
    path: str | Path, topics: list[str] | tuple[str, ...] | None = None, raw: bool = False
) -> Iterator[BagMessage]:
    """Messages of the given topics in log-time order, deserialised (and their CDR bytes with
    ``raw``); a damaged bag raises BagError."""
    with open_bag(path) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, ts, data in stored(reader, path, conns):
            try:
                msg = reader.deserialize(data, conn.msgtype)
            except Exception as e:  # truncated or foreign CDR
                raise BagError(f"{path}: cannot decode a {conn.msgtype} message on {conn.topic} ({e})") from e
            yield BagMessage(conn.topic, ts * 1e-9, conn.msgtype, msg, bytes(data) if raw else b"")


def stored(reader: AnyReader, path: str | Path, conns: list[Any] | None = None) -> Iterator[tuple[Any, int, Any]]:
    """``reader.messages()`` (of ``conns``, default all), storage-level damage (an mcap chunk or a sqlite3
    page that cannot be read) raised as BagError: the bag is damaged."""
    try:
        yield from reader.messages(connections=conns) if conns is not None else reader.messages()
    except Exception as e:  # OverflowError, struct.error, sqlite3.DatabaseError, zstd errors, MemoryError...
        raise BagError(f"{path}: bag is damaged ({type(e).__name__}: {e})") from e


def read_records(path: str | Path, topics: list[str] | tuple[str, ...] | None = None) -> Iterator[tuple[str, str, Any]]:
    """(topic, message type, CDR bytes) of the given topics in log-time order, not deserialised."""
    with open_bag(path) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, _, data in stored(reader, path, conns):
            yield conn.topic, conn.msgtype, data


def deserialize(path: str | Path, topic: str, msgtype: str, data: Any) -> Any:
    try:
        return TYPESTORE.deserialize_cdr(data, msgtype)
    except Exception as e:  # truncated or foreign CDR
        raise BagError(f"{path}: cannot decode a {msgtype} message on {topic} ({e})") from e


def source_messages(
    path: str | Path, spec: InputSpec, damaged: Counter[str] | None = None
) -> Iterator[tuple[int, float, list[float]]]:
    """(source index, header stamp, values) for each message of the spec's topics, in log-time order.

    Read from the CDR bytes where the message layout allows (as the node does), else deserialised. A
    message whose bytes cannot be decoded (a damaged record: cut short, or of another type) is left
    out and counted in ``damaged`` by topic, so it is reported as damaged, not as a missed or
    non-finite sample; without ``damaged`` it refuses the bag (BagError)."""
    decode = MessageDecoder(spec)
    raw_readers = {t: decode.raw_reader(t) for t in spec.topics if decode.reads_raw(t)}
    for topic, msgtype, raw in read_records(path, list(spec.topics)):
        reader = raw_readers.get(topic)
        try:
            if reader is None:
                yield decode(topic, deserialize(path, topic, msgtype, raw))
                continue
            source, read = reader
            stamp, values = read(raw)
            if math.isnan(stamp):  # the reader's word for bytes it cannot read: a stamp is two integers
                raise BagError(f"{path}: cannot decode a {msgtype} message on {topic} (its bytes are cut short)")
        except BagError:
            if damaged is None:
                raise
            damaged[topic] += 1
            continue
        yield source, stamp, values


def copy_bag(
    src: str | Path,
    dst: str | Path,
    keep: Callable[[str, float], bool] = lambda _topic, _t: True,
    storage: str = "mcap",
    shift_stamps: dict[str, float] | None = None,
    extra: list[tuple[str, float, Any]] | None = None,
    extra_raw: list[tuple[str, str, float, bytes]] | None = None,
) -> tuple[int, int]:
    """A copy of a bag with only the messages ``keep(topic, log_time)`` accepts (a sensor that dies),
    the header stamps of the topics in ``shift_stamps`` moved by that many seconds (a sensor on
    another clock), and the ``extra`` (topic, log time, message) and ``extra_raw`` (topic, type,
    log time, CDR bytes) added; returns (kept, left out)."""
    kept = left = 0
    with open_bag(src) as reader, BagWriter(dst, storage) as out:
        for topic, log_time, msg in extra or []:
            out.add(topic, log_time, msg)
        for topic, msgtype, log_time, data in extra_raw or []:
            out.add_raw(topic, msgtype, log_time, data)
        for conn, ts, raw in stored(reader, src):
            if not keep(conn.topic, ts * 1e-9):
                left += 1
                continue
            if shift_stamps and conn.topic in shift_stamps:
                msg = TYPESTORE.deserialize_cdr(bytes(raw), conn.msgtype)
                msg.header.stamp = stamp_of(to_seconds(msg.header.stamp) + shift_stamps[conn.topic])
                out.add(conn.topic, ts * 1e-9, msg)
            else:
                out.add_raw(conn.topic, conn.msgtype, ts * 1e-9, bytes(raw))
            kept += 1
    return kept, left


STEP_TYPE = "terrain_classifier_msgs/msg/TerrainStep"  # classifier_node's terrain/step


def recorded_steps(path: str | Path) -> tuple[list[dict[str, Any]], int]:
    """The classifier_node results recorded in a bag (any topic of TerrainStep: ``ros2 bag record``
    beside the node, or ``terrain replay --out``): start, end, class and probabilities of each; and
    how many such records could not be decoded (left out)."""
    steps, damaged = [], 0
    with open_bag(path) as reader:
        conns = [c for c in reader.connections if c.msgtype == STEP_TYPE]
        for conn, _, data in stored(reader, path, conns) if conns else ():
            try:
                m = reader.deserialize(data, conn.msgtype)
                step = {"start": to_seconds(m.start), "end": to_seconds(m.end), "label": str(m.terrain),
                        "probabilities": {str(c): float(p) for c, p in zip(m.classes, m.probabilities)}}  # fmt: skip
            except Exception:  # a record its own schema cannot decode: damaged
                damaged += 1
                continue
            steps.append(step)
    return steps, damaged


def first_stamp(path: str | Path) -> tuple[float, float, float]:
    """The bag's first header stamp (of any message that has one), and its first and last log times."""
    with open_bag(path) as reader:
        start, end = reader.start_time * 1e-9, reader.end_time * 1e-9
        for conn, _, data in stored(reader, path):
            fields = TYPESTORE.fielddefs.get(conn.msgtype, ((), ()))[1]
            if fields and fields[0][0] == "header":
                return to_seconds(reader.deserialize(data, conn.msgtype).header.stamp), start, end
    raise BagError(f"{path}: no message with a header stamp to time the labels by")


def label_bag(
    src: str | Path,
    dst: str | Path,
    changes: list[tuple[float, str]],
    topic: str = GROUND_TRUTH_TOPIC,
    absolute: bool = False,
    storage: str = "mcap",
) -> list[tuple[float, str]]:
    """A copy of a recording in which the terrain changes, with its terrain on ``topic``: one
    std_msgs/Header per change, stamp = where the terrain starts, frame_id = the terrain (as
    ``terrain simulate`` writes the ground truth), so train, evaluate and replay score each step by
    the terrain at its middle. ``changes`` are (seconds, terrain), from the bag's first header stamp
    (``absolute``: header-stamp seconds, as ``terrain replay`` prints a step's start and end), in
    increasing order. Returns the changes in header-stamp seconds."""
    problem = first_label_problem(label for _, label in changes)
    if problem:
        raise ValueError(problem)
    times = [t for t, _ in changes]
    if not changes or any(not np.isfinite(t) for t in times) or any(b <= a for a, b in zip(times, times[1:])):
        raise ValueError(f"the change times must be finite and increasing, not {times}")
    found = bag_topics(src)
    if topic in found:
        raise BagError(f"{src}: has a {topic} topic already ({found[topic]}); label the recording without it")
    stamp0, start, end = first_stamp(src)
    stamps = [t if absolute else stamp0 + t for t in times]
    late = stamps[-1] > stamp0 + (end - start)
    if late or (times[0] < 0 and not absolute):
        span = f"its stamps end at {stamp0 + end - start:.3f} s" if absolute else f"0 to {end - start:.3f} s"
        raise ValueError(f"a change at {times[-1] if late else times[0]} s is outside the bag ({span})")
    extra = [(topic, max(start + s - stamp0, 0.0), header(s, label)) for s, (_, label) in zip(stamps, changes)]
    copy_bag(src, dst, storage=storage, extra=extra)
    return [(s, label) for s, (_, label) in zip(stamps, changes)]


def check_topics(path: str | Path, spec: InputSpec) -> None:
    """Raise BagError naming the spec topics a bag lacks or carries with another type."""
    found = bag_topics(path)
    problems = []
    for s in spec.sources:
        if s.topic not in found:
            problems.append(f"missing topic {s.topic} ({s.msg_type})")
        elif found[s.topic] != s.msg_type:
            problems.append(f"topic {s.topic} has type {found[s.topic]}, expected {s.msg_type}")
    if problems:
        raise BagError(f"{path}: " + "; ".join(problems) + f" (found: {sorted(found)})" + _robot_hint(found, spec))


def _robot_hint(found: dict[str, str], spec: InputSpec) -> str:
    """'; ... robot husky's topics ...' when the bag holds every topic of another known robot (bags given
    one by one, away from the labels.yaml that names their robot, are read as the default robot's)."""
    from ..core.robots import RobotFileError, known_robots, robot_spec

    fitting = []
    for name in known_robots():
        try:
            other = robot_spec(name)
        except RobotFileError:  # a broken robot file is refused where it is used, not here
            continue
        if other.topics != spec.topics and all(found.get(s.topic) == s.msg_type for s in other.sources):
            fitting.append(name)
    if not fitting:
        return ""
    name = " or ".join(fitting)  # robots with the same topics at other rates (husky, husky_borealtc)
    option = " or ".join(f"--robot {n}" for n in fitting)
    return (
        f"; the bag holds robot {name}'s topics: load it with {option} (or a labels.yaml naming "
        f"the robot), replay it with a model of {name}"
    )


def label_problem(label: str) -> str | None:
    """Why ``label`` cannot name a terrain (None when it can): empty, blank at an end (' grass' would
    be a terrain of its own), the node's word for a step it will not name, or not a name
    (:func:`~..core.names.name_problem`: it reaches topics and file names)."""
    if not isinstance(label, str):
        return f"the terrain label {label!r} is not text"
    if not label.strip():
        return "an empty terrain label"
    if label != label.strip():
        return f"the terrain label {label!r} begins or ends with blanks"
    if label == UNKNOWN:
        return f"the terrain label {label!r} is what the node publishes for a step it will not name; call it otherwise"
    return name_problem(label, "terrain label")


def first_label_problem(labels: Iterable[str]) -> str | None:
    """:func:`label_problem` of the first label (of each distinct one, in order) that cannot name a terrain."""
    return next((problem for label in dict.fromkeys(labels) if (problem := label_problem(label))), None)


class LabelTrack:
    """Terrain over time: the label in force at time t is the last one that started before it."""

    def __init__(self, times: list[float], labels: list[str]) -> None:
        order = np.argsort(times, kind="stable")
        self.times = [times[i] for i in order]
        self.labels = [labels[i] for i in order]

    def at(self, t: float) -> str | None:
        i = bisect.bisect_right(self.times, t) - 1
        return self.labels[i] if i >= 0 else None

    def for_step(self, start: float, end: float) -> str | None:
        """A step's label: the one in force at its midpoint (detection lags touchdown a little)."""
        return self.at(0.5 * (start + end))

    def __len__(self) -> int:
        return len(self.times)


def read_label_track(path: str | Path, topic: str = GROUND_TRUTH_TOPIC) -> LabelTrack | None:
    """The label topic of a bag as a LabelTrack, or None when the bag has no such topic."""
    types = bag_topics(path)
    if topic not in types:
        return None
    if types[topic] not in (HEADER, STRING):
        raise BagError(f"{path}: label topic {topic} has type {types[topic]}, expected {HEADER} or {STRING}")
    times, labels = [], []
    for m in read_messages(path, [topic]):
        if m.msgtype == HEADER:
            times.append(to_seconds(m.msg.stamp))
            labels.append(m.msg.frame_id)
        else:
            times.append(m.log_time)
            labels.append(m.msg.data)
    bad = first_label_problem(labels)
    if bad:
        raise BagError(f"{path}: label topic {topic}: {bad}")
    return LabelTrack(times, labels)


def _labels_yaml(folder: str | Path) -> dict[str, Any]:
    """labels.yaml of a folder as a mapping (empty when there is none); malformed files refused."""
    p = Path(folder) / LABELS_FILE
    if not p.is_file():
        return {}
    try:
        data = read_yaml(p) or {}
    except DocumentError as e:
        raise BagError(str(e)) from None
    labels = data.get("labels") if isinstance(data, dict) else None
    if not isinstance(labels, dict) or not all(isinstance(v, str) for v in labels.values()):
        raise BagError(f"{p}: expected a mapping 'labels: {{bag_name: terrain}}'")
    bad = next(((k, problem) for k, v in labels.items() if (problem := label_problem(v))), None)
    if bad:
        raise BagError(f"{p}: labels.{bad[0]}: {bad[1]}")
    if not isinstance(data.get("robot", ""), str):
        raise BagError(f"{p}: 'robot' must be a robot name, not {data['robot']!r}")
    return data


def read_labels_file(folder: str | Path) -> dict[str, str]:
    """labels.yaml of a folder: ``labels: {bag_name: terrain}``; empty when there is none."""
    return {str(k): v for k, v in _labels_yaml(folder).get("labels", {}).items()}


def write_labels_file(folder: str | Path, labels: dict[str, str], robot: str) -> None:
    """labels.yaml: each bag's terrain and the robot that recorded the bags (the input spec's name)."""
    text = yaml.safe_dump({"robot": robot, "labels": dict(sorted(labels.items()))}, sort_keys=False)
    write_text_atomic(
        Path(folder) / LABELS_FILE, "# the robot that recorded these bags, and the terrain of each bag\n" + text
    )


def labels_to_keep(out: str | Path, robot: str) -> dict[str, str]:
    """The labels.yaml entries of a folder that new bags are added to (none for a new folder), so that
    its labels.yaml names the bags that were there too; a folder of another robot's bags is refused."""
    out = Path(out)
    data = _labels_yaml(out) if out.is_dir() else {}
    theirs = data.get("robot")
    if theirs and theirs != robot:
        raise BagError(
            f"{out / LABELS_FILE}: the bags there are robot {theirs}'s, not {robot}'s: write to another --out"
        )
    return {str(k): v for k, v in data.get("labels", {}).items()}


def recorded_robot(paths: list[str | Path]) -> str | None:
    """The robot named by the labels.yaml of the bags under ``paths``; None when none names one.

    Bags of two robots in one data set are refused: no one input spec reads both."""
    folders = {b.parent for b, _ in find_bags(paths)}
    robots = {r: f for f in sorted(folders) if (r := _labels_yaml(f).get("robot"))}
    if len(robots) > 1:
        raise BagError(f"the data mixes robots: {', '.join(f'{r} ({f})' for r, f in sorted(robots.items()))}")
    return next(iter(robots), None)


def find_bags(paths: list[str | Path]) -> list[tuple[Path, str | None]]:
    """Bags named directly or held in named folders, each with its labels.yaml label (or None)."""
    out: list[tuple[Path, str | None]] = []
    for p in map(Path, paths):
        if is_bag(p):
            out.append((p, read_labels_file(p.parent).get(p.name)))
        elif p.is_dir():
            labels = read_labels_file(p)
            bags = sorted(c for c in p.iterdir() if is_bag(c))
            if not bags:
                raise BagError(f"{p}: no rosbag2 folders (with metadata.yaml) inside")
            absent = sorted(set(labels) - {b.name for b in bags})
            if absent:  # a typo would leave that bag's terrain out of training without a word
                shown = ", ".join(absent[:5]) + (f" and {len(absent) - 5} more" if len(absent) > 5 else "")
                raise BagError(
                    f"{p / LABELS_FILE}: labels bags that are not in {p}: {shown} "
                    "(a typo, or a bag removed: take its line out of labels.yaml)"
                )
            out.extend((b, labels.get(b.name)) for b in bags)
        else:
            raise BagError(f"{p}: neither a rosbag2 folder nor a folder of bags")
    return out
