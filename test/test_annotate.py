"""``terrain replay --out ANNOTATED``: the recording copied whole with the node's messages for it on
/terrain/*, each stamped with its step's end and built by the node's own message code; ``terrain
replay`` reads the copy back, finds the recorded results and says they agree with its own."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from terrain_classifier.cli import main
from terrain_classifier.data.bags import first_stamp, open_bag, stored, to_seconds
from terrain_classifier.data.simulate import simulate_walk


def _run(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code or 0)


def _counts(bag: Path) -> Counter[tuple[str, str]]:
    with open_bag(bag) as reader:
        return Counter((c.topic, c.msgtype) for c, _, _ in stored(reader, bag))


def test_an_annotated_copy_carries_the_node_messages_and_reads_back(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    walk = simulate_walk(tmp_path / "walk", ["grass", "sand"], 4, seed=8)
    before = {f.name: f.read_bytes() for f in walk.iterdir()}
    out, first = tmp_path / "annotated", tmp_path / "first.json"
    assert _run(["replay", str(walk), "--out", str(out), "--json", str(first)]) == 0
    printed = capsys.readouterr().out
    steps = json.loads(first.read_text())["steps"]
    assert len(steps) >= 6 and f"wrote {out}" in printed
    assert {f.name: f.read_bytes() for f in walk.iterdir()} == before  # the recording itself untouched
    source, copy = _counts(walk), _counts(out)
    assert all(copy[k] == n for k, n in source.items())  # every message of the recording
    added = {k: n for k, n in copy.items() if k not in source}
    changes = sum(1 for s in steps if s["changed_from"])
    assert added == {
        ("/terrain/step", "terrain_classifier_msgs/msg/TerrainStep"): len(steps),
        ("/terrain/estimate", "terrain_classifier_msgs/msg/TerrainEstimate"): len(steps),
        ("/terrain/change", "terrain_classifier_msgs/msg/TerrainChange"): changes,
        ("/terrain/class", "std_msgs/msg/String"): len(steps),
        ("/terrain/probability", "std_msgs/msg/Float32"): len(steps),
    }
    assert changes >= 1
    stamp0, log0, _ = first_stamp(walk)  # each step at its end, mapped onto the log times by the first message
    with open_bag(out) as reader:
        conns = [c for c in reader.connections if c.topic == "/terrain/step"]
        read = [(t, reader.deserialize(d, c.msgtype)) for c, t, d in stored(reader, out, conns)]
    for (t, m), s in zip(read, steps):
        assert abs(to_seconds(m.header.stamp) - s["end"]) < 1e-9 and abs(t * 1e-9 - (log0 + s["end"] - stamp0)) < 1e-6
        assert m.terrain == s["label"] and abs(m.probability - s["probability"]) < 1e-12
        assert dict(zip(m.classes, m.probabilities)) == pytest.approx(s["probabilities"], abs=1e-12)
    # read back by replay: the same steps, and the node's results found and compared
    again = tmp_path / "again.json"
    assert _run(["replay", str(out), "--json", str(again)]) == 0
    assert f"recorded node results (terrain/step): {len(steps)}; {len(steps)} with a step" in capsys.readouterr().out
    report = json.loads(again.read_text())
    assert [s["label"] for s in report["steps"]] == [s["label"] for s in steps]
    assert report["recorded"] == {"steps": len(steps), "matched": len(steps), "same_class": len(steps),
                                  "damaged": 0, "max_probability_difference": 0.0}  # fmt: skip


def test_annotating_is_refused_before_anything_is_written(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    walk = simulate_walk(tmp_path / "walk", ["grass"], 3, seed=9)
    other = simulate_walk(tmp_path / "other", ["sand"], 3, seed=10)
    annotated = tmp_path / "annotated"
    assert _run(["replay", str(walk), "--out", str(annotated)]) == 0
    capsys.readouterr()
    cases = [
        ([str(walk), str(other), "--out", str(tmp_path / "two")], "--out copies one bag; 2 were given"),
        ([str(walk), "--out", str(annotated)], "exists; refusing to overwrite a bag"),
        ([str(annotated), "--out", str(tmp_path / "twice")], "has node results on /terrain/class, /terrain/estimate"),
        ([str(walk), "--out", str(walk / "inside")], "lies inside the input"),
    ]
    for argv, why in cases:
        assert _run(["replay", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert why in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "two").exists() and not (tmp_path / "twice").exists() and not (walk / "inside").exists()
