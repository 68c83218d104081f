"""Robot files: the shipped ones, one-line refusals, and a robot the package has never seen
(Vector3Stamped feet, a JointState, an IMU) taken from CSV logs to a trained model and a replay."""

from __future__ import annotations

import copy
import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from terrain_classifier.cli import main
from terrain_classifier.core.inputs import InputSpec, MessageDecoder
from terrain_classifier.core.robots import RobotFileError, load_robot, robot_path, spec_from_dict
from terrain_classifier.data.bags import TYPESTORE, bag_topics, read_labels_file, read_records, source_messages
from terrain_classifier.data.importers import ImportFormatError
from terrain_classifier.data.importers.csvlogs import import_csv
from terrain_classifier.data.simulate import simulate

DYRET = yaml.safe_load(robot_path("dyret").read_text())


def test_shipped_robots() -> None:
    dyret, husky = load_robot("dyret"), load_robot("husky")
    assert len(dyret.spec.channels) == 22 and dyret.spec.clock == "imu" and dyret.spec.sample_rate_hz == 100.0
    assert dyret.spec.subsets["force1"] == ("fl_force_x", "fl_force_y", "fl_force_z")
    assert husky.spec.source("wheels").fields[2] == "effort[0]" and husky.segmentation["mode"] == "fixed"
    assert not MessageDecoder(husky.spec).reads_raw("/wheels")  # JointState: the message path
    assert MessageDecoder(dyret.spec).reads_raw("/dyret/sensor/imu")  # Imu: the CDR fast path
    # the wheels publish at 15 Hz, held on the IMU's 50 Hz clock; DyRET's sources all at the fused rate
    assert husky.spec.source("wheels").rate_hz == 15.0 and husky.spec.source("imu").rate_hz is None
    assert all(s.rate_hz is None for s in dyret.spec.sources)
    again = spec_from_dict(husky.spec.to_dict(), "model")  # what a model file keeps
    assert again == husky.spec and "rate_hz" not in dyret.spec.to_dict()["sources"][0]


def _edit(path: str, value: object) -> dict:
    """DyRET's robot file with one key (a/b/0/c path) set to ``value``."""
    d = copy.deepcopy(DYRET)
    *parents, last = path.split("/")
    node = d
    for p in parents:
        node = node[int(p)] if p.isdigit() else node[p]
    if value is None:
        del node[int(last) if last.isdigit() else last]
    else:
        node[int(last) if last.isdigit() else last] = value
    return d


@pytest.mark.parametrize(
    "path,value,message",
    [
        ("sources/0/msg_type", "geometry_msgs/msg/Wrenchy", "sources[fl].msg_type: unknown message type"),
        ("sources/0/msg_type", "geometry_msgs/msg/Vector3", "has no std_msgs/Header first"),
        ("sources/0/fields/2", "wrench.force.w", "sources[fl].fields: 'wrench.force.w' is not a field"),
        ("sources/0/fields/2", "wrench.force", "is a geometry_msgs/msg/Vector3 message, not a number"),
        ("sources/0/fields/2", "header.frame_id", "is not a number"),
        ("sources/4/fields/0", "orientation_covariance[9]", "index 9 is outside orientation_covariance"),
        ("sources/0/fields/2", "wrench[0]", "is not an array to index"),
        (
            "sources/1/channels/0",
            "fl_force_x",
            "sources[fr].channels: duplicate channel 'fl_force_x' (also in source fl)",
        ),
        ("sources/1/name", "fl", "sources[fl].name: duplicate source name 'fl'"),
        ("sources/0/channels", ["a", "b"], "sources[fl]: 3 fields but 2 channels"),
        ("subsets/force4/0", "knee_z", "subsets.force4: 'knee_z' is not a channel"),
        ("subsets/all", ["ori_x"], "subsets.all:"),
        ("clock", "gps", "clock 'gps' is not a source"),
        ("sample_rate_hz", -5, "sample_rate_hz = -5 is not allowed"),
        ("sources/2/topic", None, "sources[2].topic is missing"),
        ("colour", "red", "unknown key colour"),
        ("segmentation/channel", "knee_z", "segmentation.channel 'knee_z' is not a channel"),
        ("segmentation/off_threshold", 20.0, "segmentation: segmentation off_threshold must be below on_threshold"),
        ("sources/0/rate_hz", 0, "sources[0].rate_hz = 0 is not allowed: input should be greater than 0"),
        ("sources/0/rate_hz", 250.0, "sources[fl].rate_hz: 250 Hz is above the fused sample_rate_hz (100 Hz)"),
        # accepted before: a topic no bag can hold or no ROS node can subscribe, two sources on one topic
        # (the pipeline keys its inputs by topic: one was lost), an empty subset (a model of no channel)
        ("sources/1/topic", "dyret/sensor/contact/fr", "sources[fr].topic: 'dyret/sensor/contact/fr' is not absolute"),
        ("sources/1/topic", "/dyret/sensor/contact fr", "sources[fr].topic: '/dyret/sensor/contact fr' is not a ROS"),
        ("sources/1/topic", "/dyret//fr", "an empty token ('//' or a trailing '/')"),
        (
            "sources/1/topic",
            "/dyret/sensor/contact/fl",
            "sources: /dyret/sensor/contact/fl is the topic of sources fl and fr",
        ),
        ("subsets/force4", [], "subsets.force4: no channels"),
    ],
)
def test_bad_robot_files_are_one_line_naming_the_key(tmp_path: Path, path: str, value: object, message: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(_edit(path, value)))
    with pytest.raises(RobotFileError) as e:
        load_robot(f)
    assert message in str(e.value) and "\n" not in str(e.value) and str(e.value).startswith("bad.yaml:")


