"""Novelty: how unlike every training terrain a step is.

What is scored (``inputs``): the RNN's state at the step's end and, with the front-end, the step's
mean of the (normalised) frame features beside it (``state+frames``; chosen on a validation set,
see docs/estimate.md), or those frame features alone (``frames``: nothing learnt in them, so the
validation steps that set the threshold are held out even when ``fit.retrain_all`` trained the
network on them). The score is the squared Mahalanobis distance to the nearest class mean, with one
covariance pooled over the classes (fitted on the training steps, stored in the model file). A step
whose score exceeds the threshold (a quantile of the scores of the training data's validation
steps, also stored) is published as ``unknown`` instead of being forced into a known class.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal, get_args

import numpy as np

# what a novelty score can read (fit.novelty_inputs adds "auto" to these)
NoveltyInputs = Literal["state", "state+frames", "frames"]
NOVELTY_INPUTS: tuple[str, ...] = get_args(NoveltyInputs)


@dataclass(frozen=True)
class Novelty:
    means: np.ndarray  # (classes, hidden)
    precision: np.ndarray  # (hidden, hidden), the inverse of the pooled covariance
    threshold: float
    quantile: float
    inputs: str = "state"  # state | state+frames | frames: what the score reads (StreamingRNN.novelty_input)
    # precision = L L^T: a score is then one vector-matrix product, ||x L - mean L||^2, where the
    # distance to every class mean read the (cache-cold) precision matrix once per class
    _factor: np.ndarray = field(init=False, repr=False, compare=False)
    _means_factor: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        dim = self.precision.shape[-1] if self.precision.ndim == 2 else -1
        if self.means.ndim != 2 or self.means.shape[1] != dim or self.precision.shape != (dim, dim):
            return  # statistics that do not fit each other: from_dict refuses them, saying which
        symmetric = 0.5 * (self.precision + self.precision.T)  # the same quadratic form
        try:
            factor = np.linalg.cholesky(symmetric)
        except np.linalg.LinAlgError:
            raise ValueError("novelty precision is not positive definite") from None
        # float32: a score at a step's end reads the factor out of cache, and half the bytes take half the
        # time (its rounding, about 1e-6 of a score, is far inside any threshold's margin)
        object.__setattr__(self, "_factor", factor.astype(np.float32))
        object.__setattr__(self, "_means_factor", (self.means @ factor).astype(np.float32))

    @classmethod
    def fit(
        cls, states: np.ndarray, labels: np.ndarray, val_states: np.ndarray, quantile: float, inputs: str = "state"
    ) -> Novelty:
        """Class means and pooled covariance from training states; the threshold from validation states."""
        unthresholded = cls.statistics(states, labels, quantile, inputs)
        return replace(unthresholded, threshold=float(np.quantile(unthresholded.scores(val_states), quantile)))

    @classmethod
    def statistics(cls, states: np.ndarray, labels: np.ndarray, quantile: float, inputs: str = "state") -> Novelty:
        """Class means and pooled covariance from training states, no threshold yet (infinite)."""
        classes = np.unique(labels)
        means = np.stack([states[labels == c].mean(axis=0) for c in classes])
        centred = states - means[np.searchsorted(classes, labels)]
        cov = centred.T @ centred / max(len(states) - len(classes), 1)
        cov += np.eye(len(cov)) * (1e-3 * np.trace(cov) / len(cov) + 1e-9)  # a floor: states can be degenerate
        return cls(means, np.linalg.inv(cov), float("inf"), quantile, inputs)

    def scores(self, states: np.ndarray) -> np.ndarray:
        """The score of each state (rows)."""
        return np.array([self.score(s) for s in np.asarray(states, dtype=np.float64)])

    def score(self, state: np.ndarray) -> float:
        """One state's score: one product with the float32 factor (0.04 ms median for 422 values in a
        replay of the shipped model, 2026-12-25 (645d817)); the node scores the state after each
        front-end frame, so a step's end reads the last frame's score (StreamingRNN.novelty_score)."""
        y = np.asarray(state, dtype=np.float32) @ self._factor
        return float(((y - self._means_factor) ** 2).sum(axis=1, dtype=np.float64).min())

    def summary(self) -> dict[str, Any]:
        """What the model file's JSON metadata holds (the arrays are stored as tensors beside it)."""
        return {
            "threshold": self.threshold,
            "quantile": self.quantile,
            "inputs": self.inputs,
            "dims": len(self.precision),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The statistics stored as tensors in the model file."""
        return {"means": self.means, "precision": self.precision}

    def to_dict(self) -> dict[str, Any]:
        return {**self.summary(), "means": self.means.tolist(), "precision": self.precision.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any], hidden: int, frame_features: int = 0) -> Novelty:
        """Read from a model file's metadata; a malformed entry is refused (ValueError) with the reason.
        ``hidden``: the RNN's state size; ``frame_features``: the front-end's (0 without one)."""
        inputs = str(d.get("inputs", "state"))
        if inputs not in NOVELTY_INPUTS or (inputs != "state" and not frame_features):
            raise ValueError(f"novelty inputs {inputs!r} do not fit this network")
        dim = (hidden if "state" in inputs else 0) + (frame_features if "frames" in inputs else 0)
        means, precision = np.asarray(d["means"], dtype=np.float64), np.asarray(d["precision"], dtype=np.float64)
        if means.ndim != 2 or means.shape[1] != dim or precision.shape != (dim, dim):
            raise ValueError(f"novelty statistics do not fit a {hidden}-unit RNN ({inputs}: {dim} values)")
        if not (np.isfinite(means).all() and np.isfinite(precision).all() and np.isfinite(d["threshold"])):
            raise ValueError("novelty statistics hold NaN or Inf")
        quantile = float(d["quantile"])
        if not 0.0 < quantile < 1.0:  # the terrain filter reads 1 - quantile as the false-flag rate
            raise ValueError(f"novelty quantile {quantile} is outside (0, 1)")
        return cls(means, precision, float(d["threshold"]), quantile, inputs)
