"""Soak: classifier_node over DDS for a long run of simulated walking, with feet dying and coming
back and the node killed (-9) and restarted once; prints the figures and writes JSON.

    python benchmarks/soak.py [--minutes 30] [--rate 10] [--announce S] [--json FILE]

The walk is a cycle of distinct simulated segments (each a few minutes of robot time over random
terrains), played back to back with their stamps shifted so that time runs on (the CDR header
stamps are patched in place). Every ``--outage-every`` minutes of wall time one segment is played
with a foot (in turn fl, fr, br, bl) silent for its middle half. What the node should publish is
known exactly: the offline replay of each segment as played (same pipeline, degraded mode). At
``--kill-at`` of the run the node is killed with SIGKILL and started again at once, beside the
publishing, which goes on at the rate (before 2026-12-15 (be1fc36) the publishing waited for the new process
to be up, then sent what had come due meanwhile in one burst). The results and the node's
/diagnostics are read in a process of their own (ros/live.ResultListener; before 2026-12-15 (ea1320a) in this
one, where the publishing loop held the GIL while the reading waited).

Figures: steps published against steps expected, steps lost while the node was up and while it
was down (from the kill to the first step published after the restart: the new process's start-up
and its discovery by DDS), time from the restart to the first published step (which includes the
rest of the step under way when the node came up: that one cannot be whole), the steps lost that
began after the restarted node was up (subscribed: "resumes within one step" means none), and the
first of those steps (when it began and ended after the node was up, published or not), accuracy of the
steps classified by the primary model and by fallbacks, resident memory (VmRSS) of each node
process at its start and end, step latency (the message that ends a step published -> its result
received) p50/p99 in the first and last 5 minutes, per minute (JSON), and the ten slowest; and for
each step lost while the node was up, the node's counts on /diagnostics (dropped samples, steps,
events, samples without a source, samples held) that changed in the 5 s either side of it; and each
node process's counts in its last /diagnostics (``final_counts``; ``discovery retried``: the throwaway
DDS participants it made at start-up), its slowest message callback
per minute (``node_callback_by_minute``, JSON), when the restarted node was matched, received its
first message and published its first result (``restarted_node_matched``), and every publish()
call of the player slower than 20 ms (``publish_stalls``), and per minute the share of the
machine's CPU time that was busy and stolen by the hypervisor (``machine_by_minute``, JSON), and
the page faults of the node, the listener and the player per minute (``faults_by_minute``, JSON;
their sum over the run, ``major_faults``).

``--announce S``: the player (this process) and the listener announce their DDS participant every
S seconds instead of Fast DDS's 3 s (benchmarks/restarts.announce_every); the node is left as it is. A
restarted node that missed the player's first answer waits for its next announcement (docs/results/soak.md,
2026-12-17 (1f3e23a)).
"""

from __future__ import annotations

import argparse
import os
import signal
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from restarts import announce_every  # beside this script

from terrain_classifier.core.modelfile import load_model_file
from terrain_classifier.data.bags import open_bag
from terrain_classifier.data.simulate import TERRAINS, simulate, write_bag
from terrain_classifier.files import write_json
from terrain_classifier.resources import default_model_path
from terrain_classifier.ros.live import QUEUE_DEPTH, NodeProcess, ResultListener, Spinner, use_local_dds
from terrain_classifier.ros.participant import PROFILE_VARS

FEET = ("fl", "fr", "br", "bl")
STALL_S = 0.02  # a publish() call this slow is noted (publish_stalls): the player itself held up
_STAMP = struct.Struct("<iI")  # sec, nanosec after the 4-byte CDR encapsulation header


class Segment:
    """One simulated walk as (log time, topic, CDR bytes), and what replay publishes on it with
    each foot silent for the middle half (``expected[foot]``; ``expected[None]``: all there)."""

    def __init__(self, path: Path, model: Any) -> None:
        self.messages: list[tuple[float, str, bytes]] = []
        with open_bag(path) as reader:
            for conn, ts, raw in reader.messages():
                self.messages.append((ts * 1e-9, conn.topic, bytes(raw)))
        self.start, self.end = self.messages[0][0], self.messages[-1][0]
        span = self.end - self.start
        self.outage = (self.start + span / 4, self.start + 3 * span / 4)
        self.expected = {dead: _replay_messages(model, list(self.played(dead))) for dead in (None, *FEET)}

    def played(self, dead: str | None):
        """The messages as played with ``dead`` silent during the outage."""
        topic = f"/dyret/sensor/contact/{dead}" if dead else None
        lo, hi = self.outage
        return (m for m in self.messages if not (m[1] == topic and lo <= m[0] < hi))


