"""The rclpy node: subscriptions, parameters, publishing, diagnostics. All logic lives in the core.

Publishes, for every step, the moment the message that ends it arrives (terrain_classifier_msgs,
each stamped with the step's end in the sensors' time, frame_id the robot's name):
- ``terrain/step`` (TerrainStep): the class (``unknown`` below ``min_confidence`` or when novel),
  its probability, every class's probability, the step's start and end, novelty, the model that
  classified it and the silent sources (degraded mode);
- ``terrain/estimate`` (TerrainEstimate): the filtered terrain (core/estimate.py) after that step,
  its belief and the steps since it changed;
- ``terrain/change`` (TerrainChange), on the step where the estimate changes: previous and new;
- ``terrain/class`` (std_msgs/String) and ``terrain/probability`` (std_msgs/Float32): the step's
  class and probability for consumers without terrain_classifier_msgs (``ros2 topic echo``, a
  script); no header, so use terrain/step where the time matters.
Health goes to ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) about once a second.
"""

from __future__ import annotations

import os
import sys
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from traceback import format_exc
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, State, TransitionCallbackReturn
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_policy_name_from_kind, qos_profile_sensor_data
from std_msgs.msg import Float32, String

from terrain_classifier_msgs.msg import TerrainChange, TerrainEstimate, TerrainStep

from ..core import cdr
from ..core.cdr import rclpy_layout
from ..core.estimate import DEFAULT_SWITCH_PROBABILITY
from ..core.fusion import DEFAULT_WAIT_S
from ..core.inputs import InputSpec
from ..core.modelfile import PRIMARY, ModelFile, load_model_file
from ..core.properties import load_properties
from ..core.streaming import DEFAULT_SILENT_AFTER_S, StepClassifier, StepResult
from ..resources import default_model_path
from .arguments import RCLError, before_ros_args, init, signalled
from .messages import estimate_messages, step_message
from .participant import (
    RECEIVE_BUFFER_BYTES,
    nudge,
    nudging,
    receive_buffer_cap,
    topics_without_publisher,
    use_node_profile,
)

# The node's publishers get no QoS-event handlers (rclpy gives each two by default). Every handler
# is a waitable that rclpy's executor walks in Python on each wake-up: with rclpy's defaults the
# node had 29, and at 5,000 messages/s walking them cost more CPU than the node's own work. A reader
# whose QoS does not fit a publisher is warned on its own side.
_NO_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
DRAIN = 32  # messages an input's callback handles per executor wake-up, at most (see _callback)

NODE_NAME = "terrain_classifier"
# parameters read by a lifecycle transition: settable before it only (ClassifierNode._on_parameters)
READ_AT_CONFIGURE = (
    "model_path", "topics", "switch_probability", "degraded", "silent_after_s", "fusion_wait_s", "properties_path",
)  # fmt: skip
READ_AT_ACTIVATE = ("qos_depth", "reliable")


