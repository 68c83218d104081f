"""How long a run will take, said before it starts, from a short timing on the user's own data.

The probe trains the run's RNN on a tenth of the first fold's training steps (every tenth step, so
every recording and class keeps some) and scores it on a tenth of the fold's test steps: once for 1
epoch to warm up what a process pays once (imports, caches; not timed), then for 1 epoch and for 2.
The difference is one epoch's cost; the rest is what a fold pays whatever its epochs (the
front-end, the random convolutions, the head refit). A fold is then at most
``scale x (rest + max_epochs x epoch)``, ``scale`` the fold's training steps over the probe's:
linear in the data, where training measured below linear (benchmarks/train_scaling.py: 29x the data
7x the time), and every epoch run, where early stopping usually ends sooner: an upper bound.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..data.datasets import Examples

STRIDE = 10  # the probe reads every tenth step
MIN_STEPS = 300  # a fold with fewer training steps takes about as long as the probe would


@dataclass(frozen=True)
class Pace:
    one_epoch_s: float
    two_epochs_s: float
    scale: float  # the fold's training steps over the probe's
    max_epochs: int

    @property
    def epoch_s(self) -> float:
        return max(self.two_epochs_s - self.one_epoch_s, 0.0)

    @property
    def fold_s(self) -> float:
        """A fold's time, at most (every epoch run, linear in the data)."""
        return self.scale * (max(self.one_epoch_s - self.epoch_s, 0.0) + self.max_epochs * self.epoch_s)

    def line(self, folds: int, what: str, of: str = "the first fold's steps") -> str:
        """The line a run prints before it starts: ``folds`` such folds are ``what`` (the RNN's 5
        folds, a trial); ``of``: what the probe read a tenth of."""
        from .tasks import duration

        return (
            f"pace: 1 and 2 epochs on a tenth of {of} took {duration(self.one_epoch_s)} and "
            f"{duration(self.two_epochs_s)}: a fold at most about {duration(self.fold_s)} ({self.max_epochs} epochs; "
            f"early stopping ends sooner), {what} at most about {duration(folds * self.fold_s)}"
        )


def probe(exp: Any, examples: Examples, train: np.ndarray, test: np.ndarray, min_steps: int = MIN_STEPS) -> Pace | None:
    """The pace of the RNN of ``exp`` on the fold (``train``, ``test``); None for a fold of fewer
    than ``min_steps`` training steps, or where a tenth of it cannot be trained on (one class)."""
    from .crossval import run_fold
    from .zoo import rnn_choice

    if len(train) < min_steps:
        return None
    few, tested = np.asarray(train)[::STRIDE], np.asarray(test)[::STRIDE]
    if len({examples.labels[i] for i in few}) < 2 or not len(tested):
        return None
    seconds = []
    for epochs in (1, 1, 2):  # the first run warms up what a process pays once (imports, caches): not timed
        short = replace(exp, fit=replace(exp.fit, max_epochs=epochs, patience=epochs))
        started = time.perf_counter()
        try:
            run_fold(rnn_choice(short), examples, few, tested, exp.channels, exp.fit.seed)
        except (ValueError, RuntimeError):  # a tenth too small for its validation split: no estimate
            return None
        seconds.append(time.perf_counter() - started)
    return Pace(seconds[1], seconds[2], len(train) / len(few), exp.fit.max_epochs)
