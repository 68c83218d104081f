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
from terrain_classifier.data.datasets import grouped_split, load_steps
from terrain_classifier.learning.config import ConfigError, ExperimentConfig, FitConfig, load_experiment
from terrain_classifier.learning.headfit import (
    C_GRID,
    KERNEL_C_GRID,
    STATE_SCALE,
    _folds,
    head_inputs,
    refit_head,
    shifted_reads,
)
from terrain_classifier.learning.network import TerrainRNN, load_model, save_model
from terrain_classifier.learning.normalisation import set_normalisation
from terrain_classifier.learning.training import fit, for_refit, set_prototypes, successors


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


def test_hiding_prototypes_without_any_is_the_plain_refit() -> None:
    """fit.refit_cv_prototypes training on a head without prototypes gives the refit of ``all``."""
    cfg = NetConfig(hidden=5, fc=0, frontend="stft", window=16, hop=8, bands=4, pool="logmean")
    steps, y, groups = _steps(3, seed=3)
    heads = []
    for hide in ("all", "training"):
        torch.manual_seed(0)
        net = TerrainRNN(4, 3, cfg).eval()
        set_normalisation(net, steps)
        info = refit_head(net, steps, y, groups, seed=0, cv_prototypes=hide)
        heads.append((info["inner_accuracy"], net.out.weight.detach().clone()))
    assert heads[0][0] == heads[1][0] and torch.equal(heads[0][1], heads[1][1])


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


def test_shifted_reads_are_the_windows_between_a_step_and_its_successor() -> None:
    """fit.refit_shifts: each step with a successor read at i / (n + 1) of its length into it, the same
    length; a step without one (or n 0) gives none."""
    a, b, c = (np.arange(k, k + 12, dtype=np.float32)[:, None] * [1, -1] for k in (0, 12, 40))
    reads, origin = shifted_reads([a, b, c], np.array([1, -1, -1]), 3)
    assert origin.tolist() == [0, 0, 0]
    both = np.concatenate([a, b])
    for read, o in zip(reads, (3, 6, 9)):
        np.testing.assert_array_equal(read, both[o : o + 12])
    short = np.zeros((4, 2), np.float32)  # a successor shorter than the offset: only the reads it holds
    reads, origin = shifted_reads([a, short], np.array([1, -1]), 3)
    assert [len(r) for r in reads] == [12] and origin.tolist() == [0]
    assert shifted_reads([a, b], np.array([1, -1]), 0)[0] == []


def test_the_refit_with_shifted_reads_fits_them_and_scores_its_c_on_the_steps() -> None:
    """The shifted reads are rows of the kernel regression with their step's class (scikit-learn's on
    the steps and the reads together, the C it chose), and each C's grouped 3-fold figure is over the
    steps only, every read in its step's fold."""
    from sklearn.linear_model import LogisticRegression

    torch.manual_seed(0)
    cfg = NetConfig(hidden=5, fc=0, frontend="stft", window=16, hop=8, bands=4, pool="logmean", prototypes=30)
    net = TerrainRNN(4, 3, cfg).eval()
    steps, y, groups = _steps(3, seed=3)
    nexts = np.array([k + 3 if k + 3 < len(steps) else -1 for k in range(len(steps))])  # same class and recording
    set_normalisation(net, steps)
    set_prototypes(net, steps, seed=0)
    info = refit_head(net, steps, y, groups, seed=0, inputs="kernel", successors=nexts, shifts=2)
    reads, origin = shifted_reads(steps, nexts, 2)
    assert info["shifted_reads"] == len(reads) > len(steps)
    x = head_inputs(net, steps + reads)
    rows_y = np.concatenate([y, y[origin]])
    state = x[:, :5]
    sd = np.where(state.std(0) > 1e-9, state.std(0), 1.0)
    z = np.hstack([STATE_SCALE * (state - state.mean(0)) / sd, x[:, net.out.in_features :]])
    with torch.no_grad():
        got = torch.softmax(net([torch.from_numpy(s) for s in steps]), dim=1).double().numpy()
    expected = LogisticRegression(C=info["C"], max_iter=5000).fit(z, rows_y)
    np.testing.assert_allclose(got, expected.predict_proba(z[: len(steps)]), atol=1e-5)
    rows_of = np.concatenate([np.arange(len(steps)), origin])
    c = info["C"]
    right = 0
    for a, b in _folds(y, groups, 0):
        train = np.flatnonzero(np.isin(rows_of, a))
        right += int((LogisticRegression(C=c, max_iter=5000).fit(z[train], rows_y[train]).predict(z[b]) == y[b]).sum())
    assert info["inner_accuracy"][str(c)] == right / len(steps)


