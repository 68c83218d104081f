"""Does a subscriber's death hang its publisher? A publisher process streams 5 topics (DyRET's four
feet and IMU) at ``--rate`` messages/s each and itself starts a subscriber process (five
best-effort subscriptions, as classifier_node has), which receives and is killed with SIGKILL
``--gap`` seconds after its first messages, then started again, ``--trials`` times; prints and
writes JSON.

    python benchmarks/shm_hang.py [--trials 12] [--rate 1000] [--gap 2] [--profile node|shm] --json FILE

``--profile node``: the subscriber gets classifier_node's own Fast DDS profile (ros/participant.py:
its own participant ID, UDP locators only); ``shm``: its own participant ID only, so it also
listens on shared memory, as the node did before 2026-12-17 (1f3e23a) and as any ROS 2 node does by default.
The publisher's process reports each trial as it ends; a publisher blocked in publish() holds the
GIL and reports none, so when none has come for ``--watchdog`` seconds it is counted hung
(``publisher_hung_after``: restarts done) and the run ends. Per trial: seconds from the kill to
the new subscriber being up, from up to all five topics matched on its side and to a message on
each, and the publisher's slowest publish() meanwhile. (A first version, with the subscriber
started and killed by a process other than the publisher, did not hang in 3 runs of 12-16
restarts: what else the hang needs is not known.)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from restarts import id_only_profile_env  # beside this script

from terrain_classifier.files import write_json
from terrain_classifier.ros.live import use_local_dds

TOPICS = [f"/dyret/sensor/contact/{f}" for f in ("fl", "fr", "br", "bl")] + ["/dyret/sensor/imu"]

PUBLISHER = """
import json, signal, subprocess, sys, threading, time
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
topics, rate, trials, gap = {topics!r}, {rate!r}, {trials!r}, {gap!r}
subscriber, envs = {subscriber!r}, {envs!r}
rclpy.init()
node = rclpy.create_node("shm_hang_publisher")
qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
pubs = [node.create_publisher(Imu if t.endswith("imu") else WrenchStamped, t, qos) for t in topics]
msgs = [Imu() if t.endswith("imu") else WrenchStamped() for t in topics]
worst = [0.0]
def stream():
    t0, k = time.monotonic(), 0
    while True:
        k += 1
        for p, m in zip(pubs, msgs):
            a = time.monotonic()
            p.publish(m)
            worst[0] = max(worst[0], time.monotonic() - a)
        time.sleep(max(0.0, t0 + k / rate - time.monotonic()))
threading.Thread(target=stream, daemon=True).start()
threading.Thread(target=rclpy.spin, args=(node,), daemon=True).start()  # as a driver's node spins
def start(trial):
    proc = subprocess.Popen([sys.executable, "-c", subscriber], env=envs[trial], stdout=subprocess.PIPE, text=True)
    seen = dict()
    def read():
        for line in proc.stdout:
            name, value = line.split()
            seen[name] = float(value)
    threading.Thread(target=read, daemon=True).start()
    return proc, seen
killed = time.monotonic()
for trial in range(trials + 1):  # a start, then the restarts
    worst[0] = 0.0
    proc, seen = start(trial)
    deadline = time.monotonic() + 30
    while "FIRST" not in seen and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(gap)
    up = seen.get("UP")
    print("TRIAL", json.dumps(dict(
        up_after_kill_s=None if up is None or trial == 0 else up - killed,
        matched_after_up_s=seen["MATCHED"] - up if "MATCHED" in seen and up else None,
        first_after_up_s=seen["FIRST"] - up if "FIRST" in seen and up else None,
        slowest_publish_s=worst[0])), flush=True)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed = time.monotonic()
"""

SUBSCRIBER = """
import os, time
profile = os.environ.get("SHM_HANG_PROFILE")
if profile == "node":
    from terrain_classifier.ros.participant import use_node_profile
    use_node_profile()
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu
topics = {topics!r}
rclpy.init()
node = rclpy.create_node("shm_hang_subscriber")
matched, first = set(), set()
def on_match(t):
    def cb(info):
        matched.add(t)
        if len(matched) == len(topics):
            print("MATCHED", time.monotonic(), flush=True)
    return SubscriptionEventCallbacks(matched=cb)
def on_msg(t):
    def cb(m):
        if t not in first:
            first.add(t)
            if len(first) == len(topics):
                print("FIRST", time.monotonic(), flush=True)
    return cb
for t in topics:
    kind = Imu if t.endswith("imu") else WrenchStamped
    node.create_subscription(kind, t, on_msg(t), qos_profile_sensor_data, event_callbacks=on_match(t))
print("UP", time.monotonic(), flush=True)
rclpy.spin(node)
"""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=12)
    p.add_argument("--rate", type=float, default=1000.0, help="messages per second per topic")
    p.add_argument("--gap", type=float, default=2.0, help="seconds a subscriber runs after its first messages")
    p.add_argument("--profile", choices=("node", "shm"), default="node")
    p.add_argument("--watchdog", type=float, default=30.0, help="seconds without a trial ending: hung")
    p.add_argument("--json", required=True)
    a = p.parse_args()
    if a.trials < 1 or a.rate <= 0 or a.gap < 0 or a.watchdog < 10:
        p.error("--trials >= 1, --rate > 0, --gap >= 0 and --watchdog >= 10 are allowed")
    env = use_local_dds()
    tmp = tempfile.TemporaryDirectory(prefix="shm_hang_")
    envs = []
    for trial in range(a.trials + 1):
        sub_env = env | {"SHM_HANG_PROFILE": a.profile, "TMPDIR": tmp.name}
        if a.profile == "shm":  # a user's profile, which use_node_profile leaves alone: an ID of its own
            sub_env = id_only_profile_env(sub_env, Path(tmp.name) / f"shm_{trial}.xml", (os.getpid() + 7 * trial) % 120)
        envs.append(sub_env)
    code = PUBLISHER.format(
        topics=TOPICS, rate=a.rate, trials=a.trials, gap=a.gap, subscriber=SUBSCRIBER.format(topics=TOPICS), envs=envs
    )
    # a session of its own: the publisher and its subscribers are killed together at the end
    proc = subprocess.Popen(
        [sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    trials: list[dict[str, Any]] = []
    last = [time.monotonic()]

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("TRIAL "):
                trials.append(json.loads(line[6:]))
                last[0] = time.monotonic()
                print(f"trial {len(trials) - 1}: {line[6:].strip()}", flush=True)

    threading.Thread(target=read, daemon=True).start()
    hung = None
    while proc.poll() is None:
        if time.monotonic() - last[0] > a.watchdog:
            hung = max(0, len(trials) - 1)
            print(f"no trial ended for {a.watchdog:.0f} s: the publisher hung after {hung} restarts", flush=True)
            break
        time.sleep(0.5)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    tmp.cleanup()
    firsts = [t["first_after_up_s"] for t in trials[1:]]
    out = {
        "profile": a.profile,
        "rate_hz": a.rate,
        "gap_s": a.gap,
        "restarts_done": max(0, len(trials) - 1),
        "publisher_hung_after": hung,
        "first_after_up_s": firsts,
        "restarts_over_1s": sum(f is None or f > 1.0 for f in firsts),
        "slowest_publish_s": max((t["slowest_publish_s"] for t in trials), default=None),
        "trials": trials,
    }
    print(json.dumps({k: v for k, v in out.items() if k != "trials"}))
    write_json(a.json, out)


if __name__ == "__main__":
    main()
