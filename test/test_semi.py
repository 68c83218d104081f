"""Semi-supervised: the predictor learns, FE keeps it frozen, the label-fraction split, the stack streams."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from terrain_classifier.cli import main
from terrain_classifier.core.modelfile import ModelFileError
from terrain_classifier.core.netconfig import NetConfig
from terrain_classifier.core.streaming import StreamingRNN
from terrain_classifier.data.datasets import load_steps
from terrain_classifier.data.simulate import simulate_dataset
from terrain_classifier.learning.config import DataConfig, ExperimentConfig, FitConfig
from terrain_classifier.learning.network import load_model, save_model
from terrain_classifier.learning.protocols import label_fraction_split
from terrain_classifier.learning.semi import PredictorConfig, load_predictor, pretrain, save_predictor
from terrain_classifier.learning.tables import format_fraction_table
from terrain_classifier.learning.trainer import Outcome
from terrain_classifier.learning.training import _fine_tune, build_net, fit

IMU = ExperimentConfig(data=DataConfig(sensors="imu"))
SPEC, SEG, CHANNELS = IMU.spec, IMU.segmentation, IMU.channels


@pytest.fixture(scope="module")
def predictor_and_data(small_dataset: Path, tmp_path_factory: pytest.TempPathFactory):
    data = load_steps([small_dataset], SPEC, SEG)
    res = pretrain(
        data.unlabelled(), replace(IMU, fit=FitConfig(max_epochs=6, batch_size=16)), PredictorConfig(16), False
    )
    return res, data


def test_predictor_beats_copying_the_last_sample(predictor_and_data, tmp_path: Path) -> None:
    res, _ = predictor_and_data
    held = tmp_path / "held"
    simulate_dataset(held, ["grass", "gravel"], [5], trials=2, steps=3, seed=77, progress=False)
    steps = [torch.from_numpy(x) for x in load_steps([held], SPEC, SEG).columns(CHANNELS)]
    with torch.no_grad():
        err, copy_err = res.predictor.net.losses(steps)
    assert float(err) < 0.9 * float(copy_err), (float(err), float(copy_err))
    path = tmp_path / "p.pt"
    save_predictor(res.predictor, path)
    again = load_predictor(path)
    with torch.no_grad():
        assert torch.allclose(again.net.losses(steps)[0], err)
    with pytest.raises(ModelFileError, match="predictor"):
        load_predictor(tmp_path / "missing.pt")


def test_fe_keeps_the_predictor_frozen_and_the_stack_streams(predictor_and_data, tmp_path: Path) -> None:
    res, data = predictor_and_data
    pred = res.predictor
    exp = replace(IMU, net=NetConfig(hidden=12, fc=8), fit=FitConfig(max_epochs=3, patience=3, batch_size=16))
    fe = fit(data, exp, progress=False, predictor=pred, mode="fe").model
    for k, v in pred.net.rnn.state_dict().items():
        assert torch.equal(fe.net.pre.state_dict()[k], v)  # frozen
    ft = fit(data, replace(exp, fit=replace(exp.fit, lr=0.05)), progress=False, predictor=pred, mode="fe-ft").model
    assert ft.info["training"]["mode"] == "fe-ft" and "fine_tune" in ft.info["training"]["stages"]
    # one model file holds the whole stack, and it streams exactly as it runs offline
    path = tmp_path / "stack.pt"
    save_model(ft, path)
    model = load_model(path)
    assert model.net.pre is not None and model.net.net.predictor_hidden == 16
    steps = data.subset(range(12)).columns(model.channels)
    offline = model.predict_proba(steps)
    stream = StreamingRNN(model.runtime())
    worst = 0.0
    for step, expected in zip(steps, offline):
        stream.reset()
        for x in step:
            stream.update(x)
        diff = float(np.abs(stream.probabilities() - expected).max())
        assert np.isfinite(diff)  # max() below would pass a NaN over
        worst = max(worst, diff)
    assert worst < 1e-5
    with pytest.raises(ValueError, match="need a predictor"):
        fit(data, exp, progress=False, mode="fe")
    with pytest.raises(ValueError, match="predictor reads 10 channels"):
        fit(data, ExperimentConfig(), progress=False, predictor=pred, mode="fe")


def test_retrain_all_repeats_fe_and_fe_ft_on_every_labelled_step(predictor_and_data) -> None:
    """fit.retrain_all on a predictor's stack: FE trained again on the training and validation steps
    for the epochs its run chose, the predictor still frozen; FE+FT (fine-tuning kept) the same FE
    epochs, then its fine-tuning epochs with the predictor trainable (so the predictor moves)."""
    res, data = predictor_and_data
    pred = res.predictor
    base = replace(IMU, net=NetConfig(hidden=12, fc=8), fit=FitConfig(max_epochs=3, patience=3, batch_size=16))
    exp = replace(base, fit=replace(base.fit, retrain_all=True))
    fe = fit(data, exp, progress=False, predictor=pred, mode="fe").model
    stages = fe.info["training"]["stages"]
    assert stages["retrain_all"]["epochs"] == stages["first"]["best_epoch"]
    assert stages["retrain_all"]["steps"] == len(data) and "fine_tune_epochs" not in stages["retrain_all"]
    for k, v in pred.net.rnn.state_dict().items():
        assert torch.equal(fe.net.pre.state_dict()[k], v)  # frozen through the retraining too
    alone = fit(data, base, progress=False, predictor=pred, mode="fe").model
    assert not torch.equal(fe.net.out.weight, alone.net.out.weight)  # it did train again, on more steps
    ft_exp = replace(exp, fit=replace(exp.fit, lr=0.05, ft_lr_factor=1.0))
    ft = fit(data, ft_exp, progress=False, predictor=pred, mode="fe-ft").model
    st = ft.info["training"]["stages"]
    kept = st["fine_tune"]["val_accuracy"] >= st["first"]["val_accuracy"]
    fine = st["retrain_all"].get("fine_tune_epochs", 0)
    assert fine == (st["fine_tune"]["best_epoch"] if kept else 0)
    assert st["retrain_all"]["epochs"] == st["first"]["best_epoch"] + fine
    moved = any(not torch.equal(ft.net.pre.state_dict()[k], v) for k, v in pred.net.rnn.state_dict().items())
    assert moved == kept
    assert all(not p.requires_grad for p in ft.net.pre.parameters())


def test_retrain_phases_repeat_what_fe_and_fine_tuning_chose(predictor_and_data) -> None:
    """The schedule fit.retrain_all repeats: FE's epochs up to its best at the rates its run used,
    then (fine-tuning kept) the fine-tuning run's epochs up to its best, the predictor trainable in
    them only; retrained on those phases, the stack's predictor moves, and is frozen after."""
    from terrain_classifier.learning.training import _phases, _retrained

    cfg = FitConfig(lr=0.01)
    first = Outcome({}, 0.8, 3, [{"lr": 0.01}, {"lr": 0.002}, {"lr": 0.002}, {"lr": 0.0004}])
    assert _phases(cfg, first, first, 0.001) == [([0.01, 0.01, 0.002], False)]  # FE, or FE+FT keeping FE
    ft = Outcome({}, 0.9, 4 + 2, first.history + [{"lr": 0.001}, {"lr": 0.0002}, {"lr": 0.0002}])
    assert _phases(cfg, first, ft, 0.001) == [([0.01, 0.01, 0.002], False), ([0.001, 0.001], True)]
    res, data = predictor_and_data
    exp = replace(IMU, net=NetConfig(hidden=6, fc=0), fit=FitConfig(batch_size=16))
    xs = [torch.from_numpy(x) for x in data.columns(CHANNELS)]
    y = torch.tensor([data.classes.index(c) for c in data.labels])
    split = (np.arange(0, len(xs), 2), np.arange(1, len(xs), 2))
    net = build_net(len(CHANNELS), len(data.classes), exp, res.predictor)
    pre = {k: v.clone() for k, v in res.predictor.net.rnn.state_dict().items()}
    for phases, moves in (([([0.01], False)], False), ([([0.01], False), ([0.01], True)], True)):
        again = _retrained(net, len(CHANNELS), len(data.classes), exp, exp.fit, phases, xs, y, split, res.predictor)
        assert any(not torch.equal(again.pre.state_dict()[k], v) for k, v in pre.items()) == moves
        assert not any(p.requires_grad for p in again.pre.parameters())