@pytest.mark.parametrize("n_prototypes", [60, 25])
def test_the_refits_folds_can_leave_out_the_held_out_steps_own_prototypes(n_prototypes: int) -> None:
    """fit.refit_cv_prototypes training: each C's grouped 3-fold figure is the regression's with the
    held-out steps' own kernel similarities dropped (recomputed by hand), every prototype drawn from
    the steps (all of them, or some at random); the final fit reads every prototype, as with all."""
    from sklearn.linear_model import LogisticRegression

    torch.manual_seed(0)
    cfg = NetConfig(hidden=5, fc=0, frontend="stft", window=16, hop=8, bands=4, pool="logmean", prototypes=n_prototypes)
    net = TerrainRNN(4, 3, cfg).eval()
    steps, y, groups = _steps(3, seed=4)
    set_normalisation(net, steps)
    pick = set_prototypes(net, steps, seed=0)
    assert len(set(pick.tolist())) == n_prototypes and pick.max() < len(steps)
    both = TerrainRNN(4, 3, cfg).eval()
    both.load_state_dict(net.state_dict())
    info = refit_head(net, steps, y, groups, seed=0, inputs="kernel", prototype_steps=pick, cv_prototypes="training")
    plain = refit_head(both, steps, y, groups, seed=0, inputs="kernel")
    assert info["cv_prototypes"] == "training" and plain["cv_prototypes"] == "all"
    x = head_inputs(net, steps)
    head = net.out.in_features
    state = x[:, :5]
    sd = np.where(state.std(0) > 1e-9, state.std(0), 1.0)
    z = np.hstack([STATE_SCALE * (state - state.mean(0)) / sd, x[:, head:]])
    differs = 0
    for c in KERNEL_C_GRID:
        right = left_in = 0
        for a, b in _folds(y, groups, 0):
            keep = np.r_[np.arange(5), 5 + np.flatnonzero(~np.isin(pick, b))]  # the state, the others' prototypes
            lr = LogisticRegression(C=c, max_iter=5000)
            right += int((lr.fit(z[a][:, keep], y[a]).predict(z[b][:, keep]) == y[b]).sum())
            left_in += int((LogisticRegression(C=c, max_iter=5000).fit(z[a], y[a]).predict(z[b]) == y[b]).sum())
        assert info["inner_accuracy"][str(c)] == right / len(steps)
        assert plain["inner_accuracy"][str(c)] == left_in / len(steps)
        differs += right != left_in
    assert differs  # a held-out step's own prototype changes some C's figure: the check can fail
    expected = LogisticRegression(C=info["C"], max_iter=5000).fit(z, y)
    with torch.no_grad():
        got = torch.softmax(net([torch.from_numpy(s) for s in steps]), dim=1).double().numpy()
    np.testing.assert_allclose(got, expected.predict_proba(z), atol=1e-5)
    with pytest.raises(ValueError, match="refit_cv_prototypes 'training' needs the prototypes' steps"):
        refit_head(net, steps, y, groups, seed=0, inputs="kernel", cv_prototypes="training")


def test_for_refit_says_which_step_each_prototype_is() -> None:
    """What fit hands the refit as the prototypes' steps: each prototype of the rebuilt head (with the
    statistics, in the wider space) is that step's pooled features, standardised."""
    torch.manual_seed(0)
    cfg = NetConfig(hidden=5, fc=0, frontend="stft", window=16, hop=8, bands=4, pool="logmean", prototypes=20)
    net = TerrainRNN(4, 3, cfg).eval()
    steps, _, _ = _steps(3, seed=5)
    set_normalisation(net, steps[:30])
    set_prototypes(net, steps[:30], seed=0)
    wide, pick = for_refit(net, steps, seed=1, stats=True, prototypes=25)
    assert pick is not None and len(set(pick.tolist())) == 25 and pick.max() < len(steps)
    with torch.no_grad():
        pooled = wide.pooled([torch.from_numpy(steps[i]) for i in pick])
        np.testing.assert_allclose(wide.proto_points, (pooled - wide.proto_mean) / wide.proto_std, atol=1e-5)
    assert for_refit(TerrainRNN(4, 3, replace(cfg, prototypes=0)), steps, 1, True, 0)[1] is None


