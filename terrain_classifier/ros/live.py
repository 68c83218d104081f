"""Drive the real node over DDS: start classifier_node in a process, play a bag to it, collect results.

Used by ``make demo``, the end-to-end test and the online benchmark. DDS discovery is kept on this
machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and on a domain of its own.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

QUEUE_DEPTH = 10000  # per topic, on both sides of a live run
LIVE_WAIT_S = 2.0  # the node's fusion_wait_s in a live run (bags played at 4-8x)
NODE_NAME = "terrain_classifier"


def local_dds_env(domain_id: int | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else 17 + os.getpid() % 80)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def use_local_dds(domain_id: int | None = None) -> dict[str, str]:
    """:func:`local_dds_env` for child processes, with this process's own rclpy (created after the
    call) put on the same domain and discovery range."""
    env = local_dds_env(domain_id)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
    return env


def interrupt(proc: subprocess.Popen[str], timeout: float) -> int:
    """SIGINT a process (as Ctrl-C would) and wait; one still running after ``timeout`` is killed."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)


class NodeProcess:
    """classifier_node in its own process, stopped with SIGINT (as Ctrl-C would): this package's
    (``python -m terrain_classifier.ros.node``), or ``command`` (an installed ``classifier_node``),
    with ``params_file`` and then ``params``."""

    def __init__(
        self,
        env: dict[str, str],
        params: dict[str, Any],
        args: tuple[str, ...] = (),
        command: list[str] | None = None,
        params_file: str | Path | None = None,
    ) -> None:
        cmd = [*(command or [sys.executable, "-m", "terrain_classifier.ros.node"]), *args, "--ros-args"]
        if params_file is not None:
            cmd += ["--params-file", str(params_file)]
        for k, v in params.items():
            value = str(v).lower() if isinstance(v, bool) else str(v)
            cmd += ["-p", f"{k}:={value}"]
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.output: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line.rstrip())

    def stop(self, timeout: float = 10.0) -> int:
        code = interrupt(self.proc, timeout)
        self._reader.join(2.0)
        return code


