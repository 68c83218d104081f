"""``terrain replay --out ANNOTATED``: a copy of a recording with what classifier_node publishes for
it (terrain/step, terrain/estimate, terrain/change, terrain/class, terrain/probability), built by
the node's own message code (ros/messages.py) and placed at each step's end, in an mcap bag that
Foxglove or PlotJuggler opens beside the signals and ``terrain replay`` reads back."""

from __future__ import annotations

import sys
from pathlib import Path

from rclpy.serialization import serialize_message
from rosbags.typesys import get_types_from_msg
from std_msgs.msg import Float32, String

from ..core.cdr import TYPESTORE
from ..core.streaming import StepResult
from ..data.bags import copy_bag, first_stamp
from .messages import estimate_messages, step_message

PACKAGE = "terrain_classifier_msgs"
NAMES = ("TerrainStep", "TerrainEstimate", "TerrainChange")


def _message_folder() -> Path:
    """The installed terrain_classifier_msgs/msg: through the ament index (a ROS install), else the
    venv the wheels and tools/build_msgs.py installed into."""
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(PACKAGE)) / "msg"
    except Exception:  # PackageNotFoundError, or no AMENT_PREFIX_PATH at all (a venv)
        return Path(sys.prefix) / "share" / PACKAGE / "msg"


def register_types() -> None:
    """The node's message types in the bags' type store (their definitions go into the mcap file)."""
    if f"{PACKAGE}/msg/{NAMES[0]}" in TYPESTORE.fielddefs:
        return
    folder = _message_folder()
    types = {}
    for name in NAMES:
        types.update(get_types_from_msg((folder / f"{name}.msg").read_text(), f"{PACKAGE}/msg/{name}"))
    TYPESTORE.register(types)


def annotate(src: str | Path, dst: str | Path, results: list[StepResult], classes: list[str], robot: str) -> int:
    """Write ``dst``: ``src`` whole, plus the node's messages for ``results``, each at the log time of
    its step's end (the bag's header stamps mapped onto its log times by its first message); returns
    how many messages were added."""
    register_types()
    stamp0, start, _ = first_stamp(src)
    extra: list[tuple[str, str, float, bytes]] = []

    def add(topic: str, t: float, msg: object) -> None:
        extra.append(
            (topic, type(msg).__module__.split(".")[0] + "/msg/" + type(msg).__name__, t, serialize_message(msg))
        )

    for r in results:
        t = max(start + r.end - stamp0, 0.0)
        add("/terrain/step", t, step_message(r, classes, robot))
        add("/terrain/class", t, String(data=r.label))
        add("/terrain/probability", t, Float32(data=r.probability))
        if r.estimate is not None:
            estimate, change = estimate_messages(r, robot)
            add("/terrain/estimate", t, estimate)
            if change is not None:
                add("/terrain/change", t, change)
    copy_bag(src, dst, extra_raw=extra)
    return len(extra)
