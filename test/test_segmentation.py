from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from terrain_classifier.core.fusion import Fuser
from terrain_classifier.core.robots import load_robot, robot_spec
from terrain_classifier.core.segmentation import ContactSegmenter, FixedSegmenter, SegmentationConfig, StepCutter
from terrain_classifier.data.simulate import SPEEDS, TERRAINS, simulate


def _feed(rec, cutter: StepCutter):
    """Messages of a recording in arrival order, as the node would get them."""
    spec = cutter.spec
    events = []
    for i, s in enumerate(spec.sources):
        if s.name == "imu":
            events += [(t, i, list(v)) for t, v in zip(rec.imu_t, rec.imu)]
        else:
            events += [(t, i, list(v)) for t, v in zip(rec.foot_t[s.name], rec.foot[s.name])]
    events.sort(key=lambda e: e[0])
    closed = []
    for t, i, v in events:
        closed += [c for c, _ in cutter.push(i, t, v) if c is not None]
    return closed


@pytest.mark.parametrize("speed", sorted(SPEEDS))
def test_contact_segmentation_matches_ground_truth(speed: int) -> None:
    terrains = list(TERRAINS)
    rec = simulate(terrains, speed=speed, seed=10 + speed)
    closed = _feed(rec, StepCutter(robot_spec("dyret"), SegmentationConfig()))
    assert all(c.ok for c in closed)
    starts = np.array([c.start for c in closed])
    truth = rec.step_t
    assert len(starts) == len(truth)
    delay = starts - truth
    # detection lags the physical touchdown by the loading time to the threshold, never leads it
    assert (delay >= 0).all() and (delay < 0.25).all(), delay
    assert closed[-1].end == pytest.approx(rec.end_t, abs=0.25)


def test_too_short_and_too_long_steps_are_skipped() -> None:
    cfg = SegmentationConfig(min_duration_s=1.0, max_duration_s=3.0, min_swing_s=0.05)
    seg = ContactSegmenter(cfg)
    out = []

    def run(t0: float, t1: float, force: float) -> None:
        for t in np.arange(t0, t1, 0.01):
            c, _ = seg.update(float(t), force)
            if c is not None:
                out.append(c)

    run(0.0, 0.2, 0.0)
    run(0.2, 0.5, 30.0)  # touchdown at 0.2
    run(0.5, 0.7, 0.0)
    run(0.7, 0.9, 30.0)  # touchdown 0.5 s later: too short
    run(0.9, 1.5, 0.0)
    run(1.5, 2.0, 30.0)  # 0.8 s: too short again
    run(2.0, 6.0, 0.0)  # nothing for 4 s: too long
    assert [c.skipped for c in out] == ["too_short", "too_short", "too_long"]


def test_fixed_segmenter_windows() -> None:
    seg = FixedSegmenter(SegmentationConfig(mode="fixed", period_s=1.0))
    ends = [c for t in np.arange(0, 5.001, 0.01) if (c := seg.update(float(t), 0.0)[0]) is not None]
    assert len(ends) == 5 and all(abs(e.end - e.start - 1.0) < 0.011 for e in ends)


