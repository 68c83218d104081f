"""A small end-to-end train on simulated bags that must learn; and the CLI around it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from terrain_classifier.cli import main
from terrain_classifier.core.inputs import dyret_spec
from terrain_classifier.core.model import NetConfig, load_model
from terrain_classifier.core.segmentation import SegmentationConfig
from terrain_classifier.data.datasets import load_steps
from terrain_classifier.data.simulate import simulate_dataset
from terrain_classifier.learning.training import FitConfig, fit


def test_small_train_learns(small_dataset: Path, tmp_path: Path) -> None:
    spec, seg = dyret_spec(), SegmentationConfig()
    data = load_steps([small_dataset], spec, seg)
    assert len(data.steps) == 3 * 8 * 4
    result = fit(
        data,
        spec,
        seg,
        spec.channels,
        NetConfig(hidden=24, fc=16),
        FitConfig(max_epochs=12, patience=12, batch_size=16, seed=0),
        progress=False,
    )
    held_out = tmp_path / "held_out"
    simulate_dataset(held_out, ["concrete", "grass", "sand"], [5], trials=2, steps=4, seed=99, progress=False)
    test = load_steps([held_out], spec, seg)
    p = result.model.predict_proba([s.data for s in test.steps]).argmax(1)
    y = np.array([result.model.classes.index(s.label) for s in test.steps])
    acc = float((p == y).mean())
    assert acc >= 0.6, acc  # chance is 1/3
    assert np.isfinite(result.model.predict_proba([s.data for s in test.steps])).all()


def test_cli_simulate_train_info(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "d"
    assert (
        main(
            [
                "simulate",
                "--out",
                str(data),
                "--terrains",
                "concrete,sand",
                "--speeds",
                "5",
                "--trials",
                "2",
                "--steps",
                "3",
                "--storage",
                "sqlite3",
                "--quiet",
            ]
        )
        == 0
    )
    assert sorted(p.name for p in data.iterdir())[-1] == "sand_s5_t01"
    model = tmp_path / "m.pt"
    assert main(["train", str(data), "--out", str(model), "--epochs", "2", "--hidden", "8", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["info", str(model)]) == 0
    meta = json.loads(capsys.readouterr().out)
    assert meta["classes"] == ["concrete", "sand"] and len(meta["channels"]) == 22
    assert meta["training"]["train_steps"] + meta["training"]["val_steps"] == 2 * 2 * 3
    assert load_model(model).net.net.hidden == 8


def test_cli_refuses_bad_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    assert main(["info", str(bad)]) == 2
    assert "not a loadable model file" in capsys.readouterr().err
    assert main(["train", str(tmp_path), "--out", str(tmp_path / "m.pt")]) == 2
    assert "no rosbag2 folders" in capsys.readouterr().err
    assert not (tmp_path / "m.pt").exists()