def _replay_messages(model: Any, messages: list[tuple[float, str, bytes]]) -> list[dict[str, Any]]:
    """The node's pipeline over these messages offline: the steps it publishes (with the truth)."""
    from terrain_classifier.core.streaming import StepClassifier
    from terrain_classifier.data.bags import GROUND_TRUTH_TOPIC, LabelTrack

    pipeline = StepClassifier(model)
    times, labels = [], []
    out = []
    for _, topic, raw in messages:
        if topic == GROUND_TRUTH_TOPIC:
            sec, nsec = _STAMP.unpack_from(raw, 4)
            times.append(sec + nsec * 1e-9)
            labels.append(raw[16 : 16 + struct.unpack_from("<I", raw, 12)[0] - 1].decode())
            continue
        out += [r.to_dict() for r in pipeline.push_raw(topic, raw) if r.ok]
    track = LabelTrack(times, labels)
    for r in out:
        r["truth"] = track.for_step(r["start"], r["end"])
    return out


def shifted(raw: bytes, offset_s: int) -> bytes:
    """The message with its header stamp moved by a whole number of seconds."""
    b = bytearray(raw)
    sec, nsec = _STAMP.unpack_from(b, 4)
    _STAMP.pack_into(b, 4, sec + offset_s, nsec)
    return bytes(b)


def make_segments(folder: Path, model: Any, count: int, steps: int, seed: int) -> list[Segment]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        terrains = [TERRAINS[i] for i in rng.permutation(len(TERRAINS))]
        path = folder / f"segment{k}"
        write_bag(simulate([t for t in terrains for _ in range(steps)], 5, seed + k), path, seed=seed + k)
        out.append(Segment(path, model))
    return out