@dataclass(frozen=True)
class Parameter:
    """One of the node's parameters: its default (which sets its type), what it does, its range."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    type: int | None = None  # a ParameterType, where the default does not tell it (a string array)


PARAMETERS = (
    Parameter("model_path", "", "model file; empty: the shipped model (read at configure)"),
    Parameter(
        "properties_path", "",
        "terrain properties table (YAML: friction, stiffness, a speed limit per terrain and for 'unknown'); "
        "terrain/estimate carries their belief-weighted values; empty: none (read at configure)",
    ),
    Parameter("min_confidence", 0.0, "publish 'unknown' when the best probability is below this", 0.0, 1.0),
    Parameter(
        "topics",
        [""],
        "source=topic overrides, e.g. fl=/dyret/sensor/contact/fl; empty: the model's (read at configure)",
        type=ParameterType.PARAMETER_STRING_ARRAY,
    ),
    Parameter(
        "qos_depth", 100,
        "subscription queue depth (messages kept per input while the node is busy; read at activate)", 1, 100_000,
    ),
    Parameter("reliable", False, "reliable subscriptions (default: best effort; read at activate)"),
    Parameter(
        "degraded", True,
        "go on without a silent source: the model file's fallbacks, else 'unknown' steps (read at configure)",
    ),
    Parameter(
        "silent_after_s", DEFAULT_SILENT_AFTER_S,
        "a source missing this long in a step takes the models that need it out (degraded mode; read at configure)",
        0.0, 10.0,
    ),
    Parameter(
        "fusion_wait_s", DEFAULT_WAIT_S,
        "s of stamps a sample waits for a topic that arrives late (a silent one is seen after this long); "
        "raise it where topics lag more (a loaded machine, a bag played fast; read at configure)",
        0.01, 30.0,
    ),
    Parameter(
        "discovery_retries", 3,
        "autostart: throwaway DDS participants, one at a time, "
        "while an input has no publisher (Fast DDS can miss a publisher's first answer); 0: none",
        0, 10,
    ),
    Parameter(
        "discovery_retry_s", 0.3, "autostart: s to wait for every input's publisher in the graph, per look", 0.05, 10.0
    ),
    Parameter("diagnostics_period", 1.0, "seconds between /diagnostics", 0.05, 3600.0),
    Parameter(
        "switch_probability", -1.0,
        "the terrain filter's prior that the terrain changes from one step to the next; "
        f"-1: the model's (its estimate settings; {DEFAULT_SWITCH_PROBABILITY} for a model without; "
        "read at configure)",
        -1.0, 0.99,
    ),
)  # fmt: skip
PARAMETER_NAMES = tuple(p.name for p in PARAMETERS)
UNDECLARED = "parameters given that the node does not have"


class Refused(RuntimeError):
    """The node cannot run with what it was given (a model, a parameter, a message type): the reason
    in one line and exit code 2, as the CLI's refusals. Anything else is a bug: a traceback, exit 1."""


REFUSALS = (Refused, ValueError, OSError, ParameterException)  # ModelFileError is a ValueError


def message_class(msg_type: str) -> Any:
    """The rclpy class of a ROS type name (``geometry_msgs/msg/WrenchStamped``), or Refused naming it."""
    cls = cdr.message_class(msg_type)
    if cls is None:
        raise Refused(f"message type {msg_type} is not installed (ros-jazzy-common-interfaces has the common ones)")
    return cls


