"""Asynchronous topics to one sample per clock message (the IMU), by header stamps, with staleness limits.

The sample for a clock message stamped t holds, for every other source, its latest reading stamped
at or before t. A clock message waits until every source has reported at or after t (or until the
clock is ``wait_s`` past t: a source that is late by more is taken as silent), so the result
depends on the stamps alone, not on the order in which DDS or a bag delivers the topics: the node
online and replay offline fuse the same samples, even when one topic's messages arrive in a burst
well behind the others' (a busy executor, a bag played fast).
A source's latest reading is held for ``staleness_s`` (a message or a burst lost in transport):
a reading older than that, or a value that is not finite in float32, never enters a sample: the
sample is dropped and the reason counted (``stale_<source>``, ``nonfinite_<source>``; a tick before
a source's first reading, as at a recording's start, is ``before_first_<source>``). The clock is
held the same way: when its messages are lost for at most ``staleness_s``, the ticks it missed are
filled in at its rate with its last values (counted per source in ``held``), so the other
sources' readings of that time still make samples and the step has no gap. A source whose stamps
jump back by more than ``jump_back_s`` (a bag looping, a driver restart, one wild stamp before)
starts its history afresh, so one bad stamp cannot block a sensor for good.
A message stamped more than ``wait_s`` from the clock source's newest stamp, while it ticks on, is
counted per source in ``off_clock`` (with the last such offset): every source must stamp from one
clock, and a sensor on another clock (or a driver that leaves header.stamp 0) otherwise only shows
as samples dropped or without it.
A source's history keeps every reading a waiting or future clock message may still need (those
since the newest one at or before the first waiting clock stamp, less ``jump_back_s``), however
fast the source or long the wait; only a source that floods while the clock is silent is capped (``MAX_HISTORY``), and a
sample that would have needed a reading dropped that way is counted as ``evicted_<source>``.

Degraded mode (``fill_missing``, the node and replay): a source that is stale or silent does not
drop the sample; its channels are NaN (counted per source in ``missing``) and the models that need
it skip the sample (core/streaming.py). A source whose newest reading is more than ``wait_s``
older than a clock stamp is no longer waited for. When the clock source has been silent for
``wait_s`` of a fallback's stamps, the first of the spec's ``clock_fallbacks`` that is still
publishing becomes the clock, from the old clock's last stamp on (its readings since then become
clock ticks, so the step has no gap), until the clock source publishes again (counted as events
``clock_<source>``). Every one of these decisions takes ``wait_s`` of stamps, never less, so a
topic that arrives up to ``wait_s`` behind the others (DDS under load, a bag played fast) gives
the same samples as in-order delivery: online equals replay in degraded mode too.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter, deque
from collections.abc import Sequence

import numpy as np

from .inputs import InputSpec

DEFAULT_WAIT_S = 0.5  # s of stamps a sample waits for a late topic (and a silent one takes to be seen)
RATE_TOLERANCE = 0.2  # the clock's rate by its stamps may differ this much (relative) from sample_rate_hz
MAX_HISTORY = 20000  # readings per source at most (20 s at 1 kHz), for a clock that has gone silent
_F32_MAX = float(np.finfo(np.float32).max)  # the RNN runs in float32: larger values would be inf


class Fuser:
    """Fuses the latest value of each source on the clock source's stamps."""

    def __init__(
        self,
        spec: InputSpec,
        jump_back_s: float = 0.5,
        wait_s: float = DEFAULT_WAIT_S,
        fill_missing: bool = False,
    ) -> None:
        self.spec = spec
        self.jump_back_s = jump_back_s
        self.wait_s = max(wait_s, spec.staleness_s)
        self.fill_missing = fill_missing
        self._names = [s.name for s in spec.sources]
        self._primary = self._names.index(spec.clock)
        # the clock and, in degraded mode, the sources that stand in for it, in order of preference
        self._clocks = [self._primary] + ([self._names.index(n) for n in spec.clock_fallbacks] if fill_missing else [])
        self._sizes = [len(s.channels) for s in spec.sources]
        self._nan = [[math.nan] * n for n in self._sizes]
        self.dropped: Counter[str] = Counter()
        self.missing: Counter[str] = Counter()  # samples given with a source's channels NaN (degraded mode)
        self.held: Counter[str] = Counter()  # ticks filled in with the clock's last values (lost clock messages)
        # messages stamped more than wait_s from the clock source's newest stamp while it ticks on: a
        # sensor on another clock, or one whose driver leaves header.stamp 0; and that offset, the last one
        self.off_clock: Counter[str] = Counter()
        self.off_clock_s: dict[str, float] = {}
        self._intervals: deque[float] = deque(maxlen=256)  # the clock source's last stamp intervals
        self._period = 1.0 / spec.sample_rate_hz
        self.events: Counter[str] = Counter()
        self.reset()

    def reset(self) -> None:
        self._clock = self._primary
        self._times: list[deque[float]] = [deque() for _ in self._names]
        self._values: list[deque[Sequence[float]]] = [deque() for _ in self._names]
        self._evicted = [False] * len(self._names)  # readings a waiting sample may need were dropped
        self._pending: deque[tuple[float, Sequence[float], int]] = deque()  # stamp, values, clock source
        self._newest_clock = -math.inf
        self._first_clock = math.inf
        self._latest = [-math.inf] * len(self._names)  # newest stamp of each source
        self._last_tick: tuple[float, Sequence[float]] | None = None
        self._primary_stamp = -math.inf  # the clock source's last stamp, and that at each source's last message
        self._clock_at = [-math.inf] * len(self._names)

    @property
    def pending(self) -> int:
        return len(self._pending)

    @property
    def newest_clock(self) -> float:
        """The newest clock tick's stamp, whichever source gave it (-inf before the first)."""
        return self._newest_clock

    @property
    def clock(self) -> int:
        """The source whose messages are the clock now (the spec's, or a fallback in degraded mode)."""
        return self._clock

    def _silent(self, i: int, t: float) -> bool:
        """Whether source ``i`` lags clock stamp ``t`` by more than wait_s (or is the clock source
        while a fallback stands in for it)."""
        if i == self._primary and self._clock != self._primary:
            return True
        last = self._latest[i] if self._latest[i] > -math.inf else self._first_clock
        return t - last > self.wait_s

    def _switch_clock(self, source: int, stamp: float) -> list[tuple[float, np.ndarray]]:
        """Degraded mode: whether a message of ``source`` at ``stamp`` moves the clock, judged on
        stamps alone. A source preferred to the clock takes over from the first of its readings the
        clock has not passed; a fallback takes over from a clock silent for wait_s when no source
        preferred to it is publishing. Returns the samples the switch completed."""
        newest = self._newest_clock
        if newest == -math.inf:
            return []
        ranks, current = self._clocks, self._clocks.index(self._clock)
        if source == self._clock:  # the clock's next tick: has a preferred source readings before it?
            for c in ranks[:current]:
                times = self._times[c]
                if times and times[-1] > newest and times[bisect.bisect_right(times, newest)] <= stamp:
                    return self._switch_to(c)
            return []
        if source not in ranks:
            return []
        rank = ranks.index(source)
        if rank < current and stamp <= newest:  # a preferred source back behind the clock: from the next tick on
            return self._switch_to(source)
        silent = stamp - newest > self.wait_s  # the clock, on this source's stamps
        times = self._times[source]  # and this source publishing on, not one wild stamp
        steady = bool(times) and stamp - times[-1] <= self.wait_s
        if silent and steady and all(self._silent(c, stamp) for c in ranks[:rank] if c != self._clock):
            return self._switch_to(source)
        return []

    def _switch_to(self, source: int) -> list[tuple[float, np.ndarray]]:
        """``source`` becomes the clock from the last tick on: its readings since then become ticks (no
        gap); the old clock is an ordinary source again; the ticks waiting wait on as before."""
        since = self._newest_clock
        if self._last_tick is not None:  # the old clock's newest reading serves the samples after the switch
            self._times[self._clock].append(self._last_tick[0])
            self._values[self._clock].append(self._last_tick[1])
        times, values = self._times[source], self._values[source]
        backlog = []  # its readings after the last tick, which the ticks waiting may still need too
        while times and times[-1] > since:
            backlog.append((times.pop(), values.pop(), source))
        backlog.reverse()
        self._clock = source
        self.events[f"clock_{self._names[source]}"] += 1
        self._pending.extend(backlog)
        self._last_tick = backlog[-1][:2] if backlog else None
        if backlog:
            self._newest_clock = backlog[-1][0]
        return self._drain()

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
        self._check_clock(source, stamp)
        released = self._switch_clock(source, stamp) if len(self._clocks) > 1 else []
        if source == self._clock:
            if self.fill_missing and stamp <= self._newest_clock:  # a clock back behind the ticks a fallback gave
                self.dropped[f"behind_clock_{self._names[source]}"] += 1
                return released
            self._hold_clock(source, stamp)
            self._pending.append((stamp, values, source))
            self._latest[source] = max(self._latest[source], stamp)
            self._last_tick = (stamp, values)
            self._newest_clock = max(self._newest_clock, stamp)
            self._first_clock = min(self._first_clock, stamp)
        else:
            times = self._times[source]
            if times and stamp < times[-1] - self.jump_back_s:
                self.events[f"time_jump_back_{self._names[source]}"] += 1  # the readings before are void
                times.clear()
                self._evicted[source] = False
                self._values[source].clear()
                self._latest[source] = -math.inf  # its wild stamp says nothing of what it has sent
            elif times and stamp <= times[-1]:
                self.dropped[f"out_of_order_{self._names[source]}"] += 1
                return released
            times.append(stamp)
            self._values[source].append(values)
            self._latest[source] = max(self._latest[source], stamp)
            self._prune(source)
        return released + self._drain()

    def _check_clock(self, source: int, stamp: float) -> None:
        """Count a message of another source stamped more than wait_s from the clock source's newest
        stamp (the spec's clock, not a fallback standing in for it), when that clock has ticked since
        the source's last message: a silent clock says nothing of the others' stamps."""
        if source == self._primary:
            if 0.0 < stamp - self._primary_stamp < 1.0:  # a gap of a second or more says nothing of the rate
                self._intervals.append(stamp - self._primary_stamp)
            self._primary_stamp = stamp
            return
        newest = self._primary_stamp
        if newest != self._clock_at[source]:
            self._clock_at[source] = newest
            if abs(stamp - newest) > self.wait_s and newest > -math.inf:
                self.off_clock[self._names[source]] += 1
                self.off_clock_s[self._names[source]] = stamp - newest

    def off_clock_problem(self, source: str, topics: dict[str, str]) -> str:
        """A source counted in ``off_clock`` said for a person: its topic, its last offset, the clock
        source's topic (``topics``: source name -> topic, as the caller names them)."""
        return f"{topics[source]} stamped {self.off_clock_s[source]:+.3f} s from {topics[self.spec.clock]}'s stamps"

    def clock_rate_hz(self) -> float | None:
        """The clock source's rate by its stamps: 1 / the median of its last 256 intervals (robust to
        lost messages); None before 16."""
        if len(self._intervals) < 16:
            return None
        return 1.0 / float(np.median(self._intervals))

    def rate_mismatch(self) -> float | None:
        """The clock source's rate when it differs from the spec's sample_rate_hz by more than
        RATE_TOLERANCE: the front-end's window and the model's features assume that rate (an IMU set
        to another rate than in the training data; the fusion fills a slower clock's gaps with held
        ticks, so nothing else shows it)."""
        rate = self.clock_rate_hz()
        if rate is None or abs(rate / self.spec.sample_rate_hz - 1.0) <= RATE_TOLERANCE:
            return None
        return rate

    def rate_problem(self, clock_topic: str) -> str | None:
        """:meth:`rate_mismatch` said for a person, naming the clock's topic; None when the rate fits."""
        rate = self.rate_mismatch()
        if rate is None:
            return None
        return (
            f"{clock_topic} ticks at {rate:.1f} Hz by its header stamps, not at the {self.spec.sample_rate_hz:g} Hz "
            "of the robot file's sample_rate_hz (the rate a model's features assume)"
        )

    def holds(self, gap: float) -> bool:
        """Whether the clock's ticks missed over ``gap`` seconds between two of its messages are
        filled in (at most staleness_s of them, give or take half a tick)."""
        return gap <= self.spec.staleness_s + 0.5 * self._period

    def _hold_clock(self, source: int, stamp: float) -> None:
        """Fill the ticks the clock missed since its last one, if they span at most staleness_s, with
        its last values, evenly spaced at about its rate."""
        if self._last_tick is None:
            return
        last, values = self._last_tick
        gap = stamp - last
        if not 1.5 * self._period < gap or not self.holds(gap):
            return
        n = round(gap / self._period) - 1
        for k in range(1, n + 1):
            self._pending.append((last + k * gap / (n + 1), values, source))
        self.held[self._names[source]] += n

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

    def _ready(self, t: float, clock: int) -> bool:
        """Every source but the tick's has reported at or after t (or, in degraded mode, is silent),
        or the clock is wait_s past t."""
        if self._newest_clock - t > self.wait_s:
            return True
        fill = self.fill_missing  # only degraded mode stops waiting for a silent source
        return all(latest >= t or i == clock or (fill and self._silent(i, t)) for i, latest in enumerate(self._latest))

    def _drain(self) -> list[tuple[float, np.ndarray]]:
        out = []
        pending, staleness = self._pending, self.spec.staleness_s
        while pending and self._ready(pending[0][0], pending[0][2]):
            t, clock_values, clock = pending.popleft()
            parts: list[float] = []
            for i, times in enumerate(self._times):
                if i == clock:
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
                elif k < 0:  # no reading at or before the tick: a recording's start, not a stale sensor
                    self.dropped[f"before_first_{self._names[i]}"] += 1
                else:
                    self.dropped[f"stale_{self._names[i]}"] += 1
                break
            else:
                out.append((t, np.array(parts, dtype=np.float64)))
        return out
