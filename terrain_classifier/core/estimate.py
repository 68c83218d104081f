"""The terrain estimate a gait controller can act on: a discrete Bayes filter (HMM forward pass)
over the terrain classes, fed each step's class probabilities, and the change events it makes.

The terrain is assumed to stay the same from one step to the next with probability
1 - ``switch_probability`` and to switch to each other class with equal probability. One noisy
step then moves the estimate only as far as its evidence outweighs that prior, while a real
change, confirmed by the next steps, moves it within a step or two. O(classes) per step.

With a model's novelty check, the filter has one more state, ``unknown`` (a terrain unlike every
training terrain), and reads each step's novelty flag as evidence too: a flag is taken to come
with probability ``false_flag_rate`` (1 - the model's novelty quantile) on a known terrain and
``detection`` on an unknown one, and the class probabilities of a step on an unknown terrain as
those of no class in particular (1/classes each). So a run of flagged steps moves the estimate to
``unknown`` (the node publishes those steps ``unknown``; before, the estimate kept naming the last
known terrain, at the confidence of probabilities that the check had just called untrustworthy),
one flag among known steps does not, and the next unflagged confident step brings it back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np

from .schema import CHECKED

LIKELIHOOD_FLOOR = 1e-6  # no single step may rule a class out for good
DEFAULT_SWITCH_PROBABILITY = 0.3  # chosen on validation walks with DEFAULT_DETECTION (benchmarks/estimate.py)
DEFAULT_DETECTION = 0.5  # P(novelty flag | unknown terrain): the same choice (docs/estimate.md)
UNKNOWN = "unknown"  # the estimate's (and a step's) label for a terrain the model does not know


@dataclass(frozen=True)
class EstimateSettings:
    """How a model's steps are filtered into the estimate: the experiment config's ``estimate``
    section, kept in the model file, so that each robot's model carries the settings chosen on its
    own validation data (benchmarks/estimate.py); a model without one gets these defaults."""

    __pydantic_config__ = CHECKED  # unknown keys, NaN and infinities are errors when a file is read

    switch_probability: float = DEFAULT_SWITCH_PROBABILITY  # prior that the terrain changes between steps, [0, 1)
    unknown_state: bool = True  # with the model's novelty check, the filter's `unknown` state, fed its flags
    detection: float = DEFAULT_DETECTION  # P(novelty flag | unknown terrain), (0, 1)

    def __post_init__(self) -> None:
        if not 0.0 <= self.switch_probability < 1.0:
            raise ValueError(f"estimate.switch_probability must lie in [0, 1), not {self.switch_probability}")
        if not 0.0 < self.detection < 1.0:
            raise ValueError(f"estimate.detection must lie in (0, 1), not {self.detection}")
        if not isinstance(self.unknown_state, bool):
            raise ValueError(f"estimate.unknown_state must be true or false, not {self.unknown_state!r}")

    @classmethod
    def of_model(cls, info: dict[str, Any]) -> EstimateSettings:
        """The settings in a model's metadata (its experiment config); the defaults where it has none."""
        stored = (info.get("experiment") or {}).get("estimate")
        if stored is None:
            return cls()
        if not isinstance(stored, dict) or set(stored) - {f.name for f in fields(cls)}:
            raise ValueError(f"the estimate settings are not a mapping of {[f.name for f in fields(cls)]}: {stored!r}")
        return cls(**stored)

    def make_filter(
        self, classes: list[str], false_flag_rate: float | None, switch: float | None = None
    ) -> TerrainFilter:
        """The filter of these settings (``switch``: a switching prior given by the user instead);
        the unknown state only with ``unknown_state`` and a novelty check (a false-flag rate)."""
        prior = self.switch_probability if switch is None else switch
        if not self.unknown_state or false_flag_rate is None:
            return TerrainFilter(classes, prior)
        return TerrainFilter(classes, prior, false_flag_rate, self.detection)


class Estimate(NamedTuple):
    """The filtered terrain after a step; ``changed_from`` is set on the step where it changed.
    (A named tuple: made once per step, four times cheaper than a frozen dataclass.)"""

    label: str
    probability: float
    steps_since_change: int
    changed_from: str = ""
    properties: tuple[tuple[str, float], ...] = ()  # (name, value) of the terrain properties (core/properties.py)