class ClassifierNode(LifecycleNode):
    """A managed node (rclpy LifecycleNode): configure loads and checks the model and builds the
    pipeline and the (lifecycle) publishers; activate subscribes the model's topics and publishes a
    result per step; deactivate unsubscribes and closes the open step (counted as skipped
    ``reset``), so a later activate starts from a clean step; cleanup releases the model. With
    autostart (main's default) it configures and activates itself: ``ros2 run`` stays one command.
    /diagnostics reports in every state, and says which."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._declare_parameters()
        self.model: ModelFile | None = None
        self.pipeline: StepClassifier | None = None
        self.model_path = ""
        self.error = ""  # why the last configure failed
        self.refused = False  # and whether that was a refusal (not a bug)
        self._subs: list[Any] = []
        self._pubs: list[Any] = []
        self.received: Counter[str] = Counter()
        self.matched: Counter[str] = Counter()  # publishers matched per input topic (reader side)
        self.resolved: dict[str, str] = {}  # each input topic as this node's ROS remapping rules name it
        self._last_received: Counter[str] = Counter()
        self._last_off_clock: Counter[str] = Counter()
        self._latency_max = 0.0
        self.discovery_retried = 0  # throwaway participants made at start (discovery_retries)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10, event_callbacks=_NO_EVENTS)
        self._diag_t = time.monotonic()
        self.create_timer(
            float(self.get_parameter("diagnostics_period").value),
            self._diagnostics,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )
        self.add_on_set_parameters_callback(self._on_parameters)
        # a transition the current state has not (cleanup while unconfigured) makes rclpy's service
        # raise RCLError out of the executor, and the node die; it is refused with a log line instead
        self._service_change_state.callback = self._change_state_or_refuse(self._service_change_state.callback)

    def _change_state_or_refuse(self, change: Any) -> Any:
        def guarded(request: Any, response: Any) -> Any:
            state = self.state_label()
            try:
                return change(request, response)
            except RCLError:
                t = request.transition
                self.get_logger().warn(
                    f"lifecycle transition {t.label or t.id} refused: not allowed in state {state} "
                    f"(ros2 lifecycle list {self.get_name()} shows the allowed ones)"
                )
                response.success = False
                return response

        return guarded

    def namesakes(self) -> int:
        """Other nodes of this node's name and namespace on the DDS graph (a second launch of it)."""
        me = (self.get_name(), self.get_namespace())
        return max(0, sum(1 for n in self.get_node_names_and_namespaces() if n == me) - 1)

    # --- lifecycle transitions -------------------------------------------------------------

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        try:
            self.pipeline = self._pipeline()
            self.resolved = self._resolved(self.pipeline.topics)
        except Exception as e:  # a refused model, a type not installed: the reason, in one line
            self.error = str(e)
            self.refused = isinstance(e, REFUSALS)
            # a transition must not raise; a bug (not a refusal) is logged with its traceback
            self.get_logger().error(f"configure failed: {e}" + ("" if self.refused else f"\n{format_exc()}"))
            self.model = self.pipeline = None
            return TransitionCallbackReturn.FAILURE
        self.error = ""
        pub = self.create_lifecycle_publisher
        self.pub_class = pub(String, "terrain/class", 10, event_callbacks=_NO_EVENTS)
        self.pub_prob = pub(Float32, "terrain/probability", 10, event_callbacks=_NO_EVENTS)
        self.pub_step = pub(TerrainStep, "terrain/step", 10, event_callbacks=_NO_EVENTS)
        self.pub_estimate = pub(TerrainEstimate, "terrain/estimate", 10, event_callbacks=_NO_EVENTS)
        self.pub_change = pub(TerrainChange, "terrain/change", 10, event_callbacks=_NO_EVENTS)
        self._pubs = [self.pub_class, self.pub_prob, self.pub_step, self.pub_estimate, self.pub_change]
        return TransitionCallbackReturn.SUCCESS

    def _pipeline(self) -> StepClassifier:
        path = self.get_parameter("model_path").value or default_model_path()
        if not path:
            raise Refused("no model_path given and no shipped model found")
        self.model = load_model_file(path)  # ModelFileError says why a file is refused
        self.model_path = str(path)
        overrides = InputSpec.topic_overrides(list(self.get_parameter("topics").value))
        spec = self.model.spec.with_topics(overrides)
        self._classes = {s.msg_type: message_class(s.msg_type) for s in spec.sources}
        return StepClassifier(
            self.model,
            spec,
            self.get_parameter("min_confidence").value,
            switch if (switch := self.get_parameter("switch_probability").value) >= 0.0 else None,
            layouts=rclpy_layout,  # from the rclpy classes: rosbags' typestore is not built in the node
            degraded=self.get_parameter("degraded").value,
            silent_after_s=self.get_parameter("silent_after_s").value,
            wait_s=self.get_parameter("fusion_wait_s").value,
            properties=load_properties(table) if (table := self.get_parameter("properties_path").value) else None,
        )

    def _resolved(self, topics: Iterable[str]) -> dict[str, str]:
        """Each input topic as its subscription will be named: expanded (a relative name, ~) and
        remapped (``--ros-args -r /dyret/sensor/imu:=/xsens/imu``). rcl's graph queries apply no
        remapping, so the discovery look, the wrong-type check and /diagnostics use these names."""
        out = {}
        for topic in topics:
            try:
                out[topic] = self.resolve_topic_name(topic)
            except RuntimeError as e:  # rclpy's RCLError: "failed to resolve name: <why>, at <C source>"
                why = str(e).removeprefix("failed to resolve name: ").split(", at /")[0]
                raise ValueError(f"input topic {topic!r} is not a valid ROS topic name: {why}") from None
        return out

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        assert self.pipeline is not None and self.model is not None
        result = super().on_activate(state)  # the lifecycle publishers publish from now on
        self._subs = self._subscribe(self.pipeline.spec)
        self.get_logger().info(
            f"model {self.model_path}: classes {self.model.classes}, inputs {list(self.model.channels)}, "
            f"topics {list(self.resolved.values())}"
        )
        return result

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        for sub in self._subs:
            self.destroy_subscription(sub)
        self._subs = []
        self.matched.clear()
        if self.pipeline is not None:
            self.pipeline.reset()  # the open step ends here (skipped: reset): none spans the pause
        return super().on_deactivate(state)

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        for pub in self._pubs:
            self.destroy_publisher(pub)
        self._pubs = []
        self.model = self.pipeline = None
        self.resolved = {}
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        for sub in self._subs:
            self.destroy_subscription(sub)
        self._subs = []
        return self.on_cleanup(state)

    def state_label(self) -> str:
        """unconfigured, inactive, active, finalized (the lifecycle state's label)."""
        return self._state_machine.current_state[1]

    def _declare_parameters(self) -> None:
        """Every parameter of PARAMETERS, with its descriptor (ranges where they apply; read-only
        unless it can change: ``min_confidence`` live, the READ_AT_CONFIGURE and READ_AT_ACTIVATE ones
        before that transition); those a parameter file gives that are none of them, warned of."""
        for p in PARAMETERS:
            settable = p.name == "min_confidence" or p.name in READ_AT_CONFIGURE or p.name in READ_AT_ACTIVATE
            kind: dict[str, Any] = {"type": p.type} if p.type is not None else {}
            if p.low is not None and isinstance(p.default, int):
                kind["integer_range"] = [IntegerRange(from_value=int(p.low), to_value=int(p.high))]
            elif p.low is not None:
                kind["floating_point_range"] = [FloatingPointRange(from_value=p.low, to_value=p.high)]
            descriptor = ParameterDescriptor(description=p.description, read_only=not settable, **kind)
            self.declare_parameter(p.name, p.default, descriptor)
        # a typo in a parameter file (model_pth) would leave the default in force without a word
        self.undeclared = sorted(set(self._parameter_overrides) - set(self._parameters))
        if self.undeclared:
            self.get_logger().warn(f"{UNDECLARED}: {', '.join(self.undeclared)} (known: {', '.join(PARAMETER_NAMES)})")

    def _subscribe(self, spec: InputSpec) -> list[Any]:
        """One sensor-data subscription per input source (best effort unless ``reliable``)."""
        reliable = bool(self.get_parameter("reliable").value)
        qos = QoSProfile(
            history=qos_profile_sensor_data.history,
            depth=int(self.get_parameter("qos_depth").value),
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=qos_profile_sensor_data.durability,
        )
        # a header followed by float64 fields (WrenchStamped, Imu, Vector3Stamped) arrives as CDR bytes and
        # is read in place (as replay reads bags); other types (JointState) as messages
        subs = []
        for s in spec.sources:
            holder: list[Any] = []  # the subscription, for its callback to take what is queued behind
            sub = self.create_subscription(
                self._classes[s.msg_type],
                s.topic,
                self._callback(s.topic, holder),
                qos,
                raw=self.pipeline.reads_raw(s.topic),
                event_callbacks=self._events(s.topic, reliable),
            )
            holder.append(sub)
            subs.append(sub)
        return subs

    def _events(self, topic: str, reliable: bool) -> SubscriptionEventCallbacks:
        """The events an input subscription reacts to, and no more (see _NO_EVENTS): matched
        publishers and, when reliable, a best-effort publisher. A best-effort, volatile reader with
        default deadline and liveliness accepts any publisher's QoS, so it needs no incompatible-QoS
        handler; Fast DDS raises no incompatible-type event (a publisher of another type is found
        by _wrong_types instead)."""
        log = self.get_logger()

        def incompatible_qos(info: Any) -> None:
            policy = qos_policy_name_from_kind(info.last_policy_kind)
            log.warn(
                f"a publisher on {self.resolved[topic]} offers QoS this reliable subscription does not accept "
                f"({policy}): nothing is received from it (reliable:=false takes any publisher)"
            )

        return SubscriptionEventCallbacks(
            matched=self._on_matched(topic),
            incompatible_qos=incompatible_qos if reliable else None,
            use_default_callbacks=False,
        )

    def _on_matched(self, topic: str) -> Any:
        """Publishers this subscription has matched, reported on /diagnostics at once: what a player
        (or a driver) waits for before its first message, since the publisher side can see this node
        seconds before this node sees it, and a message sent in between is lost."""

        def on_matched(info: Any) -> None:
            self.matched[topic] = int(info.current_count)
            self._diagnostics()

        return on_matched

    def _on_parameters(self, params: list[Any]) -> Any:
        """``min_confidence`` takes effect at once; what configure reads (the model, its topics, the
        fusion and filter settings) may change in the unconfigured state only, what activate reads
        (the subscriptions' QoS) while not active: a new model without a restart is deactivate,
        cleanup, set, configure, activate. A change the state does not allow is refused, saying so."""
        from rcl_interfaces.msg import SetParametersResult

        state = self.state_label()
        for p in params:
            if p.name in READ_AT_CONFIGURE and state != "unconfigured":
                when, first = "configure", "deactivate, then cleanup"
            elif p.name in READ_AT_ACTIVATE and state not in ("unconfigured", "inactive"):
                when, first = "activate", "deactivate"
            else:
                continue
            why = f"{p.name} is read at {when} and the node is {state}: first {first} (ros2 lifecycle set "
            return SetParametersResult(successful=False, reason=why + f"{self.get_fully_qualified_name()} ...)")
        for p in params:
            if p.name == "min_confidence" and self.pipeline is not None:
                self.pipeline.min_confidence = float(p.value)
        return SetParametersResult(successful=True)

    def _callback(self, topic: str, holder: list[Any]) -> Any:
        """The message callback of one input. It also takes up to DRAIN - 1 messages already queued
        behind the one rclpy hands it: rclpy's executor takes one message per subscription per
        wake-up and rebuilds its wait set in Python each time, which cost about ten times the
        node's own work per message; under load, the queue is emptied in one wake-up instead. With no
        backlog it takes one message, as before. Each topic's order is kept; how far one topic can
        run ahead of the others (DRAIN messages) is well inside the fusion's hold."""
        push = self.pipeline.push_raw if self.pipeline.reads_raw(topic) else self.pipeline.push_msg

        def handle(msg: Any) -> None:
            self.received[topic] += 1
            for result in push(topic, msg):
                if result.ok:
                    self._publish(result)

        def on_msg(msg: Any) -> None:
            t0 = time.perf_counter()
            handle(msg)
            sub = holder[0]
            for _ in range(DRAIN - 1):
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                handle(taken[0])
            self._latency_max = max(self._latency_max, time.perf_counter() - t0)

        return on_msg

    def _publish(self, result: StepResult) -> None:
        robot = self.model.spec.robot
        self.pub_step.publish(step_message(result, self.model.classes, robot))  # the whole result first
        self.pub_class.publish(String(data=result.label))
        self.pub_prob.publish(Float32(data=result.probability))
        estimate, change = estimate_messages(result, robot)
        self.pub_estimate.publish(estimate)
        if change is not None:
            self.pub_change.publish(change)

    def _diagnostics(self) -> None:
        now = time.monotonic()
        dt = max(now - self._diag_t, 1e-9)
        self._diag_t = now
        state = self.state_label()
        p = self.pipeline
        loaded = [KeyValue(key="model file", value=self.model_path)] if p is not None else []  # which one runs
        if p is None or state != "active":
            why = f": {self.error}" if self.error and p is None else ""
            level = DiagnosticStatus.OK if not why else DiagnosticStatus.ERROR
            self._send_status(level, f"{state}{why}", [KeyValue(key="state", value=state), *loaded])
            return
        kv = [KeyValue(key="state", value=state), *loaded]
        kv.append(KeyValue(key="discovery retried", value=str(self.discovery_retried)))
        silent = []
        for topic in p.topics:
            rate = (self.received[topic] - self._last_received[topic]) / dt
            name = self.resolved[topic]
            kv.append(KeyValue(key=f"rate {name}", value=f"{rate:.1f}"))
            kv.append(KeyValue(key=f"received {name}", value=str(self.received[topic])))
            kv.append(KeyValue(key=f"publishers {name}", value=str(self.matched[topic])))
            if rate == 0:
                silent.append(topic)
        self._last_received = Counter(self.received)
        for reason, n in sorted(p.cutter.dropped.items()):
            kv.append(KeyValue(key=f"dropped samples: {reason}", value=str(n)))
        for reason, n in sorted(p.results.items()):
            kv.append(KeyValue(key=f"steps {reason}", value=str(n)))
        for event, n in sorted(p.cutter.events.items()):
            kv.append(KeyValue(key=f"event {event}", value=str(n)))
        mean_us = 1e6 * p.update_seconds / p.updates if p.updates else 0.0
        kv.append(KeyValue(key="inference us per sample (mean)", value=f"{mean_us:.1f}"))
        kv.append(KeyValue(key="callback ms (max since last)", value=f"{1e3 * self._latency_max:.3f}"))
        self._latency_max = 0.0
        for source, n in sorted(p.cutter.fuser.missing.items()):
            kv.append(KeyValue(key=f"samples without {source}", value=str(n)))
        fuser = p.cutter.fuser
        for source, n in sorted(fuser.held.items()):
            kv.append(KeyValue(key=f"samples held: {source}", value=str(n)))
        for source, n in sorted(fuser.off_clock.items()):
            offset = fuser.off_clock_s[source]
            kv.append(KeyValue(key=f"stamped off the clock: {source}", value=f"{n} ({offset:+.3f} s)"))
        off_clock = [s for s, n in fuser.off_clock.items() if n > self._last_off_clock[s]]  # in this period
        self._last_off_clock = Counter(fuser.off_clock)
        kv.append(KeyValue(key="model (last step)", value=p.last_model))
        stale = [k for k in p.cutter.dropped if k.startswith("stale_")]
        if silent and len(silent) == len(p.topics):
            level, message = DiagnosticStatus.WARN, "no input"
        elif p.last_model != PRIMARY:
            gone = ", ".join(p.last_missing) or "an input"
            level, message = DiagnosticStatus.WARN, f"degraded: {gone} silent, classifying with model {p.last_model}"
        elif silent:
            level, message = DiagnosticStatus.WARN, f"silent: {', '.join(self.resolved[t] for t in silent)}"
        else:
            level, message = DiagnosticStatus.OK, "ok" if not stale else f"ok (stale seen: {', '.join(stale)})"
        names = {src.name: self.resolved[src.topic] for src in p.spec.sources}
        clock = names[p.spec.clock]
        if off_clock:
            level = DiagnosticStatus.WARN
            message += "".join(
                f"; {fuser.off_clock_problem(s, names)} (one clock for all inputs)" for s in sorted(off_clock)
            )
        rate, problem = fuser.clock_rate_hz(), fuser.rate_problem(clock)
        if rate is not None:
            kv.append(KeyValue(key=f"clock rate {clock} (stamps)", value=f"{rate:.1f} Hz"))
        if problem:
            level, message = DiagnosticStatus.WARN, f"{message}; {problem}: set the sensor to that rate"
        for topic, (offered, expected) in self._wrong_types(silent).items():
            name = self.resolved[topic]
            kv.append(KeyValue(key=f"wrong type {name}", value=f"{offered} (expects {expected})"))
            message += f"; {name} has a publisher of {offered}, not {expected}"
        self._send_status(level, message, kv)

    def _wrong_types(self, topics: list[str]) -> dict[str, tuple[str, str]]:
        """Silent inputs that a publisher of another type is on: (offered, expected) per topic. DDS
        does not match them and Fast DDS raises no incompatible-type event, so the node asks the
        graph, for silent topics only, once per diagnostics period."""
        assert self.pipeline is not None
        expected = {s.topic: s.msg_type for s in self.pipeline.spec.sources}
        out = {}
        for topic in topics:
            publishers = self.get_publishers_info_by_topic(self.resolved[topic])
            offered = {i.topic_type for i in publishers} - {expected[topic]}
            if offered:
                out[topic] = (", ".join(sorted(offered)), expected[topic])
        return out

    def _send_status(self, level: bytes, message: str, kv: list[KeyValue]) -> None:
        if others := self.namesakes():  # two nodes of one name: services and parameters answer from either
            fqn = self.get_fully_qualified_name()
            kv = [*kv, KeyValue(key="nodes of this name", value=str(others + 1))]
            level = max(level, DiagnosticStatus.WARN)
            message += f"; {others} other node(s) named {fqn} on this ROS graph: give each its own name (-r __node:=)"
        if self.undeclared:  # said in every report, not only in the start-up log
            kv = [*kv, KeyValue(key=UNDECLARED, value=", ".join(self.undeclared))]
            level = max(level, DiagnosticStatus.WARN)
            message += f"; {UNDECLARED}: {', '.join(self.undeclared)}"
        robot = self.model.spec.robot if self.model is not None else ""
        name = f"{self.get_fully_qualified_name().lstrip('/')}: inputs and steps"  # two robots' nodes apart
        status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=robot, values=kv)
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)


