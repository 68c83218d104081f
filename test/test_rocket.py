"""The random-convolution front-end (core/rocket.py): the definition, sample by sample as whole
steps, in a network and its model file, and the stacked refit that learns its weights."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from terrain_classifier.core import rocket
from terrain_classifier.core.modelfile import ModelFileError, load_model_file, save_model_file
from terrain_classifier.core.netconfig import NetConfig
from terrain_classifier.core.robots import robot_spec
from terrain_classifier.core.segmentation import SegmentationConfig
from terrain_classifier.core.streaming import StreamingRNN
from terrain_classifier.learning import headfit
from terrain_classifier.learning.network import TerrainModel, TerrainRNN
from terrain_classifier.learning.training import set_prototypes, set_rocket


def _steps(rng: np.random.Generator, lengths: list[int], channels: int = 4) -> list[np.ndarray]:
    return [
        (rng.normal(size=(n, channels)) + np.sin(np.arange(n) / (2 + c))[:, None]).astype(np.float32)
        for c, n in enumerate(lengths)
    ]


def _by_definition(front: rocket.Rocket, z: np.ndarray) -> np.ndarray:
    """Each feature by MiniRocket's definition, one output at a time, in float64: the share of the
    outputs a (dilation, kernel) counts that lie above the bias."""
    q = rocket.quantised(z).astype(np.float64)
    n, out = len(q), []
    ends = np.cumsum(len(rocket.KERNELS) * front.per_dilation)
    bias_blocks = [b.reshape(len(rocket.KERNELS), -1) for b in np.split(front.biases, ends[:-1])]
    for i, d in enumerate(front.dilations):
        for k, two in enumerate(rocket.KERNELS):
            weights = np.where(np.isin(np.arange(9), two), 2.0, -1.0)
            channels = front.channels[i, k] > 0
            values, counted = [], 0
            for t in range(n):
                taps = [t - (8 - j) * int(d) for j in range(9)]
                if min(taps) < 0 and not front.padded[i, k]:
                    continue  # a kernel that is not padded: only outputs inside the step
                rows = np.array([q[s] if s >= 0 else np.zeros(q.shape[1]) for s in taps])
                values.append(float((weights[:, None] * rows[:, channels]).sum()))
                counted += 1
            values_ = np.array(values)
            biases = bias_blocks[i][k]
            out += [float((values_ > b).sum() / counted) if counted else 0.0 for b in biases]
    return np.array(out)


def test_features_are_minirockets_proportions_by_definition() -> None:
    """The vectorised counts equal the definition, padded and unpadded kernels alike, for steps
    shorter than the widest kernel, between and longer, and biases drawn from the steps' own outputs."""
    rng = np.random.default_rng(0)
    steps = _steps(rng, [40, 41, 57])
    front = rocket.draw(steps, 200, seed=3, length=rocket.median_length(steps))
    assert front.n_features == rocket.shapes(41, 200, 4)["biases"][0]
    assert set(front.padded.ravel()) == {0.0, 1.0}
    for z in [*steps, steps[0][:5], steps[1][:17]]:
        got = rocket.step_features(front, z)
        np.testing.assert_array_equal(got, _by_definition(front, z))
    spread = rocket.step_features(front, steps[2])
    assert 0.1 < spread.mean() < 0.9 and spread.std() > 0.1  # biases at quantiles: not all 0 or 1