def test_fusion_channel_order_and_staleness() -> None:
    spec = dataclasses.replace(robot_spec("dyret"), staleness_s=0.05)  # dyret's own holds 0.5 s
    assert len(spec.channels) == 22 and spec.channels[:3] == ("fl_force_x", "fl_force_y", "fl_force_z")
    assert spec.channels[12:] == spec.subsets["imu"]
    f = Fuser(spec)
    assert f.push(4, 1.0, [0.0] * 10) == [] and f.pending == 1  # the IMU waits for the feet
    for i in range(4):
        f.push(i, 0.995, [float(i), 1.0 + i, 2.0 + i])
    assert f.pending == 1
    out = []
    for i in range(4):  # feet report after t=1.0: the sample at 1.0 takes their readings at 0.995
        out += f.push(i, 1.005, [9.0, 9.0, 9.0])
    assert len(out) == 1 and out[0][0] == 1.0 and f.pending == 0
    np.testing.assert_array_equal(out[0][1][:12], [0, 1, 2, 1, 2, 3, 2, 3, 4, 3, 4, 5])
    np.testing.assert_array_equal(out[0][1][12:], np.zeros(10))
    # the feet go silent: the IMU sample waits (wait_s, 0.5 s of stamps), then is dropped as stale
    assert f.push(4, 1.1, list(np.arange(10.0))) == []
    assert f.push(4, 1.5, list(np.arange(10.0))) == [] and f.pending == 2 and not f.dropped
    assert f.push(4, 1.61, list(np.arange(10.0))) == [] and f.dropped["stale_fl"] == 1 and f.pending == 2
    assert f.push(0, 1.21, [float("nan")] * 3) == [] and f.dropped["nonfinite_fl"] == 1
    # a tick before a source's first reading (a recording's start) is not a stale source
    g = Fuser(spec)
    assert g.push(4, 1.0, [0.0] * 10) == [] and g.push(4, 1.01, [0.0] * 10) == []
    assert sum((g.push(i, 1.005, [1.0, 2.0, 3.0]) for i in range(4)), []) == []
    assert g.dropped == {"before_first_fl": 1} and g.pending == 1  # the tick at 1.01 waits for the feet


@pytest.mark.parametrize("degraded", [False, True], ids=["training", "degraded"])
def test_messages_lost_for_less_than_the_staleness_are_held_not_a_gap(degraded: bool) -> None:
    """Best-effort transport loses messages in bursts. A burst of the clock's (the IMU's) messages
    up to staleness_s is filled in at its rate with its last values, so the feet's readings of that
    time still make samples and the step is not skipped for a gap; a foot's burst is held the same
    way. A longer loss is a gap (or, in degraded mode, a fallback clock) as before."""
    spec = robot_spec("dyret")
    assert spec.staleness_s == 0.5
    msgs = _messages(simulate(["grass"] * 3, speed=5, seed=8))
    t0 = msgs[0][0]
    whole = Fuser(spec, fill_missing=degraded)
    n_whole = len([s for m in msgs for s in whole.push(m[1], m[0], m[2])])

    def lose(source: int, start: float, length: float) -> int:
        kept = [m for m in msgs if not (m[1] == source and t0 + start <= m[0] < t0 + start + length)]
        lost, msgs[:] = len(msgs) - len(kept), kept
        return lost

    lost = lose(4, 3.0, 0.3) + lose(4, 7.0, 0.45)  # IMU messages, inside steps
    lose(1, 5.0, 0.4)  # fr's
    fuser = Fuser(spec, fill_missing=degraded)
    ticks = [t for m in msgs for t, _ in fuser.push(m[1], m[0], m[2])]
    assert fuser.held["imu"] == lost > 60 and max(np.diff(ticks)) < 0.015  # every tick there: no gap
    assert len(ticks) == n_whole and fuser.missing == whole.missing and fuser.dropped == whole.dropped  # fr held
    cutter = StepCutter(spec, SegmentationConfig(), fill_missing=degraded, silent_after_s=0.1)
    closed = [c for t, i, v in msgs for c, _ in cutter.push(i, t, v) if c is not None]
    assert len(closed) == 3 and all(c.ok for c in closed) and "missed_imu" not in cutter.dropped
    # a burst longer than the hold: a gap that skips its step (training) or the feet stand in as
    # the clock (degraded mode)
    lost = lose(4, 11.0, 0.8)
    cutter = StepCutter(spec, SegmentationConfig(), fill_missing=degraded, silent_after_s=0.1)
    closed = [c for t, i, v in msgs for c, _ in cutter.push(i, t, v) if c is not None]
    if degraded:
        assert all(c.ok for c in closed) and cutter.events["clock_fl"] == 1
    else:
        assert [c.skipped for c in closed].count("gap") == 1 and cutter.dropped["missed_imu"] == lost


