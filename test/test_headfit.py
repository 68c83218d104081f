"""fit.head_refit: the linear head (and the kernel head) fitted again to convergence by an L2 logistic
regression, its weights mapped back into the network exactly."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from terrain_classifier.core.netconfig import NetConfig
from terrain_classifier.core.streaming import StreamingRNN
from terrain_classifier.data.datasets import load_steps
from terrain_classifier.learning.config import ConfigError, ExperimentConfig, FitConfig, load_experiment
from terrain_classifier.learning.headfit import C_GRID, KERNEL_C_GRID, STATE_SCALE, head_inputs, refit_head
from terrain_classifier.learning.network import TerrainRNN, load_model, save_model
from terrain_classifier.learning.training import fit, set_normalisation, set_prototypes


def _steps(n_classes: int, seed: int) -> tuple[list[np.ndarray], np.ndarray, list[str]]:
    """Steps whose class sets their vibration frequency, in 12 recordings."""
    rng = np.random.default_rng(seed)
    steps, y, groups = [], [], []
    for k in range(60):
        c = k % n_classes
        t = np.arange(int(rng.integers(40, 90)))
        x = np.sin(t[:, None] * (0.3 + 0.4 * c) + rng.normal(size=4)) + rng.normal(scale=0.8, size=(len(t), 4))
        steps.append(x.astype(np.float32))
        y.append(c)
        groups.append(f"rec{k % 12}")
    return steps, np.array(y), groups


@pytest.mark.parametrize("n_classes,prototypes", [(3, 20), (2, 0), (4, 60)])
def test_the_refitted_head_is_scikit_learns_logistic_regression(n_classes: int, prototypes: int) -> None:
    """The network's probabilities after the refit are those of the logistic regression it ran (on
    standardised head inputs, the C it chose): the mapping back into the network's units is exact,
    for the binary model too."""
    from sklearn.linear_model import LogisticRegression

    torch.manual_seed(0)
    cfg = NetConfig(hidden=5, fc=0, frontend="stft", window=16, hop=8, bands=4, pool="logmean", prototypes=prototypes)
    net = TerrainRNN(4, n_classes, cfg).eval()
    steps, y, groups = _steps(n_classes, seed=n_classes)
    set_normalisation(net, steps)
    if prototypes:
        set_prototypes(net, steps, seed=0)
    before = net.out.weight.detach().clone()
    info = refit_head(net, steps, y, groups, seed=0)
    assert info["C"] in C_GRID and set(info["inner_accuracy"]) == {str(c) for c in C_GRID}
    assert not torch.allclose(before, net.out.weight)
    x = head_inputs(net, steps)  # the refit changed only the head: the same inputs as it read
    sd = np.where(x.std(0) > 1e-9, x.std(0), 1.0)
    expected = LogisticRegression(C=info["C"], max_iter=5000).fit((x - x.mean(0)) / sd, y)
    with torch.no_grad():
        got = torch.softmax(net([torch.from_numpy(s) for s in steps]), dim=1).double().numpy()
    np.testing.assert_allclose(got, expected.predict_proba((x - x.mean(0)) / sd), atol=1e-5)


@pytest.mark.parametrize("n_classes", [2, 3])
def test_the_kernel_refit_is_a_kernel_logistic_regression_beside_the_scaled_state(n_classes: int) -> None:
    """fit.refit_inputs kernel: the network's probabilities are scikit-learn's on the raw kernel
    similarities and the standardised state x STATE_SCALE; the pooled features' weights are 0."""
    from sklearn.linear_model import LogisticRegression

    torch.manual_seed(0)
    cfg = NetConfig(hidden=5, fc=0, frontend="stft", window=16, hop=8, bands=4, pool="logmean", prototypes=30)
    net = TerrainRNN(4, n_classes, cfg).eval()
    steps, y, groups = _steps(n_classes, seed=n_classes)
    set_normalisation(net, steps)
    set_prototypes(net, steps, seed=0)
    info = refit_head(net, steps, y, groups, seed=0, inputs="kernel")
    assert info["inputs"] == "kernel" and info["C"] in KERNEL_C_GRID
    assert set(info["inner_accuracy"]) == {str(c) for c in KERNEL_C_GRID}
    x = head_inputs(net, steps)
    hidden, head = 5, net.out.in_features
    state = x[:, :hidden]
    sd = np.where(state.std(0) > 1e-9, state.std(0), 1.0)
    z = np.hstack([STATE_SCALE * (state - state.mean(0)) / sd, x[:, head:]])
    expected = LogisticRegression(C=info["C"], max_iter=5000).fit(z, y)
    with torch.no_grad():
        got = torch.softmax(net([torch.from_numpy(s) for s in steps]), dim=1).double().numpy()
    np.testing.assert_allclose(got, expected.predict_proba(z), atol=1e-5)
    assert float(net.out.weight[:, hidden:].abs().max()) == 0.0  # the pooled features are the kernel's only
    with pytest.raises(ValueError, match="kernel needs net.prototypes"):
        refit_head(TerrainRNN(4, n_classes, replace(cfg, prototypes=0)), steps, y, groups, seed=0, inputs="kernel")