def test_fe_ft_keeps_fe_weights_unless_fine_tuning_matches_them(predictor_and_data) -> None:
    res, _ = predictor_and_data
    exp = replace(IMU, net=NetConfig(hidden=6, fc=0))
    net = build_net(len(CHANNELS), 3, exp, res.predictor)
    fe_state = {k: v.clone() for k, v in net.state_dict().items()}
    first = Outcome(fe_state, 0.75, 4, [{"epoch": e} for e in range(1, 7)])
    ft_state = {k: v + 1.0 for k, v in fe_state.items()}
    for ft_acc, keeps_fe in ((0.70, True), (0.75, False), (0.80, False)):
        ran: list[float] = []

        def run(lr: float, desc: str, acc: float = ft_acc, ran: list[float] = ran) -> Outcome:
            ran.append(lr)
            assert all(p.requires_grad for p in net.parameters())  # the whole stack fine-tunes
            return Outcome(ft_state, acc, 2, [{"epoch": 1}, {"epoch": 2}, {"epoch": 3}])

        best, stage = _fine_tune(net, first, run, exp)
        assert ran == [pytest.approx(exp.fit.lr * exp.fit.ft_lr_factor)]
        assert best.state is (fe_state if keeps_fe else ft_state)
        assert best.epoch == (4 if keeps_fe else 6 + 2) and len(best.history) == 9
        assert stage == {"best_epoch": 2, "val_accuracy": ft_acc, "epochs": 3}


