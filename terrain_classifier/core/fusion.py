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

Degraded mode (``fill_missing``, the node and replay): a source that is stale or silent does not
drop the sample; its channels are NaN (counted per source in ``missing``) and the models that need
it skip the sample (core/streaming.py). A source silent for ``silent_after_s`` of clock time is
no longer waited for. While the clock source itself is silent (five sample periods), the first
of the spec's ``clock_fallbacks`` that is still publishing becomes the clock, until the clock
source publishes again (counted as events ``clock_<source>``).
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

    def __init__(
        self,
        spec: InputSpec,
        jump_back_s: float = 0.5,
        wait_s: float = 0.5,
        fill_missing: bool = False,
        silent_after_s: float = math.inf,
    ) -> None:
        self.spec = spec
        self.jump_back_s = jump_back_s
        self.wait_s = max(wait_s, spec.staleness_s)
        self.fill_missing = fill_missing
        self.silent_after_s = silent_after_s
        # a silent clock is replaced sooner: five sample periods, so the switch leaves no gap in a step
        self.clock_after_s = min(silent_after_s, 5.0 / spec.sample_rate_hz)
        self._names = [s.name for s in spec.sources]
        self._primary = self._names.index(spec.clock)
        # the clock and, in degraded mode, the sources that stand in for it, in order of preference
        self._clocks = [self._primary] + ([self._names.index(n) for n in spec.clock_fallbacks] if fill_missing else [])
        self._sizes = [len(s.channels) for s in spec.sources]
        self._nan = [[math.nan] * n for n in self._sizes]
        self.dropped: Counter[str] = Counter()
        self.missing: Counter[str] = Counter()  # samples given with a source's channels NaN (degraded mode)
        self.events: Counter[str] = Counter()
        self.reset()

    def reset(self) -> None:
        self._clock = self._primary
        self._times: list[deque[float]] = [deque() for _ in self._names]
        self._values: list[deque[Sequence[float]]] = [deque() for _ in self._names]
        self._evicted = [False] * len(self._names)  # readings a waiting sample may need were dropped
        self._pending: deque[tuple[float, Sequence[float]]] = deque()
        self._newest_clock = -math.inf
        self._first_clock = math.inf
        self._latest = [-math.inf] * len(self._names)  # newest stamp of each source

    @property
    def pending(self) -> int:
        return len(self._pending)

    @property
    def clock(self) -> int:
        """The source whose messages are the clock now (the spec's, or a fallback in degraded mode)."""
        return self._clock

    def _silent(self, i: int, t: float) -> bool:
        """Whether source ``i`` has been silent for silent_after_s of clock time at ``t``."""
        last = self._latest[i] if self._latest[i] > -math.inf else self._first_clock
        return t - last > self.silent_after_s

    def _switch_clock(self, source: int, stamp: float) -> list[tuple[float, np.ndarray]]:
        """Degraded mode: ``source`` becomes the clock (a fallback while the clock is silent, or the
        clock source back); what waits is released first (returned), and the old clock is an
        ordinary source."""
        if source not in self._clocks or source == self._clock:
            return []
        better = self._clocks.index(source) < self._clocks.index(self._clock)
        if not (better or (stamp - self._newest_clock > self.clock_after_s and self._newest_clock > -math.inf)):
            return []
        released = self._drain(force=True)
        self._times[source].clear()
        self._values[source].clear()
        self._clock = source
        self.events[f"clock_{self._names[source]}"] += 1
        return released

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
        released = self._switch_clock(source, stamp) if len(self._clocks) > 1 else []
        self._latest[source] = max(self._latest[source], stamp)
        if source == self._clock:
            self._pending.append((stamp, values))
            self._newest_clock = max(self._newest_clock, stamp)
            self._first_clock = min(self._first_clock, stamp)
        else:
            times = self._times[source]
            if times and stamp < times[-1] - self.jump_back_s:
                self.events[f"time_jump_back_{self._names[source]}"] += 1  # the readings before are void
                times.clear()
                self._evicted[source] = False
                self._values[source].clear()
            elif times and stamp <= times[-1]:
                self.dropped[f"out_of_order_{self._names[source]}"] += 1
                return released
            times.append(stamp)
            self._values[source].append(values)
            self._prune(source)
        return released + self._drain()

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

    def _ready(self, t: float) -> bool:
        """Every other source has reported at or after t (or, in degraded mode, is silent), or the
        clock is wait_s past t."""
        if self._newest_clock - t > self.wait_s:
            return True
        return all(latest >= t or i == self._clock or self._silent(i, t) for i, latest in enumerate(self._latest))

    def _drain(self, force: bool = False) -> list[tuple[float, np.ndarray]]:
        out = []
        pending, staleness = self._pending, self.spec.staleness_s
        while pending and (force or self._ready(pending[0][0])):
            t, clock_values = pending.popleft()
            parts: list[float] = []
            for i, times in enumerate(self._times):
                if i == self._clock:
                    parts += clock_values
                    continue
                k = bisect.bisect_right(times, t) - 1
                if k >= 0 and t - times[k] <= staleness:
                    parts += self._values[i][k]
                    continue
                if self.fill_missing:  # degraded mode: the sample goes on without this source
                    self.missing[self._names[i]] += 1
                    parts += self._nan[i]
                    continue
                if k < 0 and self._evicted[i]:
                    self.dropped[f"evicted_{self._names[i]}"] += 1
                elif k < 0 or t - times[k] > staleness:
                    self.dropped["waiting" if not times else f"stale_{self._names[i]}"] += 1
                break
            else:
                out.append((t, np.array(parts, dtype=np.float64)))
        return out