def test_a_class_without_training_steps_is_never_the_result() -> None:
    torch.manual_seed(0)
    net = TerrainRNN(4, 4, NetConfig(hidden=5, fc=0, frontend="stft", window=16, hop=8, bands=4, pool="mean")).eval()
    steps, y, groups = _steps(3, seed=1)
    set_normalisation(net, steps)
    refit_head(net, steps, y, groups, seed=0)
    with torch.no_grad():
        p = torch.softmax(net([torch.from_numpy(s) for s in steps]), dim=1)
    assert float(p[:, 3].max()) < 1e-6


@pytest.mark.parametrize(
    "stats,inputs,shifts,cv", [(False, "all", 0, "all"), (True, "all", 0, "all"), (True, "kernel", 2, "training")]
)
def test_fit_with_head_refit_records_it_and_streams(
    small_dataset: Path, tmp_path: Path, stats: bool, inputs: str, shifts: int, cv: str
) -> None:
    """The refit is recorded and changes the result; with ``net.stats`` the head and the kernel read
    the step statistics too (their weights from the refit alone), with ``fit.refit_shifts`` the
    training steps' reads into their successors too, and the saved model streams as it predicts."""
    net = NetConfig(
        hidden=6, fc=0, frontend="stft", window=32, hop=16, bands=4, pool="logmean", prototypes=50, stats=stats
    )
    fit_cfg = FitConfig(
        max_epochs=2, batch_size=16, head_refit=True, l2=0.0003, refit_inputs=inputs, refit_shifts=shifts,
        refit_cv_prototypes=cv,
    )  # fmt: skip
    exp = ExperimentConfig(net=net, fit=fit_cfg)
    examples = load_steps([small_dataset], exp.spec, exp.segmentation)
    result = fit(examples, exp, progress=False)
    refit = result.model.info["training"]["stages"]["head_refit"]
    assert refit["C"] in (KERNEL_C_GRID if inputs == "kernel" else C_GRID) and refit["inputs"] == inputs
    assert refit["cv_prototypes"] == cv
    assert result.val_accuracy == refit["val_accuracy"]
    train_idx, _ = grouped_split(examples.groups, fit_cfg.val_fraction, fit_cfg.seed, [str(a) for a in examples.labels])
    with_successor = int((successors(examples, train_idx) >= 0).sum())  # the refit's steps: the training split
    if shifts:
        assert with_successor > 0 and 0 < refit["shifted_reads"] <= shifts * with_successor
    else:
        assert refit["shifted_reads"] == 0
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
    plain_fit = replace(exp.fit, head_refit=False, refit_inputs="all", refit_shifts=0, refit_cv_prototypes="all")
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
    # from a plain head (config/train.yaml reads the convolutions through the stacked refit)
    plain = ["net.rocket=0", "net.prototypes=0", "net.stats=false", "fit.head_refit=false", "fit.refit_inputs=all"]
    with pytest.raises(ConfigError, match="fit.head_refit refits a linear head: it needs net.fc 0, not 32"):
        load_experiment(None, [*plain, "fit.head_refit=true", "net.fc=32"])
    stft = ["net.frontend=stft", "net.window=32", "net.hop=16", "net.bands=4", "net.pool=logmean"]
    with pytest.raises(ConfigError, match="fit.refit_inputs kernel .* needs fit.head_refit true and net.prototypes"):
        load_experiment(None, [*plain, *stft, "fit.head_refit=true", "fit.refit_inputs=kernel"])
    with pytest.raises(ConfigError, match=r"head_refit false, prototypes 20\)"):
        load_experiment(None, [*plain, *stft, "net.prototypes=20", "fit.refit_inputs=kernel"])
    with pytest.raises(ConfigError, match="fit.refit_inputs = 'svm' is not allowed"):
        load_experiment(None, [*plain, "fit.refit_inputs=svm"])
    with pytest.raises(ConfigError, match="fit.refit_shifts 3 adds rows to the head's refit: it needs fit.head_refit"):
        load_experiment(None, [*plain, "fit.refit_shifts=3"])
    with pytest.raises(ConfigError, match="fit.refit_shifts"):
        load_experiment(None, [*plain, "fit.head_refit=true", "fit.refit_shifts=16"])
    # with no prototype to hide, training is read as all (terrain tune may choose net.prototypes 0)
    hide = load_experiment(None, [*plain, *stft, "fit.head_refit=true", "fit.refit_cv_prototypes=training"])
    assert hide.fit.refit_cv_prototypes == "training" and hide.net.prototypes == 0
    with pytest.raises(ConfigError, match="fit.refit_cv_prototypes = 'held_out' is not allowed"):
        load_experiment(None, [*plain, "fit.refit_cv_prototypes=held_out"])
