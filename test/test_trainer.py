"""The one trainer: early stopping, the learning-rate drop, the best state kept; reproducible fits;
grouped validation splits that never split a recording."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from terrain_classifier.core.netconfig import NetConfig
from terrain_classifier.data.datasets import grouped_split, load_steps
from terrain_classifier.learning.config import DataConfig, ExperimentConfig, FitConfig, load_experiment
from terrain_classifier.learning.network import TerrainRNN
from terrain_classifier.learning.trainer import train, train_schedule
from terrain_classifier.learning.training import fit


@dataclass
class Scripted:
    """A real loss (the weight's square) with validation figures read from a script."""

    script: list[float]
    mode: str = "max"
    seen: list[torch.Tensor] = field(default_factory=list)

    def loss(self, net: nn.Module, xs: list[torch.Tensor], y: torch.Tensor | None) -> torch.Tensor:
        return (net.weight**2).sum() + 0 * net(torch.stack(xs)).sum()

    def validate(self, net: nn.Module, xs: list[torch.Tensor], y: torch.Tensor | None) -> dict[str, float]:
        self.seen.append(net.weight.detach().clone())
        return {"monitor": self.script[len(self.seen) - 1]}


def _run(script: list[float], mode: str, **cfg: float):
    torch.manual_seed(0)
    net = nn.Linear(3, 1)
    objective = Scripted(script, mode)
    xs = [torch.randn(3) for _ in range(8)]
    fit_cfg = FitConfig(max_epochs=len(script), lr=0.1, min_lr=0.0, batch_size=4, **cfg)  # type: ignore[arg-type]
    out = train(net, objective, xs, None, (np.arange(6), np.arange(6, 8)), fit_cfg, progress=False)
    return out, objective


def test_early_stop_lr_drop_and_best_state() -> None:
    out, objective = _run(
        [0.5, 0.6, 0.6, 0.6, 0.6, 0.6, 0.9, 0.9], "max", patience=4, lr_drop_patience=1, lr_drop_factor=0.5
    )
    assert [h["epoch"] for h in out.history] == [1, 2, 3, 4, 5, 6]  # 4 epochs without improvement after epoch 2
    assert [h["lr"] for h in out.history] == pytest.approx([0.1, 0.1, 0.1, 0.05, 0.05, 0.025])
    assert out.epoch == 2 and out.monitor == 0.6
    assert torch.equal(out.state["weight"], objective.seen[1])  # the state validated at epoch 2
    assert not torch.equal(objective.seen[1], objective.seen[-1])  # and training went on past it


def test_lower_is_better_for_min_objectives() -> None:
    out, objective = _run([3.0, 2.0, 2.5, 1.0, 1.5], "min", patience=10, lr_drop_patience=10)
    assert out.epoch == 4 and out.monitor == 1.0 and len(out.history) == 5
    assert torch.equal(out.state["weight"], objective.seen[3])


def test_a_schedule_is_trained_epoch_by_epoch_at_its_rates() -> None:
    """fit.retrain_all's trainer: one epoch per rate, in order, each at its rate, no selection (the
    net is left where the last epoch took it): an epoch at rate 0 moves nothing."""
    xs = [torch.randn(3, generator=torch.Generator().manual_seed(k)) for k in range(8)]

    def weights(rates: list[float]) -> torch.Tensor:
        torch.manual_seed(0)
        net = nn.Linear(3, 1)
        objective = Scripted([])
        train_schedule(net, objective, xs, None, np.arange(8), FitConfig(batch_size=4), rates)
        return net.weight.detach().clone()

    start = weights([])
    assert torch.equal(weights([0.0, 0.0]), start)
    assert torch.equal(weights([0.1, 0.0]), weights([0.1])) and not torch.equal(weights([0.1]), start)
    assert not torch.equal(weights([0.1, 0.05]), weights([0.1]))  # the second epoch ran at its rate


def test_retrain_all_trains_again_on_the_validation_steps_too(small_dataset: Path) -> None:
    """fit.retrain_all: each network trained again from its start on every labelled step, for the
    epochs early stopping chose; the validation figure reported is the one from before (the split is
    in the training data after), and the result differs from the network trained without the split."""
    exp = ExperimentConfig(
        net=NetConfig(hidden=6, fc=0, frontend="stft", window=32, hop=16, bands=4, pool="logmean"),
        fit=FitConfig(max_epochs=3, batch_size=16, ensemble=2),
    )
    data = load_steps([small_dataset], exp.spec, exp.segmentation)
    plain = fit(data, exp, progress=False)
    again = fit(data, replace(exp, fit=replace(exp.fit, retrain_all=True)), progress=False)
    stages = again.model.info["training"]["stages"]
    for member, first in zip(stages["members"], plain.model.info["training"]["stages"]["members"]):
        assert member["retrain_all"] == {"epochs": first["first"]["best_epoch"], "steps": len(data)}
    assert again.val_accuracy == stages["retrain_all_val_accuracy_before"] == plain.val_accuracy
    a, b = plain.model.net.state_dict(), again.model.net.state_dict()
    assert not all(torch.allclose(a[k], b[k]) for k in a if k.startswith(("rnn.", "out.")))
    assert all(torch.equal(a[k], b[k]) for k in ("mean", "std", "feat_mean", "feat_std"))  # same statistics


@pytest.mark.parametrize("stats", [False, True])
def test_retrain_all_draws_the_prototypes_from_every_labelled_step(small_dataset: Path, stats: bool) -> None:
    """With fit.retrain_all and fit.head_refit the kernel's prototypes are drawn again before the refit
    from every labelled step (the network has learnt from them all); without retrain_all, from the
    training split; the model streams as it predicts."""
    from terrain_classifier.core.streaming import StreamingRNN

    net = NetConfig(hidden=6, fc=0, frontend="stft", window=32, hop=16, bands=4, pool="logmean", prototypes=1000)
    refit = FitConfig(max_epochs=2, batch_size=16, head_refit=True, refit_inputs="kernel")
    exp = ExperimentConfig(net=replace(net, stats=stats), fit=refit)
    data = load_steps([small_dataset], exp.spec, exp.segmentation)
    plain = fit(data, exp, progress=False).model
    assert plain.net.proto_points.shape[0] == plain.info["training"]["train_steps"] < len(data)
    model = fit(data, replace(exp, fit=replace(exp.fit, retrain_all=True)), progress=False).model
    assert model.net.proto_points.shape[0] == model.net.net.prototypes == len(data)
    steps = data.columns(model.channels)
    pooled = model.net.pooled([torch.from_numpy(np.ascontiguousarray(x)) for x in steps])
    points = (pooled - model.net.proto_mean) / model.net.proto_std
    assert torch.allclose(torch.sort(points, dim=0).values, torch.sort(model.net.proto_points, dim=0).values)
    stream = StreamingRNN(model.runtime())
    for step, expected in zip(steps[:4], model.predict_proba(steps[:4])):
        for x in step:
            stream.update(x)
        assert np.abs(stream.probabilities() - expected).max() < 1e-5
        stream.reset()


@pytest.mark.parametrize("augment", [{"augment_gain": 0.1}], ids=["gain"])
def test_same_seed_same_data_same_model(small_dataset: Path, augment: dict) -> None:
    """The augmentation draws from the run's seed: the same seed gives the same model, another seed
    another, and the augmentation changes what was learnt."""
    exp = ExperimentConfig(net=NetConfig(hidden=6, fc=4), fit=FitConfig(max_epochs=2, batch_size=16, **augment))
    data = load_steps([small_dataset], exp.spec, exp.segmentation)
    a, b = (fit(data, exp, progress=False).model.net.state_dict() for _ in range(2))
    assert all(torch.allclose(a[k], b[k], atol=1e-6, rtol=0) for k in a)
    c = fit(data, replace(exp, fit=replace(exp.fit, seed=1)), progress=False).model.net.state_dict()
    assert not all(torch.allclose(a[k], c[k], atol=1e-6, rtol=0) for k in a)
    off = replace(exp, fit=replace(exp.fit, **{k: 0.0 for k in augment}))
    plain = fit(data, off, progress=False).model.net.state_dict()
    assert not all(torch.allclose(a[k], plain[k], atol=1e-6, rtol=0) for k in a)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grouped_split_keeps_each_recording_on_one_side(seed: int) -> None:
    rng = np.random.default_rng(seed)
    groups = [f"r{int(g)}" for g in rng.integers(0, 30, 400)]
    label_of = {g: "abc"[int(g[1:]) % 3] for g in set(groups)}
    labels = [label_of[g] for g in groups]
    for lab in (labels, None):
        a, b = grouped_split(groups, 0.2, seed, lab)
        assert sorted(np.concatenate([a, b]).tolist()) == list(range(len(groups)))  # each example once
        ga, gb = {groups[i] for i in a}, {groups[i] for i in b}
        assert ga and gb and not ga & gb
        assert 0.1 <= len(gb) / len(set(groups)) <= 0.35
        if lab is not None:
            assert {labels[i] for i in b} == {"a", "b", "c"}  # stratified
    one = ["x", "x", "y", "z", "z"]  # a class with one recording: a plain grouped shuffle split
    a, b = grouped_split(one, 0.4, seed, ["p", "p", "q", "p", "p"])
    assert not {one[i] for i in a} & {one[i] for i in b}
    with pytest.raises(ValueError, match="at least two recordings"):
        grouped_split(["x", "x"], 0.2, seed)


@pytest.mark.parametrize("pool", ["mean", "logmean"])
def test_pooled_features_are_what_the_head_reads_without_the_rnn(pool: str) -> None:
    """``TerrainRNN.pooled`` (what set_prototypes and the refit standardise) computes, without the
    RNN, exactly the pooled part of what the head reads, for steps of any length."""
    torch.manual_seed(0)
    cfg = NetConfig(hidden=5, fc=0, frontend="stft", window=16, hop=8, bands=4, pool=pool, dc=pool == "logmean")
    net = TerrainRNN(4, 3, cfg).eval()
    rng = np.random.default_rng(0)
    steps = [torch.from_numpy(rng.normal(size=(int(n), 4)).astype(np.float32)) for n in (16, 17, 23, 24, 89)]
    with torch.no_grad():
        assert torch.equal(net.pooled(steps), net.head_input(steps)[:, 5:])


@pytest.mark.parametrize("pool", ["none", "logmean"])
def test_a_batch_reads_each_step_as_it_reads_it_alone(pool: str) -> None:
    """The front-end runs over a whole padded batch in one pass: each step's features are the values
    it gets alone, whatever the other steps' lengths; so the RNN's state is what it is over the
    steps' features computed one by one, and the pool what each step's alone is. To the last bit for
    steps of two frames or more; a step of one frame alone gets MKL's FFT of a single frame, which
    rounds differently in the last bit (about 6e-8 of a feature)."""
    torch.manual_seed(0)
    cfg = NetConfig(hidden=5, fc=0, frontend="stft", window=16, hop=8, bands=4, pool=pool, dc=True)
    net = TerrainRNN(4, 3, cfg).eval()
    rng = np.random.default_rng(1)
    for lengths, exact in [((89, 24, 40, 31, 64), True), ((89, 16, 40, 17, 23, 64), False)]:
        steps = [torch.from_numpy(rng.normal(size=(n, 4)).astype(np.float32)) for n in lengths]
        same = torch.equal if exact else lambda a, b: torch.allclose(a, b, rtol=1e-6, atol=1e-6)
        with torch.no_grad():
            batch = net.head_input(steps)
            assert same(batch[:, :5], net._last_output([net.features(s) for s in steps]))
            if pool == "logmean":
                assert same(batch[:, 5:], torch.cat([net.head_input([s])[:, 5:] for s in steps]))


def test_supervised_only_options_are_refused_for_semi_supervised_modes() -> None:
    """FE and FE+FT train one network on a predictor's stack: an ensemble or net.nyquist is refused
    before anything is read, every one named at once with its --set (config/vulpi.yaml has both)."""
    vulpi = load_experiment(Path(__file__).resolve().parents[1] / "config" / "vulpi.yaml", [])
    with pytest.raises(ValueError, match=r"mode fe-ft trains .*: --set fit.ensemble=1 --set net.nyquist=false$"):
        fit(None, vulpi, predictor=object(), mode="fe-ft")  # type: ignore[arg-type]


def test_one_terrain_is_refused() -> None:
    """Steps of one terrain only (a wrong folder, a labels.yaml naming one class) make no classifier:
    it would publish that terrain at probability 1 everywhere. Refused, naming what was found."""
    from terrain_classifier.data.datasets import Examples

    exp = ExperimentConfig(data=DataConfig(sensors="imu"), fit=FitConfig(max_epochs=1))
    ex = Examples.empty(exp.channels)
    for k in range(6):
        ex.append(np.zeros((200, len(exp.channels)), np.float32), "sand", f"r{k}", (3.0 * k, 3.0 * k + 2))
    with pytest.raises(ValueError, match=r"at least two terrains; found \['sand'\]"):
        fit(ex, exp, progress=False)


@pytest.mark.parametrize(
    "net",
    [
        NetConfig(
            hidden=6, fc=0, frontend="stft", window=32, hop=16, bands=4, pool="logmean", stats=True, prototypes=8
        ),
        NetConfig(hidden=6, fc=4, frontend="stft", window=32, hop=16, bands=4, pool="mean"),
        NetConfig(hidden=6, fc=4, frontend="stft", window=32, hop=16, bands=4),
        NetConfig(hidden=6, fc=4, frontend="none", norm="causal_step"),
    ],
    ids=["logmean-stats-kernel", "mean", "no-pool", "per-sample"],
)
def test_what_training_keeps_of_each_step_changes_no_bit(
    small_dataset: Path, net: NetConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The trainer computes what no parameter changes (the front-end's frames, their features, the
    pool and the step statistics) once per step for a run, not in every epoch: the models are the
    same to the last bit as with everything computed in every batch, with an ensemble,
    retraining and the head refit."""
    import contextlib

    from terrain_classifier.learning import trainer

    refit = {"head_refit": True, "refit_inputs": "kernel"} if net.prototypes else {}
    exp = ExperimentConfig(net=net, fit=FitConfig(max_epochs=3, batch_size=16, ensemble=2, retrain_all=True, **refit))
    data = load_steps([small_dataset], exp.spec, exp.segmentation)
    kept = fit(data, exp, progress=False).model.net.state_dict()
    monkeypatch.setattr(trainer, "_frames_kept", lambda net, xs: contextlib.nullcontext())
    computed = fit(data, exp, progress=False).model.net.state_dict()
    assert kept.keys() == computed.keys()
    assert [k for k in kept if not torch.equal(kept[k], computed[k])] == []
