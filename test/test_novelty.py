"""Novelty: a state unlike every class is scored high and published as unknown; the statistics
travel in the model file and a malformed entry is refused at load."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from terrain_classifier.core.modelfile import ModelFileError, load_model_file, save_model_file
from terrain_classifier.core.novelty import Novelty
from terrain_classifier.data.simulate import simulate_walk
from terrain_classifier.learning.network import save_model
from terrain_classifier.replay import replay


def test_scores_separate_an_unseen_cluster() -> None:
    rng = np.random.default_rng(0)
    centres = rng.normal(size=(3, 8)) * 4
    labels = np.repeat(np.arange(3), 200)
    states = centres[labels] + rng.normal(size=(600, 8))
    val = centres[np.repeat(np.arange(3), 50)] + rng.normal(size=(150, 8))
    nov = Novelty.fit(states, labels, val, quantile=0.95)
    assert np.mean(nov.scores(val) > nov.threshold) == pytest.approx(0.05, abs=0.02)
    unseen = rng.normal(size=(100, 8)) + 20.0
    assert np.mean(nov.scores(unseen) > nov.threshold) == 1.0
    assert nov.score(val[0]) == pytest.approx(nov.scores(val[:1])[0])
    again = Novelty.from_dict(json.loads(json.dumps(nov.to_dict())), 8)
    assert np.allclose(again.scores(val), nov.scores(val))
    with pytest.raises(ValueError, match="do not fit a 5-unit"):
        Novelty.from_dict(nov.to_dict(), 5)
    for quantile in (0.0, 1.0, 1.5):  # the terrain filter reads 1 - quantile as a rate
        with pytest.raises(ValueError, match=f"novelty quantile {quantile} is outside"):
            Novelty.from_dict({**nov.to_dict(), "quantile": quantile}, 8)


def test_crossfit_scores_each_step_without_its_recording() -> None:
    """fit.novelty_threshold crossfit: every step is scored by statistics that never saw its recording,
    so a recording unlike the others scores high (the validation split of a few steps may miss it)."""
    from terrain_classifier.learning.training import crossfit_scores

    rng = np.random.default_rng(1)
    labels = np.tile(np.arange(2), 60)
    groups = [f"run{i // 24}" for i in range(120)]  # five recordings of 24 steps: one a fold
    states = np.eye(4)[labels] * 5 + rng.normal(size=(120, 4))
    states[96:] += 3.0  # the last recording sits apart
    scores = crossfit_scores(states, labels, groups)
    assert scores is not None and scores.shape == (120,)
    for run in ("run0", "run4"):  # each recording's scores: statistics fitted on the other four
        held = np.array([g == run for g in groups])
        alone = Novelty.fit(states[~held], labels[~held], states[held], 0.95).scores(states[held])
        assert np.allclose(scores[held], alone)
    assert scores[96:].mean() > 3 * scores[:96].mean()
    assert crossfit_scores(states[:48], labels[:48], groups[:48]) is None  # two recordings


def test_trained_model_flags_novel_steps_and_refuses_bad_statistics(small_dataset: Path, tmp_path: Path) -> None:
    from terrain_classifier.core.netconfig import NetConfig
    from terrain_classifier.data.datasets import load_steps
    from terrain_classifier.learning.config import ExperimentConfig, FitConfig
    from terrain_classifier.learning.training import fit, fit_novelty

    net = NetConfig(hidden=8, fc=0, frontend="stft", window=64, hop=32, bands=8)
    exp = ExperimentConfig(net=net, fit=FitConfig(max_epochs=3, batch_size=16))
    data = load_steps([small_dataset], exp.spec, exp.segmentation)
    model = fit(data, exp, progress=False).model
    assert model.novelty is not None and np.isfinite(model.novelty.threshold)
    both = model.info["training"]["stages"]["novelty_thresholds"]  # what each fit.novelty_threshold gives
    assert both["validation"] == model.novelty.threshold and both["crossfit"] > 0
    crossfit = replace(exp, fit=replace(exp.fit, novelty_threshold="crossfit"))
    assert fit(data, crossfit, progress=False).model.novelty.threshold == pytest.approx(both["crossfit"])
    xs = data.columns(model.channels)
    two = [f"run{i % 2}" for i in range(len(xs))]
    split = (np.arange(0, len(xs), 2), np.arange(1, len(xs), 2))
    with pytest.raises(ValueError, match="crossfit needs labelled steps of 3 or more recordings, not 2"):
        fit_novelty(model.net, xs, np.zeros(len(xs), int), two, split, crossfit.fit, "state+frames")
    path = tmp_path / "m.pt"
    save_model(model, path)
    loaded = load_model_file(path)  # the runtime's reader (no torch)
    assert loaded.novelty is not None and loaded.novelty.threshold == pytest.approx(model.novelty.threshold)
    walk = simulate_walk(tmp_path / "walk", ["grass", "sand"], 3, speed=5, seed=8)
    steps = replay(loaded, [walk]).steps
    assert steps and all(np.isfinite(s["novelty"]) for s in steps)
    # a threshold below every score: every step is published as unknown, and counted
    strict = replace(loaded, novelty=replace(loaded.novelty, threshold=-1.0))
    flagged = replay(strict, [walk]).steps
    assert {s["label"] for s in flagged} == {"unknown"}
    # the filtered estimate follows the flags (its unknown state), where it followed the probabilities
    assert {s["estimate"] for s in flagged} == {"unknown"} and {s["estimate"] for s in steps} != {"unknown"}
    assert loaded.novelty.inputs == "state+frames"  # with the front-end: its mean frame features too
    assert json.loads(json.dumps(loaded.metadata()))["novelty"]["dims"] == 8 + model.net.n_features
    # the score through the precision's Cholesky factor is the squared Mahalanobis distance, to the
    # float32 factor's rounding
    nov = loaded.novelty
    x = nov.means[0] + np.random.default_rng(0).normal(size=nov.means.shape[1])
    direct = min(float((x - m) @ nov.precision @ (x - m)) for m in nov.means)
    assert nov.score(x) == pytest.approx(direct, rel=1e-6)
    bad = replace(loaded, novelty=replace(loaded.novelty, means=np.zeros((1, 1))))
    save_model_file(bad, path)
    with pytest.raises(ModelFileError, match="novelty statistics are invalid"):
        load_model_file(path)
    indefinite = nov.precision.copy()
    indefinite[0, 0] = -1.0
    with pytest.raises(ValueError, match="not positive definite"):  # what load_model_file reads them with
        Novelty.from_dict({**nov.summary(), "means": nov.means, "precision": indefinite}, 8, model.net.n_features)


def test_cli_evaluate_walks_and_novelty(
    small_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from terrain_classifier.cli import main
    from terrain_classifier.data.bags import copy_bag

    walk = simulate_walk(tmp_path / "walk", ["concrete", "grass", "sand"], 3, speed=5, seed=9)
    held = tmp_path / "held"
    from terrain_classifier.data.simulate import simulate_dataset

    simulate_dataset(held, ["concrete", "grass", "sand"], [5], trials=1, steps=3, seed=31, progress=False)
    out = tmp_path / "e.json"
    fast = ["--set", "fit.max_epochs=2", "--hidden", "8", "--quiet"]
    assert (
        main(["evaluate", str(small_dataset), "--walks", str(walk), "--novelty", str(held), "--json", str(out), *fast])
        == 0
    )
    text = capsys.readouterr().out
    assert "walks: per-step accuracy" in text and "novelty, mean" in text
    d = json.loads(out.read_text())
    assert d["walks"]["true_changes"] == 2 and 0 <= d["walks"]["accuracy"] <= 1
    assert set(d["novelty"]["terrains"]) == {"concrete", "grass", "sand"}
    for r in d["novelty"]["terrains"].values():
        assert 0 <= r["held_out_flagged"] <= 1 and r["held_out_steps"] > 0 and r["known_steps"] > 0
        assert 0 <= r["held_out_estimated_unknown"] <= 1 and 0 <= r["known_estimated_unknown"] <= 1
    assert "estimate unknown on" in text
    # test bags that are not there, or lack the robot's topics, are refused before any training
    out.unlink()
    other_robot = tmp_path / "imu_only"
    copy_bag(walk, other_robot, keep=lambda topic, _t: topic == "/dyret/sensor/imu")
    off_clock = tmp_path / "off_clock"  # an IMU on another clock: no step (it was found after training)
    copy_bag(walk, off_clock, shift_stamps={"/dyret/sensor/imu": 1000.0})
    grass_only = tmp_path / "grass_only"
    simulate_dataset(grass_only, ["grass"], [5], trials=1, steps=3, seed=31, progress=False)
    refusals = [
        ("--walks", tmp_path / "nope", "neither a rosbag2 folder"),
        ("--novelty", other_robot, "missing topic /dyret/sensor/contact/fl"),
        ("--walks", off_clock, "--walks: the bags give no step with ground truth"),
        ("--novelty", grass_only, "--novelty: the bags give no step of concrete, sand (each"),
    ]
    for flag, bag, message in refusals:
        assert main(["evaluate", str(small_dataset), flag, str(bag), "--json", str(out), *fast]) == 2
        captured = capsys.readouterr()
        assert message in captured.err and "train" not in captured.out and not out.exists()


@pytest.mark.parametrize("inputs", ["state", "state+frames", "frames"])
def test_streamed_novelty_score_is_the_batch_score(small_dataset: Path, tmp_path: Path, inputs: str) -> None:
    """What the node scores at a step's end (StreamingRNN.novelty_input) is what fit scored for the
    threshold, for each of fit.novelty_inputs' choices."""
    import torch

    from terrain_classifier.core.netconfig import NetConfig
    from terrain_classifier.data.datasets import load_steps
    from terrain_classifier.learning.config import ExperimentConfig, FitConfig
    from terrain_classifier.learning.training import fit

    net = NetConfig(hidden=8, fc=0, frontend="stft", window=64, hop=32, bands=8)
    exp = ExperimentConfig(net=net, fit=FitConfig(max_epochs=2, batch_size=16, novelty_inputs=inputs))
    model = fit(load_steps([small_dataset], exp.spec, exp.segmentation), exp, progress=False).model
    assert model.novelty is not None and model.novelty.inputs == inputs
    dims = {"state": 8, "state+frames": 8 + model.net.n_features, "frames": model.net.n_features}[inputs]
    assert model.novelty.means.shape[1] == dims
    path = tmp_path / "m.pt"
    save_model(model, path)
    loaded = load_model_file(path)
    walk = simulate_walk(tmp_path / "walk", ["grass", "sand"], 3, speed=5, seed=8)
    streamed = [s["novelty"] for s in replay(loaded, [walk]).steps]
    steps = load_steps([walk], exp.spec, exp.segmentation).columns(exp.channels)
    assert len(streamed) == len(steps) > 0
    with torch.no_grad():
        h, feats = model.net.encode_with_features([torch.from_numpy(np.ascontiguousarray(x)) for x in steps])
    f = np.stack([q.double().mean(0).numpy() for q in feats])
    batch = {"state": h.numpy(), "state+frames": np.concatenate([h.numpy(), f], axis=1), "frames": f}[inputs]
    assert np.allclose(streamed, model.novelty.scores(batch), rtol=1e-4, atol=1e-6)


