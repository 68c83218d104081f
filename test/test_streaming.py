from __future__ import annotations

import numpy as np
import pytest
import torch

from terrain_classifier.core.frontend import POWER_EPS, band_keep
from terrain_classifier.core.netconfig import NetConfig
from terrain_classifier.core.robots import robot_spec
from terrain_classifier.core.segmentation import SegmentationConfig
from terrain_classifier.core.streaming import StreamingRNN
from terrain_classifier.learning.network import TerrainModel, TerrainRNN
from terrain_classifier.learning.training import set_prototypes


def _lively(net_cfg: NetConfig, classes: list[str], seed: int) -> TerrainModel:
    """A model on the IMU channels with livelier dynamics than the default init and uneven
    normalisation statistics, to stress the streaming/batch comparison."""
    torch.manual_seed(seed)
    spec = robot_spec("dyret")
    channels = spec.subsets["imu"]
    net = TerrainRNN(len(channels), len(classes), net_cfg)
    with torch.no_grad():
        for p in net.parameters():
            p.mul_(2.0)
        net.mean.copy_(torch.linspace(-1, 1, len(channels)))
        net.std.copy_(torch.linspace(0.5, 2, len(channels)))
        net.delta_std.copy_(torch.linspace(0.1, 0.3, len(channels)))
        if net_cfg.frames:
            net.feat_mean.copy_(torch.linspace(-3, 1, len(net.feat_mean)))
            net.feat_std.copy_(torch.linspace(0.5, 3, len(net.feat_std)))
        if net_cfg.prototypes:  # the prototypes: set from the steps of the test (training.set_prototypes)
            net.proto_out.weight.copy_(torch.randn(net.proto_out.weight.shape) * 3)
    return TerrainModel(net, classes, spec, channels, SegmentationConfig())


def _model(cell: str, layers: int, deltas: bool, fc: int, norm: str = "train") -> TerrainModel:
    net_cfg = NetConfig(cell=cell, hidden=24, layers=layers, fc=fc, deltas=deltas, norm=norm)
    return _lively(net_cfg, ["a", "b", "c", "d"], seed=1)


@pytest.mark.parametrize(
    "cell,layers,deltas,fc,norm",
    [
        ("gru", 1, True, 8, "train"),
        ("gru", 2, False, 0, "train"),
        ("lstm", 1, True, 8, "train"),
        ("lstm", 2, True, 0, "train"),
        ("gru", 1, True, 8, "causal_step"),
        ("lstm", 1, False, 0, "causal_step"),
    ],
)
def test_streaming_equals_batch(cell: str, layers: int, deltas: bool, fc: int, norm: str) -> None:
    model = _model(cell, layers, deltas, fc, norm)
    rng = np.random.default_rng(0)
    steps = [rng.normal(size=(n, 10)).astype(np.float32) * 2 for n in rng.integers(1, 700, 40)]
    offline = model.predict_proba(steps)
    stream = StreamingRNN(model.runtime())
    worst = 0.0
    for step, expected in zip(steps, offline):
        for x in step:
            stream.update(x)
        diff = float(np.abs(stream.probabilities() - expected).max())
        assert np.isfinite(diff)  # max() below would pass a NaN over
        worst = max(worst, diff)
        stream.reset()
    assert worst < 1e-5


def test_whole_step_normalisation_is_refused_online() -> None:
    with pytest.raises(ValueError, match="cannot run online"):
        StreamingRNN(_model("gru", 1, True, 8, "step").runtime())


def _frontend_model(
    cell: str,
    layers: int,
    window: int,
    hop: int,
    bands: int,
    fc: int,
    pool: str = "none",
    prototypes: int = 0,
    dc: bool = False,
    stats: bool = False,
    nyquist: bool = False,
) -> TerrainModel:
    net_cfg = NetConfig(
        cell=cell, hidden=16, layers=layers, fc=fc, frontend="stft", window=window, hop=hop, bands=bands, pool=pool,
        prototypes=prototypes, dc=dc, stats=stats, nyquist=nyquist,
    )  # fmt: skip
    return _lively(net_cfg, ["a", "b", "c"], seed=2)


