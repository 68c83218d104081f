"""The node over real DDS (rclpy, Fast DDS) in its own process equals offline replay."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from terrain_classifier.core.modelfile import load_model_file
from terrain_classifier.core.properties import load_properties
from terrain_classifier.data.bags import open_bag, read_label_track
from terrain_classifier.data.simulate import TERRAINS, simulate_walk
from terrain_classifier.replay import replay_bag
from terrain_classifier.resources import default_model_path
from terrain_classifier.ros.live import run_live
from terrain_classifier.ros.participant import receive_buffer_cap

MODEL = default_model_path()
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
@pytest.mark.parametrize("sim_time", [False, True], ids=["wall-clock", "use_sim_time"])
def test_node_over_dds_equals_replay(tmp_path: Path, sim_time: bool) -> None:
    bag = simulate_walk(tmp_path / "walk", list(TERRAINS), steps=2, speed=5, seed=4242)
    table = ROOT / "config" / "terrain_properties.yaml"  # terrain/estimate's friction and speed limit
    offline = replay_bag(load_model_file(MODEL), bag, properties=load_properties(table))
    params = {"use_sim_time": True, "properties_path": str(table)} if sim_time else {"properties_path": str(table)}
    live, log = run_live(bag, MODEL, rate=4.0, node_params=params, clock=sim_time)
    assert len(live) == len(offline.steps) >= 10, log
    for a, b in zip(live, offline.steps):
        # terrain_classifier_msgs/TerrainStep: stamped with the step's end in the data's time, to the ns
        assert abs(a["start"] - b["start"]) < 1e-9 and abs(a["end"] - b["end"]) < 1e-9 and a["stamp"] == a["end"]
        assert a["samples"] == b["samples"] and a["label"] == b["label"]
        assert a["probabilities"].keys() == b["probabilities"].keys()
        for c in a["probabilities"]:
            # the node's log with it: a fresh-clone run (2026-12-17, 8068c81) once differed by 1e-4, cause not found
            assert abs(a["probabilities"][c] - b["probabilities"][c]) < 1e-5, (a, b, log[-4000:])
        # the filtered estimate (terrain/estimate) too
        assert a["estimate"] == b["estimate"] and a["steps_since_change"] == b["steps_since_change"]
        assert abs(a["estimate_probability"] - b["estimate_probability"]) < 1e-5
        assert a["properties"].keys() == b["properties"].keys() == {"friction", "speed_limit"}
        assert all(abs(a["properties"][k] - b["properties"][k]) < 1e-5 for k in a["properties"]), (a, b)
    # the subscriber's results score what the online issue asks of the shipped model
    track = read_label_track(bag)
    assert track is not None
    correct = sum(track.for_step(r["start"], r["end"]) == r["label"] for r in live)
    assert correct / len(live) >= 0.90, (correct, len(live))


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
@pytest.mark.skipif(
    receive_buffer_cap() is not None, reason="net.core.rmem_max caps the node's UDP receive buffer below 4 MiB"
)
def test_a_node_stalled_for_a_second_loses_no_message(tmp_path: Path) -> None:
    """The node's process stopped (SIGSTOP) for 1 s of wall time after its first result, while a
    bag plays to it at 4x (2,000 messages/s): every step still equals replay, and every message of
    the bag reaches the node. With the system's default UDP receive buffer (208 KiB, about 0.1 s of
    this traffic) the kernel dropped what came in meanwhile (1,835 datagrams), reliable QoS resent it
    only at the publisher's next heartbeat (Fast DDS: 3 s), too late for the fusion, and a step was
    lost; fresh-clone test runs lost one so (2026-12-17). The node's profile asks for a larger
    buffer (ros/participant.py)."""
    import signal
    import threading

    bag = simulate_walk(tmp_path / "walk", ["grass", "sand"], steps=3, speed=5, seed=515)
    offline = replay_bag(load_model_file(MODEL), bag).steps
    node: list[subprocess.Popen[str]] = []
    stalled = threading.Event()

    def stall() -> None:
        node[0].send_signal(signal.SIGSTOP)
        try:
            threading.Event().wait(1.0)
        finally:
            node[0].send_signal(signal.SIGCONT)

    def on_result(_: dict) -> None:
        if not stalled.is_set():
            stalled.set()
            threading.Thread(target=stall, daemon=True).start()

    live, log = run_live(bag, MODEL, rate=4.0, on_result=on_result, on_active=node.append)
    assert stalled.is_set(), log
    assert [(r["start"], r["end"], r["samples"], r["label"]) for r in live] == [
        (s["start"], s["end"], s["samples"], s["label"]) for s in offline
    ], log[-4000:]
    diagnostics = _last_diagnostics(log[-1])
    assert diagnostics.get("steps published") == str(len(offline)), diagnostics
    with open_bag(bag) as reader:  # every message the bag holds on each input reached the node
        in_bag = {c.topic: c.msgcount for c in reader.connections if c.topic in load_model_file(MODEL).spec.topics}
    assert {t: int(diagnostics[f"received {t}"]) for t in in_bag} == in_bag, str(diagnostics)


def _last_diagnostics(line: str) -> dict[str, str]:
    """The node's last /diagnostics values, from the last line of run_live's log."""
    import ast

    prefix = "last /diagnostics: "
    assert line.startswith(prefix), line
    return ast.literal_eval(line[len(prefix) :])


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_managed_node_over_dds(tmp_path: Path) -> None:
    """classifier_node --no-autostart: configure, activate, deactivate, cleanup through its lifecycle
    services; it publishes only while active, every step of a bag played then, and /diagnostics says
    which state it is in. Then another model file through the parameter service, as `ros2 param set`
    sends it: refused while configured, taken after cleanup, loaded by the next configure (its path on
    /diagnostics)."""
    import time

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from terrain_classifier.ros.live import NodeProcess, Spinner, use_local_dds
    from terrain_classifier.ros.messages import step_values
    from terrain_classifier.ros.player import play
    from terrain_classifier_msgs.msg import TerrainStep

    bag = simulate_walk(tmp_path / "walk", ["grass", "sand"], 3, speed=5, seed=77)
    offline = replay_bag(load_model_file(MODEL), bag).steps
    expected = len(offline)
    env = use_local_dds()
    proc = NodeProcess(env, {"model_path": str(MODEL), "reliable": True, "qos_depth": 10000}, ("--no-autostart",))
    context = rclpy.Context()
    rclpy.init(context=context)
    spinner: Spinner | None = None
    try:
        node = rclpy.create_node("lifecycle_test", context=context)
        steps: list[TerrainStep] = []
        states: list[str] = []
        files: list[str] = []

        def on_diagnostics(m: DiagnosticArray) -> None:
            states.extend(v.value for v in m.status[0].values if v.key == "state")
            files.extend(v.value for v in m.status[0].values if v.key == "model file")

        node.create_subscription(TerrainStep, "terrain/step", steps.append, 1000)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 100)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spinner = Spinner(executor)
        change = node.create_client(ChangeState, "/terrain_classifier/change_state")
        get = node.create_client(GetState, "/terrain_classifier/get_state")
        assert change.wait_for_service(timeout_sec=30) and get.wait_for_service(timeout_sec=30), proc.output

        def state() -> str:
            return get.call(GetState.Request(), timeout_sec=10).current_state.label

        def transition(t: int) -> bool:
            return change.call(ChangeState.Request(transition=Transition(id=t)), timeout_sec=30).success

        setter = node.create_client(SetParameters, "/terrain_classifier/set_parameters")
        assert setter.wait_for_service(timeout_sec=30)

        def set_model(path: Path):
            request = SetParameters.Request(parameters=[Parameter("model_path", value=str(path)).to_parameter_msg()])
            return setter.call(request, timeout_sec=10).results[0]

        assert state() == "unconfigured"
        # transitions the state has not (rclpy's service raised RCLError out of the executor, and the
        # node died): refused, with a log line, and the node goes on
        assert not transition(Transition.TRANSITION_CLEANUP) and not transition(Transition.TRANSITION_ACTIVATE)
        assert state() == "unconfigured" and proc.proc.poll() is None
        deadline = time.monotonic() + 10
        while not any("refused: not allowed in state unconfigured" in line for line in proc.output):
            assert time.monotonic() < deadline, proc.output[-5:]
            time.sleep(0.05)
        assert transition(Transition.TRANSITION_CONFIGURE) and state() == "inactive"
        play(node, bag, rate=8.0, wait_for=[])  # inactive: nothing subscribed, nothing published
        time.sleep(1.0)
        assert steps == []
        assert transition(Transition.TRANSITION_ACTIVATE) and state() == "active"
        play(node, bag, rate=8.0)
        deadline = time.monotonic() + 20
        while len(steps) < expected and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)
        got = [step_values(s)["start"] for s in steps]
        assert len(steps) == expected >= 4, (got, [s["start"] for s in offline], proc.output[-5:])
        assert transition(Transition.TRANSITION_DEACTIVATE) and state() == "inactive"
        other = tmp_path / "retrained.safetensors"
        shutil.copy(MODEL, other)
        refused = set_model(other)
        assert not refused.successful and "deactivate, then cleanup" in refused.reason, refused.reason
        assert transition(Transition.TRANSITION_CLEANUP) and state() == "unconfigured"
        deadline = time.monotonic() + 10
        while "unconfigured" not in states[-1:] and time.monotonic() < deadline:  # a /diagnostics since
            time.sleep(0.05)
        assert {"inactive", "active", "unconfigured"} <= set(states), states
        assert set(files) == {str(MODEL)}, files
        assert set_model(other).successful
        assert transition(Transition.TRANSITION_CONFIGURE) and state() == "inactive"
        deadline = time.monotonic() + 5
        while files[-1] != str(other) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert files[-1] == str(other), files[-3:]
    finally:
        if spinner is not None:  # before the context, as run_live: a failed assert reports, not hangs
            spinner.stop()
        rclpy.try_shutdown(context=context)
        proc.stop()


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_the_first_step_is_not_lost(tmp_path: Path) -> None:
    """The node and a player started together: the first step of a bag whose first touchdown comes
    0.12 s after its first message (15 ms of wall time at 8x) is published, as replay gives it."""
    from terrain_classifier.data.simulate import simulate, write_bag

    bag = tmp_path / "early"
    write_bag(simulate(["grass"] * 3 + ["sand"] * 3, 5, seed=31, warmup_s=0.12), bag, seed=31)
    offline = replay_bag(load_model_file(MODEL), bag).steps
    assert offline[0]["start"] < 1000.2  # the first step opens 0.12 s into the bag
    live, log = run_live(bag, MODEL, rate=8.0, settle_s=2.0)
    assert [(r["start"], r["end"]) for r in live] == [(s["start"], s["end"]) for s in offline], log


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_a_restarted_node_loses_no_step_once_up() -> None:
    """classifier_node killed (SIGKILL) and started again at once, three times, while a publisher
    streams in real time: each time the first step it publishes is the first whose touchdown came
    after it and the publishers had matched. Before ros/participant.py the new node took the killed
    one's DDS ports, and received nothing for 1.3-2.4 s after matching in 4 of 5 restarts: a step lost
    in about half of them. The node holds no Fast DDS shared-memory port (whose owner's death can
    hang a publisher for good), and a killed node leaves no profile behind."""
    from benchmarks.restarts import restart_trials

    trials = restart_trials(4)  # a start, then three restarts
    lost = [t["steps_lost_after_up"] for t in trials]
    assert all(n is not None and n <= 0 for n in lost), trials
    assert [t["shm_ports"] for t in trials] == [0] * 4
    assert [t["profiles_left"] for t in trials] == [[]] * 4


def test_result_listener_reads_steps_and_diagnostics_in_its_own_process() -> None:
    """ResultListener (the benchmarks' reader): what it reads over DDS equals what was published,
    and each arrival is stamped on CLOCK_MONOTONIC between the publication and its return here."""
    import math
    import time

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from terrain_classifier.core.streaming import StepResult
    from terrain_classifier.ros.live import NODE_NAME, ResultListener, use_local_dds
    from terrain_classifier.ros.messages import step_message, step_values
    from terrain_classifier_msgs.msg import TerrainStep

    env = use_local_dds()
    listener = ResultListener(env, diagnostics=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("listener_test", context=context)
        steps = node.create_publisher(TerrainStep, "terrain/step", 10)
        diagnostics = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        deadline = time.monotonic() + 30
        while steps.get_subscription_count() == 0 or diagnostics.get_subscription_count() == 0:
            assert time.monotonic() < deadline, "the listener never subscribed"
            time.sleep(0.05)
        time.sleep(0.5)  # the listener's side of the match
        probabilities = {"grass": 0.25, "sand": 0.75}
        result = StepResult(1.5, 3.25, 200, "sand", 0.75, probabilities, model="imu", missing=("br",))
        status = step_message(result, ["grass", "sand"], "dyret")
        ours = DiagnosticStatus(name=f"{NODE_NAME}: inputs and steps", values=[KeyValue(key="state", value="active")])
        other = DiagnosticStatus(name="some_driver", values=[KeyValue(key="state", value="x")])
        sent = time.monotonic()
        steps.publish(status)
        diagnostics.publish(DiagnosticArray(status=[other, ours]))
        while (not listener.steps or not listener.diagnostics) and time.monotonic() < deadline:
            time.sleep(0.05)
        back = time.monotonic()
    finally:
        rclpy.try_shutdown(context=context)
        listener.stop()
    assert len(listener.steps) == 1 and len(listener.diagnostics) == 1, (listener.steps, listener.diagnostics)
    got = dict(listener.steps[0])
    assert sent < got.pop("received") < back
    expected = step_values(status)
    assert math.isnan(got.pop("novelty")) and math.isnan(expected.pop("novelty"))  # no score: NaN both sides
    assert got == expected and got["missing"] == ["br"] and got["model"] == "imu"
    t, values = listener.diagnostics[0]
    assert sent < t < back and values == {"state": "active"}  # only classifier_node's own status


def _in_process_node(ros_args: tuple[str, ...] = (), **params):
    """classifier_node (the shipped model) configured and active in a context of its own, with
    ``ros_args`` (remapping rules) given to that context as on the command line."""
    import rclpy
    from rclpy.parameter import Parameter

    from terrain_classifier.ros.live import use_local_dds
    from terrain_classifier.ros.node import ClassifierNode

    use_local_dds()
    context = rclpy.Context()
    rclpy.init(args=["classifier_node", "--ros-args", *ros_args] if ros_args else None, context=context)
    node = ClassifierNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    node.trigger_configure()
    node.trigger_activate()
    return context, node


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_the_node_filters_with_the_models_estimate_settings_unless_given_a_prior(tmp_path: Path) -> None:
    """switch_probability -1 (the default) takes the model's estimate settings, as replay does (a
    Husky model's 0.02 without the unknown state); a prior given as a parameter wins."""
    import rclpy

    from terrain_classifier.core.estimate import UNKNOWN
    from terrain_classifier.core.modelfile import read_tagged, write_tagged

    meta, tensors, _ = read_tagged(MODEL, "model", "terrain_classifier.model")
    own = {"switch_probability": 0.02, "unknown_state": False, "detection": 0.5}
    write_tagged(tmp_path / "m.safetensors", {**meta, "experiment": {**meta["experiment"], "estimate": own}}, tensors)
    for params, switch, states in (({}, 0.02, 6), ({"switch_probability": 0.4}, 0.4, 6)):
        context, node = _in_process_node(model_path=str(tmp_path / "m.safetensors"), **params)
        try:
            assert node.pipeline.filter.switch == switch and len(node.pipeline.filter.states) == states
            assert UNKNOWN not in node.pipeline.filter.states
        finally:
            node.destroy_node()
            rclpy.shutdown(context=context)
    context, node = _in_process_node()  # the shipped model has no settings of its own: the defaults
    try:
        assert node.pipeline.filter.switch == 0.3 and node.pipeline.filter.states[-1] == UNKNOWN
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_a_backlog_is_taken_in_one_wake_up() -> None:
    """Messages queued behind the one rclpy hands the callback are taken in the same executor
    wake-up (up to DRAIN), in order; the node's publishers carry no QoS-event handlers and each input
    only its matched one (reliable: and incompatible QoS), so the executor walks few waitables."""
    import time

    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from terrain_classifier.ros.node import DRAIN

    topic, n = "/dyret/sensor/contact/fl", DRAIN + 20
    context, node = _in_process_node(reliable=True, qos_depth=1000)
    try:
        assert all(not p.event_handlers for p in [node.pub_diag, *node._pubs])
        assert [len(s.event_handlers) for s in node.subscriptions] == [2] * 5  # matched, incompatible QoS
        pub_node = rclpy.create_node("backlog_test", context=context)
        pub = pub_node.create_publisher(
            WrenchStamped, topic, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        )
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline, "the node never subscribed"
            time.sleep(0.05)
        for i in range(n):
            msg = WrenchStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + i // 100, (i % 100) * 10_000_000
            msg.wrench.force.z = 10.0 + i
            pub.publish(msg)
        time.sleep(1.0)  # all queued at the node before it spins
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        wake_ups = 0
        while node.received[topic] == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.5)
            wake_ups += 1
        assert node.received[topic] == DRAIN, (node.received[topic], wake_ups)
        while node.received[topic] < n and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.5)
        assert node.received[topic] == n
        executor.shutdown()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_a_publisher_of_another_type_is_named_on_diagnostics(capfd: pytest.CaptureFixture[str]) -> None:
    """An input topic with a publisher of the wrong type (which DDS never matches) is named in the
    node's /diagnostics message; a best-effort publisher to a reliable node is named in its log."""
    import time

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    context, node = _in_process_node(reliable=True)
    other = rclpy.Context()
    rclpy.init(context=other)  # another participant: Fast DDS refuses two types on one topic in one
    try:
        driver = rclpy.create_node("wrong_type_driver", context=other)
        driver.create_publisher(String, "/dyret/sensor/imu", 10)
        best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        driver.create_publisher(WrenchStamped, "/dyret/sensor/contact/fr", best_effort)
        messages: list[str] = []
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: messages.append(m.status[0].message), 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 20
        expected = "/dyret/sensor/imu has a publisher of std_msgs/msg/String, not sensor_msgs/msg/Imu"
        while not any(expected in m for m in messages) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert any(expected in m for m in messages), messages
        executor.shutdown()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        rclpy.try_shutdown(context=other)
    err = capfd.readouterr().err
    assert "a publisher on /dyret/sensor/contact/fr offers QoS this reliable subscription does not accept" in err


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
@pytest.mark.parametrize(
    ("state", "signame"),
    [("unconfigured", "SIGINT"), ("inactive", "SIGTERM"), ("active", "SIGTERM"), ("configure refused", "SIGINT")],
)
def test_the_node_stops_on_a_signal_in_every_lifecycle_state(tmp_path: Path, state: str, signame: str) -> None:
    """SIGINT or SIGTERM: exit 0 and no traceback whatever the state, also after a configure refused for
    a property table that is an alias bomb (that configure once ran without end, signals ignored)."""
    import signal
    import time

    import rclpy
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rclpy.executors import SingleThreadedExecutor

    from terrain_classifier.ros.live import NodeProcess, Spinner, use_local_dds

    params = {"model_path": str(MODEL)}
    if state == "configure refused":
        bomb = tmp_path / "bomb.yaml"
        bomb.write_text(
            "\n".join(
                ["a: &a [x, x, x, x, x, x, x, x, x]"]
                + [f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi")]
            )
        )
        params["properties_path"] = str(bomb)
    # a name of its own: a node killed by an earlier test stays in the DDS graph for its lease (20 s),
    # and its services would answer for it
    name = f"signal_{state.replace(' ', '_')}_{os.getpid()}"
    args = ("--ros-args", "-r", f"__node:={name}")
    proc = NodeProcess(use_local_dds(), params, args if state == "active" else ("--no-autostart", *args))
    context = rclpy.Context()
    rclpy.init(context=context)
    spinner: Spinner | None = None
    try:
        node = rclpy.create_node("signal_test", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spinner = Spinner(executor)
        get = node.create_client(GetState, f"/{name}/get_state")
        change = node.create_client(ChangeState, f"/{name}/change_state")
        assert get.wait_for_service(timeout_sec=30) and change.wait_for_service(timeout_sec=30), proc.output

        def label() -> str:
            return get.call(GetState.Request(), timeout_sec=10).current_state.label

        if state in ("inactive", "configure refused"):
            configure = ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE))
            assert change.call(configure, timeout_sec=30).success == (state == "inactive"), proc.output[-5:]
        want = "unconfigured" if state == "configure refused" else state
        deadline = time.monotonic() + 30
        while label() != want:
            assert time.monotonic() < deadline, proc.output[-5:]
        proc.proc.send_signal(getattr(signal, signame))
        code = proc.proc.wait(timeout=30)
        proc._reader.join(5)
        assert code == 0 and not any("Traceback" in line for line in proc.output), proc.output[-10:]
        if state == "configure refused":
            assert any("values once its aliases are expanded" in line for line in proc.output), proc.output[-5:]
    finally:
        if spinner is not None:
            spinner.stop()
        rclpy.try_shutdown(context=context)
        proc.stop()


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_a_second_node_of_the_same_name_is_named_on_diagnostics() -> None:
    """Two nodes of one name on a graph (a launch file started twice) both run, and their services and
    parameters answer from either: the node's /diagnostics says so, with the count."""
    import time

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    name = f"namesake_{os.getpid()}"  # not terrain_classifier: earlier tests' nodes linger in the graph
    context, node = _in_process_node(("-r", f"__node:={name}"))
    other = rclpy.Context()
    rclpy.init(context=other)
    try:
        namesake = rclpy.create_node(name, context=other)  # kept: a node let go is destroyed
        reports: list[tuple[int, str]] = []

        def on_diagnostics(m: DiagnosticArray) -> None:
            reports.append((m.status[0].level[0], m.status[0].message))

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 20
        expected = f"1 other node(s) named /{name} on this ROS graph"
        while not any(expected in m for _, m in reports) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert any(expected in m and level >= 1 for level, m in reports), reports[-3:]  # WARN
        executor.shutdown()
        namesake.destroy_node()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        rclpy.try_shutdown(context=other)


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_a_remapped_input_is_looked_up_and_reported_by_its_new_name() -> None:
    """With a ROS remapping rule (``-r /dyret/sensor/imu:=/xsens/imu``) the node subscribes the new
    name, and its graph queries (the discovery look, the wrong-type check) and /diagnostics use it
    too: rcl's graph queries do not remap, so the node used to look for publishers on the old name,
    make every throwaway participant while the IMU's publisher was up, and report the old name."""
    import time

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from terrain_classifier.ros.participant import topics_without_publisher

    context, node = _in_process_node(ros_args=("-r", "/dyret/sensor/imu:=/xsens/imu"))
    other = rclpy.Context()
    rclpy.init(context=other)
    try:
        assert node.resolved["/dyret/sensor/imu"] == "/xsens/imu"
        assert node.resolved["/dyret/sensor/contact/fl"] == "/dyret/sensor/contact/fl"
        assert "/xsens/imu" in {sub.topic_name for sub in node.subscriptions}  # rclpy's own remapping
        driver = rclpy.create_node("remap_driver", context=other)
        driver.create_publisher(String, "/xsens/imu", 10)  # a wrong type: DDS never matches it
        values: list[dict[str, str]] = []
        messages: list[str] = []

        def on_diag(m: DiagnosticArray) -> None:
            messages.append(m.status[0].message)
            values.append({kv.key: kv.value for kv in m.status[0].values})

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        expected = "/xsens/imu has a publisher of std_msgs/msg/String, not sensor_msgs/msg/Imu"
        deadline = time.monotonic() + 20
        while not any(expected in m for m in messages) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert any(expected in m for m in messages), messages
        assert "received /xsens/imu" in values[-1] and "received /dyret/sensor/imu" not in values[-1]
        # the discovery look sees the new name's publisher (the feet have none here)
        missing = topics_without_publisher(node, list(node.resolved.values()), 0.5)
        assert "/xsens/imu" not in missing and "/dyret/sensor/contact/fl" in missing
        executor.shutdown()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        rclpy.try_shutdown(context=other)