def test_novelty_inputs_are_checked_against_the_network() -> None:
    """fit.novelty_inputs auto: the state and the frames with a front-end, the state without one;
    frames asked of a network without a front-end is one line naming what is allowed."""
    from terrain_classifier.core.netconfig import NetConfig
    from terrain_classifier.learning.config import ConfigError, ExperimentConfig, FitConfig, validate

    stft = NetConfig(hidden=8, fc=0, frontend="stft", window=64, hop=32, bands=8)
    assert ExperimentConfig(net=stft).novelty_inputs == "state+frames"
    assert ExperimentConfig(net=stft, fit=FitConfig(retrain_all=True)).novelty_inputs == "state+frames"
    assert ExperimentConfig(net=stft, fit=FitConfig(novelty_inputs="frames")).novelty_inputs == "frames"
    assert ExperimentConfig(net=NetConfig(frontend="none")).novelty_inputs == "state"
    base = ExperimentConfig(net=NetConfig(frontend="none")).to_dict()
    with pytest.raises(ConfigError, match="fit.novelty_inputs frames reads the front-end's frames.*allowed"):
        validate({**base, "fit": {**base["fit"], "novelty_inputs": "frames"}}, "test")
    with pytest.raises(ConfigError, match="novelty_inputs"):
        validate({**base, "fit": {**base["fit"], "novelty_inputs": "mean"}}, "test")
