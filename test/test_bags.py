from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from terrain_classifier.core.robots import robot_spec
from terrain_classifier.core.segmentation import SegmentationConfig
from terrain_classifier.data.bags import (
    GROUND_TRUTH_TOPIC,
    BagError,
    BagWriter,
    bag_topics,
    check_topics,
    copy_bag,
    find_bags,
    read_label_track,
    read_labels_file,
    read_messages,
    to_seconds,
    wrench_msg,
    write_labels_file,
)
from terrain_classifier.data.datasets import cut_steps, load_steps
from terrain_classifier.data.simulate import simulate, simulate_walk, write_bag


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_round_trip(tmp_path: Path, storage: str) -> None:
    rec = simulate(["gravel"] * 3, speed=5, seed=1)
    path = tmp_path / f"bag_{storage}"
    write_bag(rec, path, storage)
    topics = bag_topics(path)
    assert topics["/dyret/sensor/imu"] == "sensor_msgs/msg/Imu"
    assert topics["/dyret/sensor/contact/bl"] == "geometry_msgs/msg/WrenchStamped"
    fl = [m for m in read_messages(path, ["/dyret/sensor/contact/fl"])]
    assert len(fl) == len(rec.foot_t["fl"])
    stamps = np.array([to_seconds(m.msg.header.stamp) for m in fl])
    forces = np.array([[m.msg.wrench.force.x, m.msg.wrench.force.y, m.msg.wrench.force.z] for m in fl])
    np.testing.assert_allclose(stamps, rec.foot_t["fl"], atol=1e-8)
    np.testing.assert_allclose(forces, rec.foot["fl"], atol=1e-9)
    log_times = [m.log_time for m in read_messages(path)]
    assert log_times == sorted(log_times)
    track = read_label_track(path)
    assert track is not None and len(track) == 3 and track.at(rec.step_t[1] + 0.1) == "gravel"
    # the storage file carries the bag's name (not the hidden name it was written under), and
    # nothing is left beside the bag
    suffix = {"mcap": ".mcap", "sqlite3": ".db3"}[storage]
    assert sorted(p.name for p in path.iterdir()) == sorted(["metadata.yaml", f"{path.name}{suffix}"])
    assert f"{path.name}{suffix}" in (path / "metadata.yaml").read_text()
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_labels_file_and_find(small_dataset: Path) -> None:
    labels = read_labels_file(small_dataset)
    assert len(labels) == 3 * 8 and set(labels.values()) == {"concrete", "grass", "sand"}
    bags = find_bags([small_dataset])
    assert all(label == labels[p.name] for p, label in bags)


