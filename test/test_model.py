from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from terrain_classifier.core.inputs import dyret_spec
from terrain_classifier.core.model import (
    ModelFileError,
    NetConfig,
    TerrainModel,
    TerrainRNN,
    load_model,
    save_model,
)
from terrain_classifier.core.segmentation import SegmentationConfig


def _model(cell: str = "gru", layers: int = 1) -> TerrainModel:
    torch.manual_seed(0)
    spec = dyret_spec()
    net = TerrainRNN(22, 3, NetConfig(cell=cell, hidden=16, layers=layers, fc=8))
    net.mean.copy_(torch.linspace(-1, 1, 22))
    net.std.copy_(torch.linspace(0.5, 2, 22))
    return TerrainModel(net, ["a", "b", "c"], spec, spec.channels, SegmentationConfig(), {"note": "test"})


@pytest.mark.parametrize("cell,layers", [("gru", 1), ("lstm", 2)])
def test_padding_never_enters(cell: str, layers: int) -> None:
    model = _model(cell, layers)
    rng = np.random.default_rng(0)
    target = rng.normal(size=(37, 22)).astype(np.float32)
    alone = model.predict_proba([target])[0]
    for mates in ([5], [200, 3], [37, 400, 1]):
        batch = [target] + [rng.normal(size=(n, 22)).astype(np.float32) for n in mates]
        np.testing.assert_allclose(model.predict_proba(batch)[0], alone, atol=1e-6)


def test_save_load_round_trip(tmp_path: Path) -> None:
    model = _model("lstm", 2)
    path = tmp_path / "m.pt"
    save_model(model, path)
    loaded = load_model(path)
    assert loaded.classes == model.classes and loaded.channels == model.channels
    assert loaded.info["note"] == "test" and loaded.segmentation == model.segmentation
    x = [np.random.default_rng(1).normal(size=(50, 22)).astype(np.float32)]
    np.testing.assert_array_equal(loaded.predict_proba(x), model.predict_proba(x))
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]  # no temporary left behind


class _Evil:
    def __reduce__(self):
        return (Path.touch, (Path("/tmp/terrain_classifier_pwned"),))


def test_malicious_file_refused(tmp_path: Path) -> None:
    marker = Path("/tmp/terrain_classifier_pwned")
    marker.unlink(missing_ok=True)
    path = tmp_path / "evil.pt"
    torch.save({"format": "terrain_classifier.model", "payload": _Evil()}, path)
    with pytest.raises(ModelFileError, match="safe loader"):
        load_model(path)
    assert not marker.exists()
    raw = tmp_path / "raw.pt"
    raw.write_bytes(pickle.dumps(_Evil()))
    with pytest.raises(ModelFileError):
        load_model(raw)
    assert not marker.exists()


def test_mismatched_files_refused(tmp_path: Path) -> None:
    model = _model()
    path = tmp_path / "m.pt"
    save_model(model, path)
    payload = torch.load(path, weights_only=True)
    payload["state_dict"]["out.weight"] = torch.zeros(5, 8)
    torch.save(payload, tmp_path / "shape.pt")
    with pytest.raises(ModelFileError, match="weights do not match"):
        load_model(tmp_path / "shape.pt")
    payload = torch.load(path, weights_only=True)
    payload["format"] = "something else"
    torch.save(payload, tmp_path / "tag.pt")
    with pytest.raises(ModelFileError, match="format tag"):
        load_model(tmp_path / "tag.pt")
    (tmp_path / "trunc.pt").write_bytes(path.read_bytes()[:100])
    with pytest.raises(ModelFileError):
        load_model(tmp_path / "trunc.pt")
    with pytest.raises(ModelFileError, match="no such model"):
        load_model(tmp_path / "absent.pt")


def test_check_compatible_says_what_differs() -> None:
    model = _model()
    spec = dyret_spec()
    imu_only = type(spec)(tuple(s for s in spec.sources if s.name == "imu"), "imu", 100.0)
    with pytest.raises(ModelFileError, match=r"channels \['fl_force_x'"):
        model.check_compatible(imu_only)
    slow = type(spec)(spec.sources, "imu", 50.0, subsets=spec.subsets)
    with pytest.raises(ModelFileError, match="sample rate 50.0 Hz"):
        model.check_compatible(slow)
    with pytest.raises(ModelFileError, match="on_threshold"):
        model.check_compatible(spec, SegmentationConfig(on_threshold=20.0))
    model.check_compatible(spec, SegmentationConfig())