class Spinner:
    """An executor spun in a daemon thread until :meth:`stop`, which ends the thread by its own check
    (spin_once with a short timeout) and joins it before the executor is shut down, so the caller
    can destroy its node and shut its context down after. rclpy's ``Executor.spin`` in a thread,
    stopped by ``executor.shutdown()`` and the context's shutdown, raced them: once (a fresh-clone
    test run, 2026-12-20 (62c10a3)) the spinning thread kept the GIL in its wait loop and the test hung."""

    def __init__(self, executor: Any, period_s: float = 0.05) -> None:
        self.executor, self._period = executor, period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=self._period)
            except Exception:
                if self._stop.is_set():  # the context went down as it stopped: nothing lost
                    return
                raise  # a callback's error: the thread's excepthook prints it, as Executor.spin's would

    def stop(self, timeout_s: float = 5.0) -> None:
        """Idempotent: the thread ended (or given up on after ``timeout_s``), then the executor shut down."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self.executor.shutdown()


def wait_active(node: Any, node_proc: NodeProcess, timeout_s: float = 60.0) -> None:
    """Until the managed node says (its get_state service) that it is active: subscribed, publishing."""
    from lifecycle_msgs.srv import GetState

    client = node.create_client(GetState, f"/{NODE_NAME}/get_state")
    deadline = time.monotonic() + timeout_s
    while True:
        if node_proc.proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError("classifier_node did not become active:\n" + "\n".join(node_proc.output))
        if client.wait_for_service(timeout_sec=0.2):
            reply = client.call(GetState.Request(), timeout_sec=5.0)
            if reply is not None and reply.current_state.label == "active":
                break
        time.sleep(0.05)
    node.destroy_client(client)


def node_values(msg: Any) -> list[dict[str, str]]:
    """The key-value pairs of each classifier_node status in a /diagnostics message."""
    return [{v.key: v.value for v in s.values} for s in msg.status if s.name.startswith(f"{NODE_NAME}:")]


def _listen(depth: int, diagnostics: bool) -> None:
    """The body of a :class:`ResultListener` process: one JSON line per ``terrain/step`` result (and
    per classifier_node status on /diagnostics), stamped on arrival."""
    import json

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from terrain_classifier_msgs.msg import TerrainStep

    from .arguments import init
    from .messages import step_values

    init([])  # a signal stops the spin below, never a KeyboardInterrupt inside a callback
    node = rclpy.create_node("terrain_result_listener")

    def on_step(msg: TerrainStep) -> None:
        t = time.monotonic()
        print(json.dumps({"step": step_values(msg), "t": t}), flush=True)

    def on_diagnostics(msg: DiagnosticArray) -> None:
        t = time.monotonic()
        for values in node_values(msg):
            print(json.dumps({"diagnostics": values, "t": t}), flush=True)

    def on_matched(info: Any) -> None:  # the node's terrain/step publisher matched (or left) on this side
        print(json.dumps({"matched": int(info.current_count), "t": time.monotonic()}), flush=True)

    events = SubscriptionEventCallbacks(matched=on_matched)
    node.create_subscription(TerrainStep, "terrain/step", on_step, depth, event_callbacks=events)
    if diagnostics:
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 100)
    print("ready", flush=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        rclpy.try_shutdown()


class ResultListener:
    """The node's results (and, with ``diagnostics``, its /diagnostics) read in a process of its own,
    as a consumer on the robot would: each stamped when it arrived there (CLOCK_MONOTONIC, the same
    clock in every process), so a player holding this process's GIL cannot delay the reading.
    ``steps``: step_values dicts with ``received``; ``diagnostics``: (arrival, values);
    ``matched``: publishers of ``terrain/step`` matched on the listener's side."""

    def __init__(self, env: dict[str, str], depth: int = QUEUE_DEPTH, diagnostics: bool = False) -> None:
        code = f"from terrain_classifier.ros.live import _listen; _listen({int(depth)}, {bool(diagnostics)})"
        self.proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True)
        self.steps: list[dict[str, Any]] = []
        self.diagnostics: list[tuple[float, dict[str, str]]] = []
        self.matched = 0
        assert self.proc.stdout is not None
        if self.proc.stdout.readline().strip() != "ready":
            raise RuntimeError("the result listener did not start")
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        import json

        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            d = json.loads(line)
            if "step" in d:
                self.steps.append({**d["step"], "received": d["t"]})
            elif "matched" in d:
                self.matched = d["matched"]
            else:
                self.diagnostics.append((d["t"], d["diagnostics"]))

    def wait_matched(self, timeout: float = 30.0) -> None:
        """Until the node's ``terrain/step`` publisher has matched this listener: DDS can match the
        node's inputs a second or more before its results' reader, and a result sent in between is
        lost to the listener (not by the node)."""
        deadline = time.monotonic() + timeout
        while self.matched == 0:
            if time.monotonic() > deadline:
                raise RuntimeError("the node's terrain/step publisher never matched the result listener")
            time.sleep(0.02)

    def stop(self, timeout: float = 20.0) -> None:
        interrupt(self.proc, timeout)
        self._reader.join(5)


def node_sees_publishers(node: Any, topics: list[str], last: dict[str, str] | None = None) -> Callable[[], bool]:
    """A ``ready`` for :func:`play`: true once classifier_node says on /diagnostics that each of
    ``topics`` has a publisher matched on its side (its ``publishers <topic>``, sent at each match).
    ``last`` (if given) keeps the node's latest /diagnostics values."""
    from diagnostic_msgs.msg import DiagnosticArray

    seen: dict[str, int] = {}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for values in node_values(msg):
            seen.update((k[11:], int(v)) for k, v in values.items() if k.startswith("publishers "))
            if last is not None:
                last.update(values)

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 100)
    return lambda: all(seen.get(t, 0) > 0 for t in topics)


