"""How soon a restarted classifier_node is back: a publisher streams synthetic DyRET messages in
real time (a touchdown every 2 s of stamps, steps of 2 s); the node is started, timed, killed with
SIGKILL and started again, ``--trials`` times; prints and writes JSON.

    python benchmarks/restart.py [--trials 5] [--reliable] --json FILE

Per trial: seconds from process start to the node reporting every input's publisher matched on its
side (its ``publishers <topic>`` on /diagnostics) and to every publisher matching it (publisher
matched events), and which step it published first: the first touchdown after both (the step in
progress when it came up cannot be whole), or a later one.
``--reliable``: reliable QoS on both sides, 10,000 deep (as benchmarks/soak.py and the DDS tests);
default: the node's sensor-data QoS (best effort), as on a robot.
"""

from __future__ import annotations

import argparse
import os
import signal
import threading
import time

from terrain_classifier.files import write_json
from terrain_classifier.resources import default_model_path
from terrain_classifier.ros.live import NodeProcess, local_dds_env, node_sees_publishers

FEET = ("fl", "fr", "br", "bl")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--reliable", action="store_true")
    p.add_argument("--json", required=True)
    a = p.parse_args()
    env = local_dds_env()
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import WrenchStamped
    from rclpy.event_handler import PublisherEventCallbacks
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    from terrain_classifier.ros.node import parse_step_status

    rclpy.init()
    node = rclpy.create_node("restart_probe")
    depth = 10000 if a.reliable else 100
    reliability = ReliabilityPolicy.RELIABLE if a.reliable else ReliabilityPolicy.BEST_EFFORT
    qos = QoSProfile(depth=depth, reliability=reliability)
    topics = [f"/dyret/sensor/contact/{f}" for f in FEET]
    gained: dict[str, float] = {}  # topic -> when its publisher last matched a new subscription

    def on_match(topic: str):
        def cb(info) -> None:
            if info.current_count_change > 0:
                gained[topic] = time.monotonic()

        return PublisherEventCallbacks(matched=cb)

    feet = [node.create_publisher(WrenchStamped, t, qos, event_callbacks=on_match(t)) for t in topics]
    imu = node.create_publisher(Imu, "/dyret/sensor/imu", qos, event_callbacks=on_match("/dyret/sensor/imu"))
    starts: list[float] = []
    node.create_subscription(
        DiagnosticStatus, "terrain/step", lambda m: starts.append(parse_step_status(m)["start"]), 100
    )
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    now = [1000.0]
    running = [True]

    def stream() -> None:  # 100 Hz of stamps in real time; stance on even seconds
        t0, k = time.monotonic(), 0
        while running[0]:
            k += 1
            t = 1000.0 + 0.01 * k
            now[0] = t
            sec, nsec = int(t), int(round((t % 1) * 1e9)) % 1_000_000_000
            for pub in feet:
                m = WrenchStamped()
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
                m.wrench.force.z = 40.0 if int(t) % 2 == 0 else 0.0
                pub.publish(m)
            m = Imu()
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
            m.orientation.w = 1.0
            imu.publish(m)
            time.sleep(max(0.0, t0 + 0.01 * k - time.monotonic()))

    threading.Thread(target=stream, daemon=True).start()
    params = {"model_path": str(default_model_path())} | ({"reliable": True, "qos_depth": 10000} if a.reliable else {})
    trials = []
    for trial in range(a.trials):
        ready = node_sees_publishers(node, [*topics, "/dyret/sensor/imu"])
        n0, stamp0, t0 = len(starts), now[0], time.monotonic()
        gained.clear()
        proc = NodeProcess(env, params)
        matched = first = None
        while time.monotonic() - t0 < 20 and first is None:
            if matched is None and ready():
                matched = time.monotonic() - t0
            if len(starts) > n0:
                first = starts[n0]
            time.sleep(0.01)
        # up: both sides matched (the node knows the publishers, the publishers know the node)
        writers = max(gained.values()) - t0 if len(gained) == 5 else None
        both = max(matched, writers) if matched is not None and writers is not None else None
        up = stamp0 + (both if both is not None else 20.0)
        touchdown = 2.0 * (int(up) // 2 + 1)  # the first touchdown after the node was up
        late = None if first is None else round((first - touchdown) / 2.0)  # whole steps lost after it was up
        trials.append({"matched_s": matched, "writers_matched_s": writers, "up_stamp": up,
                       "first_touchdown_after_up": touchdown, "first_step_start": first,
                       "steps_lost_after_up": late})  # fmt: skip
        print(f"trial {trial}: node side matched {matched} s, publishers' side {writers} s after start; "
              f"steps lost after both: {late}", flush=True)  # fmt: skip
        proc.proc.send_signal(signal.SIGKILL)
        proc.proc.wait()
        time.sleep(1.0)
    running[0] = False
    executor.shutdown()
    rclpy.try_shutdown()
    write_json(a.json, {"reliable": a.reliable, "trials": trials})


if __name__ == "__main__":
    main()
