"""Property tests: malformed message values thrown at the core never crash it or publish NaN."""

from __future__ import annotations

import math

import numpy as np
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from terrain_classifier.core.netconfig import NetConfig
from terrain_classifier.core.robots import robot_spec
from terrain_classifier.core.segmentation import SegmentationConfig
from terrain_classifier.core.streaming import NO_MODEL, StepClassifier
from terrain_classifier.learning.network import TerrainModel, TerrainRNN

SPEC = robot_spec("dyret")
SOURCE_SIZES = [len(s.channels) for s in SPEC.sources]


def _model() -> TerrainModel:
    torch.manual_seed(0)
    net = TerrainRNN(len(SPEC.channels), 3, NetConfig(hidden=8, fc=4))
    seg = SegmentationConfig(min_duration_s=0.05, max_duration_s=2.0, min_swing_s=0.0)
    return TerrainModel(net, ["a", "b", "c"], SPEC, SPEC.channels, seg)


MODEL = _model()

weird = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),  # NaN, +-inf, subnormals, +-1.8e308
    st.floats(-100.0, 100.0),  # plausible values, so steps do open and close
    st.sampled_from([0.0, 15.5, 40.0, 1e30, -1e30]),
)


@st.composite
def message(draw: st.DrawFn, t0: float) -> tuple[int, float, list[float]]:
    source = draw(st.integers(0, len(SOURCE_SIZES) - 1))
    stamp = draw(
        st.one_of(
            st.floats(t0, t0 + 30.0),  # in range, any order
            st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, 1e18]),  # broken stamps
        )
    )
    values = draw(st.lists(weird, min_size=SOURCE_SIZES[source], max_size=SOURCE_SIZES[source]))
    return source, stamp, values


@st.composite
def stream(draw: st.DrawFn) -> tuple[list[tuple[int, float, list[float]]], int]:
    """A plausible 100 Hz stream (so steps happen) with malformed messages mixed into its first
    part; returns the messages and the index after the last malformed one."""
    msgs: list[tuple[int, float, list[float]]] = []
    clean_from = 0
    t = 1000.0
    n_bad_part = draw(st.integers(0, 200))
    for k in range(n_bad_part + draw(st.integers(0, 300))):
        if k < n_bad_part and draw(st.integers(0, 9)) == 0:
            msgs.append(draw(message(1000.0)))
            clean_from = len(msgs)
            continue
        t += 0.01
        force = 40.0 if (k // 25) % 2 == 0 else 0.0  # the reference foot touches down every 0.5 s
        for source, size in enumerate(SOURCE_SIZES):
            values = [force] * size if source < 4 else [0.1] * size
            msgs.append((source, t, values))
    return msgs, clean_from


def _check(results: list, pipeline: StepClassifier) -> None:
    for r in results:
        if r.ok:
            p = np.array(list(r.probabilities.values()))
            assert np.isfinite(p).all() and math.isfinite(r.probability)
            assert abs(p.sum() - 1.0) < 1e-4 and 0.0 <= r.probability <= 1.0
            # a class, or (degraded mode, a source missing and no fallback in the file) 'unknown'
            assert r.label in MODEL.classes or (r.label == "unknown" and r.model == NO_MODEL)
            assert r.samples > 0
            assert math.isfinite(r.start) and math.isfinite(r.end) and r.end >= r.start


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stream())
def test_malformed_streams_never_crash_or_publish_nan(case: tuple[list[tuple[int, float, list[float]]], int]) -> None:
    msgs, clean_from = case
    pipeline = StepClassifier(MODEL.runtime())
    published = published_clean = 0
    for i, (source, stamp, values) in enumerate(msgs):
        results = pipeline.push(source, stamp, values)
        _check(results, pipeline)
        published += sum(r.ok for r in results)
        published_clean += sum(r.ok for r in results) if i >= clean_from else 0
    assert pipeline.results["published"] == published
    # whatever came before, 1.5 s of good data after the last bad message gives steps again
    if (len(msgs) - clean_from) // len(SOURCE_SIZES) >= 150:
        assert published_clean >= 1
    # every fused sample the RNN saw was finite
    assert all(np.isfinite(h).all() for h in pipeline.rnn.h)


@settings(max_examples=60, deadline=None)
@given(st.lists(message(1000.0), max_size=200))
def test_random_messages_never_crash(msgs: list[tuple[int, float, list[float]]]) -> None:
    pipeline = StepClassifier(MODEL.runtime())
    for source, stamp, values in msgs:
        _check(pipeline.push(source, stamp, values), pipeline)
    pipeline.reset()