def make_executor(kind: str | None = None) -> Any:
    """The executor named by TERRAIN_EXECUTOR: single (default) or events (rclpy.experimental; it
    delivered nothing to this node in our tests on Jazzy 7.1.6 from PyPI, so it is opt-in)."""
    kind = kind or os.environ.get("TERRAIN_EXECUTOR", "single")
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except ImportError:
            pass
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def _configure(node: ClassifierNode) -> None:
    if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
        if not node.refused:
            raise RuntimeError(f"configure failed on a bug (traceback logged above): {node.error}")
        raise Refused(node.error or "configure failed")


def _configure_and_activate(node: ClassifierNode, nudge_reaches_node: bool) -> None:
    """Autostart: configure; while an input topic has no publisher in the node's DDS graph
    ``discovery_retry_s`` after that, make a throwaway participant that every publisher answers, also
    to the node (ros/participant.nudge), at most ``discovery_retries`` times; then activate. Fast
    DDS 2.14 can miss a publisher's one immediate answer to a new participant, and then knows that
    publisher only at its next periodic announcement, up to 3 s later: steps lost after a respawn.
    With no publisher up yet the node activates up to (1 + ``discovery_retries``) x
    ``discovery_retry_s`` later (plus the throwaways' own making), and discovers publishers as they
    come, as before. Only with the node's own profile and TERRAIN_DISCOVERY_NUDGE not 0
    (``nudge_reaches_node``): otherwise an answer would not reach the node, so none is made."""
    _configure(node)
    assert node.pipeline is not None
    topics, retries = list(node.resolved.values()), int(node.get_parameter("discovery_retries").value)
    retries = retries if nudge_reaches_node else 0
    wait_s = float(node.get_parameter("discovery_retry_s").value)
    missing = topics_without_publisher(node, topics, wait_s) if retries else []  # no look without a throwaway
    for attempt in range(1, retries + 1):
        if not missing:
            break
        first = missing[0] + (", ..." if missing[1:] else "")
        node.get_logger().info(
            f"no publisher yet on {len(missing)} of {len(topics)} inputs ({first}): "
            f"a throwaway DDS participant that every publisher answers, {attempt} of {retries} (Fast DDS may have "
            "missed a publisher's first answer)"
        )
        node.discovery_retried = attempt
        with nudge():
            missing = topics_without_publisher(node, topics, wait_s)
    node.trigger_activate()