def test_running_counts_equal_the_whole_step_bit_for_bit() -> None:
    """The node's counts (a block of samples at a time, the rest at the step's end) are the whole
    step's, every feature equal to the last bit, at every length around the kernels' span and the
    block, and past the buffer of sums (moved back once full, zeros again for the next step); a
    batch of steps gives what each step gives alone, counted a dilation at a time or all at once."""
    rng = np.random.default_rng(1)
    steps = _steps(rng, [90, 120, 64], channels=6)
    front = rocket.draw(steps, 1000, seed=0, length=90)
    span, block = front.span, rocket.BLOCK
    full = span - 1 + rocket.ROOM * block  # rows of the node's buffer of sums
    lengths = sorted({1, 2, span - 1, span, span + 1, block - 1, block, block + 1, 2 * block + 5, 3 * span,
                      full - 1, full, full + 1, 2 * full + 3})  # fmt: skip
    lengths += [5, span + 1]  # short steps after a step that moved the buffer
    running = rocket.RunningRocket(front)
    long = (rng.normal(size=(max(lengths), 6)) * 3).astype(np.float32)
    for n in lengths:
        running.reset()
        for x in long[:n]:
            running.update(x)
        assert np.array_equal(running.features(), rocket.step_features(front, long[:n])), n
    same = [long[:50], long[10:60], long[:70]]
    np.testing.assert_array_equal(rocket.steps_features(front, same)[1], rocket.step_features(front, same[1]))
    np.testing.assert_array_equal(
        rocket.steps_features(front, same), np.stack([rocket.step_features(front, s) for s in same])
    )
    many = [long[k : k + 50] for k in range(0, 400, 50)]  # a batch counted a dilation at a time
    assert len(many) * 50 >= rocket.SLICED_ROWS > 50
    np.testing.assert_array_equal(
        rocket.steps_features(front, many), np.stack([rocket.step_features(front, s) for s in many])
    )


def test_sums_are_exact_whatever_their_order() -> None:
    """On the grid, a convolution's float32 sum is exact: summed in any order it is the same number
    (so no comparison with a bias depends on how BLAS ordered it)."""
    rng = np.random.default_rng(2)
    q = rocket.quantised(rng.normal(size=(81,)) * 40)
    weights = np.where(rng.random(81) < 1 / 3, 2.0, -1.0).astype(np.float32)
    terms = q * weights
    exact = float(np.sum(terms.astype(np.float64)))
    for _ in range(50):  # one term after another in a random order, and numpy's pairwise sum
        order = terms[rng.permutation(81)]
        assert float(np.add.accumulate(order, dtype=np.float32)[-1]) == exact
        assert float(np.sum(order, dtype=np.float32)) == exact
    assert float(rocket.quantised(np.array([1e9]))[0]) == rocket.BOUND  # bounded, then on the grid


def _model(rocket_features: int = 300, prototypes: int = 12) -> tuple[TerrainModel, list[np.ndarray]]:
    torch.manual_seed(0)
    spec = robot_spec("dyret")
    channels = spec.subsets["imu"]
    rng = np.random.default_rng(3)
    steps = [(rng.normal(size=(n, len(channels))) * 2).astype(np.float32) for n in rng.integers(64, 300, 24)]
    cfg = NetConfig(hidden=16, fc=0, frontend="stft", window=32, hop=16, bands=8, pool="logmean",
                    prototypes=prototypes, stats=True, rocket=rocket_features,
                    rocket_span=rocket.median_length(steps))  # fmt: skip
    net = TerrainRNN(len(channels), 3, cfg)
    with torch.no_grad():
        net.mean.copy_(torch.linspace(-1, 1, len(channels)))
        net.std.copy_(torch.linspace(0.5, 2, len(channels)))
    set_prototypes(net, steps, seed=0)
    set_rocket(net, steps, seed=0)
    with torch.no_grad():
        net.rocket_out.weight.copy_(torch.randn(net.rocket_out.weight.shape))
    return TerrainModel(net, ["a", "b", "c"], spec, channels, SegmentationConfig()), steps


def test_a_network_with_random_convolutions_streams_as_its_batch(tmp_path) -> None:
    """The head's random-convolution features, read by the network in training and by the node's
    streaming RNN, give the same probabilities (to 1e-5), also after the model file's round trip."""
    model, steps = _model()
    offline = model.predict_proba(steps)
    path = tmp_path / "m.safetensors"
    save_model_file(model.runtime(), path)
    stream = StreamingRNN(load_model_file(path))
    worst = 0.0
    for step, expected in zip(steps, offline):
        stream.reset()
        for x in step:
            stream.update(x)
        worst = max(worst, float(np.abs(stream.probabilities() - expected).max()))
    assert worst < 1e-5
    assert float(offline.max(1).min()) < 0.99  # the convolutions' weights move the probabilities


