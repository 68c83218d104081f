"""The node over real DDS (rclpy, Fast DDS) in its own process equals offline replay."""

from __future__ import annotations

from pathlib import Path

import pytest

from terrain_classifier.core.modelfile import load_model_file
from terrain_classifier.data.bags import read_label_track
from terrain_classifier.data.simulate import TERRAINS, simulate_walk
from terrain_classifier.replay import replay_bag
from terrain_classifier.resources import default_model_path
from terrain_classifier.ros.live import run_live

MODEL = default_model_path()


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
@pytest.mark.parametrize("sim_time", [False, True], ids=["wall-clock", "use_sim_time"])
def test_node_over_dds_equals_replay(tmp_path: Path, sim_time: bool) -> None:
    bag = simulate_walk(tmp_path / "walk", list(TERRAINS), steps=2, speed=5, seed=4242)
    offline = replay_bag(load_model_file(MODEL), bag)
    params = {"use_sim_time": True} if sim_time else {}
    live, log = run_live(bag, MODEL, rate=4.0, node_params=params, clock=sim_time)
    assert len(live) == len(offline.steps) >= 10, log
    for a, b in zip(live, offline.steps):
        assert a["start"] == b["start"] and a["end"] == b["end"] and a["samples"] == b["samples"]
        assert a["label"] == b["label"]
        assert a["probabilities"].keys() == b["probabilities"].keys()
        for c in a["probabilities"]:
            assert abs(a["probabilities"][c] - b["probabilities"][c]) < 1e-5
        # the filtered estimate (terrain/estimate) too
        assert a["estimate"] == b["estimate"] and a["steps_since_change"] == b["steps_since_change"]
        assert abs(a["estimate_probability"] - b["estimate_probability"]) < 1e-5
    # the subscriber's results score what the online issue asks of the shipped model
    track = read_label_track(bag)
    assert track is not None
    correct = sum(track.for_step(r["start"], r["end"]) == r["label"] for r in live)
    assert correct / len(live) >= 0.90, (correct, len(live))