@pytest.mark.parametrize(
    "cell,layers,window,hop,bands,fc,pool,prototypes,dc,stats",
    [
        ("gru", 1, 32, 16, 8, 8, "none", 0, False, False),
        ("gru", 2, 16, 5, 3, 0, "none", 0, False, False),
        ("lstm", 1, 20, 20, 10, 8, "none", 0, False, False),
        ("lstm", 2, 8, 1, 4, 0, "none", 0, False, False),
        ("gru", 1, 16, 8, 4, 8, "mean", 0, False, False),
        ("lstm", 2, 20, 7, 5, 0, "mean", 0, False, False),
        ("lstm", 1, 16, 8, 4, 0, "logmean", 0, False, False),
        ("gru", 2, 20, 7, 5, 8, "logmean", 0, False, False),
        ("lstm", 1, 16, 8, 4, 0, "logmean", 20, False, False),
        ("gru", 1, 20, 7, 5, 8, "mean", 7, False, False),
        ("gru", 1, 16, 5, 8, 0, "none", 0, True, False),
        ("lstm", 1, 16, 8, 4, 0, "logmean", 20, True, False),
        ("lstm", 1, 16, 8, 4, 0, "logmean", 20, False, True),
        ("gru", 2, 20, 7, 5, 0, "mean", 0, True, True),
    ],
)
def test_frontend_streaming_equals_batch(
    cell: str,
    layers: int,
    window: int,
    hop: int,
    bands: int,
    fc: int,
    pool: str,
    prototypes: int,
    dc: bool,
    stats: bool,
) -> None:
    """The node's ring buffer and per-frame update give what the batch forward gives, for every
    step length from one window up, including lengths that end between two frames (with a ``pool``
    the head's pooled frame features too, with ``prototypes`` the kernel head on them, and with
    ``stats`` the step statistics from running sums, a flat channel among them)."""
    _check_streams_as_batch(_frontend_model(cell, layers, window, hop, bands, fc, pool, prototypes, dc, stats))


def _check_streams_as_batch(model: TerrainModel) -> None:
    cfg = model.net.net
    window, hop, prototypes = cfg.window, cfg.hop, cfg.prototypes
    rng = np.random.default_rng(1)
    lengths = [window, window + 1, window + hop - 1, window + hop, *rng.integers(window, 600, 20)]
    steps = [(rng.normal(size=(n, 10)) * 2 + np.sin(np.arange(n) / 3)[:, None]).astype(np.float32) for n in lengths]
    for s in steps[::2]:
        s[:, 2] = 0.7  # a flat channel: its skewness and kurtosis are 0, not NaN
    if prototypes:  # as training does: the kernel then scores each step against steps like it
        set_prototypes(model.net, steps, seed=0)
        kernel = model.net.similarity(model.net.pooled([torch.from_numpy(x) for x in steps])).detach()
        assert float(kernel.max()) > 0.9 and float(kernel.min()) < 0.5  # near its own step, far from others
    offline = model.predict_proba(steps)
    stream = StreamingRNN(model.runtime())
    worst = 0.0
    for step, expected in zip(steps, offline):
        for x in step:
            stream.update(x)
        assert stream.steps == (len(step) - window) // hop + 1  # one RNN update per frame, not per sample
        diff = float(np.abs(stream.probabilities() - expected).max())
        assert np.isfinite(diff)  # max() below would pass a NaN over
        worst = max(worst, diff)
        stream.reset()
    assert worst < 1e-5
    with pytest.raises(ValueError, match="shorter than one"):
        model.predict_proba([steps[0][: window - 1]])


