from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from terrain_classifier.core.modelfile import (
    ModelFileError,
    expected_weights,
    file_format,
    load_model_file,
    save_model_file,
    write_tagged,
)
from terrain_classifier.core.netconfig import NetConfig
from terrain_classifier.core.robots import robot_spec
from terrain_classifier.core.segmentation import SegmentationConfig
from terrain_classifier.learning.network import TerrainModel, TerrainRNN, load_model, save_model


def _model(cell: str = "gru", layers: int = 1) -> TerrainModel:
    torch.manual_seed(0)
    spec = robot_spec("dyret")
    net = TerrainRNN(22, 3, NetConfig(cell=cell, hidden=16, layers=layers, fc=8))
    net.mean.copy_(torch.linspace(-1, 1, 22))
    net.std.copy_(torch.linspace(0.5, 2, 22))
    return TerrainModel(net, ["a", "b", "c"], spec, spec.channels, SegmentationConfig(), {"note": "test"})


def _format1(model: TerrainModel, path: Path) -> None:
    """A model file as versions before 0.2 wrote it (torch.save of plain data)."""
    meta = {**model.metadata(), "format_version": 1}
    state = {k: v.clone() for k, v in model.net.state_dict().items()}
    torch.save({"format": meta["format"], "format_version": 1, "metadata": json.dumps(meta), "state_dict": state}, path)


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
    path = tmp_path / "m.safetensors"
    save_model(model, path)
    assert file_format(path) == 2 and path.read_bytes()[8:9] == b"{"  # safetensors: header length, then JSON
    loaded = load_model(path)
    assert loaded.classes == model.classes and loaded.channels == model.channels
    assert loaded.info["note"] == "test" and loaded.segmentation == model.segmentation
    x = [np.random.default_rng(1).normal(size=(50, 22)).astype(np.float32)]
    np.testing.assert_array_equal(loaded.predict_proba(x), model.predict_proba(x))
    assert [p.name for p in tmp_path.iterdir()] == ["m.safetensors"]  # no temporary left behind


def test_metadata_is_strict_json(tmp_path: Path) -> None:
    """A NaN or infinite figure in a model's info (a loss with nothing to measure) is null in the
    file: the header's metadata parses with a strict JSON parser, and the model loads."""
    from safetensors import safe_open

    model = _model()
    model.info.update(val_loss=float("nan"), best=[1.5, float("inf")])
    path = tmp_path / "m.safetensors"
    save_model(model, path)
    with safe_open(str(path), framework="numpy") as f:
        text = f.metadata()["metadata"]

    def strict(word: str) -> float:
        raise ValueError(f"{word} is not JSON")

    assert json.loads(text, parse_constant=strict)["best"] == [1.5, None]
    loaded = load_model(path)
    assert loaded.info["val_loss"] is None and loaded.info["note"] == "test"


def test_format_1_files_still_load_and_convert(tmp_path: Path) -> None:
    model = _model()
    old = tmp_path / "old.pt"
    _format1(model, old)
    runtime = load_model_file(old)
    assert file_format(old) == 1 and runtime.format_version == 1 and runtime.info["note"] == "test"
    for name, tensor in model.net.state_dict().items():
        np.testing.assert_array_equal(runtime.weights[name], tensor.numpy())
    save_model_file(runtime, tmp_path / "new.safetensors")
    again = load_model_file(tmp_path / "new.safetensors")
    assert again.format_version == 2 and again.metadata() == runtime.metadata()


@pytest.mark.parametrize(
    "cfg",
    [
        NetConfig(),
        NetConfig(cell="lstm", layers=2, fc=0, deltas=False),
        NetConfig(frontend="stft", window=32, hop=16, bands=8, predictor_hidden=6, predictor_layers=2),
        NetConfig(frontend="stft", window=16, hop=8, bands=4, pool="mean"),
        NetConfig(frontend="stft", window=16, hop=8, bands=4, pool="mean", fc=0),
        NetConfig(frontend="stft", window=16, hop=8, bands=4, pool="logmean", fc=0),
        NetConfig(frontend="stft", window=16, hop=8, bands=4, pool="logmean", fc=3, prototypes=9),
        NetConfig(frontend="stft", window=16, hop=8, bands=4, pool="logmean", fc=0, prototypes=5, dc=True),
        NetConfig(frontend="stft", window=16, hop=8, bands=4, pool="logmean", fc=0, prototypes=5, stats=True),
    ],
)
def test_expected_weights_are_the_torch_networks(cfg: NetConfig) -> None:
    """The runtime checks a file's tensors against expected_weights: it must equal the state dict."""
    net = TerrainRNN(7, 4, cfg)
    assert expected_weights(cfg, 7, 4) == {k: tuple(v.shape) for k, v in net.state_dict().items()}


class _Evil:
    def __reduce__(self):
        return (Path.touch, (Path("/tmp/terrain_classifier_pwned"),))