def usage() -> str:
    """What ``classifier_node --help`` prints: the command line and every parameter."""
    lines = [
        "usage: classifier_node [--no-autostart] [--ros-args -p NAME:=VALUE | --params-file FILE | -r FROM:=TO ...]",
        "",
        "The terrain classifier as a managed (lifecycle) node. With autostart (the default) it configures and",
        "activates itself; --no-autostart leaves that to a lifecycle manager (ros2 lifecycle set).",
        "",
        "parameters:",
    ]
    for p in PARAMETERS:
        shown = p.default if p.type is None else "[]"
        bounds = f", in [{p.low:g}, {p.high:g}]" if p.low is not None else ""
        lines.append(f"  {p.name} (default {shown!r}{bounds}): {p.description}")
    return "\n".join(lines)


def _stopping() -> bool:
    """Whether an exception is the stop that was asked for: a signal arrived, or the context is going
    down. Ctrl-C under load: rclpy can fail to convert a message it was taking while the signal shuts
    the context down ("Unable to convert call argument '0' to Python object": 3 of 15 SIGINTs into a
    bare subscriber under a flood, ros/joint_state_publisher#117), the context sometimes still up a
    moment when it is raised. With neither within 0.5 s, it is a bug: its traceback, exit 1."""
    deadline = time.monotonic() + 0.5
    while rclpy.ok() and not signalled() and time.monotonic() < deadline:
        time.sleep(0.01)
    return signalled() or not rclpy.ok()


