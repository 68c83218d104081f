"""The model zoo of an evaluation: the configured RNN, the paper's grid, the baselines on fixed
features (FFT/PSD/statistics with an SVM or an MLP) and the field's random-convolution classifiers
(aeon's MiniRocket and MultiRocket with a ridge classifier, untuned, as their authors run them);
each fits on training examples and predicts."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..data.datasets import Examples
from .config import ExperimentConfig
from .network import TerrainModel


@dataclass(frozen=True)
class ModelChoice:
    """One model of a comparison: an RNN (its experiment config) or a baseline on fixed features."""

    name: str
    kind: str  # "rnn", "svm", "mlp", "convolution"
    features: str = ""  # for svm/mlp: fft, psd, stats; for convolution: minirocket, multirocket
    exp: ExperimentConfig | None = None  # for rnn


BASELINES = {
    "fft_svm": ModelChoice("fft_svm", "svm", "fft"),
    "fft_mlp": ModelChoice("fft_mlp", "mlp", "fft"),
    "stats_svm": ModelChoice("stats_svm", "svm", "stats"),
    "psd_svm": ModelChoice("psd_svm", "svm", "psd"),
    "minirocket": ModelChoice("minirocket", "convolution", "minirocket"),
}
# models an evaluation runs only when named (--models): MultiRocket's features are 8 x MiniRocket's
OPTIONAL = {"multirocket": ModelChoice("multirocket", "convolution", "multirocket")}
MODEL_NAMES = ("rnn", *BASELINES, *OPTIONAL)
CONVOLUTION_KERNELS = {"minirocket": 4000, "multirocket": 1000}  # aeon's n_kernels: ~4,000 and ~8,000 features


def rnn_choice(exp: ExperimentConfig, name: str | None = None) -> ModelChoice:
    net = exp.net
    return ModelChoice(name or f"{net.cell}{net.hidden}" + (f"_fc{net.fc}" if net.fc else ""), "rnn", exp=exp)


def paper_grid(exp: ExperimentConfig) -> list[ModelChoice]:
    """The paper's grid: GRU and LSTM at 50, 100, 350 units, without and with L2, and RNN+FCL; the
    paper's method, so every sample goes into the RNN (no front-end)."""
    out = []
    exp = replace(exp, net=replace(exp.net, frontend="none"))
    for cell in ("gru", "lstm"):
        for hidden in (50, 100, 350):
            for l2 in (0.0, 0.005):
                e = replace(exp, net=replace(exp.net, cell=cell, hidden=hidden, fc=0), fit=replace(exp.fit, l2=l2))
                out.append(rnn_choice(e, f"{cell}{hidden}{'_l2' if l2 else ''}"))
            e = replace(exp, net=replace(exp.net, cell=cell, hidden=hidden, fc=100), fit=replace(exp.fit, l2=0.005))
            out.append(rnn_choice(e, f"{cell}{hidden}_fcl_l2"))
    return out


def choose(
    exp: ExperimentConfig, names: list[str], baselines: bool = False, grid: str | None = None
) -> list[ModelChoice]:
    """The models of an evaluation run: the paper's grid (if asked), then ``names``, then every baseline."""
    unknown = [n for n in names if n not in MODEL_NAMES]
    if unknown:
        raise ValueError(f"unknown model {unknown[0]!r}; known: {', '.join(MODEL_NAMES)}")
    choices = paper_grid(exp) if grid == "paper" else []
    choices += [rnn_choice(exp) if n == "rnn" else (BASELINES | OPTIONAL)[n] for n in names]
    if baselines:
        choices += [b for b in BASELINES.values() if b not in choices]
    return choices


def _classical(choice: ModelChoice, seed: int) -> Any:
    from sklearn.model_selection import GridSearchCV, StratifiedKFold
    from sklearn.neural_network import MLPClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    if choice.kind == "svm":  # C chosen by an inner 3-fold search on the training folds
        inner = StratifiedKFold(3, shuffle=True, random_state=seed)
        return GridSearchCV(make_pipeline(StandardScaler(), SVC()), {"svc__C": [1.0, 10.0, 100.0]}, cv=inner)
    if choice.kind == "mlp":
        mlp = MLPClassifier((100,), early_stopping=True, max_iter=500, random_state=seed)
        return make_pipeline(StandardScaler(), mlp)
    raise ValueError(f"unknown model kind {choice.kind!r}")


def fit_predict(
    choice: ModelChoice,
    train: Examples,
    test: Examples,
    channels: tuple[str, ...],
    classes: list[str],
    seed: int,
    progress: bool = False,
) -> tuple[list[str], TerrainModel | None]:
    """Train ``choice`` on ``train`` and predict ``test``'s classes; the RNN's model too (for figures)."""
    if choice.kind == "rnn":
        from .training import fit, min_samples

        assert choice.exp is not None
        exp = replace(choice.exp, fit=replace(choice.exp.fit, seed=seed))
        model = fit(train, exp, classes=classes, progress=progress).model
        xs = test.columns(model.channels)
        readable = [i for i, x in enumerate(xs) if len(x) >= min_samples(exp)]
        guess = ["unknown"] * len(xs)  # a test step shorter than one front-end window counts as wrong
        for i, p in zip(readable, model.predict_proba([xs[i] for i in readable])):
            guess[i] = model.classes[int(p.argmax())]
        return guess, model
    if choice.kind == "convolution":
        return _convolution(choice, train, test, channels, seed), None
    from .features import feature_matrix

    clf = _classical(choice, seed)
    clf.fit(feature_matrix(train.columns(channels), choice.features), train.labels)
    return [str(p) for p in clf.predict(feature_matrix(test.columns(channels), choice.features))], None


def _fixed_length(steps: list[np.ndarray], length: int) -> np.ndarray:
    """Steps (T, C) as one (N, C, length) array, as aeon's transforms read them: each cut at
    ``length`` samples or padded with its last sample (fixed windows pass unchanged)."""
    out = np.empty((len(steps), steps[0].shape[1], length), dtype=np.float32)
    for i, s in enumerate(steps):
        cut = s[:length]
        out[i] = np.pad(cut, ((0, length - len(cut)), (0, 0)), mode="edge").T
    return out


def _convolution(
    choice: ModelChoice, train: Examples, test: Examples, channels: tuple[str, ...], seed: int
) -> list[str]:
    """aeon's MiniRocket or MultiRocket features of each step (steps of the training steps' median
    length), standardised, then scikit-learn's RidgeClassifierCV over 10 penalties from 1e-3 to 1e3:
    the classifier of the MiniRocket paper, nothing chosen per dataset."""
    from aeon.transformations.collection.convolution_based import MiniRocket, MultiRocket
    from sklearn.linear_model import RidgeClassifierCV
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    xs, ts = train.columns(channels), test.columns(channels)
    length = max(9, int(np.median([len(x) for x in xs])))  # aeon's kernels need 9 samples
    kind = MiniRocket if choice.features == "minirocket" else MultiRocket
    transform = kind(n_kernels=CONVOLUTION_KERNELS[choice.features], random_state=seed)
    a = transform.fit_transform(_fixed_length(xs, length))
    clf = make_pipeline(StandardScaler(), RidgeClassifierCV(alphas=np.logspace(-3, 3, 10)))
    clf.fit(a, train.labels)
    return [str(p) for p in clf.predict(transform.transform(_fixed_length(ts, length)))]
