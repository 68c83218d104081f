from __future__ import annotations

import numpy as np
import pytest
import torch

from terrain_classifier.core.inputs import dyret_spec
from terrain_classifier.core.model import NetConfig, TerrainModel, TerrainRNN
from terrain_classifier.core.segmentation import SegmentationConfig
from terrain_classifier.core.streaming import StreamingRNN


def _model(cell: str, layers: int, deltas: bool, fc: int, norm: str = "train") -> TerrainModel:
    torch.manual_seed(1)
    spec = dyret_spec()
    channels = spec.subsets["imu"]
    net = TerrainRNN(len(channels), 4, NetConfig(cell=cell, hidden=24, layers=layers, fc=fc, deltas=deltas, norm=norm))
    with torch.no_grad():
        for p in net.parameters():
            p.mul_(2.0)  # livelier dynamics than the default init, to stress the comparison
        net.mean.copy_(torch.linspace(-1, 1, len(channels)))
        net.std.copy_(torch.linspace(0.5, 2, len(channels)))
        net.delta_std.copy_(torch.linspace(0.1, 0.3, len(channels)))
    return TerrainModel(net, ["a", "b", "c", "d"], spec, channels, SegmentationConfig())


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
    stream = StreamingRNN(model)
    worst = 0.0
    for step, expected in zip(steps, offline):
        for x in step:
            stream.update(x)
        worst = max(worst, float(np.abs(stream.probabilities() - expected).max()))
        stream.reset()
    assert worst < 1e-5


def test_whole_step_normalisation_is_refused_online() -> None:
    with pytest.raises(ValueError, match="cannot run online"):
        StreamingRNN(_model("gru", 1, True, 8, "step"))