def main(args: list[str] | None = None) -> int:
    """``classifier_node [--no-autostart] [--ros-args ...]``: with autostart (the default) the node
    configures and activates itself; without, a lifecycle manager (``ros2 lifecycle set``) does."""
    from threadpoolctl import threadpool_limits

    args = list(sys.argv if args is None else args)
    own = before_ros_args(args)[1:]
    if "-h" in own or "--help" in own:
        print(usage())
        return 0
    unknown = [a for a in own if a not in ("--autostart", "--no-autostart")]
    if unknown:
        print(f"{NODE_NAME}: unknown argument {unknown[0]!r} (classifier_node --help)", file=sys.stderr)
        return 2
    autostart = "--no-autostart" not in own
    args = [a for a in args if a not in ("--autostart", "--no-autostart")]
    # one BLAS thread: the node's products are small (the novelty score at a step's end is one
    # 422 by 422 x 422 product, about 0.1 ms), and waking OpenBLAS's worker threads for it cost the
    # step-end latency milliseconds (median 5.4 ms, p99 25 ms against 1.8 / 2.8 ms measured)
    threadpool_limits(limits=1, user_api="blas")
    try:
        profile = use_node_profile()  # its own DDS ports, and no shared-memory port (ros/participant.py)
    except ValueError as e:
        print(f"{NODE_NAME}: {e}", file=sys.stderr)
        return 2
    problem = init(args)
    if problem:
        print(f"{NODE_NAME}: {problem}", file=sys.stderr)
        if profile is not None:
            profile.unlink(missing_ok=True)
        return 2
    node = None
    try:
        node = ClassifierNode()
        if profile is not None:  # read when the node's participant was made: a killed node leaves none
            profile.unlink(missing_ok=True)
            cap = receive_buffer_cap()
            if cap is not None:
                node.get_logger().warn(
                    f"net.core.rmem_max is {cap} bytes: the kernel gives each UDP socket of this node that much "
                    f"receive buffer, not the {RECEIVE_BUFFER_BYTES} asked for, and drops what overflows while "
                    f"the node is not scheduled; raise it: sysctl -w net.core.rmem_max={RECEIVE_BUFFER_BYTES}"
                )
        if autostart:
            _configure_and_activate(node, nudge_reaches_node=profile is not None and nudging())
        executor = make_executor()
        executor.add_node(node)
        executor.spin()
    except ExternalShutdownException:  # SIGINT or SIGTERM: rclpy shut the context down (ros/arguments.py)
        pass
    except Exception as e:
        if isinstance(e, REFUSALS) and not signalled():  # a refused model, a bad parameter: one line, exit 2
            print(f"{NODE_NAME}: {e}", file=sys.stderr)
            return 2
        if not _stopping():  # a bug: its traceback, exit 1
            raise
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        if profile is not None:
            profile.unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