def test_convolutions_of_zero_weight_are_not_counted(tmp_path) -> None:
    """A head whose convolutions all weigh 0 (the stacked refit gave the similarities the whole mix)
    streams without counting them, to the same probabilities as the network that computes them."""
    model, steps = _model()
    with torch.no_grad():
        model.net.rocket_out.weight.zero_()
    offline = model.predict_proba(steps)
    path = tmp_path / "m.safetensors"
    save_model_file(model.runtime(), path)
    stream = StreamingRNN(load_model_file(path))
    assert stream.convolutions is None
    for step, expected in zip(steps, offline):
        stream.reset()
        for x in step:
            stream.update(x)
        np.testing.assert_allclose(stream.probabilities(), expected, atol=1e-5)


@pytest.mark.parametrize(
    "change,problem",
    [
        (lambda w: w["rocket_channels"].__setitem__((0, 0, 0), 2.0), "rocket_channels must hold 0 or 1"),
        (lambda w: w["rocket_channels"].__setitem__((1, 3), 0.0), "at least one channel"),
        (lambda w: w.__setitem__("rocket_biases", w["rocket_biases"][:-1]), "rocket_biases have shape"),
    ],
)
def test_a_model_files_convolutions_are_checked(tmp_path, change, problem: str) -> None:
    model, _ = _model()
    runtime = model.runtime()
    change(runtime.weights)
    path = tmp_path / "bad.safetensors"
    save_model_file(runtime, path)
    with pytest.raises(ModelFileError, match=problem):
        load_model_file(path)


def test_the_config_keeps_the_convolutions_to_the_stacked_refit() -> None:
    from terrain_classifier.learning.config import ConfigError, load_experiment

    for sets, problem in [
        (["fit.refit_inputs=all"], "stacked head refit only"),
        (["fit.head_refit=false", "net.stats=false"], "stacked head refit only"),
        (["net.rocket_span=85"], "set by training"),
        (["fit.refit_inputs=stacked", "fit.refit_shifts=2"], "refit_shifts 0"),
    ]:
        with pytest.raises(ConfigError, match=problem):
            load_experiment(None, sets)
    assert load_experiment(None, []).net.rocket > 0  # the default reads them


def test_the_ridge_blocks_are_scikit_learns_ridge() -> None:
    """A block's regression is scikit-learn's Ridge on the standardised columns (its penalty times
    the rows), one Cholesky factor per penalty on one Gram matrix; from the rows' raw products (the
    refit sums its folds' parts) the same, a constant column weighing 0 either way."""
    from sklearn.linear_model import Ridge
    from sklearn.preprocessing import StandardScaler

    rng = np.random.default_rng(4)
    for rows, columns in ((200, 30), (40, 90)):  # more rows than columns, and fewer (the dual form)
        x = rng.normal(size=(rows, columns)) * rng.uniform(0.1, 10, columns) + rng.normal(size=columns)
        y = rng.integers(0, 3, rows)
        targets = np.where(np.arange(3)[None] == y[:, None], 1.0, -1.0)
        x[:, 3] = 0.37  # a constant column
        for ridge in (headfit._Ridge(x, targets), headfit._Ridge(x, targets, (x.T @ x, x.T @ targets))):
            assert ridge.dual == (rows < columns)
            assert ridge.scale[3] == 0.0
            for alpha in (1e-3, 0.1, 10.0):
                z = StandardScaler().fit_transform(x)
                expected = Ridge(alpha=alpha * len(x)).fit(z, targets).predict(z[:7])
                got = ridge.decision(x[:7], ridge.weights(alpha))
                np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-8)
                coef, bias = ridge.raw(ridge.weights(alpha))
                np.testing.assert_allclose(x[:7] @ coef.T + bias, expected, rtol=1e-7, atol=1e-8)


