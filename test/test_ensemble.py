"""fit.ensemble: networks from several seeds merged into one wider RNN that computes the mean of
their logits, and that the numpy runtime streams as it streams any RNN."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from terrain_classifier.core.netconfig import NetConfig
from terrain_classifier.core.streaming import StreamingRNN
from terrain_classifier.data.datasets import load_steps
from terrain_classifier.learning.config import ExperimentConfig, FitConfig
from terrain_classifier.learning.ensemble import merge
from terrain_classifier.learning.network import TerrainRNN
from terrain_classifier.learning.training import fit, set_prototypes


def _members(cfg: NetConfig, n: int) -> list[TerrainRNN]:
    nets = []
    for k in range(n):
        torch.manual_seed(k)
        net = TerrainRNN(3, 4, cfg).eval()
        with torch.no_grad():
            net.mean.copy_(torch.tensor([0.1, -0.2, 0.3]))
            if cfg.frames:
                net.feat_std.copy_(torch.linspace(0.5, 2, len(net.feat_std)))
            if cfg.prototypes:  # trained kernel weights differ from member to member
                net.proto_out.weight.copy_(torch.randn(net.proto_out.weight.shape) * 3)
        nets.append(net)
    for net in nets[1:]:  # trained on the same data: the same normalisation statistics
        net.load_state_dict(dict(nets[0].named_buffers()), strict=False)
    return nets


@pytest.mark.parametrize(
    "cell,layers,fc,frontend,pool,prototypes",
    [
        ("gru", 1, 0, "stft", "logmean", 0),
        ("lstm", 1, 0, "stft", "logmean", 0),
        ("lstm", 2, 5, "stft", "mean", 0),
        ("gru", 2, 0, "none", "none", 0),
        ("gru", 1, 6, "stft", "none", 0),
        ("lstm", 1, 0, "stft", "logmean", 3),
    ],
)
def test_merged_network_gives_the_mean_of_the_members_logits(
    cell: str, layers: int, fc: int, frontend: str, pool: str, prototypes: int
) -> None:
    cfg = NetConfig(cell=cell, hidden=7, layers=layers, fc=fc, frontend=frontend, window=16, hop=8, bands=4, pool=pool,
                    prototypes=prototypes)  # fmt: skip
    members = _members(cfg, 3)
    rng = np.random.default_rng(0)
    steps = [torch.from_numpy(rng.normal(size=(n, 3)).astype(np.float32)) for n in (16, 40, 97)]
    if prototypes:  # the prototypes: the three steps (training.set_prototypes), the same in every member
        set_prototypes(members[0], [s.numpy() for s in steps], seed=0)
        for m in members[1:]:
            m.load_state_dict(dict(members[0].named_buffers()), strict=False)
    merged = merge(members)
    assert merged.net.hidden == 21 and merged.net.fc == 3 * fc
    with torch.no_grad():
        mean = torch.stack([m(steps) for m in members]).mean(0)
        got = merged(steps)
    assert float((got - mean).abs().max()) < 1e-5
    assert float((members[0](steps) - mean).abs().max()) > 1e-3  # the members differ: the mean is not one of them


def test_merge_refuses_networks_that_differ() -> None:
    a = _members(NetConfig(hidden=5, fc=0), 1)[0]
    b = _members(NetConfig(hidden=6, fc=0), 1)[0]
    with pytest.raises(ValueError, match="same configuration"):
        merge([a, b])


def test_an_ensemble_trains_and_streams_as_one_rnn(small_dataset: Path) -> None:
    """fit.ensemble 2: the model file holds one RNN of twice the units, its validation accuracy is the
    merged network's, and the node's streaming runtime gives the batch probabilities."""
    net = NetConfig(hidden=6, fc=0, frontend="stft", window=32, hop=16, bands=4, pool="logmean")
    exp = ExperimentConfig(net=net, fit=FitConfig(max_epochs=2, batch_size=16, ensemble=2))
    examples = load_steps([small_dataset], exp.spec, exp.segmentation)
    result = fit(examples, exp, progress=False)
    model = result.model
    assert model.net.net.hidden == 12
    assert result.model.info["training"]["stages"]["members"][1]["first"]["epochs"] >= 1
    single = fit(examples, replace(exp, fit=replace(exp.fit, ensemble=1)), progress=False).model
    steps = examples.columns(model.channels)[:6]
    assert not np.allclose(model.predict_proba(steps), single.predict_proba(steps), atol=1e-4)
    stream = StreamingRNN(model.runtime())
    for step, expected in zip(steps, model.predict_proba(steps)):
        for x in step:
            stream.update(x)
        assert np.abs(stream.probabilities() - expected).max() < 1e-5
        stream.reset()


def test_a_kernel_head_trains_on_every_training_window_and_streams(small_dataset: Path, tmp_path: Path) -> None:
    """net.prototypes above the training windows' count: every training window is a prototype (the
    model file records how many); training moves the kernel weights off 0; the file reads back and
    the node's streaming runtime gives the batch probabilities."""
    from terrain_classifier.core.modelfile import load_model_file
    from terrain_classifier.learning.network import save_model

    net = NetConfig(hidden=6, fc=0, frontend="stft", window=32, hop=16, bands=4, pool="logmean", prototypes=100000)
    exp = ExperimentConfig(net=net, fit=FitConfig(max_epochs=3, batch_size=16, ensemble=2, l2=0.0003))
    examples = load_steps([small_dataset], exp.spec, exp.segmentation)
    model = fit(examples, exp, progress=False).model
    train_steps = model.info["training"]["train_steps"]
    assert model.net.net.prototypes == train_steps < len(examples)
    assert float(model.net.proto_out.weight.abs().max()) > 1e-3
    assert float(model.net.proto_std.min()) > 0
    save_model(model, tmp_path / "m.safetensors")
    runtime = load_model_file(tmp_path / "m.safetensors")
    assert runtime.config.prototypes == train_steps and runtime.weights["proto_points"].shape[0] == train_steps
    steps = examples.columns(model.channels)[:6]
    stream = StreamingRNN(runtime)
    for step, expected in zip(steps, model.predict_proba(steps)):
        for x in step:
            stream.update(x)
        assert np.abs(stream.probabilities() - expected).max() < 1e-5
        stream.reset()


def test_ensemble_is_refused_for_semi_supervised_modes() -> None:
    """A predictor's stack cannot be merged: the mode is refused before anything is read."""
    exp = ExperimentConfig(fit=FitConfig(ensemble=2))
    with pytest.raises(ValueError, match="set for it: --set fit.ensemble=1$"):
        fit(None, exp, predictor=object(), mode="fe")  # type: ignore[arg-type]