@pytest.mark.parametrize(
    "cell,window,hop,bands,pool,prototypes,dc,stats",
    [("gru", 16, 5, 8, "none", 0, False, False), ("lstm", 32, 16, 16, "logmean", 20, True, True)],
)
def test_nyquist_bands_are_left_out_and_stream(
    cell: str, window: int, hop: int, bands: int, pool: str, prototypes: int, dc: bool, stats: bool
) -> None:
    """``net.nyquist``: the channels of a source slower than the fused rate read no band at or above
    its Nyquist frequency, whatever they hold there, and the node's update gives what the batch does."""
    model = _frontend_model(cell, 1, window, hop, bands, 0, pool, prototypes, dc, stats, nyquist=True)
    rate = model.spec.sample_rate_hz
    keep = band_keep(window, bands, dc, rate, [None] * 6 + [0.3 * rate] * 4)  # channels 6-9 at 30 Hz
    assert keep[:6].all() and keep[6:, 0].all()  # the fused-rate channels, and every band's first
    lowest = np.array([g[0] for g in np.array_split(np.arange(1, window // 2 + 1), bands)]) * rate / window
    np.testing.assert_array_equal(keep[6:, dc:], np.broadcast_to(lowest < 0.15 * rate, (4, bands)))
    assert not keep[6:].all()
    model.net.spectral.keep.copy_(torch.from_numpy(keep).float())
    rng = np.random.default_rng(3)
    step = rng.normal(size=(200, 10)).astype(np.float32)
    buzz = step.copy()
    buzz[:, 7] += 5 * np.sin(np.arange(200) * 2 * np.pi * 0.4)  # at 40 Hz: above channel 7's Nyquist only
    with torch.no_grad():
        quiet, loud = (model.net.frame_features(torch.from_numpy(x)).numpy() for x in (step, buzz))
    cols = np.flatnonzero(np.concatenate([keep.reshape(10, -1), np.ones((10, 1))], axis=1).ravel() == 0)
    np.testing.assert_array_equal(quiet[:, cols], np.float32(np.log(POWER_EPS)))  # the floor, a constant
    np.testing.assert_array_equal(loud[:, cols], quiet[:, cols])
    assert np.abs(loud - quiet).max() > 0.1  # the buzz is read where it is kept (channel 7's first band)
    _check_streams_as_batch(model)


def test_step_statistics_are_the_baselines_and_stream() -> None:
    """core/stepstats.py gives what the PSD + SVM baseline's statistics (scipy) give, from running
    sums one sample at a time as from the whole step; a flat channel has skewness and kurtosis 0,
    and a level far from 0 does not cost the sums their precision."""
    from terrain_classifier.core.stepstats import RunningStats, step_stats
    from terrain_classifier.learning.features import stat_features

    rng = np.random.default_rng(3)
    x = np.concatenate([rng.normal(size=(300, 2)), rng.exponential(size=(300, 1)), np.full((300, 1), 0.7)], axis=1)
    x[:, 1] += 1e4  # a level: the offset from the first sample keeps the moments' precision
    np.testing.assert_allclose(step_stats(x[:, :3]), stat_features(x[:, :3]), rtol=1e-7, atol=1e-9)
    got = step_stats(x).reshape(6, 4)  # mean, std, min, max, skewness, kurtosis (rows) of each channel
    assert got[4, 2] > 1.0  # the exponential channel's skewness
    assert (got[[1, 4, 5], 3] == 0).all() and (got[[0, 2, 3], 3] == np.float64(0.7)).all()  # flat: no spread
    np.testing.assert_allclose(got[:, :3].ravel(), step_stats(x[:, :3]))
    running = RunningStats(4)
    assert not running.features().any()
    for row in x:
        running.update(row)
    np.testing.assert_allclose(running.features(), step_stats(x), rtol=1e-9, atol=1e-12)


def test_frontend_features_see_frequency() -> None:
    from terrain_classifier.core.frontend import band_matrix, frame_features, taper

    t = np.arange(64) / 100.0
    frame = np.column_stack([np.sin(2 * np.pi * 30 * t), np.sin(2 * np.pi * 5 * t), np.full(64, 2.0)])
    f = frame_features(frame, taper(64), band_matrix(64, 8)).reshape(3, 9)
    assert f[0, :8].argmax() == 4 and f[1, :8].argmax() == 0  # 30 Hz: the fifth of eight 6.25 Hz bands
    assert np.allclose(f[2, :8], np.log(1e-4)) and f[2, 8] == pytest.approx(2.0)  # flat: floor power, its mean


def test_frontend_dc_band_holds_slow_shape_not_the_level() -> None:
    """``net.dc``: the DC bin's power, first of the bands. The frame's mean is removed before the
    taper, so a constant gives none, and a bowl (a change slower than the frame) gives it its power."""
    from terrain_classifier.core.frontend import band_matrix, frame_features, taper

    t = np.arange(32, dtype=np.float64)
    bowl = ((t - 15.5) / 8.0) ** 2
    frame = np.column_stack([np.full(32, 5.0), bowl, np.sin(2 * np.pi * t * 4 / 32)])  # level, bowl, bin 4
    with_dc = frame_features(frame, taper(32), band_matrix(32, 16, dc=True)).reshape(3, 18)
    without = frame_features(frame, taper(32), band_matrix(32, 16)).reshape(3, 17)
    assert np.allclose(with_dc[:, 1:], without)  # the other bands and the mean as before
    assert with_dc[0, 0] == pytest.approx(np.log(1e-4)) and with_dc[0, 17] == pytest.approx(5.0)  # level: no DC power
    centred = bowl - bowl.mean()
    assert with_dc[1, 0] == pytest.approx(np.log(np.sum(centred * taper(32)) ** 2 + 1e-4))  # the bowl's DC power
    assert with_dc[1, 0] == with_dc[1, :17].max() and with_dc[2, 0] < with_dc[2, 4]  # the bowl's, not the sine's
