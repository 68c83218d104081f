"""Reading the stamp and a few float64 fields straight from a message's CDR bytes.

Deserialising a whole sensor_msgs/Imu into Python objects costs more than everything else the
pipeline does with it, and the node (rclpy raw subscriptions) and replay (raw bag records) both
hold the CDR bytes anyway. For a message that is a ``std_msgs/Header`` followed by float64 fields
only (nested messages and fixed arrays of float64: WrenchStamped, Imu), the layout is fixed after
the frame_id string, so one ``struct.unpack_from`` reads the body. The layout comes from the
message definitions in rosbags' typestore (:func:`layout`: replay, training) or from the rclpy
message classes (:func:`rclpy_layout`: the node, which then never builds rosbags' typestore of
every ROS 2 type, 0.13 s of its start-up); a test keeps the two equal. Other types (JointState:
sequences) have no layout (None) and are deserialised the usual way.
"""

from __future__ import annotations

import functools
import importlib
import math
import operator
import re
import struct
from typing import Any

_HEADER = "std_msgs/msg/Header"
_HEAD_LE, _HEAD_BE = struct.Struct("<iII"), struct.Struct(">iII")  # stamp sec, nanosec, frame_id length


@functools.cache
def typestore() -> Any:
    """The message definitions of ROS 2 Jazzy (rosbags), built on first use."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def __getattr__(name: str) -> Any:  # ``from .cdr import TYPESTORE`` builds it then, not at import
    if name == "TYPESTORE":
        return typestore()
    raise AttributeError(name)


def layout(typestore: Any, msgtype: str) -> dict[str, int] | None:
    """Index of every float64 field path (``a.b``, ``c[3]``) in the body after the header, or None
    when the message is not a header followed by float64 fields only."""
    from rosbags.interfaces import Nodetype

    try:
        fields = typestore.get_msgdef(msgtype).fields
    except KeyError:
        return None
    if not fields or fields[0][0] != "header" or fields[0][1] != (Nodetype.NAME, _HEADER):
        return None
    out: dict[str, int] = {}

    def walk(prefix: str, defs: list[tuple[str, Any]]) -> bool:
        for name, (kind, spec) in defs:
            path = f"{prefix}{name}"
            if kind == Nodetype.BASE and spec[0] == "float64":
                out[path] = len(out)
            elif kind == Nodetype.NAME:
                if not walk(f"{path}.", typestore.get_msgdef(spec).fields):
                    return False
            elif kind == Nodetype.ARRAY and spec[0] == (Nodetype.BASE, ("float64", 0)):
                for i in range(spec[1]):
                    out[f"{path}[{i}]"] = len(out)
            else:
                return False
        return True

    return out if walk("", fields[1:]) else None


_FIXED_DOUBLES = re.compile(r"double\[(\d+)\]")


def message_class(type_name: str) -> Any | None:
    """``pkg/msg/Name`` (or ``pkg/Name``, as rclpy's field types name them) -> the installed rclpy
    message class, None when it is not installed (the node and the player use this one lookup)."""
    package, _, name = type_name.replace("/msg/", "/").partition("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError, ValueError):
        return None


def _rclpy_fields(type_name: str) -> list[tuple[str, str]] | None:
    """The rclpy class's (field, type) pairs, None if it is not installed."""
    cls = message_class(type_name)
    return None if cls is None else list(cls.get_fields_and_field_types().items())


def rclpy_layout(msgtype: str) -> dict[str, int] | None:
    """What :func:`layout` gives, from the rclpy message classes' field types."""
    fields = _rclpy_fields(msgtype)
    if not fields or fields[0] != ("header", "std_msgs/Header"):
        return None
    out: dict[str, int] = {}

    def walk(prefix: str, defs: list[tuple[str, str]]) -> bool:
        for name, kind in defs:
            path = f"{prefix}{name}"
            fixed = _FIXED_DOUBLES.fullmatch(kind)
            if kind == "double":
                out[path] = len(out)
            elif fixed:
                for i in range(int(fixed.group(1))):
                    out[f"{path}[{i}]"] = len(out)
            elif "/" in kind and "<" not in kind and "[" not in kind:
                inner = _rclpy_fields(kind)
                if inner is None or not walk(f"{path}.", inner):
                    return False
            else:
                return False
        return True

    return out if walk("", fields[1:]) else None


class CdrFieldReader:
    """raw CDR bytes -> (header stamp in s, the values of the given float64 fields)."""

    def __init__(self, body: dict[str, int], fields: tuple[str, ...]) -> None:
        missing = [f for f in fields if f not in body]
        if missing:
            raise KeyError(f"fields {missing} are not float64 fields of this message")
        index = [body[f] for f in fields]
        self._pick = operator.itemgetter(*index) if len(index) > 1 else (lambda b: (b[index[0]],))
        self._le = struct.Struct(f"<{len(body)}d")
        self._be = struct.Struct(f">{len(body)}d")

    def __call__(self, raw: bytes | memoryview) -> tuple[float, tuple[float, ...]]:
        """A truncated or foreign buffer gives a NaN stamp (dropped and counted by the fusion)."""
        try:
            little = raw[1] == 1  # encapsulation: 00 01 CDR_LE, 00 00 CDR_BE
            sec, nsec, n = (_HEAD_LE if little else _HEAD_BE).unpack_from(raw, 4)
            pos = 16 + n  # 4 encapsulation + 8 stamp + 4 length + the frame_id with its NUL
            pos = 4 + ((pos - 4 + 7) & ~7)  # float64 alignment counts from the end of the encapsulation
            body = (self._le if little else self._be).unpack_from(raw, pos)
        except (struct.error, IndexError):
            return math.nan, (math.nan,)
        return sec + nsec * 1e-9, self._pick(body)