class Player:
    """Publishers for the node's inputs, in this process (results are read in another: ResultListener)."""

    def __init__(self, topics: list[str], reliable: bool = True) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from terrain_classifier.ros.node import message_class

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("terrain_soak", context=self.context)
        reliability = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
        qos = QoSProfile(depth=QUEUE_DEPTH, reliability=reliability)
        spec = load_model_file(default_model_path()).spec
        types = {s.topic: s.msg_type for s in spec.sources}
        self.pubs = {t: self.node.create_publisher(message_class(types[t]), t, qos) for t in topics}
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spinner = Spinner(self.executor)

    def wait_subscribed(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while not all(p.get_subscription_count() > 0 for p in self.pubs.values()):
            if time.monotonic() > deadline:
                raise RuntimeError("no subscriber appeared on the input topics")
            time.sleep(0.05)
        time.sleep(0.5)  # the readers' side of the match


def cpu_times() -> tuple[float, list[int]]:
    """(now, the machine's CPU time in jiffies from /proc/stat: user nice system idle iowait irq
    softirq steal); empty where /proc/stat cannot be read."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]
    except OSError:
        fields = []
    return time.monotonic(), [int(x) for x in fields]


def page_faults(pid: int) -> tuple[int, int]:
    """(minor, major) page faults of a process so far, from /proc/PID/stat; (-1, -1) where unreadable."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return -1, -1
    return int(fields[7]), int(fields[9])


def faults_by_minute(
    samples: list[tuple[float, dict[str, tuple[int, int, int]]]], start: float
) -> list[dict[str, Any]]:
    """Per minute of wall time, the major (and minor) page faults of the node, the listener and this
    process: a process that faults in pages the machine took back stalls, whatever its own work."""
    out = []
    for (t0, a), (_, b) in zip(samples, samples[1:]):
        row: dict[str, Any] = {"minute": round((t0 - start) / 60, 1)}
        for name, (pid, minor, major) in b.items():
            if name in a and a[name][0] == pid and major >= 0 and a[name][2] >= 0:
                row[f"{name}_major"], row[f"{name}_minor"] = major - a[name][2], minor - a[name][1]
        out.append(row)
    return out


def machine_by_minute(cpu: list[tuple[float, list[int]]], start: float) -> list[dict[str, float]]:
    """Per minute of wall time, the share of the machine's CPU time that was busy (all processes,
    this run's and any other) and stolen by the hypervisor: whether a slow minute was the machine."""
    out = []
    for (t0, a), (_, b) in zip(cpu, cpu[1:]):
        if len(a) < 8 or len(b) < 8:
            continue
        d = [y - x for x, y in zip(a, b)]
        total = max(sum(d), 1)
        busy = d[0] + d[1] + d[2] + d[5] + d[6]
        out.append({"minute": round((t0 - start) / 60, 1), "busy": busy / total, "steal": d[7] / total})
    return out


def rss_mb(pid: int) -> float:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return float("nan")
    return next(int(x.split()[1]) for x in status.splitlines() if x.startswith("VmRSS:")) / 1024


def start_node(env: dict[str, str], reliable: bool = True) -> NodeProcess:
    params = {"model_path": str(default_model_path()), "reliable": reliable, "qos_depth": QUEUE_DEPTH}
    node = NodeProcess(env, params)
    deadline = time.monotonic() + 60
    while not any("] [terrain_classifier]: model " in line for line in node.output):
        if node.proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError("classifier_node did not come up:\n" + "\n".join(node.output))
        time.sleep(0.02)
    return node


def restart_node(
    env: dict[str, str], reliable: bool, nodes: list[NodeProcess], restart: dict[str, float], rss: list[dict[str, Any]]
) -> None:
    """Start the node again; note when it was up (subscribed) and its resident memory then."""
    nodes.append(start_node(env, reliable))
    restart["up"] = time.monotonic()
    rss.append({"pid": nodes[-1].proc.pid, "start_mb": rss_mb(nodes[-1].proc.pid)})


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=30.0, help="wall time of the run")
    p.add_argument("--rate", type=float, default=10.0, help="playback speed (10: 5 hours of robot time in 30 min)")
    p.add_argument("--segments", type=int, default=6, help="distinct simulated segments, cycled")
    p.add_argument("--steps", type=int, default=8, help="steps per terrain in a segment (6 terrains)")
    p.add_argument("--outage-every", type=float, default=3.0, help="minutes of wall time between foot outages")
    p.add_argument("--kill-at", type=float, default=0.5, help="fraction of the run at which the node is killed")
    p.add_argument("--seed", type=int, default=500)
    p.add_argument("--best-effort", action="store_true", help="best-effort inputs (the node's default on a robot)")
    p.add_argument(
        "--announce", type=float, help="the player's and listener's participant announcement period, s (Fast DDS: 3)"
    )
    p.add_argument("--json")
    a = p.parse_args()
    if a.announce is not None and not 0.05 <= a.announce <= 3600:
        p.error(f"--announce {a.announce}: allowed are 0.05 to 3600 s")
    model = load_model_file(default_model_path())
    env = use_local_dds()  # the node's environment
    announce = None
    if a.announce is not None:  # the player (this process) and the listener announce more often
        announce = announce_every(a.announce)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.monotonic()
        segments = make_segments(Path(d), model, a.segments, a.steps, a.seed)
        prepare_s = time.monotonic() - t0
    topics = list(model.spec.topics)
    listener_env = env if announce is None else env | {v: str(announce) for v in PROFILE_VARS}
    listener = ResultListener(listener_env, QUEUE_DEPTH, diagnostics=True)
    player = Player(topics, not a.best_effort)
    nodes = [start_node(env, not a.best_effort)]
    player.wait_subscribed()
    listener.wait_matched()
    rss = [{"pid": nodes[0].proc.pid, "start_mb": rss_mb(nodes[0].proc.pid)}]
    played: list[dict[str, Any]] = []  # per segment: offset, dead foot, wall span, the IMU stamps' publish times
    run_s, kill_wall, restart = 60.0 * a.minutes, None, {}
    restarter: threading.Thread | None = None  # the restart, once the node is killed
    start = time.monotonic()
    offset, k = 0, 0
    next_outage = 60.0 * a.outage_every
    outages = 0
    stalls: list[dict[str, Any]] = []  # publish() calls of this process slower than STALL_S
    cpu = [cpu_times()]  # the machine's CPU time, once a minute

    def faults_now() -> tuple[float, dict[str, tuple[int, int, int]]]:
        pids = {"node": nodes[-1].proc.pid, "listener": listener.proc.pid, "player": os.getpid()}
        return time.monotonic(), {name: (pid, *page_faults(pid)) for name, pid in pids.items()}

    faults = [faults_now()]
    while time.monotonic() - start < run_s:
        elapsed = time.monotonic() - start
        dead = None
        if elapsed >= next_outage:
            dead, next_outage, outages = FEET[outages % 4], next_outage + 60.0 * a.outage_every, outages + 1
        seg = segments[k % a.segments]
        messages = list(seg.played(dead))
        clock_stamps, clock_walls = [], []
        wall0, log0 = time.monotonic(), messages[0][0]
        i, n = 0, len(messages)
        while i < n:
            now = time.monotonic()
            due_log = log0 + (now - wall0) * a.rate
            while i < n and messages[i][0] <= due_log:
                _, topic, raw = messages[i]
                if topic in player.pubs:
                    t_pub = time.monotonic()
                    player.pubs[topic].publish(shifted(raw, offset))
                    if time.monotonic() - t_pub > STALL_S:
                        stalls.append({"wall_s": t_pub - start, "ms": 1e3 * (time.monotonic() - t_pub), "topic": topic})
                    if topic.endswith("imu"):
                        sec, nsec = _STAMP.unpack_from(raw, 4)
                        clock_stamps.append(sec + offset + nsec * 1e-9)
                        clock_walls.append(time.monotonic())
                i += 1
            if kill_wall is None and time.monotonic() - start > a.kill_at * run_s:
                kill_wall = time.monotonic()
                rss[0]["end_mb"] = rss_mb(nodes[0].proc.pid)
                nodes[0].proc.send_signal(signal.SIGKILL)
                nodes[0].proc.wait()
                # started beside this loop, which goes on publishing at the rate, as a robot's
                # sensors do while a node restarts
                restarter = threading.Thread(target=restart_node, args=(env, not a.best_effort, nodes, restart, rss))
                restart["killed"] = kill_wall
                restarter.start()
            if time.monotonic() - cpu[-1][0] >= 60.0:
                cpu.append(cpu_times())
                faults.append(faults_now())
            time.sleep(0.002)
        played.append(
            {
                "segment": k % a.segments,
                "dead": dead,
                "offset": offset,
                "wall": (wall0, time.monotonic()),
                "clock": (np.array(clock_stamps), np.array(clock_walls)),
            }
        )
        offset += int(np.ceil(seg.end - seg.start)) + 10  # stamps run on, with a pause between segments
        k += 1
    if restarter is not None:
        restarter.join()
    time.sleep(5.0)
    rss[-1]["end_mb"] = rss_mb(nodes[-1].proc.pid)
    for node in nodes[1:]:
        node.stop()
    player.spinner.stop()
    listener.stop()
    out = figures(a, segments, played, listener.steps, restart, rss, time.monotonic() - start, listener.diagnostics)
    out["publish_stalls"] = stalls
    out["machine_by_minute"] = machine_by_minute(cpu, start)
    out["faults_by_minute"] = faults_by_minute(faults, start)
    out["major_faults"] = {k: sum(r.get(f"{k}_major", 0) for r in out["faults_by_minute"]) for k in faults[0][1]}
    out["reliable"] = not a.best_effort
    out["publishers_announce_s"] = a.announce
    out["prepare_s"] = prepare_s
    if announce is not None:
        announce.unlink(missing_ok=True)
    for key, value in out.items():
        if key not in ("latency_by_minute", "node_callback_by_minute", "machine_by_minute", "faults_by_minute"):
            print(f"{key}: {value:.3f}" if isinstance(value, float) else f"{key}: {value}")
    if a.json:
        write_json(a.json, out)