def test_label_fraction_split_sizes() -> None:
    groups = [f"{c}{r}" for c in "abc" for r in range(20) for _ in range(4)]
    labels = [g[0] for g in groups]
    for p in (0.05, 0.1, 0.25):
        tr, va, pred = label_fraction_split(groups, labels, p, seed=1)
        assert len(set(tr) | set(va) | set(pred)) == len(groups) and not set(tr) & set(va)
        g = np.asarray(groups)
        assert not set(g[tr]) & set(g[pred]) and not set(g[va]) & set(g[pred])  # grouped by recording
        n_cls = max(2, round(2 * p * 20))
        for c in "abc":
            assert len({x for x in g[tr] if x[0] == c}) == (n_cls + 1) // 2
            assert len({x for x in g[va] if x[0] == c}) == n_cls // 2
        assert len(pred) == 4 * (60 - 3 * n_cls)
    with pytest.raises(ValueError, match="recordings"):
        label_fraction_split(["a0", "a1", "b0", "b1", "b2"], ["a", "a", "b", "b", "b"], 0.1, 0)


def test_cli_pretrain_train_fe_and_label_fractions(small_dataset: Path, tmp_path: Path, capsys) -> None:
    pred = tmp_path / "pred.pt"
    base = ["--set", "fit.max_epochs=2", "--set", "net.hidden=8", "--sensors", "imu", "--quiet"]
    assert main(["pretrain", str(small_dataset), "--out", str(pred), *base]) == 0
    out = tmp_path / "m.pt"
    assert main(["train", str(small_dataset), "--out", str(out), "--predictor", str(pred), "--mode", "fe", *base]) == 0
    assert load_model(out).net.pre is not None
    assert main(["train", str(small_dataset), "--out", str(out), "--mode", "fe", *base]) == 2  # no predictor
    # a predictor where a model goes, and a model where a predictor goes: the refusal says which it is
    with pytest.raises(ModelFileError, match="it is a predictor file \\(from terrain pretrain: --predictor\\)"):
        load_model(pred)
    with pytest.raises(ModelFileError, match="it is a model file \\(from terrain train"):
        load_predictor(out)
    capsys.readouterr()
    assert main(["info", str(pred)]) == 0  # `terrain info` shows a predictor's metadata too
    info = json.loads(capsys.readouterr().out)
    assert info["file_format"] == "predictor, 2 (safetensors)" and info["format"] == "terrain_classifier.predictor"
    assert info["predictor"]["hidden"] == 8 and info["weights"] > 0 and len(info["channels"]) == 10
    js = tmp_path / "lf.json"
    # with config/vulpi.yaml's supervised-only options (an ensemble, retraining on train + validation)
    # set: every arm still runs, one network each, on the labelled training split alone
    supervised_only = ["--set", "fit.ensemble=2", "--set", "fit.retrain_all=true"]
    rc = main(
        ["evaluate", str(small_dataset), "--label-fractions", "0.2", "--repeats", "1", "--json", str(js),
         "--report", str(tmp_path / "rep"), *base, *supervised_only]
    )  # fmt: skip
    assert rc == 0
    rows = json.loads(js.read_text())["label_fractions"]
    assert [r["fraction"] for r in rows] == [0.2]
    for k in ("supervised", "fe", "fe_ft"):
        assert rows[0][k]["failed"] == [], rows[0][k]
        assert 0.0 <= rows[0][k]["mean"] <= 1.0 and rows[0][k]["sd"] >= 0.0
    assert (tmp_path / "rep" / "label_fractions.png").is_file()


