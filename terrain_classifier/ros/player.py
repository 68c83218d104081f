"""bag -> DDS: publish a bag's messages on their topics with the recorded timing, and /clock.

A pure-Python stand-in for ``ros2 bag play`` where rosbag2 is not installed. Messages go out as
the raw CDR bytes stored in the bag (rclpy publishes serialized messages as they are).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from ..data.bags import BagError, open_bag
from .node import message_class


def play(
    node: Node,
    bag: str | Path,
    rate: float = 1.0,
    clock: bool = False,
    topics: list[str] | None = None,
    reliable: bool = True,
    depth: int = 1000,
    wait_for: list[str] | None = None,
    clock_hz: float = 100.0,
    settle_s: float = 0.5,
    ready: Callable[[], bool] | None = None,
    after_ready_s: float = 0.0,
) -> int:
    """Publish the bag from ``node``; returns the number of messages sent. ``rate`` <= 0: no waiting.

    With ``clock``, /clock carries the log time, about ``clock_hz`` times per second of wall time
    (per second of log time when ``rate`` <= 0).

    Before the first message it waits (5 s at most) for a subscriber on each ``wait_for`` topic
    (default: every topic played), so discovery does not swallow the start of the bag. That is
    the publishers' side of discovery; the subscriber can learn of the publishers seconds later (seen
    on a loaded machine: the node lost the first 9 s of a bag played at 8x), and a volatile
    subscriber drops what arrives before. So with ``ready`` (the subscriber's own word, e.g. the
    node's ``publishers <topic>`` on /diagnostics) it waits for that too (10 s at most), then
    ``after_ready_s``: a match on both sides is not yet data flowing (a restarted node got nothing
    for up to 2.4 s after it, benchmarks/restart.py); without ``ready`` it waits ``settle_s``. The
    publishers are destroyed at the end.
    """
    from rosgraph_msgs.msg import Clock

    qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT)
    sent = 0
    with open_bag(bag) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        pubs = {}
        for c in conns:
            try:
                pubs[c.id] = node.create_publisher(message_class(c.msgtype), c.topic, qos)
            except RuntimeError as e:
                raise BagError(f"{bag}: cannot publish {c.msgtype} on {c.topic}: {e}") from e
        clock_pub = node.create_publisher(Clock, "/clock", 10) if clock else None
        awaited = [pubs[c.id] for c in conns if wait_for is None or c.topic in wait_for]
        up = node.context.ok  # False once a signal shut the context down: stop at the next message
        _wait_until(lambda: not up() or all(p.get_subscription_count() > 0 for p in awaited), 5.0)
        if ready is not None:
            _wait_until(lambda: not up() or ready(), 10.0)
            time.sleep(after_ready_s)
        elif awaited:
            time.sleep(settle_s)  # a reader can lag in knowing the writer: give it a moment
        start_wall = time.monotonic()
        start_log: int | None = None
        next_clock = 0
        clock_step_ns = int(1e9 * max(rate, 1e-9) / clock_hz) if rate > 0 else int(1e9 / clock_hz)
        for conn, ts, raw in reader.messages(connections=conns):
            if not up():
                break
            if start_log is None:
                start_log = ts
            if rate > 0:
                due = start_wall + (ts - start_log) * 1e-9 / rate
                delay = due - time.monotonic()
                while delay > 0 and up():  # a gap in the bag is slept in pieces: a signal ends it
                    time.sleep(min(delay, 0.1))
                    delay = due - time.monotonic()
                if not up():
                    break
            if clock_pub is not None and ts >= next_clock:  # /clock at clock_hz of wall time, like ros2 bag play
                msg = Clock()
                msg.clock.sec, msg.clock.nanosec = divmod(ts, 1_000_000_000)
                clock_pub.publish(msg)
                next_clock = ts + clock_step_ns
            try:
                pubs[conn.id].publish(bytes(raw))
            except Exception:  # RCLError: a signal shut the context down between the check and here
                if up():
                    raise
                break
            sent += 1
        for pub in [*pubs.values(), clock_pub]:
            if pub is not None:
                node.destroy_publisher(pub)
    return sent


def _wait_until(condition: Callable[[], bool], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not condition():
        time.sleep(0.02)