COUNTED = ("dropped samples: ", "steps ", "event ", "samples without ", "samples held: ", "discovery retried")  # counts


def counts(values: dict[str, str]) -> dict[str, float]:
    """The node's numeric counts (COUNTED keys) in one /diagnostics message."""
    out = {}
    for key, value in values.items():
        if key.startswith(COUNTED):
            try:
                out[key] = float(value)
            except ValueError:
                continue
    return out


def final_counts(diagnostics: list[tuple[float, dict[str, str]]], killed: float) -> dict[str, dict[str, float]]:
    """Each node process's counts in its last /diagnostics (before the kill, and at the end): every
    reason it counted a sample or a step dropped, held or skipped, and how often."""
    first = [v for t, v in diagnostics if t < killed][-1:]
    second = [v for t, v in diagnostics if t >= killed][-1:]
    return {"first_process": counts(first[0]) if first else {}, "second_process": counts(second[0]) if second else {}}


def counters_changed(diagnostics: list[tuple[float, dict[str, str]]], t0: float, t1: float) -> dict[str, float]:
    """How the node's counts changed from just before ``t0`` to just after ``t1``: why a step was
    lost, where the node counted it."""
    before = [v for t, v in diagnostics if t <= t0][-1:]
    after = [v for t, v in diagnostics if t >= t1][:1]
    if not before or not after:
        return {}
    was = counts(before[0])
    return {key: n - was.get(key, 0.0) for key, n in counts(after[0]).items() if n != was.get(key, 0.0)}