def test_no_half_written_bag_on_error(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    with pytest.raises(RuntimeError), BagWriter(path) as w:
        w.add("/x", 1.0, wrench_msg(1.0, np.zeros(3), "f"))
        raise RuntimeError("boom")
    assert not path.exists() and not list(tmp_path.iterdir())


def test_corrupt_and_empty_bags(tmp_path: Path) -> None:
    spec, seg = robot_spec("dyret"), SegmentationConfig()
    rec = simulate(["dirt"] * 2, speed=5, seed=2)
    good = tmp_path / "good"
    write_bag(rec, good)
    # corrupt: truncate the storage file
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_text((good / "metadata.yaml").read_text())
    data = next(good.glob("*.mcap")).read_bytes()
    (broken / next(good.glob("*.mcap")).name).write_bytes(data[: len(data) // 3])
    garbage = tmp_path / "garbage"
    garbage.mkdir()
    (garbage / "metadata.yaml").write_text("not: [a bag")
    empty = tmp_path / "empty"
    with BagWriter(empty):
        pass
    for bad in (broken, garbage):
        with pytest.raises(BagError):
            list(cut_steps(bad, spec, seg)[0])
    with pytest.raises(BagError, match="missing topic /dyret/sensor/imu"):
        cut_steps(empty, spec, seg)
    out = load_steps([good, broken, garbage, empty], spec, seg)
    assert len(out) == 2 and set(out.report.skipped_bags) == {str(broken), str(garbage), str(empty)}
    # a folder of bags where one bag is wanted (terrain play) says so, naming one of them
    with pytest.raises(BagError, match=f"a folder of 4 bags, not one bag: give one, e.g. {tmp_path / 'broken'}$"):
        cut_steps(tmp_path, spec, seg)


def test_missing_topic_named(tmp_path: Path) -> None:
    rec = simulate(["sand"] * 2, speed=5, seed=4)
    path = tmp_path / "nofoot"
    with BagWriter(path) as w:
        for t, f in zip(rec.foot_t["fl"], rec.foot["fl"]):
            w.add("/dyret/sensor/contact/fl", t, wrench_msg(float(t), f, "fl"))
    with pytest.raises(BagError) as err:
        cut_steps(path, robot_spec("dyret"), SegmentationConfig())
    assert "missing topic /dyret/sensor/contact/fr" in str(err.value) and "/dyret/sensor/imu" in str(err.value)
    assert "the bag holds robot" not in str(err.value)  # a DyRET bag short of a topic is no other robot's


def test_a_bag_of_another_robot_read_as_the_default_one_names_that_robot(tmp_path: Path) -> None:
    """A Husky bag given alone (no labels.yaml beside it naming its robot) is read with DyRET's
    topics: the refusal says whose topics the bag holds and what to pass."""
    from test_importers import _write_wheeled

    from terrain_classifier.data.importers.wheeled import import_wheeled

    _write_wheeled(tmp_path / "src", "SAND", 1, 6.0, 0)
    import_wheeled(tmp_path / "src", tmp_path / "bags")
    both = "robot husky or husky_borealtc's topics: load it with --robot husky or --robot husky_borealtc"
    with pytest.raises(BagError, match=f"the bag holds {both}"):  # one Husky's topics at two rates
        check_topics(tmp_path / "bags" / "sand_1", robot_spec("dyret"))


def test_nan_and_inf_messages_are_counted_not_learned(tmp_path: Path) -> None:
    rec = simulate(["mulch"] * 3, speed=5, seed=5)
    rec.imu[300:305, 7] = math.nan  # a short hole: the step survives
    rec.foot["br"][500:503, 2] = math.inf
    rec.imu[700:720, 8] = math.nan  # 0.2 s without IMU: held (staleness_s 0.5), the step survives
    rec.imu[1100:1170, 8] = math.nan  # 0.7 s: the third step is skipped as a gap
    path = tmp_path / "nan"
    write_bag(rec, path)
    steps, cutter = cut_steps(path, robot_spec("dyret"), SegmentationConfig())
    assert cutter.dropped["nonfinite_imu"] == 95 and cutter.dropped["nonfinite_br"] == 3
    assert len(steps) == 2 and cutter.skipped["gap"] == 1 and cutter.fuser.held["imu"] == 25
    assert all(np.isfinite(d).all() for _, d in steps)


def test_label_topic_used_without_labels_file(tmp_path: Path) -> None:
    from terrain_classifier.data.simulate import simulate_walk

    path = simulate_walk(tmp_path / "walk", ["concrete", "sand"], steps=3, seed=6)
    data = load_steps([path], robot_spec("dyret"), SegmentationConfig(), GROUND_TRUTH_TOPIC)
    assert data.labels == ["concrete"] * 3 + ["sand"] * 3


def test_cdr_fast_path_equals_deserialising(tmp_path: Path) -> None:
    """The node and replay read WrenchStamped/Imu straight from CDR: the same doubles as rosbags."""
    from terrain_classifier.core.inputs import MessageDecoder
    from terrain_classifier.data.bags import TYPESTORE, deserialize, read_records

    bag = tmp_path / "walk"
    simulate_walk(bag, ["gravel", "sand"], 1, speed=6, seed=4, storage="sqlite3")
    spec = robot_spec("dyret")
    decode = MessageDecoder(spec)
    assert all(decode.reads_raw(t) for t in spec.topics)
    n = 0
    for topic, msgtype, raw in read_records(bag, list(spec.topics)):
        source, stamp, values = decode(topic, deserialize(bag, topic, msgtype, raw))
        obj = (source, stamp, tuple(values))
        assert decode.decode_raw(topic, raw) == obj  # exact, stamps included
        n += 1
        if n == 1:
            msg = TYPESTORE.deserialize_cdr(raw, msgtype)
            big = TYPESTORE.serialize_cdr(msg, msgtype, little_endian=False)
            assert decode.decode_raw(topic, big) == obj
            assert math.isnan(decode.decode_raw(topic, bytes(raw)[:20])[1])  # truncated
    assert n > 1000
    assert not MessageDecoder(robot_spec("husky")).reads_raw("/wheels")  # JointState: deserialised


def test_labels_naming_an_absent_bag_are_refused(small_dataset: Path, tmp_path: Path) -> None:
    """labels.yaml naming a bag the folder does not hold (a typo) is refused, naming it: that bag's
    terrain was left out of training without a word."""
    data = tmp_path / "data"
    shutil.copytree(small_dataset, data)
    labels = read_labels_file(data)
    write_labels_file(data, {**labels, "sand_run_9": "sand"}, "dyret")
    with pytest.raises(BagError, match=r"labels.yaml: labels bags that are not in .*data: sand_run_9 \(a typo"):
        find_bags([data])


def test_a_bag_on_two_clocks_is_a_skipped_bag_saying_why(tmp_path: Path) -> None:
    """A bag whose IMU stamps from another clock gives no step: it is a skipped bag whose reason
    names each input off the clock and the offset (it was left out silently, 'N examples from the
    other bags')."""
    walk = simulate_walk(tmp_path / "walk", ["grass"], 3, speed=5, seed=5)
    data = tmp_path / "data"
    data.mkdir()
    copy_bag(walk, data / "good")
    copy_bag(walk, data / "off", shift_stamps={"/dyret/sensor/imu": 1000.0})
    write_labels_file(data, {"good": "grass", "off": "grass"}, "dyret")
    spec = robot_spec("dyret")
    ex = load_steps([data], spec, SegmentationConfig())
    assert set(ex.recordings) == {str(data / "good")} and len(ex.labels) >= 2
    assert not ex.report.off_rate_bags
    why = ex.report.skipped_bags[str(data / "off")]
    assert why.startswith(f"{data / 'off'}: no step cut (/dyret/sensor/contact/")
    assert re.search(r"stamped -(999\.9|1000\.0)\d* s from /dyret/sensor/imu.s stamps", why) and why.endswith(
        "every input must stamp header.stamp from one clock)"
    )


@pytest.mark.parametrize(
    ("storage", "mode"), [("mcap", "storage"), ("mcap", "file"), ("sqlite3", "file"), ("sqlite3", "message")]
)
def test_compressed_bags_read_as_plain_ones(tmp_path: Path, storage: str, mode: str) -> None:
    """zstd compression as `ros2 bag record` writes it (MCAP chunk compression, rosbag2 file or
    message compression): the same messages and the same steps as the plain bag."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    from terrain_classifier.data.bags import TYPESTORE, open_bag

    walk = simulate_walk(tmp_path / "walk", ["grass", "sand"], 2, speed=5, seed=5)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(tmp_path / "zstd", version=9, storage_plugin=plugin)
    writer.set_compression(CompressionMode[mode.upper()], CompressionFormat.ZSTD)
    writer.open()
    conns: dict[str, object] = {}
    with open_bag(walk) as reader:
        for conn, ts, raw in reader.messages():
            if conn.topic not in conns:
                conns[conn.topic] = writer.add_connection(conn.topic, conn.msgtype, typestore=TYPESTORE)
            writer.write(conns[conn.topic], ts, bytes(raw))
    writer.close()
    assert any(p.suffix == ".zstd" for p in (tmp_path / "zstd").iterdir()) == (mode == "file")
    plain = [(m.topic, m.log_time, m.raw) for m in read_messages(walk, raw=True)]
    assert [(m.topic, m.log_time, m.raw) for m in read_messages(tmp_path / "zstd", raw=True)] == plain
    spec = robot_spec("dyret")
    steps = [(e.start, e.end) for e, _ in cut_steps(walk, spec, SegmentationConfig())[0]]
    assert [(e.start, e.end) for e, _ in cut_steps(tmp_path / "zstd", spec, SegmentationConfig())[0]] == steps


def test_a_training_bag_at_another_rate_is_kept_and_said(tmp_path: Path) -> None:
    """A bag whose IMU ticks at 50 Hz for the robot file's 100 Hz: its steps are kept (they are what
    they are) and the load report names it with the rate; the examples survive the task cache."""
    from terrain_classifier.data.datasets import examples_from_json, examples_to_json

    walk = simulate_walk(tmp_path / "walk", ["grass"], 3, speed=5, seed=5)
    data = tmp_path / "data"
    data.mkdir()
    seen = [0]

    def every_other_imu(topic: str, _t: float) -> bool:
        seen[0] += topic == "/dyret/sensor/imu"
        return topic != "/dyret/sensor/imu" or seen[0] % 2 == 0

    copy_bag(walk, data / "half", keep=every_other_imu)
    write_labels_file(data, {"half": "grass"}, "dyret")
    ex = load_steps([data], robot_spec("dyret"), SegmentationConfig())
    assert len(ex.labels) >= 2 and "bags at another rate than the robot file's: 1" in ex.report.summary()
    assert re.search(r"/dyret/sensor/imu ticks at (49\.9|50\.0) Hz", ex.report.off_rate_bags[str(data / "half")])
    assert examples_from_json(examples_to_json(ex)).report.off_rate_bags == ex.report.off_rate_bags


@pytest.mark.parametrize(
    ("label", "message"),
    [
        ("", "labels.run1: an empty terrain label"),
        (" grass", "labels.run1: the terrain label ' grass' begins or ends with blanks"),
        ("unknown", "labels.run1: the terrain label 'unknown' is what the node publishes for a step it will not name"),
    ],
)
def test_a_terrain_label_that_cannot_name_a_terrain_is_refused(tmp_path: Path, label: str, message: str) -> None:
    """labels.yaml took '' (a class of no name), ' grass' (a class apart from 'grass') and 'unknown'
    (what the node publishes for a step it will not name, and what the novelty figures count as
    flagged); each is refused naming the bag."""
    (tmp_path / "labels.yaml").write_text(f"robot: dyret\nlabels:\n  run1: {label!r}\n")
    with pytest.raises(BagError, match=re.escape(message)):
        read_labels_file(tmp_path)


def test_a_label_topic_saying_unknown_is_refused(tmp_path: Path) -> None:
    """The label topic too: a terrain called 'unknown' on it is refused, naming the topic."""
    from terrain_classifier.data.bags import header

    with BagWriter(tmp_path / "labelled") as out:
        out.add(GROUND_TRUTH_TOPIC, 1000.0, header(1000.0, "grass"))
        out.add(GROUND_TRUTH_TOPIC, 1000.5, header(1000.5, "unknown"))
    with pytest.raises(BagError, match="label topic /dyret/ground_truth/step: the terrain label 'unknown' is what"):
        read_label_track(tmp_path / "labelled")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_recording_labelled_afterwards_scores_as_its_ground_truth(
    tmp_path: Path, storage: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """terrain label: a field recording of two terrains, labelled by the seconds at which the terrain
    changes, gives every step the terrain its ground truth gave; a bag that has the label topic, a
    change outside the bag and an unordered list are refused in one line, and nothing is written."""
    from terrain_classifier.cli import main
    from terrain_classifier.core.modelfile import load_model_file
    from terrain_classifier.data.bags import first_stamp
    from terrain_classifier.replay import replay_bag
    from terrain_classifier.resources import default_model_path

    walk = simulate_walk(tmp_path / "walk", ["grass", "sand"], 3, speed=5, seed=5)
    truth = read_label_track(walk)
    field = tmp_path / "field"
    copy_bag(walk, field, keep=lambda topic, _t: topic != GROUND_TRUTH_TOPIC)
    change = next(t for t, label in zip(truth.times, truth.labels) if label == "sand")
    stamp0 = first_stamp(field)[0]
    out = tmp_path / "labelled"
    at = f"0=grass,{change - stamp0:.3f}=sand"
    assert main(["label", str(field), "--at", at, "--out", str(out), "--storage", storage]) == 0
    assert f"sand from {change:.3f} s" in capsys.readouterr().out
    spans = [(s["start"], s["end"]) for s in replay_bag(load_model_file(default_model_path()), walk).steps]
    again = read_label_track(out)
    assert [again.for_step(*span) for span in spans] == [truth.for_step(*span) for span in spans]
    assert {truth.for_step(*span) for span in spans} == {"grass", "sand"}
    for bag, at, message in [
        (walk, "0=grass", "has a /dyret/ground_truth/step topic already"),
        (field, "0=grass,999=sand", "a change at 999.0 s is outside the bag"),
        (field, "5=grass,1=sand", "must come in increasing time"),
        (field, "0=grass;3=sand", "the terrain label 'grass;3=sand' is not a name"),
        (field, "1_0=grass", "'1_0=grass' is not SECONDS=TERRAIN"),
        (field, "0=grass,0.0000000001=sand", "at least 1 microsecond apart"),
    ]:
        try:  # a value the grammar refuses is argparse's exit 2, a bag that refuses it the command's
            code = main(["label", str(bag), "--at", at, "--out", str(tmp_path / "refused")])
        except SystemExit as e:
            code = e.code
        assert code == 2
        assert message in capsys.readouterr().err
        assert not (tmp_path / "refused").exists()
