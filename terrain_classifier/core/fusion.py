"""Asynchronous topics to one sample per clock message (the IMU), by header stamps, with staleness limits.

The sample for a clock message stamped t holds, for every other source, its latest reading stamped
at or before t. A clock message waits until every source has reported at or after t (or until the
clock is ``wait_s`` past t: a source that is late by more is taken as silent), so the result
depends on the stamps alone, not on the order in which DDS or a bag delivers the topics: the node
online and replay offline fuse the same samples, even when one topic's messages arrive in a burst
well behind the others' (a busy executor, a bag played fast).
A reading older than ``staleness_s`` or a value that is not finite in float32 never enters a
sample: the sample is dropped and the reason counted. A source whose stamps jump back by more than
``jump_back_s`` (a bag looping, a driver restart, one wild stamp before) starts its history afresh,
so one bad stamp cannot block a sensor for good.
A source's history keeps every reading a waiting or future clock message may still need (those
since the newest one at or before the first waiting clock stamp, less ``jump_back_s``), however
fast the source or long the wait; only a source that floods while the clock is silent is capped (``MAX_HISTORY``), and a
sample that would have needed a reading dropped that way is counted as ``evicted_<source>``.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter, deque
from collections.abc import Sequence

import numpy as np

from .inputs import InputSpec

MAX_HISTORY = 20000  # readings per source at most (20 s at 1 kHz), for a clock that has gone silent
_F32_MAX = float(np.finfo(np.float32).max)  # the RNN runs in float32: larger values would be inf


class Fuser:
    """Fuses the latest value of each source on the clock source's stamps."""

    def __init__(self, spec: InputSpec, jump_back_s: float = 0.5, wait_s: float = 0.5) -> None:
        self.spec = spec
        self.jump_back_s = jump_back_s
        self.wait_s = max(wait_s, spec.staleness_s)
        self._names = [s.name for s in spec.sources]
        self._clock = self._names.index(spec.clock)
        self._sizes = [len(s.channels) for s in spec.sources]
        self.dropped: Counter[str] = Counter()
        self.events: Counter[str] = Counter()
        self.reset()

    def reset(self) -> None:
        self._times: list[deque[float]] = [deque() for _ in self._names]
        self._values: list[deque[Sequence[float]]] = [deque() for _ in self._names]
        self._evicted = [False] * len(self._names)  # readings a waiting sample may need were dropped
        self._pending: deque[tuple[float, Sequence[float]]] = deque()
        self._newest_clock = -math.inf
        # newest stamp of each source (the clock's own is +inf, so min() is over the others)
        self._latest = [math.inf if i == self._clock else -math.inf for i in range(len(self._names))]

    @property
    def pending(self) -> int:
        return len(self._pending)

    def push(self, source: int, stamp: float, values: Sequence[float]) -> list[tuple[float, np.ndarray]]:
        """Take one message's values; return the (stamp, sample) pairs that became complete."""
        # NaN or inf in any value makes the sum non-finite (and a few floats cannot overflow it)
        finite = values and math.isfinite(stamp) and math.isfinite(sum(values))
        if not (finite and -_F32_MAX <= min(values) <= max(values) <= _F32_MAX):
            self.dropped[f"nonfinite_{self._names[source]}"] += 1
            return []
        if len(values) != self._sizes[source]:
            self.dropped[f"malformed_{self._names[source]}"] += 1
            return []
        if source == self._clock:
            self._pending.append((stamp, values))
            self._newest_clock = max(self._newest_clock, stamp)
        else:
            times = self._times[source]
            if times and stamp < times[-1] - self.jump_back_s:
                self.events[f"time_jump_back_{self._names[source]}"] += 1  # the readings before are void
                times.clear()
                self._evicted[source] = False
                self._values[source].clear()
            elif times and stamp <= times[-1]:
                self.dropped[f"out_of_order_{self._names[source]}"] += 1
                return []
            times.append(stamp)
            self._values[source].append(values)
            self._latest[source] = stamp
            self._prune(source)
        return self._drain()

    def _prune(self, source: int) -> None:
        """Forget the readings no clock message can use: all but the newest one at or before the oldest
        clock stamp still to come (the first waiting one, else the newest seen, less jump_back_s for
        clock messages that arrive out of order); cap a flood."""
        times, values = self._times[source], self._values[source]
        oldest = (self._pending[0][0] if self._pending else self._newest_clock) - self.jump_back_s
        while len(times) > 1 and times[1] <= oldest:
            times.popleft()
            values.popleft()
        if len(times) > MAX_HISTORY:
            times.popleft()
            values.popleft()
            self._evicted[source] = True

    def _drain(self) -> list[tuple[float, np.ndarray]]:
        out = []
        pending, staleness = self._pending, self.spec.staleness_s
        while pending:
            t = pending[0][0]
            # ready when every other source has reported at or after t, or the clock is wait_s past t
            if min(self._latest) < t and self._newest_clock - t <= self.wait_s:
                break
            t, clock_values = pending.popleft()
            parts: list[float] = []
            for i, times in enumerate(self._times):
                if i == self._clock:
                    parts += clock_values
                    continue
                k = bisect.bisect_right(times, t) - 1
                if k < 0 and self._evicted[i]:
                    self.dropped[f"evicted_{self._names[i]}"] += 1
                    break
                if k < 0 or t - times[k] > staleness:
                    self.dropped["waiting" if not times else f"stale_{self._names[i]}"] += 1
                    break
                parts += self._values[i][k]
            else:
                out.append((t, np.array(parts, dtype=np.float64)))
        return out