def test_the_stacked_refit_chooses_on_grouped_folds_and_fits_the_head() -> None:
    """The refit sets every head weight, chooses each block's penalty and the mix from its grids on
    the grouped inner folds (the similarities' C, the convolutions' ridge), reads neither the state
    nor the pool (their weights 0), and the refitted network classifies separable training steps."""
    model, steps = _model(rocket_features=300, prototypes=12)
    net = model.net
    y = np.array([i % 3 for i in range(len(steps))])
    steps = [s + 1.5 * y[i] * np.sin(np.arange(len(s)) * (0.3 + y[i]))[:, None] for i, s in enumerate(steps)]
    steps = [s.astype(np.float32) for s in steps]
    groups = [f"rec{i % 6}" for i in range(len(steps))]
    before = {k: v.clone() for k, v in net.state_dict().items()}
    picked = np.arange(12) * 2  # the prototypes are steps 0, 2, ..., 22
    info = headfit.refit_head(net, steps, y, groups, seed=0, inputs="stacked", prototype_steps=picked)
    assert set(info["penalty"]) == {"kernel", "rocket"} and info["kernel_loss"] == "hinge"
    assert info["penalty"]["kernel"] in headfit.HINGE_C_GRID and info["penalty"]["rocket"] in headfit.RIDGE_GRID
    assert not net.out.weight.any()
    assert info["kernel_share"] in headfit.MIX_GRID and info["temperature"] > 0
    changed = {k for k, v in net.state_dict().items() if not torch.equal(v, before[k])}
    assert changed == {"out.weight", "out.bias", "proto_out.weight", "rocket_out.weight"}
    trained = replace(model, net=net)
    assert (trained.predict_proba(steps).argmax(1) == y).mean() > 0.9


@pytest.mark.parametrize("cv_prototypes", ["training", "all"])
def test_the_stacked_refit_hides_a_held_out_steps_own_prototype(monkeypatch, cv_prototypes) -> None:
    """With ``fit.refit_cv_prototypes: training`` every inner fold's hinge machines are fitted and
    scored with the held-out steps' own prototypes' similarities at 0 (a step of a new recording has
    no prototype of its own); with ``all`` they are left as they are."""
    model, steps = _model(rocket_features=300, prototypes=12)
    y = np.array([i % 3 for i in range(len(steps))])
    groups = [f"rec{i % 6}" for i in range(len(steps))]
    picked = np.arange(12) * 2
    fitted: list[np.ndarray] = []
    real = headfit._Hinge.__init__

    def spy(self, x, labels, n_classes):
        fitted.append(x.copy())
        real(self, x, labels, n_classes)

    monkeypatch.setattr(headfit._Hinge, "__init__", spy)
    headfit.refit_head(model.net, steps, y, groups, seed=0, inputs="stacked", prototype_steps=picked,
                       cv_prototypes=cv_prototypes)  # fmt: skip
    folds = headfit._folds(y, groups, 0)
    assert len(fitted) == len(folds) + 1  # one machine per inner fold, then one on every step
    for x, (a, b) in zip(fitted, folds):
        hidden = np.isin(picked, b)
        assert hidden.any() and len(x) == len(a)
        assert (not x[:, hidden].any()) == (cv_prototypes == "training")
        assert x[:, ~hidden].any()
    assert fitted[-1][:, np.isin(picked, folds[0][1])].any()  # the final fit reads every prototype


@pytest.mark.parametrize("dtype", [np.int64, np.bool_, np.uint8, np.float16])
def test_weights_of_another_type_are_refused(tmp_path, dtype) -> None:
    """A model whose weights are integers, booleans or half floats is refused at load (it predicted)."""
    model, _ = _model()
    runtime = model.runtime()
    runtime.weights["rnn.weight_hh_l0"] = runtime.weights["rnn.weight_hh_l0"].astype(dtype)
    path = tmp_path / "typed.safetensors"
    save_model_file(runtime, path)
    with pytest.raises(ModelFileError, match=f"weights rnn.weight_hh_l0 are {np.dtype(dtype)}, expected float32"):
        load_model_file(path)