def _until_quiet(last: list[float], quiet_s: float, timeout_s: float) -> None:
    """Until nothing has arrived for ``quiet_s`` (``last[0]``: when something last did), at most ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() - last[0] < quiet_s and time.monotonic() < end:
        time.sleep(0.1)


# seconds the driver waits after the node reports every input matched: fresh-clone test runs lost the
# first 12 s of two feet of a bag played at 8x (8.6 s of samples without fl and fr) although both
# sides had matched, as a restarted node got no data for up to 2.4 s after matching
LIVE_AFTER_READY_S = 3.0


def run_live(
    bag: str | Path,
    model_path: str | Path,
    rate: float = 4.0,
    on_result: Callable[[dict[str, Any]], None] | None = None,
    settle_s: float = 3.0,
    node_params: dict[str, Any] | None = None,
    timeout_s: float = 300.0,
    clock: bool = False,
    on_active: Callable[[subprocess.Popen[str]], None] | None = None,
    node_command: list[str] | None = None,
    node_env: dict[str, str] | None = None,
    params_file: str | Path | None = None,
) -> tuple[list[dict[str, Any]], list[str]]:
    """Play ``bag`` to a fresh classifier_node; return the step results it published (with the
    estimate published for each step), and its log.
    With ``clock`` the player also publishes /clock (for a node with use_sim_time); ``on_active`` is
    given the node's process once it is active, before the bag is played (a test that signals it).
    ``node_command``, ``node_env`` (over this process's) and ``params_file``: an installed node, as
    a ROS install starts it (NodeProcess)."""
    env = {**use_local_dds(), **(node_env or {})}
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from terrain_classifier_msgs.msg import TerrainEstimate, TerrainStep

    from ..core.modelfile import load_model_file
    from .messages import estimate_values, step_values
    from .player import play

    # reliable, with queues deep enough (about 12 s of the bag at 8x) that a busy machine cannot
    # overwrite messages the node has not taken yet; the player keeps as many for resending
    # and a fusion wait of 2 s of stamps (0.25-0.5 s of wall at 4-8x): a starved process can deliver a
    # topic that late (a fresh-clone run saw two feet 3.8 s of samples 'missing' at 0.5 s)
    params = {"model_path": str(model_path), "reliable": True, "qos_depth": QUEUE_DEPTH, "fusion_wait_s": LIVE_WAIT_S}
    params.update(node_params or {})
    node_proc = NodeProcess(env, params, command=node_command, params_file=params_file)
    context = rclpy.Context()
    rclpy.init(context=context)
    results: list[dict[str, Any]] = []
    diagnostics: dict[str, str] = {}  # the node's last word, in the log: what it received and dropped
    last = [time.monotonic()]
    spinner: Spinner | None = None
    try:
        node = rclpy.create_node("terrain_live_driver", context=context)

        def on_step(msg: TerrainStep) -> None:
            r = step_values(msg)
            r["received"] = time.monotonic()
            results.append(r)
            last[0] = time.monotonic()
            if on_result is not None:
                on_result(r)

        estimates: dict[tuple[float, float], dict[str, Any]] = {}
        node.create_subscription(TerrainStep, "terrain/step", on_step, 1000)
        node.create_subscription(
            TerrainEstimate, "terrain/estimate", lambda m: estimates.update([estimate_values(m)]), 1000
        )
        topics = list(load_model_file(model_path).spec.topics)
        ready = node_sees_publishers(node, topics, diagnostics)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spinner = Spinner(executor)
        wait_active(node, node_proc)
        if on_active is not None:
            on_active(node_proc.proc)
        # wait for the node's inputs only (nobody subscribes the bag's ground-truth topic), on both sides
        play(
            node,
            bag,
            rate=rate,
            clock=clock,
            depth=QUEUE_DEPTH,
            wait_for=topics,
            ready=ready,
            after_ready_s=LIVE_AFTER_READY_S,
        )
        last[0] = time.monotonic()
        _until_quiet(last, settle_s, timeout_s)
        spinner.stop()
        node.destroy_node()
        for res in results:  # each step's filtered estimate, published beside it
            res.update(estimates.get((res["start"], res["end"]), {}))
    finally:
        if spinner is not None:  # before the context: spinning on a shut-down context takes the GIL for good
            spinner.stop()
        rclpy.try_shutdown(context=context)
        node_proc.stop()
    return results, [*node_proc.output, f"last /diagnostics: {diagnostics}"]
