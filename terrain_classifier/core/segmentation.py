"""Online, causal step segmentation: contact-based (touchdown of a reference foot) or fixed period.

A step is the time from one touchdown of the reference foot to the next. Touchdown is a rising
crossing of ``on_threshold`` by the foot's normal force, re-armed only once the force has stayed
below ``off_threshold`` for ``min_swing_s`` (hysteresis and debounce, so impact ringing is no
touchdown). The touchdown sample opens the next step. Steps shorter than ``min_duration_s`` or
longer than ``max_duration_s`` are closed as skipped, with the reason.

:class:`StepCutter` puts fusion and segmentation together; the node, replay and the training
datasets all cut steps with it, so a step seen in training is cut exactly as the node cuts it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Annotated, Any, Literal

import numpy as np
from annotated_types import Ge, Gt, Le

from .fusion import DEFAULT_WAIT_S, Fuser
from .inputs import InputSpec
from .schema import CHECKED

MAX_STEP_S = 600.0  # s: the longest step or window a segmentation may cut


@dataclass(frozen=True)
class SegmentationConfig:
    """How steps are cut, online and offline alike (the field types and bounds are what the
    experiment config checks; __post_init__ checks the relations between fields)."""

    __pydantic_config__ = CHECKED  # unknown keys, NaN and infinities are errors when a file is read

    # (every length is at most MAX_STEP_S: above that it is no gait step, and its buffer would be large)
    mode: Literal["contact", "fixed"] = "contact"  # contact: a step per touchdown of a reference foot; fixed: windows
    channel: str = "fl_force_z"  # contact mode: the reference foot's normal force channel
    on_threshold: float = 15.0  # contact mode: touchdown when the force rises above this
    off_threshold: float = 6.0  # contact mode: ...after it stayed below this for min_swing_s (hysteresis)
    min_duration_s: Annotated[float, Gt(0), Le(MAX_STEP_S)] = 1.5  # shorter steps are skipped (counted)
    max_duration_s: Annotated[float, Gt(0), Le(MAX_STEP_S)] = 12.0  # longer steps are skipped (counted)
    period_s: Annotated[float, Gt(0), Le(MAX_STEP_S)] = 2.0  # fixed mode: window length
    # a longer gap between samples inside a step skips the step
    max_gap_s: Annotated[float, Gt(0), Le(MAX_STEP_S)] = 0.1
    # the foot must stay below off_threshold this long to re-arm
    min_swing_s: Annotated[float, Ge(0), Le(MAX_STEP_S)] = 0.1
    # degraded mode: the reference channels in order while ``channel``'s source is silent
    fallback_channels: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.mode not in ("contact", "fixed"):
            raise ValueError(f"segmentation mode must be 'contact' or 'fixed', not {self.mode!r}")
        if self.mode == "contact" and self.off_threshold >= self.on_threshold:
            raise ValueError("segmentation off_threshold must be below on_threshold (hysteresis)")
        if not 0 < self.min_duration_s < self.max_duration_s:
            raise ValueError("segmentation needs 0 < min_duration_s < max_duration_s")
        if self.period_s <= 0 or self.max_gap_s <= 0:
            raise ValueError("segmentation period_s and max_gap_s must be positive")

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "fallback_channels": list(self.fallback_channels)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SegmentationConfig:
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown segmentation settings {sorted(unknown)}; known: {sorted(known)}")
        return cls(**{**d, "fallback_channels": tuple(d.get("fallback_channels", ()))})


@dataclass(frozen=True)
class StepEnd:
    """A closed step: its start and end times, and why it was skipped ('' when it is usable)."""

    start: float
    end: float
    skipped: str = ""

    @property
    def ok(self) -> bool:
        return not self.skipped


class ContactSegmenter:
    def __init__(self, cfg: SegmentationConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self._armed = False  # becomes True once the foot has been seen off the ground long enough
        self._below_since: float | None = None
        self._start: float | None = None

    @property
    def start(self) -> float | None:
        return self._start

    def update(self, t: float, force: float) -> tuple[StepEnd | None, bool]:
        """Advance by one sample; return the step closed before it (if any) and whether it is in a step."""
        cfg = self.cfg
        closed = None
        touchdown = False
        if force < cfg.off_threshold:
            if self._below_since is None:
                self._below_since = t
            if t - self._below_since >= cfg.min_swing_s - 1e-9:
                self._armed = True
        else:
            self._below_since = None
        if self._armed and force > cfg.on_threshold:
            self._armed = False
            touchdown = True
        if touchdown:
            if self._start is not None:
                dur = t - self._start
                closed = StepEnd(self._start, t, "too_short" if dur < cfg.min_duration_s else "")
            self._start = t
        elif self._start is not None and t - self._start > cfg.max_duration_s:
            closed = StepEnd(self._start, t, "too_long")
            self._start = None
        return closed, self._start is not None


class FixedSegmenter:
    """Back-to-back windows of ``period_s``, for robots without a contact signal (wheels)."""

    def __init__(self, cfg: SegmentationConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self._start: float | None = None

    @property
    def start(self) -> float | None:
        return self._start

    def update(self, t: float, _force: float) -> tuple[StepEnd | None, bool]:
        closed = None
        if self._start is None:
            self._start = t
        elif t - self._start >= self.cfg.period_s - 1e-9:
            closed = StepEnd(self._start, t)
            self._start = t
        return closed, True


def make_segmenter(cfg: SegmentationConfig) -> ContactSegmenter | FixedSegmenter:
    return ContactSegmenter(cfg) if cfg.mode == "contact" else FixedSegmenter(cfg)


class StepCutter:
    """Messages in, steps out: fusion, segmentation, time jumps and gaps, with counted skips.

    A clock stamp that goes back in time (a bag looping, a sim-time reset) closes the open step as
    skipped and starts afresh.
    """

    def __init__(
        self,
        spec: InputSpec,
        seg: SegmentationConfig,
        jump_back_s: float = 0.5,
        fill_missing: bool = False,
        silent_after_s: float = math.inf,
        wait_s: float = DEFAULT_WAIT_S,
    ) -> None:
        """``fill_missing``, ``silent_after_s``: degraded mode (core/fusion.py); the contact reference
        then falls back to ``seg.fallback_channels`` in order while its own source is missing."""
        refs = (seg.channel, *seg.fallback_channels) if seg.mode == "contact" else ()
        missing = [c for c in refs if c not in spec.channels]
        if missing:
            raise ValueError(f"segmentation channels {missing} are not in the input spec")
        self.spec = spec
        self.seg_cfg = seg
        self.fuser = Fuser(spec, jump_back_s, wait_s, fill_missing=fill_missing)
        self._silent_after_s = silent_after_s
        self.segmenter = make_segmenter(seg)
        self._refs = [spec.channels.index(c) for c in (refs if fill_missing else refs[:1])] or [0]
        self._jump_back = jump_back_s
        self.events = self.fuser.events  # time jumps, the fuser's per source and the clock's
        self.skipped: Counter[str] = Counter()
        self._reset_state()

    def _reset_state(self) -> None:
        self.fuser.reset()
        self.segmenter.reset()
        self._last_sample_t: float | None = None
        self._ref_missing_since: float | None = None
        self._open_start: float | None = None
        self._gap = False

    def reset(self) -> StepEnd | None:
        """Drop all state; the open step (if any) is returned as skipped ('reset')."""
        closed = None
        if self._open_start is not None and self._last_sample_t is not None:
            closed = StepEnd(self._open_start, self._last_sample_t, "reset")
            self.skipped["reset"] += 1
        self._reset_state()
        return closed

    @property
    def last_t(self) -> float:
        """Stamp of the last fused sample (NaN before the first)."""
        return math.nan if self._last_sample_t is None else self._last_sample_t

    @property
    def dropped(self) -> Counter[str]:
        return self.fuser.dropped

    def push(
        self, source: int, stamp: float, values: Sequence[float]
    ) -> list[tuple[StepEnd | None, np.ndarray | None]]:
        """Take one message; return ``(closed, sample)`` for each fused sample it completed.

        ``closed`` is the step that ended just before that sample (or None); ``sample`` is the fused
        sample if it belongs to the open step (or None). A time jump back yields ``(skipped, None)``.
        """
        out: list[tuple[StepEnd | None, np.ndarray | None]] = []
        if source == self.fuser.clock and math.isfinite(stamp):  # the fuser drops and counts the others
            last = self.fuser.newest_clock  # the newest tick, whichever source gave it (degraded mode)
            if stamp < last - self._jump_back:
                self.events["time_jump_back"] += 1
                jumped = self.reset()
                if jumped is not None:
                    out.append((jumped, None))
            elif stamp <= last:
                self.fuser.dropped["out_of_order"] += 1
                return out
            elif last > -math.inf:
                # clock messages that never arrived (lost in transport, a full queue, a sensor hiccup)
                missed = round((stamp - last) * self.spec.sample_rate_hz) - 1
                held = self.fuser.holds(stamp - last)  # the fuser fills them in
                if 0 < missed < 10 * self.spec.sample_rate_hz and not held:  # longer: a pause, not lost messages
                    self.fuser.dropped[f"missed_{self.spec.clock}"] += missed
        for t, sample in self.fuser.push(source, stamp, values):
            out.append(self._segment(t, sample))
        return out

    def _segment(self, t: float, sample: np.ndarray) -> tuple[StepEnd | None, np.ndarray | None]:
        if self._last_sample_t is not None and t - self._last_sample_t > self.seg_cfg.max_gap_s:
            self._gap = True
        self._last_sample_t = t
        force = float(sample[self._refs[0]])
        if math.isnan(force):  # degraded mode: the reference's source is missing
            if self._ref_missing_since is None:
                self._ref_missing_since = t
            if t - self._ref_missing_since <= self._silent_after_s:  # a moment: as if the sample were not there
                return None, (sample if self._open_start is not None else None)
            force = next((float(sample[r]) for r in self._refs[1:] if not math.isnan(sample[r])), math.nan)
        else:
            self._ref_missing_since = None
        closed, in_step = self.segmenter.update(t, force)
        if closed is not None:
            if closed.ok and self._gap:
                closed = StepEnd(closed.start, closed.end, "gap")
            if closed.skipped:
                self.skipped[closed.skipped] += 1
        start = self.segmenter.start if in_step else None
        if start == t:  # a step opens at this sample: earlier gaps are not its own
            self._gap = False
        self._open_start = start
        return closed, (sample if in_step else None)
