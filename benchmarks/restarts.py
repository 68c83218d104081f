"""Restart trials of the real node over DDS, for benchmarks/restart.py, benchmarks/shm_hang.py and the
end-to-end test: how soon a restarted classifier_node is back, and the Fast DDS profiles compared.
Not part of the installed package (terrain_classifier.ros.live is what ``make demo`` runs)."""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
import time
from collections.abc import Callable, MutableMapping
from pathlib import Path
from typing import Any

from terrain_classifier.ros.live import NodeProcess, Spinner, node_sees_publishers, use_local_dds
from terrain_classifier.ros.participant import PROFILE_VARS, temp_profile

# the node's Fast DDS profile before 2026-12-17 (1f3e23a): its own participant ID, every transport's locators
PROFILE_ID_ONLY = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com">
  <participant profile_name="before" is_default_profile="true">
    <rtps><participantID>{pid}</participantID></rtps>
  </participant>
</profiles>
"""


# A publisher's (or any participant's) participant announcement period, for benchmarks and for a
# robot's own processes: how long a participant that missed another's first announcement waits.
ANNOUNCE_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com">
  <participant profile_name="announce" is_default_profile="true">
    <rtps><builtin><discovery_config>
      <leaseAnnouncement><sec>{sec}</sec><nanosec>{nanosec}</nanosec></leaseAnnouncement>
    </discovery_config></builtin></rtps>
  </participant>
</profiles>
"""


def announce_every(seconds: float, environ: MutableMapping[str, str] = os.environ) -> Path:
    """Point Fast DDS at a profile announcing this process's participant every ``seconds`` (Fast DDS:
    3 s) instead; call it before the process's first node. Returns the profile (the caller deletes it)."""
    if not 0.05 <= seconds <= 3600:
        raise ValueError(f"announcement period {seconds} s: allowed are 0.05 to 3600 s")
    sec, nanosec = divmod(round(seconds * 1e9), 1_000_000_000)
    path = temp_profile("announce", ANNOUNCE_PROFILE.format(sec=sec, nanosec=nanosec))
    for v in PROFILE_VARS:
        environ[v] = str(path)
    return path


def id_only_profile_env(env: dict[str, str], path: Path, start: int) -> dict[str, str]:
    """``env`` pointed at PROFILE_ID_ONLY written to ``path``, with a free participant ID from
    ``start`` on: a node's (or a benchmark subscriber's) profile as before 2026-12-17 (1f3e23a)."""
    from terrain_classifier.ros.participant import PROFILE_VARS, free_participant_id

    path.write_text(PROFILE_ID_ONLY.format(pid=free_participant_id(int(env["ROS_DOMAIN_ID"]), start)))
    return env | {v: str(path) for v in PROFILE_VARS}


def shm_ports_held(pid: int) -> int:
    """Fast DDS shared-memory ports a process has open (its /proc fds on /dev/shm/fastrtps_port*)."""
    n = 0
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):  # closed meanwhile
            n += os.readlink(fd).startswith("/dev/shm/fastrtps_port")
    return n


