"""Novelty: how unlike every training terrain a step is, from the RNN's state at the step's end.

The score is the squared Mahalanobis distance of that state to the nearest class mean, with one
covariance pooled over the classes (fitted on the training steps, stored in the model file). A step
whose score exceeds the threshold (a quantile of the scores of the training data's validation
steps, also stored) is published as ``unknown`` instead of being forced into a known class.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Novelty:
    means: np.ndarray  # (classes, hidden)
    precision: np.ndarray  # (hidden, hidden), the inverse of the pooled covariance
    threshold: float
    quantile: float

    @classmethod
    def fit(cls, states: np.ndarray, labels: np.ndarray, val_states: np.ndarray, quantile: float) -> Novelty:
        """Class means and pooled covariance from training states; the threshold from validation states."""
        classes = np.unique(labels)
        means = np.stack([states[labels == c].mean(axis=0) for c in classes])
        centred = states - means[np.searchsorted(classes, labels)]
        cov = centred.T @ centred / max(len(states) - len(classes), 1)
        cov += np.eye(len(cov)) * (1e-3 * np.trace(cov) / len(cov) + 1e-9)  # a floor: states can be degenerate
        novelty = cls(means, np.linalg.inv(cov), float("inf"), quantile)
        scores = novelty.scores(val_states)
        return cls(means, novelty.precision, float(np.quantile(scores, quantile)), quantile)

    def scores(self, states: np.ndarray) -> np.ndarray:
        """The score of each state (rows)."""
        d = np.asarray(states, dtype=np.float64)[:, None, :] - self.means[None]  # (n, classes, hidden)
        return np.einsum("nkh,hg,nkg->nk", d, self.precision, d).min(axis=1)

    def score(self, state: np.ndarray) -> float:
        d = np.asarray(state, dtype=np.float64)[None, :] - self.means
        return float(np.min(np.einsum("kh,hg,kg->k", d, self.precision, d)))

    def to_dict(self) -> dict[str, Any]:
        return {
            "means": self.means.tolist(),
            "precision": self.precision.tolist(),
            "threshold": self.threshold,
            "quantile": self.quantile,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], hidden: int) -> Novelty:
        """Read from a model file's metadata; a malformed entry is refused (ValueError) with the reason."""
        means, precision = np.asarray(d["means"], dtype=np.float64), np.asarray(d["precision"], dtype=np.float64)
        if means.ndim != 2 or means.shape[1] != hidden or precision.shape != (hidden, hidden):
            raise ValueError(f"novelty statistics do not fit a {hidden}-unit RNN state")
        if not (np.isfinite(means).all() and np.isfinite(precision).all() and np.isfinite(d["threshold"])):
            raise ValueError("novelty statistics hold NaN or Inf")
        return cls(means, precision, float(d["threshold"]), float(d["quantile"]))