def received_after(step: tuple[float, float, dict[str, Any] | None]) -> float | None:
    """Seconds from a step's end (its last clock message published) to its result's arrival."""
    return None if step[2] is None else float(step[2]["received"] - step[1])


CALLBACK = "callback ms (max since last)"  # the node's slowest message callback between two /diagnostics


def node_callback_by_minute(diagnostics: list[tuple[float, dict[str, str]]], t_start: float) -> list[dict[str, float]]:
    """The node's slowest message callback per minute of wall time, from its /diagnostics: whether
    a slow step was the node's own time or came from outside it (transport, this process, the
    machine)."""
    worst: dict[int, float] = {}
    for t, values in diagnostics:
        try:
            ms = float(values[CALLBACK])
        except (KeyError, ValueError):
            continue
        m = int((t - t_start) // 60)
        worst[m] = max(worst.get(m, 0.0), ms)
    return [{"minute": m, "callback_ms_max": ms} for m, ms in sorted(worst.items())]


def restart_matching(
    diagnostics: list[tuple[float, dict[str, str]]], up: float, results: list[dict[str, Any]]
) -> dict[str, float | None]:
    """After the restart, seconds from the new node being up to: its first /diagnostics, the first
    that says every input topic has a publisher matched on its side (sent at each match), the first
    with a message received, and its first result: where a slow resumption spends its time."""

    def first(pred: Any) -> float | None:
        return next((t - up for t, v in diagnostics if t >= up and pred(v)), None)

    def all_matched(v: dict[str, str]) -> bool:
        counts = [int(x) for k, x in v.items() if k.startswith("publishers ")]
        return bool(counts) and min(counts) > 0

    received = lambda v: any(int(x) > 0 for k, x in v.items() if k.startswith("received "))  # noqa: E731
    return {
        "first_diagnostics_s": first(lambda v: True),
        "all_inputs_matched_s": first(all_matched),
        "first_message_received_s": first(received),
        "first_result_s": next((r["received"] - up for r in results if r["received"] >= up), None),
    }


def latency_by_minute(lat: np.ndarray) -> list[dict[str, float]]:
    """Step latency per minute of wall time (p50, p99, max, steps): where a tail came from."""
    out = []
    for m in range(int(lat[:, 0].max() // 60) + 1):
        ms = lat[(lat[:, 0] >= 60 * m) & (lat[:, 0] < 60 * (m + 1)), 1]
        if len(ms):
            p50, p99 = np.percentile(ms, [50, 99])
            out.append({"minute": m, "p50": float(p50), "p99": float(p99), "max": float(ms.max()), "steps": len(ms)})
    return out


def figures(
    a: argparse.Namespace,
    segments: list[Segment],
    played: list[dict[str, Any]],
    results: list[dict[str, Any]],
    restart: dict[str, float],
    rss: list[dict[str, Any]],
    wall_s: float,
    diagnostics: list[tuple[float, dict[str, str]]],
) -> dict[str, Any]:
    got = {(round(r["start"], 3), round(r["end"], 3)): r for r in results}
    expected = lost_up = lost_down = lost_after_up = 0
    first_whole: tuple[float, float, dict[str, Any] | None] | None = None  # the first step begun after the restart
    lost_at: list[dict[str, Any]] = []  # where each step lost while the node was up was
    by_model: dict[str, list[bool]] = {}
    latencies: list[tuple[float, float]] = []  # (wall time since start, ms)
    down = (restart.get("killed", np.inf), restart.get("up", np.inf))
    first_after = min((r["received"] for r in results if r["received"] > down[1]), default=np.nan)
    t_start = played[0]["wall"][0]
    for seg_run in played:
        seg = segments[seg_run["segment"]]
        stamps, walls = seg_run["clock"]
        for e in seg.expected[seg_run["dead"]]:
            end = e["end"] + seg_run["offset"]
            key = (round(e["start"] + seg_run["offset"], 3), round(end, 3))
            j = int(np.searchsorted(stamps, end - 1e-5))
            published = walls[j] if j < len(walls) and abs(stamps[j] - end) < 1e-5 else np.nan
            if np.isnan(published):  # the segment was cut short at the end of the run
                continue
            expected += 1
            live = got.get(key)
            i0 = int(np.searchsorted(stamps, e["start"] + seg_run["offset"] - 1e-5))
            began = walls[min(i0, len(walls) - 1)]  # when the step's first clock message was published
            if began >= down[1] and (first_whole is None or began < first_whole[0]):
                first_whole = (began, published, live)
            if live is None:
                if down[0] - 1.0 <= published <= first_after:  # killed, restarting, rediscovered by DDS
                    lost_down += 1
                    lost_after_up += int(began >= down[1])  # though the restarted node was up when it began
                else:
                    lost_up += 1
                    lost_at.append(
                        {
                            "wall_s": published - t_start,
                            "start": key[0],
                            "dead": seg_run["dead"],
                            "counters_changed": counters_changed(diagnostics, published - 5.0, published + 5.0),
                        }
                    )
                continue
            by_model.setdefault("primary" if live["model"] == "primary" else "fallback", []).append(
                live["label"] == e["truth"]
            )
            latencies.append((published - t_start, 1e3 * (live["received"] - published)))
    lat = np.array(latencies)
    first, last = lat[lat[:, 0] < 300, 1], lat[lat[:, 0] > lat[:, 0].max() - 300, 1]
    return {
        "wall_s": wall_s,
        "robot_hours": sum(segments[s["segment"]].end - segments[s["segment"]].start for s in played) / 3600,
        "segments_played": len(played),
        "foot_outages": sum(s["dead"] is not None for s in played),
        "diagnostics_received": len(diagnostics),
        "final_counts": final_counts(diagnostics, down[0]),
        "steps_expected": expected,
        "steps_published_matched": expected - lost_up - lost_down,
        "steps_published_total": len(results),
        "steps_lost_while_up": lost_up,
        "steps_lost_while_down": lost_down,
        "lost_while_up": lost_at,
        "restart_s": down[1] - down[0],
        "first_step_after_restart_s": first_after - down[1],
        "steps_lost_begun_after_restart": lost_after_up,
        "restarted_node_matched": restart_matching(diagnostics, down[1], results),
        "first_step_begun_after_restart": None
        if first_whole is None
        else {
            "began_s_after_up": float(first_whole[0] - down[1]),
            "ended_s_after_up": float(first_whole[1] - down[1]),
            "published": first_whole[2] is not None,
            "received_s_after_end": received_after(first_whole),
        },
        "accuracy_primary": float(np.mean(by_model.get("primary", [np.nan]))),
        "steps_primary": len(by_model.get("primary", [])),
        "accuracy_fallback": float(np.mean(by_model.get("fallback", [np.nan]))),
        "steps_fallback": len(by_model.get("fallback", [])),
        "rss_mb": rss,
        "rss_growth_mb_max": max(r["end_mb"] - r["start_mb"] for r in rss),
        "latency_ms_first5min_p50": float(np.percentile(first, 50)),
        "latency_ms_first5min_p99": float(np.percentile(first, 99)),
        "latency_ms_last5min_p50": float(np.percentile(last, 50)),
        "latency_ms_last5min_p99": float(np.percentile(last, 99)),
        "latency_p99_last_over_first": float(np.percentile(last, 99) / np.percentile(first, 99)),
        "latency_by_minute": latency_by_minute(lat),
        "node_callback_by_minute": node_callback_by_minute(diagnostics, t_start),
        "slowest_steps": [{"wall_s": float(t), "ms": float(ms)} for t, ms in lat[np.argsort(lat[:, 1])[-10:][::-1]]],
    }


if __name__ == "__main__":
    sys.exit(main())