def test_a_step_with_every_source_lost_beyond_the_hold_is_cut_up_to_the_robots_max_gap() -> None:
    """A stalled reader loses every source at once. DyRET's robot file lets a step keep a hole of up
    to max_gap_s (1 s) of no samples at all (beyond the 0.5 s hold), so it is still classified; a
    longer one skips the step as a gap, counted."""
    robot = load_robot("dyret")
    seg = SegmentationConfig(**robot.segmentation)
    assert seg.max_gap_s == 1.0 and robot.spec.staleness_s == 0.5
    msgs = _messages(simulate(["grass"] * 4, speed=5, seed=8))
    t0 = msgs[0][0]

    def steps(hole: float) -> tuple[list, StepCutter]:
        kept = [m for m in msgs if not (t0 + 5.0 <= m[0] < t0 + 5.0 + hole)]
        cutter = StepCutter(robot.spec, seg)
        return [c for t, i, v in kept for c, _ in cutter.push(i, t, v) if c is not None], cutter

    whole, _ = steps(0.0)
    held, cutter = steps(0.8)
    assert [(c.start, c.end, c.ok) for c in held] == [(c.start, c.end, c.ok) for c in whole]
    assert cutter.dropped["missed_imu"] == 80 and not cutter.fuser.held
    longer, cutter = steps(1.2)
    assert [c.skipped for c in longer].count("gap") == 1 and cutter.skipped["gap"] == 1
    assert len([c for c in longer if c.ok]) == len([c for c in whole if c.ok]) - 1


@pytest.mark.parametrize("scale", [1.0, 10.0], ids=["late-by-30ms", "late-by-300ms"])
def test_fusion_does_not_depend_on_arrival_order(scale: float) -> None:
    spec = robot_spec("dyret")
    rec = simulate(["grass"] * 2, speed=5, seed=8)
    msgs = [(t, 4, list(v)) for t, v in zip(rec.imu_t, rec.imu)]
    for i, foot in enumerate(("fl", "fr", "br", "bl")):
        msgs += [(t, i, list(v)) for t, v in zip(rec.foot_t[foot], rec.foot[foot])]
    msgs.sort(key=lambda m: m[0])
    delay = [0.03, 0.012, 0.0, 0.021, 0.0]  # feet arriving late, each topic still in order
    shuffled = sorted(msgs, key=lambda m: m[0] + scale * delay[m[1]])
    a, b = Fuser(spec), Fuser(spec)
    out_a = [s for t, i, v in msgs for s in a.push(i, t, v)]
    out_b = [s for t, i, v in shuffled for s in b.push(i, t, v)]
    assert len(out_a) == len(out_b) > 0.95 * len(rec.imu_t)
    for (ta, sa), (tb, sb) in zip(out_a, out_b):
        assert ta == tb
        np.testing.assert_array_equal(sa, sb)


def _messages(rec, dead: int | None = None, span: tuple[float, float] = (2.0, 5.0)) -> list:
    """(stamp, source, values) of a recording in stamp order; source ``dead`` silent over ``span``
    seconds after the first message."""
    msgs = [(t, 4, list(v)) for t, v in zip(rec.imu_t, rec.imu)]
    for i, foot in enumerate(("fl", "fr", "br", "bl")):
        msgs += [(t, i, list(v)) for t, v in zip(rec.foot_t[foot], rec.foot[foot])]
    msgs.sort(key=lambda m: m[0])
    t0 = msgs[0][0]
    return [m for m in msgs if m[1] != dead or not (t0 + span[0] < m[0] < t0 + span[1])]


def _cut(msgs: list) -> tuple[list, list]:
    """Degraded-mode cutting, as the node runs it: the steps closed and every fused sample."""
    cutter = StepCutter(robot_spec("dyret"), SegmentationConfig(), fill_missing=True, silent_after_s=0.1)
    steps, samples = [], []
    for t, i, v in msgs:
        for closed, sample in cutter.push(i, t, v):
            steps += [closed] if closed is not None else []
            samples += [sample] if sample is not None else []
    return steps, samples