def test_a_class_without_training_steps_is_never_the_result() -> None:
    torch.manual_seed(0)
    net = TerrainRNN(4, 4, NetConfig(hidden=5, fc=0, frontend="stft", window=16, hop=8, bands=4, pool="mean")).eval()
    steps, y, groups = _steps(3, seed=1)
    set_normalisation(net, steps)
    refit_head(net, steps, y, groups, seed=0)
    with torch.no_grad():
        p = torch.softmax(net([torch.from_numpy(s) for s in steps]), dim=1)
    assert float(p[:, 3].max()) < 1e-6


@pytest.mark.parametrize("stats,inputs", [(False, "all"), (True, "all"), (True, "kernel")])
def test_fit_with_head_refit_records_it_and_streams(
    small_dataset: Path, tmp_path: Path, stats: bool, inputs: str
) -> None:
    """The refit is recorded and changes the result; with ``net.stats`` the head and the kernel read
    the step statistics too (their weights from the refit alone), and the saved model streams as it
    predicts."""
    net = NetConfig(
        hidden=6, fc=0, frontend="stft", window=32, hop=16, bands=4, pool="logmean", prototypes=50, stats=stats
    )
    fit_cfg = FitConfig(max_epochs=2, batch_size=16, head_refit=True, l2=0.0003, refit_inputs=inputs)
    exp = ExperimentConfig(net=net, fit=fit_cfg)
    examples = load_steps([small_dataset], exp.spec, exp.segmentation)
    result = fit(examples, exp, progress=False)
    refit = result.model.info["training"]["stages"]["head_refit"]
    assert refit["C"] in (KERNEL_C_GRID if inputs == "kernel" else C_GRID) and refit["inputs"] == inputs
    assert result.val_accuracy == refit["val_accuracy"]
    model = result.model
    if stats and inputs == "kernel":  # the statistics reach the result through the kernel only
        assert float(model.net.out.weight[:, 6:].abs().max()) == 0.0
        assert float(model.net.proto_out.weight.abs().max()) > 0
        save_model(model, tmp_path / "m.safetensors")
        model = load_model(tmp_path / "m.safetensors")
    elif stats:
        width = len(model.channels) * (4 + 1) + 6 * len(model.channels)  # logmean features, then statistics
        assert model.net.net.stats and model.net.proto_points.shape[1] == width
        assert float(model.net.out.weight[:, 6 + width - 6 * len(model.channels) :].abs().min()) > 0
        save_model(model, tmp_path / "m.safetensors")
        model = load_model(tmp_path / "m.safetensors")
    plain_fit = replace(exp.fit, head_refit=False, refit_inputs="all")
    plain_exp = replace(exp, net=replace(exp.net, stats=False), fit=plain_fit)
    plain = fit(examples, plain_exp, progress=False).model
    steps = examples.columns(plain.channels)[:6]
    assert not np.allclose(model.predict_proba(steps), plain.predict_proba(steps), atol=1e-4)
    stream = StreamingRNN(model.runtime())
    for step, expected in zip(steps, model.predict_proba(steps)):
        for x in step:
            stream.update(x)
        assert np.abs(stream.probabilities() - expected).max() < 1e-5
        stream.reset()


def test_head_refit_needs_a_linear_head() -> None:
    with pytest.raises(ConfigError, match="fit.head_refit refits a linear head: it needs net.fc 0, not 32"):
        load_experiment(None, ["fit.head_refit=true", "net.fc=32"])
    stft = ["net.frontend=stft", "net.window=32", "net.hop=16", "net.bands=4", "net.pool=logmean"]
    with pytest.raises(ConfigError, match="fit.refit_inputs kernel .* needs fit.head_refit true and net.prototypes"):
        load_experiment(None, [*stft, "fit.head_refit=true", "fit.refit_inputs=kernel"])
    with pytest.raises(ConfigError, match=r"head_refit false, prototypes 20\)"):
        load_experiment(None, [*stft, "net.prototypes=20", "fit.refit_inputs=kernel"])
    with pytest.raises(ConfigError, match="fit.refit_inputs = 'svm' is not allowed"):
        load_experiment(None, ["fit.refit_inputs=svm"])
