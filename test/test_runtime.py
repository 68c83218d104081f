"""The robot's runtime needs only requirements-runtime.txt: the node and `terrain replay` run with
torch (and every other offline-only package) made unimportable."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

from terrain_classifier.data.simulate import simulate_walk
from terrain_classifier.resources import default_model_path

ROOT = Path(__file__).resolve().parents[1]
OFFLINE_ONLY = ("torch", "scipy", "sklearn", "matplotlib", "tqdm", "hypothesis")

BLOCKER = f"""
import importlib.abc, sys
class Offline(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {OFFLINE_ONLY!r}:
            raise ImportError(f"{{name}} is not a runtime requirement")
sys.meta_path.insert(0, Offline())
"""

RUN = """
import rclpy
from terrain_classifier.cli import main
from terrain_classifier.ros.node import ClassifierNode

rc = main(["replay", sys.argv[1], "--json", sys.argv[2]])
rclpy.init()
node = ClassifierNode()  # the shipped model, subscriptions and publishers
node.trigger_configure()
node.trigger_activate()
subscribed = sorted(s.topic_name for s in node.subscriptions)
node.destroy_node()
rclpy.shutdown()
print("RESULT", rc, subscribed, sorted(m for m in sys.modules if m.split(".")[0] in {blocked!r}))
"""


def test_node_and_replay_run_without_torch(tmp_path: Path) -> None:
    walk = simulate_walk(tmp_path / "walk", ["grass", "sand"], 3, speed=5, seed=5)
    out = tmp_path / "replay.json"
    code = BLOCKER + RUN.format(blocked=OFFLINE_ONLY)
    run = subprocess.run(
        [sys.executable, "-c", code, str(walk), str(out)], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert run.returncode == 0, run.stderr
    line = [x for x in run.stdout.splitlines() if x.startswith("RESULT")][-1]
    assert line.startswith("RESULT 0 ['/dyret/sensor/contact/bl'") and line.endswith("[]")  # nothing offline loaded
    report = json.loads(out.read_text())
    assert report["scored_steps"] >= 5 and report["accuracy"] > 0.5
    # the same answers as replay with everything installed
    from terrain_classifier.core.modelfile import load_model_file
    from terrain_classifier.replay import replay

    full = replay(load_model_file(default_model_path()), [walk]).to_dict()
    assert [s["label"] for s in full["steps"]] == [s["label"] for s in report["steps"]]


def test_offline_tools_are_not_runtime_requirements() -> None:
    """requirements-runtime.txt names none of the offline-only packages; requirements.txt includes it."""
    runtime = (ROOT / "requirements-runtime.txt").read_text().lower()
    names = {line.split("==")[0].strip() for line in runtime.splitlines() if "==" in line and not line.startswith("#")}
    assert not names & {"torch", "scipy", "scikit-learn", "matplotlib", "tqdm", "hypothesis", "pytest"}
    assert {"numpy", "safetensors", "ros-jazzy-rclpy", "rosbags"} <= names
    assert "-r requirements-runtime.txt" in (ROOT / "requirements.txt").read_text()


def test_classifier_yaml_sets_the_node_parameters() -> None:
    """config/classifier.yaml names every parameter the node declares (and no other)."""
    import rclpy
    import yaml

    from terrain_classifier.ros.node import ClassifierNode

    params = yaml.safe_load((Path(__file__).resolve().parents[1] / "config" / "classifier.yaml").read_text())
    keys = set(params["/**"]["ros__parameters"])
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = ClassifierNode(context=context)
        declared = set(node._parameters) - {"start_type_description_service"}  # rclpy's own
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert keys == declared, (sorted(keys - declared), sorted(declared - keys))


def test_classifier_yaml_applies_to_a_namespaced_renamed_node(tmp_path: Path) -> None:
    """The parameter file reaches the node under a namespace and another name (two robots on one
    network, a launch file's namespace): a value set in it is the node's, not the default; its
    /diagnostics status names it with the namespace."""
    import time

    import rclpy
    import rclpy.executors
    import yaml
    from diagnostic_msgs.msg import DiagnosticArray

    from terrain_classifier.ros.node import ClassifierNode

    params = yaml.safe_load((ROOT / "config" / "classifier.yaml").read_text())
    params["/**"]["ros__parameters"]["qos_depth"] = 7
    path = tmp_path / "classifier.yaml"
    path.write_text(yaml.safe_dump(params))
    args = ["classifier_node", "--ros-args", "--params-file", str(path), "-r", "__ns:=/robot1", "-r", "__node:=terrain"]
    context = rclpy.Context()
    rclpy.init(args=args, context=context)
    statuses: list[str] = []
    try:
        node = ClassifierNode(context=context)
        name, depth = node.get_fully_qualified_name(), node.get_parameter("qos_depth").value
        listener = rclpy.create_node("listener", context=context)

        def names(msg: DiagnosticArray) -> None:
            statuses.extend(s.name for s in msg.status)

        listener.create_subscription(
            DiagnosticArray, "/diagnostics", lambda m: statuses.extend(s.name for s in m.status), 10
        )
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        for n in (node, listener):
            executor.add_node(n)
        deadline = time.monotonic() + 10.0
        while not statuses and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        listener.destroy_node()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert (name, depth) == ("/robot1/terrain", 7)
    assert statuses and statuses[0] == "robot1/terrain: inputs and steps"  # /diagnostics tells two robots apart


def test_a_new_model_without_a_restart_through_the_lifecycle(tmp_path: Path) -> None:
    """What configure reads (model_path, ...) is set in the unconfigured state and refused, saying
    how, once configured; what activate reads (qos_depth) is refused while active only;
    min_confidence changes live. Deactivate, cleanup, set, configure loads the new file."""
    import shutil

    import rclpy
    from rclpy.parameter import Parameter

    from terrain_classifier.resources import default_model_path
    from terrain_classifier.ros.node import ClassifierNode

    other = tmp_path / "retrained.safetensors"
    shutil.copy(default_model_path(), other)
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = ClassifierNode(context=context)

        def set_(name: str, value: object):
            return node.set_parameters([Parameter(name, value=value)])[0]

        node.trigger_configure()
        assert node.model_path == str(default_model_path())
        refused = set_("model_path", str(other))
        assert not refused.successful and "read at configure" in refused.reason and "cleanup" in refused.reason
        assert node.get_parameter("model_path").value == ""  # unchanged
        assert set_("qos_depth", 50).successful  # inactive: activate has not read it yet
        node.trigger_activate()
        assert node.state_label() == "active"
        late = set_("qos_depth", 60)
        assert not late.successful and "read at activate" in late.reason and "deactivate" in late.reason
        assert set_("min_confidence", 0.5).successful and node.pipeline.min_confidence == 0.5
        node.trigger_deactivate()
        node.trigger_cleanup()
        assert set_("model_path", str(other)).successful and set_("fusion_wait_s", 1.0).successful
        node.trigger_configure()
        assert node.state_label() == "inactive" and node.model_path == str(other)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_launch_file_starts_the_installed_node_with_its_parameters() -> None:
    """launch/classifier.launch.py (not importable here: launch is not on PyPI) names the console
    script setup.py installs, the parameter file it installs, and only parameters the node declares;
    setup.py installs the launch file."""
    import ast

    import yaml

    from terrain_classifier.ros.node import NODE_NAME

    source = (ROOT / "launch" / "classifier.launch.py").read_text()
    tree = ast.parse(source)
    strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    setup = (ROOT / "setup.py").read_text()
    assert "classifier_node = terrain_classifier.entry:classifier_node" in setup and "classifier_node" in strings
    assert 'share/{PACKAGE}/launch", glob("launch/*.launch.py")' in setup
    imported = {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    package = (ROOT / "package.xml").read_text()  # rosdep installs what the launch file imports
    assert all(f"<exec_depend>{m}</exec_depend>" in package for m in imported - {"__future__", "os"})
    assert {"config", "classifier.yaml", NODE_NAME} <= strings
    overrides = {
        n.slice.value
        for n in ast.walk(tree)
        if isinstance(n, ast.Subscript) and isinstance(n.value, ast.Name) and n.value.id == "overrides"
    }
    params = set(yaml.safe_load((ROOT / "config" / "classifier.yaml").read_text())["/**"]["ros__parameters"])
    assert overrides and overrides <= params, sorted(overrides - params)


def test_replay_of_a_field_recording_says_nothing_was_scored(tmp_path: Path, capsys) -> None:
    """A bag without ground truth (no label topic, no labels.yaml): every step classified, and the
    last line says there was nothing to score, not 'accuracy nan over 0 steps'; the JSON has null."""
    from terrain_classifier.cli import main
    from terrain_classifier.data.bags import GROUND_TRUTH_TOPIC, copy_bag

    walk = simulate_walk(tmp_path / "walk", ["grass", "sand"], 3, speed=5, seed=5)
    field = tmp_path / "field"
    copy_bag(walk, field, keep=lambda topic, _t: topic != GROUND_TRUTH_TOPIC)
    assert main(["replay", str(field), "--json", str(tmp_path / "r.json")]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert "nan" not in lines[-1] and lines[-1].endswith("steps classified; no ground truth to score them (a label "
                                                         "topic or labels.yaml)")  # fmt: skip
    n = int(lines[-1].split()[0])
    report = json.loads((tmp_path / "r.json").read_text())
    assert n == len(report["steps"]) >= 4 and report["accuracy"] is None and report["scored_steps"] == 0


def test_replay_of_sensors_on_two_clocks_says_which_and_by_how_much(tmp_path: Path, capsys) -> None:
    """A bag whose IMU stamps header.stamp from another clock (1000 s ahead of the feet) gives no
    step; replay names each foot topic, the offset and the clock it is measured against, and its
    last line says no step was classified (it said 'no ground truth', with labels.yaml there)."""
    from terrain_classifier.cli import main
    from terrain_classifier.data.bags import copy_bag, write_labels_file

    walk = simulate_walk(tmp_path / "walk", ["grass"], 3, speed=5, seed=5)
    data = tmp_path / "data"
    data.mkdir()
    copy_bag(walk, data / "bag", shift_stamps={"/dyret/sensor/imu": 1000.0})
    write_labels_file(data, {"bag": "grass"}, "dyret")
    assert main(["replay", str(data), "--json", str(tmp_path / "r.json")]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip().splitlines()[-1] == "no step classified: see the skipped steps and samples above"
    feet = [f"/dyret/sensor/contact/{f}" for f in ("fl", "fr", "br", "bl")]
    for topic in feet:
        line = next(ln for ln in captured.err.splitlines() if ln.startswith(f"{topic}: "))
        assert "from /dyret/sensor/imu's newest stamp (the last 999.9" in line and "s behind it)" in line
    report = json.loads((tmp_path / "r.json").read_text())
    assert sorted(report["off_clock"]) == sorted(feet) and report["steps"] == []
    assert all(abs(e["offset_s"] + 1000.0) < 0.02 for e in report["off_clock"].values())


def test_replay_says_when_the_clock_ticks_at_another_rate(tmp_path: Path, capsys) -> None:
    """A bag whose IMU (the clock) publishes at 50 Hz to a 100 Hz model: the novelty check flags its
    steps unknown, and replay says why, naming the rate (it said nothing; the fusion had filled
    the gaps with held ticks)."""
    from terrain_classifier.cli import main
    from terrain_classifier.data.bags import copy_bag

    walk = simulate_walk(tmp_path / "walk", ["grass"], 3, speed=5, seed=5)
    seen = [0]

    def every_other_imu(topic: str, _t: float) -> bool:
        seen[0] += topic == "/dyret/sensor/imu"
        return topic != "/dyret/sensor/imu" or seen[0] % 2 == 0

    copy_bag(walk, tmp_path / "half", keep=every_other_imu)
    assert main(["replay", str(tmp_path / "half"), "--json", str(tmp_path / "r.json")]) == 0
    err = capsys.readouterr().err
    assert re.search(r"/dyret/sensor/imu ticks at (49\.9|50\.0) Hz by its header stamps, not at the 100 Hz", err)
    assert len(json.loads((tmp_path / "r.json").read_text())["rate_problems"]) == 1
    assert main(["replay", str(walk)]) == 0 and "ticks at" not in capsys.readouterr().err