def restart_trials(
    trials: int,
    reliable: bool = False,
    latched: bool = False,
    rate_hz: float = 100.0,
    pause_s: float = 1.0,
    shm_profile: bool = False,
    report: Callable[[dict[str, Any]], None] | None = None,
    announce_s: float | None = None,
    discovery_retries: int | None = None,
) -> list[dict[str, Any]]:
    """How soon a restarted classifier_node is back (benchmarks/restart.py, test_node_e2e): a
    publisher streams synthetic DyRET messages in real time (all four feet down on even seconds of
    stamp, up on odd ones: a touchdown and a step every 2 s); the node is started, killed with
    SIGKILL and started again at once, ``trials`` times. Per trial: seconds from process start to
    the node reporting every input's publisher matched on its side, to every publisher matching it,
    to this probe's terrain/step reader matching the node; the first step it published against the
    first touchdown after all that (``steps_lost_after_up``: 0 when none was lost); its
    /diagnostics. ``reliable``: reliable QoS, 10,000 deep, on both sides (else best effort, as on a
    robot); ``latched``: this probe reads terrain/step transient-local; ``rate_hz``: messages per
    second per topic (stamps still run in real time); ``pause_s``: from the kill to the next start;
    ``shm_profile``: give each node a profile of this probe's with its participant ID only, so it
    receives over shared memory as nodes before 2026-12-17 (1f3e23a) did (benchmarks/restart.py's "before").
    Also per trial: the shared-memory ports the node held before the kill, and the profiles the
    killed nodes have left behind (``profiles_left``, in a TMPDIR of their own); ``report`` is
    called with each trial as it ends; ``discovery_retries``: the node's parameter, with
    TERRAIN_DISCOVERY_NUDGE=1 set for it (None: neither; the node's defaults, on and 3)."""
    from terrain_classifier.resources import default_model_path
    from terrain_classifier.ros.messages import step_values
    from terrain_classifier.ros.participant import NUDGE_SWITCH, PROFILE_VARS

    min_swing_s = 0.1  # the segmenter's default: the foot must be seen up this long before a touchdown
    env = use_local_dds()  # the nodes' environment: without this probe's profile below
    announce = announce_every(announce_s) if announce_s is not None else None
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    from terrain_classifier_msgs.msg import TerrainStep

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("restart_probe", context=context)
    depth = 10000 if reliable else 100
    reliability = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
    qos = QoSProfile(depth=depth, reliability=reliability)
    topics = [f"/dyret/sensor/contact/{f}" for f in ("fl", "fr", "br", "bl")]
    gained: dict[str, float] = {}  # topic -> when its publisher last matched a new subscription

    def on_match(topic: str):
        def cb(info) -> None:
            if info.current_count_change > 0:
                gained[topic] = time.monotonic()

        return PublisherEventCallbacks(matched=cb)

    feet = [node.create_publisher(WrenchStamped, t, qos, event_callbacks=on_match(t)) for t in topics]
    imu = node.create_publisher(Imu, "/dyret/sensor/imu", qos, event_callbacks=on_match("/dyret/sensor/imu"))
    starts: list[float] = []
    result_matched: list[float] = []  # when this probe's terrain/step reader matched the node's writer

    def on_result_match(info) -> None:
        if info.current_count_change > 0:
            result_matched.append(time.monotonic())

    node.create_subscription(
        TerrainStep,
        "terrain/step",
        lambda m: starts.append(step_values(m)["start"]),
        QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE),
        event_callbacks=SubscriptionEventCallbacks(matched=on_result_match),
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = Spinner(executor)
    now = [1000.0]
    running = [True]

    def stream() -> None:  # rate_hz of stamps in real time; stance on even seconds
        t0, k = time.monotonic(), 0
        foot, body = WrenchStamped(), Imu()  # one of each, restamped: publish() serialises at once
        body.orientation.w = 1.0
        while running[0]:
            k += 1
            t = 1000.0 + k / rate_hz
            now[0] = t
            sec, nsec = int(t), int(round((t % 1) * 1e9)) % 1_000_000_000
            foot.header.stamp.sec, foot.header.stamp.nanosec = sec, nsec
            foot.wrench.force.z = 40.0 if int(t) % 2 == 0 else 0.0
            for pub in feet:
                pub.publish(foot)
            body.header.stamp.sec, body.header.stamp.nanosec = sec, nsec
            imu.publish(body)
            time.sleep(max(0.0, t0 + k / rate_hz - time.monotonic()))

    threading.Thread(target=stream, daemon=True).start()
    params = {"model_path": str(default_model_path())} | ({"reliable": True, "qos_depth": 10000} if reliable else {})
    if discovery_retries is not None:  # the throwaway participants (ros/participant.nudging), said explicitly
        params["discovery_retries"] = discovery_retries
        env = env | {NUDGE_SWITCH: "1"}
    out: list[dict[str, Any]] = []
    proc: NodeProcess | None = None
    profiles = tempfile.TemporaryDirectory(prefix="restart_profiles_")
    env = env | {"TMPDIR": profiles.name}
    try:
        for trial in range(trials):
            if shm_profile:  # a user's profile: the node leaves it alone, and listens on shared memory too
                env = id_only_profile_env(env, Path(profiles.name) / f"before_{trial}.xml", (os.getpid() + trial) % 120)
            last: dict[str, str] = {}
            ready = node_sees_publishers(node, [*topics, "/dyret/sensor/imu"], last)
            result_matched.clear()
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
            time.sleep(1.2)  # a fresh /diagnostics (about 1 Hz): the steps the node itself published by now
            node_published, received = int(last.get("steps published", 0)), len(starts) - n0
            # up: both sides matched (the node knows the publishers, the publishers know the node)
            writers = max(gained.values()) - t0 if len(gained) == 5 else None
            both = max(matched, writers) if matched is not None and writers is not None else None
            up = stamp0 + (both if both is not None else 20.0)
            # the first touchdown after the node was up, with the swing before it long enough to re-arm
            touchdown = 2.0 * (int(up + min_swing_s) // 2 + 1)
            late = None if first is None else round((first - touchdown) / 2.0)  # whole steps lost after it was up
            results_s = result_matched[0] - t0 if result_matched else None
            out.append({"matched_s": matched, "writers_matched_s": writers, "results_matched_s": results_s,
                           "node_published": node_published, "probe_received": received, "up_stamp": up,
                           "first_touchdown_after_up": touchdown, "first_step_start": first,
                           "steps_lost_after_up": late, "shm_ports": shm_ports_held(proc.proc.pid),
                           "node_diagnostics": dict(last)})  # fmt: skip
            print(f"trial {trial}: node side matched {matched} s, publishers' side {writers} s, this probe's "
                  f"terrain/step reader {results_s} s after start; steps lost after both: {late}; "
                  f"the node published {node_published}, the probe received {received}", flush=True)  # fmt: skip
            proc.proc.send_signal(signal.SIGKILL)
            proc.proc.wait()
            time.sleep(pause_s)
            out[-1]["profiles_left"] = sorted(f.name for f in Path(profiles.name).iterdir() if f.stem[:7] != "before_")
            if report is not None:
                report(out[-1])
    finally:
        if proc is not None and proc.proc.poll() is None:
            proc.proc.kill()
            proc.proc.wait()
        running[0] = False
        spinner.stop()
        rclpy.try_shutdown(context=context)
        profiles.cleanup()
        if announce is not None:
            announce.unlink(missing_ok=True)
            for v in PROFILE_VARS:
                os.environ.pop(v, None)
    return out