class TerrainFilter:
    """Forward pass of an HMM over the classes (and ``unknown``, given a false-flag rate) with a
    uniform switching prior."""

    def __init__(
        self,
        classes: list[str],
        switch_probability: float = DEFAULT_SWITCH_PROBABILITY,
        false_flag_rate: float | None = None,
        detection: float = DEFAULT_DETECTION,
    ) -> None:
        if not 0.0 <= switch_probability < 1.0:
            raise ValueError(f"switch_probability must lie in [0, 1), not {switch_probability}")
        if len(classes) < 2:
            raise ValueError("a terrain filter needs at least two classes")
        if UNKNOWN in classes:
            raise ValueError(f"a terrain class may not be called {UNKNOWN!r}: the filter's own state")
        for name, rate in (("false_flag_rate", false_flag_rate), ("detection", detection)):
            if rate is not None and not 0.0 < rate < 1.0:
                raise ValueError(f"{name} must lie in (0, 1), not {rate}")
        self.classes = list(classes)
        self.states = [*self.classes, UNKNOWN] if false_flag_rate is not None else list(self.classes)
        self.switch = float(switch_probability)
        self.false_flag_rate = false_flag_rate
        self.detection = float(detection)
        # predicted = belief * (1 - s) + (1 - belief) * s / (n - 1) = belief * keep + spread
        self._spread = self.switch / (len(self.states) - 1)
        self._keep = 1.0 - self.switch - self._spread
        self.reset()

    @property
    def belief(self) -> np.ndarray:
        """The posterior over ``states`` after the last step."""
        return np.array(self._belief)

    def reset(self) -> None:
        self._belief = [1.0 / len(self.states)] * len(self.states)
        self.label = ""
        self.since = 0
        self._evidence = False  # no step has been read yet: the estimate is UNKNOWN, not a tie's first class

    def update(self, probabilities: np.ndarray | list[float] | None, flagged: bool | None = None) -> Estimate:
        """Take one step's class probabilities (in ``classes`` order; None: no evidence, as for a
        step no model could classify) and whether the novelty check flagged it (None: no check ran,
        as for a fallback's step); return the estimate after it.

        Plain floats: for six classes this is several times faster than numpy's per-call overhead."""
        keep, spread, floor = self._keep, self._spread, LIKELIHOOD_FLOOR
        predicted = [b * keep + spread for b in self._belief]
        posterior, total = predicted, math.nan
        if probabilities is not None:
            p = probabilities.tolist() if isinstance(probabilities, np.ndarray) else list(probabilities)
            if self.false_flag_rate is None:  # (floor if x < floor else x) is nan for nan, as it must
                posterior = [q * (floor if x < floor else x) for q, x in zip(predicted, p)]
            else:
                known, novel = (1.0, 1.0) if flagged is None else (self.false_flag_rate, self.detection)
                if flagged is False:
                    known, novel = 1.0 - known, 1.0 - novel
                posterior = [q * known * (floor if x < floor else x) for q, x in zip(predicted, p)]
                posterior.append(predicted[-1] * novel / len(self.classes))
            total = sum(posterior)
        if math.isfinite(total) and total > 0.0:
            self._evidence = True
        else:  # no usable evidence: the prediction stands
            posterior, total = predicted, sum(predicted)
        self._belief = belief = [q / total for q in posterior]
        best = belief.index(max(belief))  # the first of a tie, as before
        label, previous = (self.states[best] if self._evidence else UNKNOWN), self.label
        if label != previous:
            self.label, self.since = label, 0
        else:
            self.since += 1
        return Estimate(label, self._belief[best], self.since, previous if previous != label else "")


def change_figures(truth: list[str], estimate: list[str]) -> dict[str, Any]:
    """How the filtered estimate follows a walk's ground truth, step by step.

    A true change is a step whose terrain differs from the step before; it is detected at the first
    step from there on (before the next true change) where the estimate changes to the new terrain,
    and its delay is the number of steps in between (0: on the step itself). Every other change of
    the estimate is a false change."""
    if len(truth) != len(estimate):
        raise ValueError("truth and estimate must have one entry per step")
    true_changes = [i for i in range(1, len(truth)) if truth[i] != truth[i - 1]]
    est_changes = {j for j in range(1, len(estimate)) if estimate[j] != estimate[j - 1]}
    delays: list[int] = []
    missed = 0
    detected: set[int] = set()
    for n, i in enumerate(true_changes):
        until = true_changes[n + 1] if n + 1 < len(true_changes) else len(truth)
        hit = next((j for j in range(i, until) if j in est_changes and estimate[j] == truth[i]), None)
        if hit is None:
            missed += 1
        else:
            delays.append(hit - i)
            detected.add(hit)
    correct = sum(t == e for t, e in zip(truth, estimate))
    return {
        "steps": len(truth),
        "accuracy": correct / len(truth) if truth else float("nan"),
        "true_changes": len(true_changes),
        "delays": delays,
        "missed_changes": missed,
        "false_changes": len(est_changes - detected),
    }


def pooled_change_figures(walks: list[dict[str, Any]]) -> dict[str, Any]:
    """``change_figures`` of several walks as one: accuracy over all steps, delays pooled (median,
    p90), missed and false changes summed (false ones per 100 steps)."""
    steps = sum(int(w["steps"]) for w in walks)
    delays = [d for w in walks for d in w["delays"]]
    return {
        "steps": steps,
        "accuracy": sum(float(w["accuracy"]) * int(w["steps"]) for w in walks) / steps if steps else float("nan"),
        "true_changes": sum(int(w["true_changes"]) for w in walks),
        "missed_changes": sum(int(w["missed_changes"]) for w in walks),
        "delay_median": float(np.median(delays)) if delays else float("nan"),
        "delay_p90": float(np.percentile(delays, 90)) if delays else float("nan"),
        "false_changes_per_100_steps": 100 * sum(int(w["false_changes"]) for w in walks) / steps if steps else 0.0,
    }