def _default_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _play(walk: Path) -> subprocess.Popen:
    """`terrain play` through its console entry (its signal handler from the first line), started as
    from a terminal: SIGINT at its default. A suite run as a background job (`make test &`) hands its
    children SIGINT ignored, and a signal before the entry's first line was then lost (a CI run of
    0b558a1 on 2026-12-25)."""
    from terrain_classifier.ros.live import local_dds_env

    entry = "from terrain_classifier.entry import terrain; terrain()"
    cmd = [sys.executable, "-c", entry, "play", str(walk), "--rate", "1"]
    return subprocess.Popen(cmd, env=local_dds_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)  # fmt: skip


def _stops(proc: subprocess.Popen, signame: str) -> tuple[str, str]:
    import signal
    import time

    proc.send_signal(getattr(signal, signame))
    sent = time.monotonic()
    out, err = proc.communicate(timeout=20)
    assert time.monotonic() - sent < 5.0 and "Traceback" not in err, err
    return out, err


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_terrain_play_stops_cleanly_on_a_signal(tmp_path: Path, signame: str) -> None:
    """`terrain play` stopped at any moment exits at once without a traceback: while it imports
    (a line and exit 130), while it waits for subscribers, and in its publishing loop (exit 0, saying
    how far it got: it used to die in publish() on the context rclpy's handler had shut down). The
    test waits for what the process prints or publishes, never for a fixed time."""
    import signal

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Imu

    from terrain_classifier.ros.live import use_local_dds

    walk = simulate_walk(tmp_path / "walk", ["grass"], 8, speed=5, seed=9)
    early = _play(walk)  # at once: the interpreter is starting or importing
    out, err = _stops(early, signame)
    lines = err.strip().splitlines()
    assert (
        (early.returncode == -getattr(signal, signame) and not out and not err)  # before Python's own handler
        or (early.returncode == 130 and lines[-1:] in (["terrain: interrupted"], ["terrain play: interrupted"]))
        or (early.returncode == 0 and out.startswith("stopped after 0 messages"))
    ), (early.returncode, out, err)
    waiting = _play(walk)
    assert "waiting up to 5 s for subscribers" in waiting.stderr.readline()
    out, _ = _stops(waiting, signame)
    assert waiting.returncode == 0 and out.startswith("stopped after 0 messages"), out
    use_local_dds()  # this process's rclpy on the children's domain
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("play_listener", context=context)
        got: list[bytes] = []
        node.create_subscription(Imu, "/dyret/sensor/imu", got.append, 100, raw=True)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        playing = _play(walk)
        while not got and playing.poll() is None:  # its first message: it is in the publishing loop
            executor.spin_once(timeout_sec=0.1)
        out, _ = _stops(playing, signame)
        assert playing.returncode == 0 and out.startswith("stopped after "), out
        assert not out.startswith("stopped after 0 "), out
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize(
    "name, value", [("qos_depth", 0), ("qos_depth", -5), ("diagnostics_period", 0.0), ("min_confidence", 2.0)]
)
def test_out_of_range_parameters_are_refused_when_declared(name: str, value: float) -> None:
    """A queue depth below 1 (rcl: 'invalid allocator', and the node hung) or a diagnostics period of
    0 (the node ran on with 'rcl node's context is invalid' errors) is refused by its range, naming it."""
    import rclpy
    from rclpy.exceptions import InvalidParameterValueException
    from rclpy.parameter import Parameter

    from terrain_classifier.ros.live import use_local_dds
    from terrain_classifier.ros.node import ClassifierNode

    use_local_dds()
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(InvalidParameterValueException, match=f"{name} out of range"):
            ClassifierNode(context=context, parameter_overrides=[Parameter(name, value=value)])
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
@pytest.mark.parametrize("case", ["imu-1000s-ahead", "imu-at-50hz"])
def test_an_input_on_another_clock_or_rate_is_named_on_diagnostics(case: str) -> None:
    """An IMU stamping from another clock than the feet (1000 s ahead) is a WARN on /diagnostics
    naming each foot topic and its offset, with a 'stamped off the clock' count per source (the
    node said 'ok' and classified nothing); an IMU at 50 Hz to a 100 Hz model is a WARN naming its
    rate (the fusion filled its gaps with held ticks: nothing showed it)."""
    import time

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Imu

    from terrain_classifier.data.bags import stamp_of

    context, node = _in_process_node(diagnostics_period=0.2)
    other = rclpy.Context()
    rclpy.init(context=other)
    try:
        driver = rclpy.create_node("clock_driver", context=other)
        feet = {
            f: driver.create_publisher(WrenchStamped, f"/dyret/sensor/contact/{f}", 100)
            for f in ("fl", "fr", "br", "bl")
        }
        imu = driver.create_publisher(Imu, "/dyret/sensor/imu", 100)
        statuses: list[DiagnosticStatus] = []
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.append(m.status[0]), 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        ahead = case == "imu-1000s-ahead"
        expected = "; /dyret/sensor/contact/fl stamped -1000.0" if ahead else "; /dyret/sensor/imu ticks at 50.0 Hz"
        t, k, deadline = 100.0, 0, time.monotonic() + 30
        while not any(expected in st.message for st in statuses) and time.monotonic() < deadline:
            for pub in feet.values():
                msg = WrenchStamped()
                msg.header.stamp = stamp_of(t)
                pub.publish(msg)
            if ahead or k % 2 == 0:
                msg = Imu()
                msg.header.stamp = stamp_of(t + (1000.0 if ahead else 0.0))
                imu.publish(msg)
            t, k = t + 0.01, k + 1
            executor.spin_once(timeout_sec=0.005)
        hit = next((st for st in statuses if expected in st.message), None)
        assert hit is not None, [st.message for st in statuses[-3:]]
        assert hit.level == DiagnosticStatus.WARN
        values = {kv.key: kv.value for kv in hit.values}
        if ahead:
            assert "s from /dyret/sensor/imu's stamps" in hit.message
            count, offset = values["stamped off the clock: fl"].split(" (")
            assert int(count) >= 1 and abs(float(offset.removesuffix(" s)")) + 1000.0) < 0.1  # DDS orders loosely
            assert values["clock rate /dyret/sensor/imu (stamps)"] == "100.0 Hz"
        else:
            assert "not at the 100 Hz of the robot file's sample_rate_hz" in hit.message
            assert values["clock rate /dyret/sensor/imu (stamps)"] == "50.0 Hz"
        executor.shutdown()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        rclpy.try_shutdown(context=other)


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_terrain_play_with_a_remap_feeds_a_node_with_the_same_remap(tmp_path: Path) -> None:
    """`terrain play BAG --ros-args -r /dyret/sensor/imu:=/xsens/imu` publishes the IMU on the new
    name, and a node remapped the same way takes every message of it and classifies the walk's
    steps (terrain play took no ROS arguments: a remapped node could not be fed)."""
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from terrain_classifier.data.bags import bag_topics, read_records
    from terrain_classifier.ros.live import local_dds_env

    walk = simulate_walk(tmp_path / "walk", ["grass", "sand"], 3, speed=5, seed=4)
    imu = sum(1 for topic, _, _ in read_records(walk, ["/dyret/sensor/imu"]))
    assert "/dyret/sensor/imu" in bag_topics(walk) and imu > 100
    remap = ("-r", "/dyret/sensor/imu:=/xsens/imu")
    context, node = _in_process_node(ros_args=remap, reliable=True, qos_depth=10000)
    try:
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        cmd = [sys.executable, "-m", "terrain_classifier.cli", "play", str(walk), "--rate", "4", "--ros-args", *remap]
        proc = subprocess.Popen(cmd, env=local_dds_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        for _ in range(200):  # what is still queued
            executor.spin_once(timeout_sec=0.01)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert node.received["/dyret/sensor/imu"] == imu  # keyed by the model's topic, taken on /xsens/imu
        assert node.pipeline.results["published"] >= 3
        executor.shutdown()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize(
    "param, message",
    [
        ("model_path:=/no/such.safetensors", "/no/such.safetensors: no such model file"),
        ("min_confidence:=2.0", "Parameter min_confidence out of range Min: 0.0, Max: 1.0"),
    ],
)
def test_the_node_refuses_a_bad_model_or_parameter_with_exit_code_2(param: str, message: str, tmp_path: Path) -> None:
    """classifier_node given a model file that does not exist or a parameter out of its range exits
    2 (refused, as the CLI) with the reason on its last line and no traceback; it exited 1, the code a
    bug gives."""
    from terrain_classifier.ros.live import local_dds_env

    cmd = [sys.executable, "-m", "terrain_classifier.ros.node", "--ros-args", "-p", param]
    done = subprocess.run(cmd, env=local_dds_env(), capture_output=True, text=True, timeout=60, cwd=tmp_path)
    last = done.stderr.strip().splitlines()[-1]
    assert done.returncode == 2, done.stderr
    assert last.startswith("terrain_classifier: ") and message in last, last
    assert "Traceback" not in done.stderr + done.stdout


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_an_invalid_topic_name_fails_configure_naming_it() -> None:
    """A ``topics`` override that is no ROS topic name fails configure with the reason in one line
    (rcl's, without its C source location), not at activate with a bare 'configure failed'."""
    import rclpy
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    from terrain_classifier.ros.live import use_local_dds
    from terrain_classifier.ros.node import ClassifierNode

    use_local_dds()
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = ClassifierNode(context=context, parameter_overrides=[Parameter("topics", value=["imu=bad name"])])
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert node.error.startswith("input topic 'bad name' is not a valid ROS topic name: topic name must not")
        assert ".c:" not in node.error
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_a_wheeled_robot_over_dds_equals_replay(tmp_path: Path) -> None:
    """The Husky (robot file husky.yaml): fixed 1.7 s windows, the IMU at 50 Hz as the clock and the
    wheels' JointState at 15 Hz, deserialised (not the CDR fast path) and held between messages. A
    model trained with config/vulpi.yaml's front-end and kernel head, in the node over Fast DDS, gives
    every window that replay gives, with the same class and probabilities."""
    from test_importers import _write_wheeled

    from terrain_classifier.data.datasets import load_steps
    from terrain_classifier.data.importers.wheeled import import_wheeled
    from terrain_classifier.learning.config import experiment_for
    from terrain_classifier.learning.network import save_model
    from terrain_classifier.learning.training import fit

    src = tmp_path / "src"
    for cls, shift in (("CONCRETE", 0), ("SAND", 10)):
        for run in (1, 2, 3, 4):
            _write_wheeled(src, cls, run, 12.0, run + shift)
    import_wheeled(src, tmp_path / "bags")
    train = [tmp_path / "bags" / f"{c}_{r}" for c in ("concrete", "sand") for r in (1, 2, 3)]
    exp = experiment_for(train, None, ["fit.ensemble=1", "fit.max_epochs=3", "fit.threads=1"])
    assert exp.spec.robot == "husky" and exp.net.frontend == "stft" and exp.net.prototypes > 0
    model = tmp_path / "husky.safetensors"
    save_model(fit(load_steps(train, exp.spec, exp.segmentation), exp, progress=False).model, model)
    bag = tmp_path / "bags" / "sand_4"
    offline = replay_bag(load_model_file(model), bag).steps
    live, log = run_live(bag, model, rate=8.0)
    assert len(live) == len(offline) >= 5, log
    for a, b in zip(live, offline):
        assert abs(a["start"] - b["start"]) < 1e-9 and abs(a["end"] - b["end"]) < 1e-9 and a["stamp"] == a["end"]
        assert (a["samples"], a["label"]) == (b["samples"], b["label"])
        for c in a["probabilities"]:
            assert abs(a["probabilities"][c] - b["probabilities"][c]) < 1e-5, (a, b, log[-4000:])
    _ctrl_c_under_a_flood(model, trials=6)


def _ctrl_c_under_a_flood(model: Path, trials: int) -> None:
    """SIGINT the node while a flood of its inputs reaches it: exit 0 and no traceback, every time.
    rclpy can fail to convert a deserialised message (the Husky's JointState) it was taking while the
    signal shut the context down: 12 of 30 such stops ended in a traceback and exit code 1 before
    the node took that for the shutdown it is (ros/node.py main)."""
    import signal
    import time

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, JointState

    from terrain_classifier.ros.live import use_local_dds

    env = use_local_dds()
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("flood", context=context)
        qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
        wheels = JointState(name=["l", "r"], position=[0.0] * 2, velocity=[1.0] * 2, effort=[0.5] * 2)
        flood = [(node.create_publisher(JointState, "/wheels", qos), wheels),
                 (node.create_publisher(Imu, "/imu/data", qos), Imu())]  # fmt: skip
        cmd = [sys.executable, "-m", "terrain_classifier.ros.node", "--ros-args", "-p", f"model_path:={model}",
               "-p", "reliable:=true"]  # fmt: skip
        for _ in range(trials):
            proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            assert proc.stdout is not None
            for line in proc.stdout:  # subscribed
                if "] [terrain_classifier]: model " in line:
                    break
            deadline = time.monotonic() + 30
            while not all(pub.get_subscription_count() for pub, _ in flood):  # the node's subscriptions matched
                assert time.monotonic() < deadline, "the node never subscribed"
                time.sleep(0.01)
            stop, sent = time.monotonic() + 1.0, 0
            while time.monotonic() < stop:
                for pub, msg in flood:
                    pub.publish(msg)
                sent += 1
                if sent == 600:
                    proc.send_signal(signal.SIGINT)
            out = proc.communicate(timeout=30)[0]
            assert proc.returncode == 0 and "Traceback" not in out, out[-3000:]
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