DELAYS = {"imu-late-60ms": [0, 0, 0, 0, 0.06], "imu-late-300ms": [0, 0, 0, 0, 0.3], "feet-late": [0.2, 0, 0.1, 0.03, 0]}


@pytest.mark.parametrize("delay", list(DELAYS.values()), ids=list(DELAYS))
@pytest.mark.parametrize("dead", [None, 4, 1], ids=["healthy", "imu-dead", "fr-dead"])
def test_degraded_fusion_does_not_depend_on_arrival_order(delay: list[float], dead: int | None) -> None:
    """In degraded mode (the node's default) a topic arriving up to wait_s (0.5 s of stamps) behind the
    others gives the samples and steps of in-order delivery: no clock switch and no source taken as
    silent for a lag (an IMU 60 ms late made the clock hop between feet and IMU, 1,299 samples from
    1,044); a dead source, the clock included, switches the same way in both orders."""
    rec = simulate(["grass"] * 4, speed=5, seed=8)
    msgs = _messages(rec, dead)
    shuffled = sorted(msgs, key=lambda m: m[0] + delay[m[1]])
    spec = robot_spec("dyret")
    a, b = Fuser(spec, fill_missing=True), Fuser(spec, fill_missing=True)
    out_a = [s for t, i, v in msgs for s in a.push(i, t, v)]
    out_b = [s for t, i, v in shuffled for s in b.push(i, t, v)]
    ticks_a, ticks_b = [t for t, _ in out_a], [t for t, _ in out_b]
    steps_a, steps_b = _cut(msgs)[0], _cut(shuffled)[0]
    assert len(steps_a) >= 3 and a.events == b.events  # steps; the same clock switches
    assert not a.off_clock and not b.off_clock  # a lag inside wait_s, or a dead clock, is no other clock
    if dead == 4:
        assert a.events["clock_fl"] == 1 and a.events["clock_imu"] == 1
    assert max(np.diff(ticks_b)) < 0.015  # no gap in the samples (100 Hz), whatever the order
    if dead is None or delay[dead] == 0:
        assert ticks_a == ticks_b  # the same samples, to the bit
        for (_, sa), (_, sb) in zip(out_a, out_b):
            np.testing.assert_array_equal(sa, sb)
        assert [(s.start, s.end, s.skipped) for s in steps_a] == [(s.start, s.end, s.skipped) for s in steps_b]
    else:  # a source coming back late is the one case a lag shows in: for as long as the lag
        assert abs(len(ticks_a) - len(ticks_b)) <= 1
        assert sum(b.missing.values()) - sum(a.missing.values()) <= 100 * delay[dead] + 1
        assert len(steps_a) == len(steps_b)
        for x, y in zip(steps_a, steps_b):
            assert abs(x.start - y.start) <= delay[dead] and abs(x.end - y.end) <= delay[dead]


@pytest.mark.parametrize("offset", [1000.0, -2.0])
def test_a_source_on_another_clock_is_counted_with_its_offset(offset: float) -> None:
    """An IMU stamping from another clock than the feet (a driver on device time, or one that
    leaves header.stamp 0) fuses nothing useful and otherwise shows only as samples without the
    feet: every foot message is counted in off_clock, with the offset from the IMU's stamps."""
    rec = simulate(["grass"] * 2, speed=5, seed=8)
    msgs = [(t + offset if i == 4 else t, i, v) for t, i, v in _messages(rec)]
    msgs.sort(key=lambda m: m[0] - (offset if m[1] == 4 else 0.0))  # arrival order: as recorded
    f = Fuser(robot_spec("dyret"), fill_missing=True)
    for t, i, v in msgs:
        f.push(i, t, v)
    feet = {name: sum(1 for _, i, _ in msgs if i == k) for k, name in enumerate(("fl", "fr", "br", "bl"))}
    assert set(f.off_clock) == set(feet)
    for name, n in feet.items():
        assert 0.6 * n <= f.off_clock[name] <= n  # those after an IMU tick (the IMU at 100 Hz, the feet faster)
        assert abs(f.off_clock_s[name] + offset) < 0.02
    assert sum(f.missing.values()) > 0.9 * len(rec.imu_t)  # what it showed as before: the feet or the IMU missing