def test_fraction_table_names_failed_arms() -> None:
    """An arm that failed on every repeat reads ``failed``, one that failed on some is starred; no nan."""
    ok = {"mean": 0.9, "sd": 0.01, "runs": [0.9], "failed": []}
    row = {"fraction": 0.1, "supervised": ok, "fe": {"mean": None, "sd": None, "runs": [], "failed": ["fe 0.1 #1"]},
           "fe_ft": {**ok, "failed": ["fe_ft 0.1 #2"]}}  # fmt: skip
    table = format_fraction_table([row])
    assert "nan" not in table and "failed" in table.splitlines()[1] and "90.00 +/-  1.0*" in table
    assert table.splitlines()[-1].startswith("* over the repeats that ran")
    assert "*" not in format_fraction_table([{**row, "fe": ok, "fe_ft": ok}])


def test_the_stack_runs_the_frontend_and_streams(small_dataset: Path) -> None:
    """Predictor and classifier on front-end frames: the predictor beats copying the last frame, and
    the stacked model streams (ring buffer, both GRUs once per frame) exactly as it runs offline."""
    net = NetConfig(hidden=10, fc=8, frontend="stft", window=32, hop=16, bands=4, dc=True)
    exp = replace(IMU, net=net, fit=FitConfig(max_epochs=4, batch_size=16))
    data = load_steps([small_dataset], SPEC, SEG)
    res = pretrain(data.unlabelled(), exp, PredictorConfig.for_experiment(exp, 12), False)
    assert res.predictor.net.spectral is not None and res.val_mse < res.val_copy_mse
    model = fit(data, exp, progress=False, predictor=res.predictor, mode="fe-ft").model
    assert model.net.net.frames and model.net.net.predictor_hidden == 12 and model.net.net.dc  # the predictor's DC band
    steps = data.subset(range(10)).columns(model.channels)
    offline = model.predict_proba(steps)
    stream = StreamingRNN(model.runtime())
    for step, expected in zip(steps, offline):
        stream.reset()
        for x in step:
            stream.update(x)
        assert np.abs(stream.probabilities() - expected).max() < 1e-5
