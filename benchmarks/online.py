"""Online figures measured on this machine; prints them and writes JSON.

    python benchmarks/online.py [--json FILE] [--model MODEL] [--rates 2500,5000,...] [--latency-steps 16]

- streaming_update_us_median / _p99: one per-sample update of a GRU-350 with 22 inputs (numpy
  StreamingRNN), beside a plain torch GRUCell call in the same run;
- step_latency_ms_median / _p99 / _steps: over Fast DDS, from the publication of the message that
  ends a step (found by running the same messages through the same pipeline offline) to the moment
  the node's ``terrain/step`` result arrives at a listener process (the results' only reader);
  classifier_node runs in its own process, a walk of ``--latency-steps`` steps per terrain is played
  at ``--latency-rate`` (default 2,000 messages/s, 4x DyRET's rate). Publication time is taken just
  before ``publish()``, so the figure includes transport both ways;
- echo_step_latency_ms_median / _p99: the same measurement with the node replaced by an rclpy echo
  process that does no work (takes the messages raw, publishes a ready-made result of the node's
  size on each step-ending message): the floor that rclpy and DDS set on this machine;
- max_rate_msgs_per_s, max_rate_ratio_to_bare: the highest rate (of those tried) at which the node
  receives every message and publishes every step exactly as offline replay does, and the same
  for a bare rclpy subscriber (counting only) in its own process, both reliable with deep queues;
- model_update_us_median / _p99 / _mean: the same per-sample update for the model under test (the
  shipped one by default); with the front-end the mean is the amortised cost per sample;
- replay_x_realtime: ``replay_bag`` on a simulated walk, stamp span over wall time;
- startup_s_median, rss_mb_median (and _torch_path, _publishers_up; _echo, _echo_publishers_up: a
  bare rclpy node that only subscribes the same topics, the floor): classifier_node from process
  start to its subscriptions and publishers made (the log line it writes then), and its resident
  memory (VmRSS) a moment later, for the model file as shipped (format 2, read with numpy and
  safetensors) with no publisher up, for the same model as a format-1 file (torch.save: reading it
  imports torch, as every node did before 0.2), and for the shipped file with a publisher already up
  on every input (the sensor drivers running when the node starts); runs alternate, medians of
  ``--startups`` each.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from terrain_classifier.core.modelfile import ModelFile, load_model_file
from terrain_classifier.core.netconfig import NetConfig
from terrain_classifier.core.robots import robot_spec
from terrain_classifier.core.segmentation import SegmentationConfig
from terrain_classifier.core.streaming import StepClassifier, StreamingRNN
from terrain_classifier.data.bags import read_messages
from terrain_classifier.data.simulate import TERRAINS, simulate_walk
from terrain_classifier.files import write_json
from terrain_classifier.learning.network import TerrainModel, TerrainRNN
from terrain_classifier.replay import replay_bag
from terrain_classifier.resources import default_model_path
from terrain_classifier.ros.live import NodeProcess, ResultListener, Spinner, interrupt, local_dds_env, use_local_dds

DEPTH = 5000  # queue depth of every publisher and subscriber in the DDS runs


def streaming_update_us(n: int = 20000) -> tuple[float, float, float]:
    torch.manual_seed(0)
    spec = robot_spec("dyret")
    net = TerrainRNN(22, 6, NetConfig(cell="gru", hidden=350, fc=100, deltas=False))
    rnn = StreamingRNN(TerrainModel(net, list(TERRAINS), spec, spec.channels, SegmentationConfig()).runtime())
    xs = np.random.default_rng(0).normal(size=(n, 22)).astype(np.float32)
    times = np.empty(n)
    for i, x in enumerate(xs):
        t0 = time.perf_counter()
        rnn.update(x)
        times[i] = time.perf_counter() - t0
    cell = torch.nn.GRUCell(22, 350)
    h = torch.zeros(1, 350)
    xt = torch.from_numpy(xs[:, None, :])
    ref = np.empty(n // 4)
    with torch.no_grad():
        for i in range(n // 4):
            t0 = time.perf_counter()
            h = cell(xt[i], h)
            ref[i] = time.perf_counter() - t0
    return 1e6 * float(np.median(times)), 1e6 * float(np.percentile(times, 99)), 1e6 * float(np.median(ref))


def model_update_us(model: ModelFile, n: int = 20000) -> dict[str, float]:
    """Per-sample cost of a model's streaming update on simulated-like input: median, p99, and the
    mean (with the front-end, most samples only fill the ring buffer and every hop-th one runs the
    spectrum and the GRU, so the mean is the amortised cost)."""
    rnn = StreamingRNN(model)
    xs = np.random.default_rng(1).normal(size=(n, len(model.channels))).astype(np.float32) * 10
    times = np.empty(n)
    for i, x in enumerate(xs):
        if i % 600 == 0:
            rnn.reset()  # a step of 6 s
        t0 = time.perf_counter()
        rnn.update(x)
        times[i] = time.perf_counter() - t0
    us = 1e6 * times
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "mean": float(us.mean())}


def replay_speed(model: ModelFile, bag: Path, repeats: int = 3) -> float:
    """Median over ``repeats`` runs of stamp span / wall time."""
    speeds = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        report = replay_bag(model, bag)
        wall = time.perf_counter() - t0
        speeds.append((report.steps[-1]["end"] - report.steps[0]["start"]) / wall)
    return float(np.median(speeds))


# --- start-up ----------------------------------------------------------------------------------


def write_format1(model_path: Path, out: Path) -> Path:
    """The same model as a format-1 file (a torch.save archive of plain data, as before 0.2)."""
    model = replace(load_model_file(model_path), fallbacks=[])  # format 1 had no fallback models
    meta = {**model.metadata(), "format_version": 1}
    payload = {
        "format": meta["format"],
        "format_version": 1,
        "metadata": json.dumps(meta),
        "state_dict": {k: torch.from_numpy(np.array(v)) for k, v in model.weights.items()},
    }
    if model.novelty is not None:
        payload["novelty"] = {k: torch.from_numpy(np.array(v)) for k, v in model.novelty.arrays().items()}
    torch.save(payload, out)
    if load_model_file(out).metadata() != model.metadata():
        raise RuntimeError("the format-1 copy does not read back as the same model")
    return out


ECHO_STARTUP = """
import sys, rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu
rclpy.init()
node = rclpy.create_node("terrain_bench_echo_startup")
subs = [node.create_subscription(Imu if t.endswith("imu") else WrenchStamped, t, print, qos_profile_sensor_data)
        for t in sys.argv[1:]]
