"""A small end-to-end train on simulated bags that must learn; and the CLI around it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from terrain_classifier.cli import main
from terrain_classifier.core.netconfig import NetConfig
from terrain_classifier.data.datasets import load_steps
from terrain_classifier.data.simulate import simulate_dataset
from terrain_classifier.learning.config import ExperimentConfig, FitConfig
from terrain_classifier.learning.network import load_model
from terrain_classifier.learning.training import fit
from terrain_classifier.resources import default_model_path


@pytest.mark.parametrize(
    "net",
    [NetConfig(hidden=24, fc=16), NetConfig(hidden=24, fc=16, frontend="stft", window=64, hop=32, bands=16)],
    ids=["per-sample", "front-end"],
)
def test_small_train_learns(small_dataset: Path, tmp_path: Path, net: NetConfig) -> None:
    exp = ExperimentConfig(net=net, fit=FitConfig(max_epochs=12, patience=12, batch_size=16))
    data = load_steps([small_dataset], exp.spec, exp.segmentation)
    assert len(data) == 3 * 8 * 4
    result = fit(data, exp, progress=False)
    held_out = tmp_path / "held_out"
    simulate_dataset(held_out, ["concrete", "grass", "sand"], [5], trials=2, steps=4, seed=99, progress=False)
    test = load_steps([held_out], exp.spec, exp.segmentation)
    proba = result.model.predict_proba(test.columns(result.model.channels))
    y = np.array([result.model.classes.index(lab) for lab in test.labels])
    acc = float((proba.argmax(1) == y).mean())
    assert acc >= 0.6, acc  # chance is 1/3
    assert np.isfinite(proba).all()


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

    def no_nan(name: str) -> None:
        raise AssertionError(f"terrain info printed {name}: not strict JSON")

    meta = json.loads(capsys.readouterr().out, parse_constant=no_nan)
    assert meta["classes"] == ["concrete", "sand"] and len(meta["channels"]) == 22
    assert meta["training"]["train_steps"] + meta["training"]["val_steps"] == 2 * 2 * 3
    assert meta["experiment"]["net"]["hidden"] == 8 and meta["experiment"]["fit"]["max_epochs"] == 2
    assert load_model(model).net.net.hidden == 8
    # the model file holds its experiment: retraining from it runs the same experiment, to the same weights
    again = tmp_path / "again.pt"
    assert main(["train", str(data), "--out", str(again), "--config", str(model), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["info", str(again)]) == 0
    assert json.loads(capsys.readouterr().out)["experiment"] == meta["experiment"]
    a, b = load_model(model).net.state_dict(), load_model(again).net.state_dict()
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)


def test_cli_refuses_bad_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    assert main(["info", str(bad)]) == 2
    assert "not a loadable model file: neither safetensors (format 2) nor a torch archive" in capsys.readouterr().err
    cut = tmp_path / "cut.safetensors"  # a copy or download cut short
    cut.write_bytes(default_model_path().read_bytes()[:100])
    assert main(["info", str(cut)]) == 2
    assert "a safetensors header longer than the file: cut short" in capsys.readouterr().err
    assert main(["info", str(tmp_path)]) == 2  # a folder given for the file: said so, not 'no such file'
    assert "a folder, not a model file" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["train", str(tmp_path / "empty"), "--out", str(tmp_path / "m.pt")]) == 2
    assert "no rosbag2 folders" in capsys.readouterr().err
    assert not (tmp_path / "m.pt").exists()


def test_cli_refuses_unwritable_outputs_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An output that cannot be written is refused when the arguments are read, with one line naming
    it: the data is never read (it does not exist here), so no run is lost to a typo."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    nothing = str(tmp_path / "no_such_data")
    cases = [
        (["train", nothing, "--out", str(tmp_path)], "is a folder; give a file path"),
        (["train", nothing, "--out", str(a_file / "m.pt")], "is not a folder"),
        (["pretrain", nothing, "--out", str(tmp_path)], "is a folder; give a file path"),
        (["evaluate", nothing, "--json", str(tmp_path)], "is a folder; give a file path"),
        (["evaluate", nothing, "--report", str(a_file)], "is a file; give a folder"),
        (["evaluate", nothing, "--cache", str(a_file)], "is a file; give a folder"),
        (["simulate", "--out", str(a_file / "sim")], "is not a folder"),
        (["import", "vulpi", nothing, "--out", str(a_file)], "is a file; give a folder"),
        (["replay", nothing, "--json", str(tmp_path)], "is a folder; give a file path"),
        (["convert", nothing, str(tmp_path)], "is a folder; give a file path"),
    ]
    if Path("/proc/self").is_dir():  # a folder that takes no new file, even for root
        cases.append((["train", nothing, "--out", "/proc/m.pt"], "cannot write in '/proc'"))
    for argv, message in cases:
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2, argv
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert err.startswith(f"terrain {argv[0]}: error: argument ") and message in err, (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["simulate", "--out", "OUT", "--trials", "0"], "argument --trials: 0 is below 1"),
        (["simulate", "--out", "OUT", "--steps", "0"], "argument --steps: 0 is below 1"),  # was an IndexError
        (["simulate", "--out", "OUT", "--seed", "-3"], "argument --seed: -3 is below 0"),  # was numpy's words
        (
            ["import", "csv", "BAG", "--robot", "dyret", "--out", "OUT", "--label-topic", "terrain"],
            "argument --label-topic: 'terrain' is not absolute (bags hold fully qualified names: '/terrain')",
        ),
        (["simulate", "--out", "OUT", "--terrains", "ice,sand"], "argument --terrains: unknown terrain ice; known:"),
        (["simulate", "--out", "OUT", "--speeds", "9"], "argument --speeds: unknown speed 9; known: 1, 2"),
        (["play", "BAG", "--rate", "-1"], "argument --rate: -1.0 is not in [0, 1000] (0: as fast as possible)"),
        (["play", "BAG", "--rate", "inf"], "argument --rate: inf is not in [0, 1000] (0: as fast as possible)"),
        (["replay", "BAG", "--min-confidence", "1.5"], "argument --min-confidence: 1.5 is not in [0, 1]"),
        (["replay", "BAG", "--switch-probability", "1"], "argument --switch-probability: 1.0 is not in [0, 1)"),
    ],
)
def test_cli_refuses_bad_counts_and_names_when_parsing(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [str(tmp_path / a) if a in ("OUT", "BAG") else a for a in argv]
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # nothing written