def test_malicious_file_refused(tmp_path: Path) -> None:
    marker = Path("/tmp/terrain_classifier_pwned")
    marker.unlink(missing_ok=True)
    path = tmp_path / "evil.pt"
    torch.save({"format": "terrain_classifier.model", "payload": _Evil()}, path)
    with pytest.raises(ModelFileError, match="safe loader"):
        load_model_file(path)
    assert not marker.exists()
    raw = tmp_path / "raw.pt"
    raw.write_bytes(pickle.dumps(_Evil()))
    with pytest.raises(ModelFileError):
        load_model_file(raw)
    assert not marker.exists()


def test_mismatched_files_refused(tmp_path: Path) -> None:
    model = _model()
    path = tmp_path / "m.safetensors"
    save_model(model, path)
    meta = model.metadata()
    weights = {k: v.numpy() for k, v in model.net.state_dict().items()}
    write_tagged(tmp_path / "shape.st", meta, {**weights, "out.weight": np.zeros((5, 8), np.float32)})
    with pytest.raises(ModelFileError, match=r"out.weight have shape \(5, 8\), expected \(3, 8\)"):
        load_model_file(tmp_path / "shape.st")
    write_tagged(tmp_path / "missing.st", meta, {k: v for k, v in weights.items() if k != "fc.bias"})
    with pytest.raises(ModelFileError, match=r"missing \['fc.bias'\]"):
        load_model_file(tmp_path / "missing.st")
    write_tagged(tmp_path / "nan.st", meta, {**weights, "fc.bias": np.full(8, np.nan, np.float32)})
    with pytest.raises(ModelFileError, match="fc.bias hold NaN"):
        load_model_file(tmp_path / "nan.st")
    write_tagged(tmp_path / "tag.st", {**meta, "format": "something else"}, weights)
    with pytest.raises(ModelFileError, match="format tag"):
        load_model_file(tmp_path / "tag.st")
    write_tagged(tmp_path / "seg.st", {**meta, "segmentation": {"mode": "sideways"}}, weights)
    with pytest.raises(ModelFileError, match="metadata is incomplete or invalid"):
        load_model_file(tmp_path / "seg.st")
    write_tagged(tmp_path / "dc.st", {**meta, "net": {**meta["net"], "dc": "yes"}}, weights)
    with pytest.raises(ModelFileError, match="net.dc = 'yes' is not allowed: input should be a valid boolean"):
        load_model_file(tmp_path / "dc.st")
    # what the metadata declares is read strictly, with its bounds: a rate as text, a negative rate, a
    # rate the input spec does not have, a network too wide to be one, an unknown key
    spec = meta["input_spec"]
    for bad, match in (
        ({"input_spec": {**spec, "sample_rate_hz": "100"}}, "input_spec: sample_rate_hz = '100' is not allowed"),
        ({"input_spec": {**spec, "sample_rate_hz": -5.0}}, "sample_rate_hz = -5.0 is not allowed"),
        ({"sample_rate_hz": "100"}, "sample_rate_hz = '100' is not the input spec's 100 Hz"),
        ({"net": {**meta["net"], "hidden": 10**9}}, "net.hidden = 1000000000 is not allowed"),
        ({"net": {**meta["net"], "colour": 1}}, "unknown key net.colour"),
        ({"classes": ["grass", "sand;x", "snow"]}, "the name 'sand;x' is not a name"),
        ({"segmentation": {**meta["segmentation"], "max_duration_s": 1e9}}, "segmentation.max_duration_s"),
    ):
        write_tagged(tmp_path / "bad.st", {**meta, **bad}, weights)
        with pytest.raises(ModelFileError, match=match):
            load_model_file(tmp_path / "bad.st")
    for cut in (100, 8, 3):
        (tmp_path / "trunc.st").write_bytes(path.read_bytes()[:cut])
        with pytest.raises(ModelFileError):
            load_model_file(tmp_path / "trunc.st")
    with pytest.raises(ModelFileError, match="no such model"):
        load_model_file(tmp_path / "absent.pt")


def test_check_compatible_says_what_differs() -> None:
    model = _model().runtime()
    spec = robot_spec("dyret")
    imu_only = type(spec)(tuple(s for s in spec.sources if s.name == "imu"), "imu", 100.0)
    with pytest.raises(ModelFileError, match=r"channels \['fl_force_x'"):
        model.check_compatible(imu_only)
    slow = type(spec)(spec.sources, "imu", 50.0, subsets=spec.subsets)
    with pytest.raises(ModelFileError, match="sample rate 50.0 Hz"):
        model.check_compatible(slow)
    with pytest.raises(ModelFileError, match="on_threshold"):
        model.check_compatible(spec, SegmentationConfig(on_threshold=20.0))
    model.check_compatible(spec, SegmentationConfig())
