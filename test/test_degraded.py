"""Degraded mode: a sensor that dies degrades the node instead of silencing it (replay runs the
node's pipeline, so these checks need no DDS)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from terrain_classifier.core.modelfile import ModelFileError, load_model_file, save_model_file, write_tagged
from terrain_classifier.data.bags import copy_bag
from terrain_classifier.data.datasets import load_steps
from terrain_classifier.data.simulate import simulate_walk
from terrain_classifier.learning.config import load_experiment
from terrain_classifier.learning.network import save_model
from terrain_classifier.learning.training import fit, fit_fallbacks
from terrain_classifier.replay import replay
from terrain_classifier.ros.messages import step_message, step_values

FOOT_BR, IMU = "/dyret/sensor/contact/br", "/dyret/sensor/imu"
DEAD = (1009.0, 1021.0)  # s of log time: about three steps of the walk


@pytest.fixture(scope="module")
def models(small_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A small model with fallbacks imu and force4, and the same model without them."""
    sets = ["net.hidden=12", "net.fc=0", "net.bands=8", "fit.max_epochs=8", "fit.batch_size=16", "fit.augment_gain=0"]
    exp = load_experiment(None, sets)  # config/train.yaml: the robot file's segmentation, its fallback references
    data = load_steps([small_dataset], exp.spec, exp.segmentation)
    model = fit(data, exp, progress=False).model
    folder = tmp_path_factory.mktemp("models")
    save_model(model, folder / "alone.safetensors")
    model.fallbacks = fit_fallbacks(data, exp, ["imu", "force4"], progress=False)
    save_model(model, folder / "fallbacks.safetensors")
    return folder / "fallbacks.safetensors", folder / "alone.safetensors"


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_walk(tmp_path_factory.mktemp("walk") / "walk", ["concrete", "grass", "sand"], 4, speed=5, seed=12)


def _without(walk: Path, topic: str, out: Path) -> Path:
    copy_bag(walk, out, lambda t, ts: not (t == topic and DEAD[0] <= ts < DEAD[1]))
    return out


@pytest.mark.parametrize("topic,fallback,source", [(FOOT_BR, "imu", "br"), (IMU, "force4", "imu")])
def test_a_dead_sensor_switches_to_a_fallback_and_back(
    models: tuple[Path, Path], walk: Path, tmp_path: Path, topic: str, fallback: str, source: str
) -> None:
    model = load_model_file(models[0])
    assert [f.name for f in model.fallbacks] and {f.name for f in model.fallbacks} == {"imu", "force4"}
    healthy = replay(model, [walk]).steps
    broken = replay(model, [_without(walk, topic, tmp_path / "cut")]).steps
    assert len(broken) == len(healthy) >= 10  # every step walked is published
    for a, b in zip(healthy, broken):
        assert abs(a["start"] - b["start"]) < 0.2 and abs(a["end"] - b["end"]) < 0.2
    degraded = [s for s in broken if s["degraded"]]
    assert degraded and all(s["model"] == fallback and s["missing"] == [source] for s in degraded)
    assert all(DEAD[0] - 4.5 < s["start"] and s["end"] < DEAD[1] + 4.5 for s in degraded)  # only around the outage
    assert broken[-1]["model"] == "primary" and not broken[-1]["degraded"]  # back once the sensor is
    assert all(np.isfinite(s["probability"]) for s in broken)


def test_the_reference_foot_dying_keeps_the_steps(models: tuple[Path, Path], walk: Path, tmp_path: Path) -> None:
    """fl is the contact reference: its diagonal br cuts the steps while fl is silent."""
    model = load_model_file(models[0])
    healthy = replay(model, [walk]).steps
    broken = replay(model, [_without(walk, "/dyret/sensor/contact/fl", tmp_path / "cut")]).steps
    assert len(broken) == len(healthy)
    assert {s["model"] for s in broken if s["degraded"]} == {"imu"}


def test_without_a_usable_model_steps_come_as_unknown(models: tuple[Path, Path], walk: Path, tmp_path: Path) -> None:
    model = load_model_file(models[1])
    assert not model.fallbacks
    healthy = replay(model, [walk]).steps
    broken = replay(model, [_without(walk, FOOT_BR, tmp_path / "cut")]).steps
    assert len(broken) == len(healthy)
    unknown = [s for s in broken if s["model"] == "none"]
    assert unknown and all(s["label"] == "unknown" and s["degraded"] for s in unknown)
    assert all(abs(p - 1 / 3) < 1e-12 for s in unknown for p in s["probabilities"].values())
    msg = step_message(_result(unknown[0]), model.classes, model.spec.robot)
    assert msg.model == "none" and msg.degraded and list(msg.silent) == ["br"] and msg.terrain == "unknown"
    assert step_values(msg)["probabilities"] == unknown[0]["probabilities"]


