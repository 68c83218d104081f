"""Asynchronous topics to one sample per clock message (the IMU), with staleness limits.

Each source keeps its latest finite reading; a clock message emits one sample made of the latest
reading of every source. A reading older than ``staleness_s`` (by header stamps) or a non-finite
value never enters a sample: the sample is dropped and the reason counted.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from .inputs import InputSpec


class Fuser:
    """Fuses the latest value of each source on the clock source's stamps."""

    def __init__(self, spec: InputSpec) -> None:
        self.spec = spec
        self._names = [s.name for s in spec.sources]
        self._clock = self._names.index(spec.clock)
        self._slices: list[slice] = []
        start = 0
        for s in spec.sources:
            self._slices.append(slice(start, start + len(s.channels)))
            start += len(s.channels)
        self._n = start
        self.dropped: Counter[str] = Counter()
        self.reset()

    def reset(self) -> None:
        self._latest = np.zeros(self._n, dtype=np.float64)
        self._stamp = [-math.inf] * len(self._names)

    def push(self, source: int, stamp: float, values: list[float]) -> np.ndarray | None:
        """Take one message's values; return the fused sample when ``source`` is the clock."""
        if not all(math.isfinite(v) for v in values) or not math.isfinite(stamp):
            self.dropped[f"nonfinite_{self._names[source]}"] += 1
            return None
        self._latest[self._slices[source]] = values
        self._stamp[source] = stamp
        if source != self._clock:
            return None
        limit = self.spec.staleness_s
        for i, t in enumerate(self._stamp):
            if i != self._clock and abs(stamp - t) > limit:
                reason = "waiting" if t == -math.inf else f"stale_{self._names[i]}"
                self.dropped[reason] += 1
                return None
        return self._latest.copy()