@pytest.mark.parametrize(("keep_every", "lost", "expected"), [(1, 0.0, None), (1, 0.3, None), (2, 0.0, 50.0)])
def test_a_clock_at_another_rate_than_the_spec_is_named(keep_every: int, lost: float, expected: float | None) -> None:
    """The IMU at half the robot file's 100 Hz is said (the fusion fills its gaps with held ticks, so
    nothing else showed it, and the front-end's features assume 100 Hz); 30 % of its messages lost
    at random is not (the rate is the median interval's)."""
    rec = simulate(["grass"] * 2, speed=5, seed=8)
    rng = np.random.default_rng(0)
    imu = [m for m in _messages(rec) if m[1] == 4][::keep_every]
    msgs = sorted([m for m in _messages(rec) if m[1] != 4] + [m for m in imu if rng.random() >= lost])
    f = Fuser(robot_spec("dyret"), fill_missing=True)
    for t, i, v in msgs:
        f.push(i, t, v)
    assert abs(f.clock_rate_hz() / (100.0 / keep_every) - 1.0) < 0.05  # the simulated IMU's stamps jitter
    if expected is None:
        assert f.rate_mismatch() is None and f.rate_problem("/imu") is None
    else:
        assert abs(f.rate_mismatch() - expected) < 1.0
        assert re.match(
            r"/imu ticks at (49\.9|50\.0) Hz by its header stamps, not at the 100 Hz", f.rate_problem("/imu")
        )


def test_time_jump_back_resets() -> None:
    spec = robot_spec("dyret")
    cutter = StepCutter(spec, SegmentationConfig())
    rec = simulate(["concrete"] * 2, speed=5, seed=7)
    first = _feed(rec, cutter)
    second = _feed(rec, cutter)  # the same recording again: stamps jump back
    assert cutter.events["time_jump_back"] == 1
    assert [c.ok for c in first] == [True, True]
    assert sum(c.ok for c in second) == 2


def test_a_fast_source_and_a_long_wait_lose_no_sample() -> None:
    """A foot at 1 kHz while the IMU's messages arrive 0.4 s of stamps late: every IMU sample still
    finds its foot readings (a fixed 64-reading history lost them as 'stale'); a foot that floods
    while the IMU is silent is capped, and a sample that needed an evicted reading is counted."""
    from terrain_classifier.core.fusion import MAX_HISTORY

    spec = robot_spec("dyret")
    f = Fuser(spec)
    imu_t = np.arange(0.0, 2.0, 0.01)
    foot_t = np.arange(0.0, 2.0, 0.001)
    events = [(t, 4, [0.0] * 10) for t in imu_t] + [(t, i, [1.0, 2.0, 3.0]) for t in foot_t for i in range(4)]
    events.sort(key=lambda e: e[0] + (0.4 if e[1] == 4 else 0.0))  # the IMU arrives 0.4 s late
    out = [s for t, i, v in events for s in f.push(i, t, v)]
    out += [s for t in (2.5, 3.0) for s in f.push(4, t, [0.0] * 10)]  # later IMU messages flush the rest
    assert len([s for s in out if s[0] < 2.0]) == len(imu_t) and not f.dropped
    assert max(len(h) for h in f._times) < 1000  # history pruned by time, not by count
    g = Fuser(spec)
    g.push(4, 0.0, [0.0] * 10)  # one IMU sample waiting, then the IMU goes silent while fl floods
    for k in range(MAX_HISTORY + 10):
        g.push(0, 0.0005 * k, [1.0, 2.0, 3.0])
    assert len(g._times[0]) == MAX_HISTORY
    for i in range(1, 4):
        g.push(i, 0.001, [1.0, 2.0, 3.0])
    assert g.dropped["evicted_fl"] == 1