def test_unknown_robot_and_cli(small_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(RobotFileError, match="unknown robot 'tank'; known: dyret, husky"):
        load_robot("tank")
    with pytest.raises(RobotFileError, match="no such robot file"):
        load_robot(tmp_path / "absent.yaml")
    assert main(["train", str(small_dataset), "--robot", "tank", "--out", str(tmp_path / "m")]) == 2
    assert "unknown robot 'tank'" in capsys.readouterr().err


QUAD = {
    "robot": "quad",
    "sample_rate_hz": 100.0,
    "clock": "imu",
    "staleness_s": 0.05,
    "sources": [
        {
            "name": foot,
            "topic": f"/quad/{foot}/force",
            "msg_type": "geometry_msgs/msg/Vector3Stamped",
            "fields": ["vector.x", "vector.y", "vector.z"],
            "channels": [f"{foot}_x", f"{foot}_y", f"{foot}_z"],
        }
        for foot in ("fl", "fr")
    ]
    + [
        {
            "name": "legs",
            "topic": "/quad/joint_states",
            "msg_type": "sensor_msgs/msg/JointState",
            "fields": ["effort[0]", "effort[1]"],
            "channels": ["br_effort", "bl_effort"],
        },
        {
            "name": "imu",
            "topic": "/quad/imu",
            "msg_type": "sensor_msgs/msg/Imu",
            "fields": ["angular_velocity.x", "angular_velocity.y", "angular_velocity.z", "linear_acceleration.z"],
            "channels": ["gx", "gy", "gz", "az"],
        },
    ],
    "subsets": {"imu": ["gx", "gy", "gz", "az"]},
    "segmentation": {"mode": "contact", "channel": "fl_z", "on_threshold": 15.0, "off_threshold": 6.0},
}
COLUMNS = {
    "time": "t_ms",
    "time_unit": "ms",
    "channels": {
        **{f"{f}_{a}": f"{f.upper()}_{a}" for f in ("fl", "fr") for a in "xyz"},
        "br_effort": "BR_z",
        "bl_effort": "BL_z",
        "gx": "gyro_x",
        "gy": "gyro_y",
        "gz": "gyro_z",
        "az": "acc_z",
    },
}


def _write_log(path: Path, terrains: list[str], seed: int, label_column: bool) -> None:
    """A simulated walk as a robot's CSV log: one row per sensor reading, other sensors' cells blank."""
    rec = simulate(terrains, 5, seed)
    header = ["t_ms", *[f"{f.upper()}_{a}" for f in ("fl", "fr") for a in "xyz"], "BR_z", "BL_z"]
    header += ["gyro_x", "gyro_y", "gyro_z", "acc_z", *(["terrain"] if label_column else [])]
    rows: list[tuple[float, dict[str, float]]] = []
    for foot in ("fl", "fr"):
        for t, f in zip(rec.foot_t[foot], rec.foot[foot]):
            rows.append((t, {f"{foot.upper()}_{a}": v for a, v in zip("xyz", f)}))
    for t, br, bl in zip(rec.foot_t["br"], rec.foot["br"], rec.foot["bl"]):
        rows.append((t, {"BR_z": br[2], "BL_z": bl[2]}))
    for t, v in zip(rec.imu_t, rec.imu):
        rows.append((t, {"gyro_x": v[4], "gyro_y": v[5], "gyro_z": v[6], "acc_z": v[9]}))
    rows.sort(key=lambda r: r[0])
    starts = list(rec.step_t)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for t, cells in rows:
            k = max(0, int(np.searchsorted(starts, t, side="right")) - 1)
            row = [f"{(t - 900.0) * 1000:.3f}", *[repr(float(cells[h])) if h in cells else "" for h in header[1:13]]]
            w.writerow(row + ([rec.step_terrain[k]] if label_column else []))


def test_a_new_robot_from_csv_logs_to_a_trained_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    robot = tmp_path / "quad.yaml"
    robot.write_text(yaml.safe_dump(QUAD, sort_keys=False))
    cols = tmp_path / "columns.yaml"
    cols.write_text(yaml.safe_dump({**COLUMNS, "label": {"folder": True}}))
    logs = tmp_path / "logs"
    for terrain in ("concrete", "sand"):
        for trial in range(4):
            _write_log(logs / terrain / f"trial{trial}.csv", [terrain] * 4, 100 * trial + len(terrain), False)
    out = tmp_path / "bags"
    argv = ["import", "csv", str(logs), "--robot", str(robot), "--columns", str(cols), "--out", str(out)]
    assert main(argv) == 0
    bags = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert bags == [f"{t}_trial{k}" for t in ("concrete", "sand") for k in range(4)]
    topics = bag_topics(out / "sand_trial0")
    assert topics["/quad/fl/force"] == "geometry_msgs/msg/Vector3Stamped"
    assert topics["/quad/joint_states"] == "sensor_msgs/msg/JointState"
    labels = yaml.safe_load((out / "labels.yaml").read_text())
    assert labels["robot"] == "quad" and labels["labels"]["sand_trial3"] == "sand"

    # Vector3Stamped through the CDR fast path gives what deserialising gives
    spec = load_robot(robot).spec
    decode = MessageDecoder(spec)
    assert decode.reads_raw("/quad/fl/force") and not decode.reads_raw("/quad/joint_states")
    n = 0
    for topic, msgtype, raw in read_records(out / "sand_trial0", ["/quad/fl/force"]):
        source, stamp, values = decode.decode_raw(topic, raw)
        assert (source, stamp, list(values)) == decode(topic, TYPESTORE.deserialize_cdr(raw, msgtype))
        n += 1
    assert n > 100
    first = next(source_messages(out / "sand_trial0", spec))
    assert np.all(np.isfinite(first[2]))

    # train on it with the robot file, then replay a walk logged with a label column
    model = tmp_path / "quad.safetensors"
    sets = ["--set", "fit.max_epochs=12", "--set", "net.hidden=12", "--set", "fit.val_fraction=0.25"]
    argv = ["train", str(out), "--robot", str(robot), "--out", str(model), *sets]  # no --config: config/train.yaml's
    assert main([*argv, "--set", "net.window=32", "--set", "net.hop=16", "--set", "net.bands=8", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["info", str(model)]) == 0
    net = json.loads(capsys.readouterr().out)["experiment"]["net"]
    assert (net["frontend"], net["pool"], net["cell"]) == ("stft", "logmean", "gru")  # the front-end, not per-sample
    walk_logs = tmp_path / "walklogs"
    _write_log(walk_logs / "walk.csv", ["concrete"] * 5 + ["sand"] * 5, 999, True)
    cols.write_text(yaml.safe_dump({**COLUMNS, "label": {"column": "terrain"}}))
    walk = tmp_path / "walk"
    argv = ["import", "csv", str(walk_logs), "--robot", str(robot), "--columns", str(cols), "--out", str(walk)]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(["replay", str(walk), "--model", str(model), "--json", str(tmp_path / "r.json")]) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    truths = [s["truth"] for s in report["steps"]]
    assert len(report["steps"]) >= 7 and set(truths) == {"concrete", "sand"}
    assert report["accuracy"] >= 0.8  # two terrains the simulator tells apart; chance is 0.5


def test_csv_import_refusals(tmp_path: Path) -> None:
    robot = tmp_path / "quad.yaml"
    robot.write_text(yaml.safe_dump(QUAD, sort_keys=False))
    logs = tmp_path / "logs"
    _write_log(logs / "grass" / "a.csv", ["grass"] * 2, 1, False)
    cols = tmp_path / "columns.yaml"

    def refused(columns: dict, match: str) -> None:
        cols.write_text(yaml.safe_dump(columns))
        with pytest.raises(ImportFormatError, match=match):
            import_csv(logs, robot, cols, tmp_path / "out")
        assert not (tmp_path / "out").exists()  # nothing written

    refused({**COLUMNS, "label": {}}, "give exactly one of")
    refused({**COLUMNS, "label": {"folder": True, "column": "x"}}, "give exactly one of")
    partial = {k: v for k, v in COLUMNS["channels"].items() if k != "gz"}
    refused({**COLUMNS, "channels": partial, "label": {"folder": True}}, r"channels \['gz'\] have no column")
    refused({**COLUMNS, "channels": {**COLUMNS["channels"], "knee": "K"}, "label": {"folder": True}}, "channels.knee")
    refused({**COLUMNS, "time": "clock", "label": {"folder": True}}, r"missing columns \['clock'\]")
    refused({**COLUMNS, "time_unit": "h", "label": {"folder": True}}, "time_unit")
    refused({**COLUMNS, "label": {"column": "terrain"}}, r"missing columns \['terrain'\]")
    refused({**COLUMNS, "label": {"file": "labels.csv"}}, "no such labels file")
    text = (logs / "grass" / "a.csv").read_text().splitlines()
    cells = text[5].split(",")
    cells[1] = "n/a" if cells[1] else cells[1]
    cells[7] = "abc" if not cells[1] else cells[7]
    (logs / "grass" / "a.csv").write_text("\n".join([*text[:5], ",".join(cells), *text[6:]]) + "\n")
    refused({**COLUMNS, "label": {"folder": True}}, r"a.csv:6: column .*: '(n/a|abc)' is not a number")
    # a 'nan' cell (numpy's savetxt writes them) beside filled ones: the row's columns named
    rows = [ln.split(",") for ln in text]
    k = next(i for i, r in enumerate(rows[1:], 1) if r[9])  # an IMU row (gyro_x is column 9)
    rows[k][9] = "nan"
    (logs / "grass" / "a.csv").write_text("\n".join(",".join(r) for r in rows) + "\n")
    refused(
        {**COLUMNS, "label": {"folder": True}},
        rf"a.csv:{k + 1}: source imu has cells \['gyro_y', 'gyro_z', 'acc_z'\] filled and \['gyro_x'\] empty \(or nan",
    )
    (logs / "grass" / "a.csv").write_text("\n".join(ln.replace(",", ";") for ln in text) + "\n")
    refused(
        {**COLUMNS, "label": {"folder": True}}, "the header is one column holding ';': columns must be separated by ','"
    )
    # a folder (the terrain) called 'unknown': the node's word for a step it will not name
    _write_log(tmp_path / "logs2" / "unknown" / "a.csv", ["grass"] * 2, 1, False)
    cols.write_text(yaml.safe_dump({**COLUMNS, "label": {"folder": True}}))
    with pytest.raises(ImportFormatError, match="a.csv: the terrain label 'unknown' is what the node publishes"):
        import_csv(tmp_path / "logs2", robot, cols, tmp_path / "out2")
    assert not (tmp_path / "out2").exists()


def test_a_csv_log_with_a_byte_order_mark_imports(tmp_path: Path) -> None:
    """A CSV saved by a spreadsheet starts with a UTF-8 byte-order mark: its first column is
    still found (it was 'missing columns ['t_ms'] (found ['\\ufefft_ms', ...])')."""
    robot = tmp_path / "quad.yaml"
    robot.write_text(yaml.safe_dump(QUAD, sort_keys=False))
    log = tmp_path / "logs" / "grass" / "a.csv"
    _write_log(log, ["grass"] * 2, 1, False)
    log.write_bytes(b"\xef\xbb\xbf" + log.read_bytes())
    cols = tmp_path / "columns.yaml"
    cols.write_text(yaml.safe_dump({**COLUMNS, "label": {"folder": True}}))
    import_csv(tmp_path / "logs", robot, cols, tmp_path / "out")
    assert read_labels_file(tmp_path / "out") == {"grass_a": "grass"}


def test_the_node_subscribes_every_tested_message_type() -> None:
    from terrain_classifier.core.robots import TESTED_TYPES
    from terrain_classifier.ros.node import message_class

    for msg_type in TESTED_TYPES:
        cls = message_class(msg_type)
        assert cls.__name__ == msg_type.rsplit("/", 1)[1] and hasattr(cls(), "header")
    with pytest.raises(RuntimeError, match="foo_msgs/msg/Bar is not installed"):
        message_class("foo_msgs/msg/Bar")


def test_the_nodes_message_layouts_equal_rosbags() -> None:
    """The node reads CDR layouts from rclpy's classes, replay from rosbags' definitions: the same."""
    from terrain_classifier.core.cdr import layout, rclpy_layout, typestore
    from terrain_classifier.core.robots import TESTED_TYPES

    others = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped", "sensor_msgs/msg/MagneticField")
    for msg_type in (*TESTED_TYPES, *others, "std_msgs/msg/Header", "sensor_msgs/msg/NavSatFix"):
        assert rclpy_layout(msg_type) == layout(typestore(), msg_type), msg_type
    assert rclpy_layout("sensor_msgs/msg/JointState") is None and len(rclpy_layout("sensor_msgs/msg/Imu")) == 37
    assert rclpy_layout("foo_msgs/msg/Bar") is None


def test_topic_overrides_that_give_two_sources_one_topic_are_refused() -> None:
    """The node's `topics` parameter cannot put two sources on one topic either."""
    spec = load_robot("dyret").spec
    with pytest.raises(ValueError, match="topics: /x is the topic of sources fl and imu"):
        spec.with_topics({"fl": "/x", "imu": "/x"})
    assert spec.with_topics({"imu": "/xsens/imu"}).topics[-1] == "/xsens/imu"


def test_topic_overrides_refuse_malformed_items() -> None:
    """The node's ``topics`` parameter: source=topic items (spaces allowed, empty items skipped); an
    item without '=', an empty side or a source named twice is one line naming it."""
    assert InputSpec.topic_overrides(["", "imu = /xsens/imu", "fl=/quad/fl"]) == {"imu": "/xsens/imu", "fl": "/quad/fl"}
    for items, message in (
        (["fl"], "topics item 'fl' is not source=topic"),
        (["fl="], "topics item 'fl=' is not source=topic"),
        (["=/x"], "topics item '=/x' is not source=topic"),
        (["imu=/a", "imu=/b"], "topics names source 'imu' twice ('/a' and '/b')"),
    ):
        with pytest.raises(ValueError, match=re.escape(message)):
            InputSpec.topic_overrides(items)


def test_terrain_info_checks_a_robot_file_or_an_experiment_config(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """terrain info on a robot file (or a shipped robot's name) prints it as the commands read it; on an
    experiment config, the config with its base applied and the channels it reads; a bad one is one
    line and exit 2."""
    robot = tmp_path / "quad.yaml"
    robot.write_text(yaml.safe_dump(QUAD, sort_keys=False))
    assert main(["info", str(robot)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["file_format"] == "robot file" and info["robot"] == QUAD["robot"]
    assert info["channels"] == [c for s in QUAD["sources"] for c in s["channels"]]
    assert main(["info", "husky"]) == 0
    husky = json.loads(capsys.readouterr().out)
    assert husky["segmentation"]["mode"] == "fixed" and husky["sample_rate_hz"] == 50.0
    borealtc = Path(__file__).resolve().parents[1] / "config" / "borealtc.yaml"  # base: vulpi.yaml, its own rates
    assert main(["info", str(borealtc)]) == 0
    exp = json.loads(capsys.readouterr().out)
    assert exp["file_format"] == "experiment config" and exp["data"]["robot"] == "husky_borealtc"
    assert exp["net"]["window"] == 64 and exp["net"]["prototypes"] == 512 and len(exp["channels"]) == 10
    broken = dict(QUAD, sample_rate_hz=-1)
    robot.write_text(yaml.safe_dump(broken, sort_keys=False))
    assert main(["info", str(robot)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "sample_rate_hz" in err
    assert main(["info", str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml: no such file" in capsys.readouterr().err


def test_csv_import_reports_each_recordings_rate_and_gaps(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Each recording's clock as measured: its rate and, where it has them, its gaps (count and the
    longest), so a hole in a log is named at import, not found as dropped samples in training."""
    robot = tmp_path / "quad.yaml"
    robot.write_text(yaml.safe_dump(QUAD, sort_keys=False))
    cols = tmp_path / "columns.yaml"
    cols.write_text(yaml.safe_dump({**COLUMNS, "label": {"folder": True}}))
    logs = tmp_path / "logs"
    _write_log(logs / "grass" / "whole.csv", ["grass"] * 3, 3, False)
    holed = logs / "grass" / "holed.csv"
    _write_log(holed, ["grass"] * 3, 4, False)
    lines = holed.read_text().splitlines()
    head, rows = lines[0], lines[1:]
    t = head.split(",").index(COLUMNS["time"])
    cut = [r for i, r in enumerate(rows) if not 100 <= i < 150]  # 50 rows missing: a hole
    shifted = []  # and later rows 9 s later (a logger that stopped)
    for i, r in enumerate(cut):
        cells = r.split(",")
        if i >= 250:
            cells[t] = str(float(cells[t]) + 9000.0)
        shifted.append(",".join(cells))
    holed.write_text("\n".join([head, *shifted]) + "\n")
    out = tmp_path / "bags"
    assert main(["import", "csv", str(logs), "--robot", str(robot), "--columns", str(cols), "--out", str(out)]) == 0
    printed = {line.split(":")[0]: line for line in capsys.readouterr().out.splitlines() if ":" in line}
    rate = QUAD["sample_rate_hz"]
    assert f"Hz measured (robot file: {rate:g} Hz)" in printed["grass_whole"] and "no gap" in printed["grass_whole"]
    assert "2 gap(s)" in printed["grass_holed"] and "the longest 9" in printed["grass_holed"]
    # --split-gaps: the log cut where its time jumps by more than the bound, each piece a bag
    split = tmp_path / "split"
    argv = ["import", "csv", str(logs), "--robot", str(robot), "--columns", str(cols), "--out", str(split)]
    assert main([*argv, "--split-gaps", "5"]) == 0
    printed = {line.split(":")[0]: line for line in capsys.readouterr().out.splitlines() if ":" in line}
    assert {"grass_whole", "grass_holed_part01", "grass_holed_part02"} <= set(printed), printed
    assert "the longest 9" not in printed["grass_holed_part01"] + printed["grass_holed_part02"]
    labels = yaml.safe_load((split / "labels.yaml").read_text())["labels"]
    assert labels["grass_holed_part01"] == labels["grass_holed_part02"] == "grass"


def test_a_robots_label_topic_is_its_own(tmp_path: Path) -> None:
    """config/train.yaml named DyRET's label topic, so a Go1 model's config carried
    /dyret/ground_truth/step; the default is now each robot's own, and import csv writes to it."""
    from terrain_classifier.learning.config import load_experiment

    root = Path(__file__).resolve().parents[1]
    robot = tmp_path / "quad.yaml"
    robot.write_text(yaml.safe_dump(QUAD, sort_keys=False))
    exp = load_experiment(root / "config" / "train.yaml", [f"data.robot={robot}"])
    assert exp.data.label_topic == f"/{QUAD['robot']}/ground_truth/step"
    assert load_experiment(root / "config" / "train.yaml").data.label_topic == "/dyret/ground_truth/step"
    cols = tmp_path / "columns.yaml"
    cols.write_text(yaml.safe_dump({**COLUMNS, "label": {"column": "terrain"}}))
    _write_log(tmp_path / "logs" / "walk.csv", ["grass"] * 3 + ["sand"] * 3, 5, True)
    out = tmp_path / "bags"
    assert main(["import", "csv", str(tmp_path / "logs"), "--robot", str(robot), "--columns", str(cols),
                 "--out", str(out)]) == 0  # fmt: skip
    assert f"/{QUAD['robot']}/ground_truth/step" in bag_topics(out / "walk")