node.get_logger().info("model none: subscribed")
rclpy.spin(node)
"""


def node_startup(
    model_path: Path | None, timeout: float = 30.0, topics: list[str] | None = None
) -> tuple[float, float]:
    """(seconds from process start to the node's 'model ...' log line, VmRSS in MB just after);
    ``model_path`` None: an echo node that only subscribes ``topics`` (rclpy's own floor)."""
    env = local_dds_env()
    cmd = [sys.executable, "-m", "terrain_classifier.ros.node", "--ros-args", "-p", f"model_path:={model_path}"]
    if model_path is None:
        cmd = [sys.executable, "-c", ECHO_STARTUP, *(topics or [])]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:  # the node logs this line at activation: its subscriptions are made
            if "]: model " in line:
                ready = time.perf_counter() - t0
                break
        else:
            raise RuntimeError(f"classifier_node exited with {proc.wait()} before it was ready")
        time.sleep(0.3)
        status = Path(f"/proc/{proc.pid}/status").read_text()
        rss = next(int(x.split()[1]) for x in status.splitlines() if x.startswith("VmRSS:")) / 1024
    finally:
        interrupt(proc, timeout)
    return ready, rss


def startup_figures(model_path: Path, tmp: Path, repeats: int, topics: list[str]) -> dict[str, float]:
    """Start-up with no publisher up (the discovery look makes its throwaways), the same model as a
    format-1 file, and with a publisher already up on every input (a driver running when the node
    starts: the look ends when it sees them); runs alternate, medians of ``repeats`` each."""
    use_local_dds()  # this process's publishers on the node's domain
    old = write_format1(model_path, tmp / "format1.pt")
    runs: dict[str, list[tuple[float, float]]] = {
        "": [], "_torch_path": [], "_publishers_up": [], "_echo": [], "_echo_publishers_up": [],
    }  # fmt: skip
    node_startup(model_path)  # one untimed start: the files in the page cache for both
    for _ in range(repeats):
        runs[""].append(node_startup(model_path))
        runs["_echo"].append(node_startup(None, topics=topics))
        runs["_torch_path"].append(node_startup(old))
        driver = Driver(topics)
        try:
            runs["_publishers_up"].append(node_startup(model_path))
            runs["_echo_publishers_up"].append(node_startup(None, topics=topics))
        finally:
            driver.close()
    out = {}
    for suffix, values in runs.items():
        out[f"startup_s_median{suffix}"] = float(np.median([v[0] for v in values]))
        out[f"rss_mb_median{suffix}"] = float(np.median([v[1] for v in values]))
    out["startup_ratio_torch_to_numpy"] = out["startup_s_median_torch_path"] / out["startup_s_median"]
    out["rss_ratio_torch_to_numpy"] = out["rss_mb_median_torch_path"] / out["rss_mb_median"]
    return out


# --- DDS -------------------------------------------------------------------------------------


def offline_run(model: ModelFile, bag: Path) -> tuple[list[tuple[str, bytes]], list[tuple[int, dict[str, Any]]]]:
    """The bag's input messages (topic, raw CDR) in log order, and each step result with the index
    of the message that produced it, from the node's pipeline run offline."""
    pipeline = StepClassifier(model)
    msgs: list[tuple[str, bytes]] = []
    results: list[tuple[int, dict[str, Any]]] = []
    for m in read_messages(bag, list(pipeline.topics), raw=True):
        msgs.append((m.topic, m.raw))
        results += [(len(msgs) - 1, r.to_dict()) for r in pipeline.push_msg(m.topic, m.msg) if r.ok]
    return msgs, results


class Driver:
    """This process's side of the DDS runs: publishers for the node's inputs and a /diagnostics
    subscriber (the node's receive counts). Step results are read by a ResultListener process."""

    def __init__(self, topics: list[str]) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Imu

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("terrain_bench_driver", context=self.context)
        qos = QoSProfile(depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs = {t: self.node.create_publisher(Imu if t.endswith("imu") else WrenchStamped, t, qos) for t in topics}
        self.received: dict[str, int] = {}

        def on_diag(msg: DiagnosticArray) -> None:
            for status in msg.status:
                for kv in status.values:
                    if kv.key.startswith("received "):
                        self.received[kv.key[9:]] = int(kv.value)

        self.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinner = Spinner(self.executor)

    def wait_subscribed(self, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while not all(p.get_subscription_count() > 0 for p in self.pubs.values()):
            if time.monotonic() > deadline:
                raise RuntimeError("no subscriber appeared on the input topics")
            time.sleep(0.05)
        time.sleep(0.5)  # let the other endpoints match too

    def publish(self, msgs: list[tuple[str, bytes]], rate: float) -> tuple[np.ndarray, float]:
        """Publish at ``rate`` messages/s; returns each message's publication time and the rate achieved."""
        pubs = [self.pubs[t] for t, _ in msgs]
        stamps = np.empty(len(msgs))
        clock = time.monotonic  # CLOCK_MONOTONIC: comparable with the listener process's arrival times
        start = clock()
        for i, (pub, (_, raw)) in enumerate(zip(pubs, msgs)):
            delay = start + i / rate - clock()
            if delay > 0.001:
                time.sleep(delay)
            stamps[i] = clock()
            pub.publish(raw)
        return stamps, len(msgs) / (clock() - start)

    def close(self) -> None:
        import rclpy

        self._spinner.stop()  # the thread joined, then the executor shut down: before node and context
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _wait_quiet(get_count: Any, settle_s: float, timeout: float = 60.0) -> None:
    last, since, deadline = get_count(), time.monotonic(), time.monotonic() + timeout
    while time.monotonic() - since < settle_s and time.monotonic() < deadline:
        time.sleep(0.1)
        now = get_count()
        if now != last:
            last, since = now, time.monotonic()


def node_run(
    driver: Driver, env: dict[str, str], model_path: Path, msgs: list[tuple[str, bytes]], rate: float
) -> dict[str, Any]:
    listener = ResultListener(env)
    node = NodeProcess(env, {"model_path": str(model_path), "reliable": True, "qos_depth": DEPTH})
    try:
        driver.received.clear()
        driver.wait_subscribed()
        listener.wait_matched()  # else the first results can be lost to a late match, not by the node
        stamps, achieved = driver.publish(msgs, rate)
        _wait_quiet(lambda: (len(listener.steps), sum(driver.received.values())), settle_s=2.5)
    finally:
        node.stop()
        listener.stop()
    return {
        "stamps": stamps,
        "achieved": achieved,
        "results": list(listener.steps),
        "received": dict(driver.received),
    }


def same_as_offline(online: list[dict[str, Any]], offline: list[tuple[int, dict[str, Any]]]) -> bool:
    if len(online) != len(offline):
        return False
    for a, (_, b) in zip(online, offline):
        if abs(a["start"] - b["start"]) > 1e-6 or a["samples"] != b["samples"] or a["label"] != b["label"]:
            return False
        if any(abs(a["probabilities"][c] - p) > 1e-5 for c, p in b["probabilities"].items()):
            return False
    return True


def latencies_ms(
    arrivals: list[dict[str, Any]], offline: list[tuple[int, dict[str, Any]]], stamps: np.ndarray
) -> list[float]:
    """For each result that arrived: from the publication of the message that ended its step (the
    offline run says which) to its arrival at the listener."""
    ends = {(round(o["start"], 6), round(o["end"], 6)): i for i, o in offline}
    keys = ((round(r["start"], 6), round(r["end"], 6)) for r in arrivals)
    return [1e3 * (r["received"] - stamps[ends[k]]) for r, k in zip(arrivals, keys) if k in ends]


ECHO = """
import sys, rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import Imu
from terrain_classifier.ros.messages import stamp
from terrain_classifier_msgs.msg import TerrainStep
rclpy.init()
node = rclpy.create_node("terrain_bench_echo")
depth, classes, ends = int(sys.argv[1]), sys.argv[2].split(","), sys.argv[3]
steps = {int(i): (s, e) for i, s, e in (x.split(":") for x in ends.split(","))}
pub = node.create_publisher(TerrainStep, "terrain/step", 10)
count = [0]
def cb(_raw):
    i = count[0]
    count[0] += 1
    if i in steps:
        start, end = (float(t) for t in steps[i])
        pub.publish(TerrainStep(start=stamp(start), end=stamp(end), terrain=classes[0], probability=1.0,
                                classes=classes, probabilities=[0.0] * len(classes), model="primary"))
qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
subs = [node.create_subscription(Imu if t.endswith("imu") else WrenchStamped, t, cb, qos, raw=True)
        for t in sys.argv[4:]]
ex = SingleThreadedExecutor(); ex.add_node(node)
try:
    ex.spin()
except (KeyboardInterrupt, ExternalShutdownException):
    pass
except RuntimeError:  # rclpy's shutdown race under load (the node's main takes it so too): count what came
    time.sleep(0.5)
    if rclpy.ok():
        raise
print("received", count[0], flush=True)
"""


def echo_latency_run(
    driver: Driver,
    env: dict[str, str],
    msgs: list[tuple[str, bytes]],
    offline: list[tuple[int, dict[str, Any]]],
    rate: float,
) -> tuple[list[float], int]:
    """The floor of the step latency on this machine: an rclpy process that takes the same
    messages (raw, no work) and, on each message that ends a step, publishes a ready-made result of
    the node's size to the same listener; returns its latencies and the messages it received."""
    ends = ",".join(f"{i}:{o['start']!r}:{o['end']!r}" for i, o in offline)
    classes = ",".join(offline[0][1]["probabilities"])  # the classes a TerrainStep carries, in the same order
    listener = ResultListener(env)
    proc = subprocess.Popen(
        [sys.executable, "-c", ECHO, str(DEPTH), classes, ends, *driver.pubs],
        env=env, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        driver.wait_subscribed()
        listener.wait_matched()
        stamps, _ = driver.publish(msgs, rate)
        _wait_quiet(lambda: len(listener.steps), settle_s=2.5)
    finally:
        out = _interrupt(proc)
        listener.stop()
    got = [int(line.split()[1]) for line in out.splitlines() if line.startswith("received")]
    return latencies_ms(listener.steps, offline, stamps), (got[0] if got else -1)


BARE = """
import signal, sys, time, rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import Imu
rclpy.init()
node = rclpy.create_node("terrain_bench_bare")
count = [0]
def cb(_msg): count[0] += 1
qos = QoSProfile(depth=int(sys.argv[1]), reliability=ReliabilityPolicy.RELIABLE)
subs = [node.create_subscription(Imu if t.endswith("imu") else WrenchStamped, t, cb, qos) for t in sys.argv[2:]]
ex = SingleThreadedExecutor(); ex.add_node(node)
try:
    ex.spin()
except (KeyboardInterrupt, ExternalShutdownException):
    pass
except RuntimeError:  # rclpy's shutdown race under load (the node's main takes it so too): count what came
    time.sleep(0.5)
    if rclpy.ok():
        raise
print("received", count[0], flush=True)
"""


def bare_run(driver: Driver, env: dict[str, str], msgs: list[tuple[str, bytes]], rate: float) -> tuple[int, float]:
    proc = subprocess.Popen(
        [sys.executable, "-c", BARE, str(DEPTH), *driver.pubs], env=env, stdout=subprocess.PIPE, text=True
    )
    try:
        driver.wait_subscribed()
        _, achieved = driver.publish(msgs, rate)
        time.sleep(2.5)
    finally:
        out = _interrupt(proc)
    got = [int(line.split()[1]) for line in out.splitlines() if line.startswith("received")]
    return (got[0] if got else -1), achieved


def _interrupt(proc: subprocess.Popen[str], timeout: float = 20.0) -> str:
    """SIGINT a helper process and return its output (one line, written as it exits); one that does
    not exit (an rclpy shutdown that hung, seen once at 5,000 msg/s) is killed, and its count is
    then missing (-1)."""
    interrupt(proc, timeout)
    assert proc.stdout is not None
    return proc.stdout.read()


def percentiles(values: list[float], prefix: str) -> dict[str, Any]:
    return {
        f"{prefix}_median": float(np.median(values)) if values else None,
        f"{prefix}_p99": float(np.percentile(values, 99)) if values else None,
        f"{prefix}_steps": len(values),
    }


def dds_figures(
    model_path: Path, model: ModelFile, bag: Path, latency_bag: Path, rates: list[float], latency_rate: float
) -> dict[str, Any]:
    env = use_local_dds()
    msgs, offline = offline_run(model, bag)
    lat_msgs, lat_offline = offline_run(model, latency_bag)
    driver = Driver(sorted({t for t, _ in msgs}))
    out: dict[str, Any] = {"dds_messages_per_run": len(msgs), "dds_steps_per_run": len(offline)}
    try:
        # latency: the node, then the bare echo, on the longer walk
        run = node_run(driver, env, model_path, lat_msgs, rate=latency_rate)
        out.update(percentiles(latencies_ms(run["results"], lat_offline, run["stamps"]), "step_latency_ms"))
        out["latency_run_same_as_offline"] = same_as_offline(run["results"], lat_offline)
        echo, echo_received = echo_latency_run(driver, env, lat_msgs, lat_offline, latency_rate)
        out.update(percentiles(echo, "echo_step_latency_ms"))
        out["echo_received_all"] = echo_received == len(lat_msgs)
        out["latency_rate_msgs_per_s"] = latency_rate
        # sustained rate: the node, then a bare subscriber, at increasing rates until one loses
        per_rate: list[dict[str, Any]] = []
        node_ok = bare_ok = True
        node_max = bare_max = 0.0
        for rate in rates:
            entry: dict[str, Any] = {"rate": rate}
            if node_ok:
                run = node_run(driver, env, model_path, msgs, rate)
                received = sum(run["received"].values())
                node_ok = received == len(msgs) and same_as_offline(run["results"], offline)
                entry.update(
                    node_received=received, node_steps=len(run["results"]), node_ok=node_ok, achieved=run["achieved"]
                )
                if not node_ok:  # which steps, by their place in the walk: the first ones are a late match
                    got = {round(r["start"], 6) for r in run["results"]}
                    entry["node_steps_missing_at"] = [
                        k for k, (_, o) in enumerate(offline) if round(o["start"], 6) not in got
                    ]
                if node_ok:
                    node_max = max(node_max, run["achieved"])
            if bare_ok:
                got, achieved = bare_run(driver, env, msgs, rate)
                bare_ok = got == len(msgs)
                entry.update(bare_received=got, bare_ok=bare_ok, bare_achieved=achieved)
                if bare_ok:
                    bare_max = max(bare_max, achieved)
            per_rate.append(entry)
            print("  rate", json.dumps(entry), flush=True)
            if not node_ok and not bare_ok:
                break
        out["rates_tried"] = per_rate
        out["max_rate_msgs_per_s"] = node_max
        out["bare_max_rate_msgs_per_s"] = bare_max
        out["bare_lost_at_some_rate"] = not bare_ok
        out["max_rate_ratio_to_bare"] = node_max / bare_max if bare_max else None
    finally:
        driver.close()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json")
    p.add_argument("--model", default=None)
    p.add_argument("--rates", default="2500,5000,7500,10000,15000,20000", help="input rates to try, messages/s")
    p.add_argument("--steps", type=int, default=4, help="steps per terrain in the simulated walk of the rate runs")
    p.add_argument("--latency-steps", type=int, default=16, help="steps per terrain in the latency runs' walk")
    p.add_argument("--latency-rate", type=float, default=2000.0, help="input rate of the latency runs, messages/s")
    p.add_argument("--startups", type=int, default=7, help="node start-ups timed per model file format")
    p.add_argument("--only", choices=["startup"], help="only the start-up figures (beside the echo node's)")
    a = p.parse_args()
    torch.set_num_threads(1)
    started = time.monotonic()
    if a.only == "startup":
        model_path = Path(a.model) if a.model else default_model_path()
        with tempfile.TemporaryDirectory() as d:
            topics = sorted(StepClassifier(load_model_file(model_path)).topics)
            out = startup_figures(model_path, Path(d), a.startups, topics)
        out["seconds"] = time.monotonic() - started
        for k, v in out.items():
            print(f"{k}: {v:.3f}")
        if a.json:
            write_json(a.json, out)
        return
    med, p99, ref = streaming_update_us()
    out: dict[str, Any] = {
        "streaming_update_us_median": med,
        "streaming_update_us_p99": p99,
        "torch_grucell_us_median": ref,
    }
    model_path = Path(a.model) if a.model else default_model_path()
    if model_path is None:
        sys.exit("no model given and none shipped")
    model = load_model_file(model_path)
    for k, v in model_update_us(model).items():
        out[f"model_update_us_{k}"] = v
    with tempfile.TemporaryDirectory() as d:
        bag = simulate_walk(Path(d) / "walk", list(TERRAINS), steps=a.steps, speed=5, seed=777)
        out["replay_x_realtime"] = replay_speed(model, bag)
        latency_bag = simulate_walk(Path(d) / "long", list(TERRAINS), steps=a.latency_steps, speed=5, seed=778)
        rates = [float(r) for r in a.rates.split(",")]
        out.update(dds_figures(model_path, model, bag, latency_bag, rates, a.latency_rate))
        out.update(startup_figures(model_path, Path(d), a.startups, sorted(StepClassifier(model).topics)))
    out["seconds"] = time.monotonic() - started
    for k, v in out.items():
        if k != "rates_tried":
            print(f"{k}: {v:.2f}" if isinstance(v, float) else f"{k}: {v}")
    if a.json:
        write_json(a.json, out)


if __name__ == "__main__":
    main()