def _result(d: dict):
    from terrain_classifier.core.streaming import StepResult

    return StepResult(
        d["start"], d["end"], d["samples"], d["label"], d["probability"], d["probabilities"], model=d["model"],
        missing=tuple(d["missing"]),
    )  # fmt: skip


def test_fallbacks_round_trip_and_are_checked(models: tuple[Path, Path], tmp_path: Path) -> None:
    model = load_model_file(models[0])
    save_model_file(model, tmp_path / "again.safetensors")
    again = load_model_file(tmp_path / "again.safetensors")
    assert [f.name for f in again.fallbacks] == [f.name for f in model.fallbacks]
    for f, g in zip(model.fallbacks, again.fallbacks):
        assert f.channels == g.channels and all(np.array_equal(f.weights[k], g.weights[k]) for k in f.weights)
    tensors = dict(model.weights)
    for f in model.fallbacks:
        tensors |= {f"fallback.{f.name}.{k}": v for k, v in f.weights.items()}
    tensors["fallback.imu.out.bias"] = np.zeros(7, np.float32)
    write_tagged(tmp_path / "bad.safetensors", replace(model, novelty=None).metadata(), tensors)
    with pytest.raises(ModelFileError, match=r"out.bias have shape \(7,\)"):
        load_model_file(tmp_path / "bad.safetensors")
    tensors["fallback.imu.out.bias"] = model.fallbacks[0].weights["out.bias"]
    tensors["fallback.imu.std"] = np.zeros_like(model.fallbacks[0].weights["std"])  # a std of 0: Inf online
    write_tagged(tmp_path / "zero_std.safetensors", replace(model, novelty=None).metadata(), tensors)
    with pytest.raises(ModelFileError, match="normalisation std must be positive"):
        load_model_file(tmp_path / "zero_std.safetensors")


def test_bad_fallback_names_are_refused(
    small_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from terrain_classifier.cli import main

    out = tmp_path / "m.safetensors"
    assert main(["train", str(small_dataset), "--out", str(out), "--fallbacks", "imu,legs", "--quiet"]) == 2
    assert not out.exists()
    with pytest.raises(SystemExit):  # an empty list trained no fallback without a word; refused when parsed
        main(["train", str(small_dataset), "--out", str(out), "--fallbacks", ",", "--quiet"])
    assert "argument --fallbacks: ',' names nothing" in capsys.readouterr().err and not out.exists()


def test_fallbacks_are_refused_when_unknown_repeated_or_the_primarys_own() -> None:
    from terrain_classifier.learning.config import DataConfig, ExperimentConfig
    from terrain_classifier.learning.training import check_fallbacks

    check_fallbacks(ExperimentConfig(), ["imu", "force4"])
    for exp, subsets, message in (
        (ExperimentConfig(), ["legs"], "--fallbacks 'legs' is not a sensor subset of robot dyret"),
        (ExperimentConfig(), ["imu", "force4", "imu"], "--fallbacks names 'imu' twice"),
        (ExperimentConfig(data=DataConfig(sensors="imu")), ["imu"], "'imu' reads the primary model's own channels"),
    ):
        with pytest.raises(ValueError, match=message):
            check_fallbacks(exp, subsets)


def test_fallbacks_taking_a_steps_samples_late_give_what_they_give_taking_them_as_they_come(
    models: tuple[Path, Path], walk: Path, tmp_path: Path
) -> None:
    """In a step with every source there only the primary runs; at the first missing value the
    fallbacks take the step's samples kept so far. Against a pipeline whose fallbacks take every
    sample as it comes, the degraded steps' results are the same."""
    from terrain_classifier.core.streaming import StepClassifier
    from terrain_classifier.replay import source_messages

    class AsTheyCome(StepClassifier):
        def _clear_runs(self) -> None:
            super()._clear_runs()
            self._kept = None  # every model takes every sample

    model = load_model_file(models[0])
    start = 1010.0  # a moment into a step: the fallback that classifies it takes the samples before
    bag = tmp_path / "cut"
    copy_bag(walk, bag, lambda t, ts: not (t == FOOT_BR and start <= ts < DEAD[1]))
    runs = []
    for kind in (StepClassifier, AsTheyCome):
        pipeline = kind(model)
        runs.append([r for m in source_messages(bag, pipeline.spec) for r in pipeline.push(*m) if r.ok])
    late, eager = runs
    assert len(late) == len(eager) and any(r.degraded and r.start < start for r in late)
    for a, b in zip(late, eager):
        assert (a.start, a.end, a.model, a.label) == (b.start, b.end, b.model, b.label)
        assert a.probabilities == b.probabilities
        assert a.novelty == b.novelty or (np.isnan(a.novelty) and np.isnan(b.novelty))
