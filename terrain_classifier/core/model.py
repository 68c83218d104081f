"""The RNN classifier (GRU or LSTM, then a fully connected tanh layer) and its model file.

The network reads whole steps of varying length through packed sequences, so padding never enters
the result, and classifies from the last valid output. Inputs are normalised with per-channel
statistics of the training set held in the model (causal, so the node can do the same online),
optionally then by the step's own running statistics (also causal).

The model file is one ``torch.save`` archive of plain data: a format tag, a JSON metadata string
and the state dict. It is read with ``torch.load(weights_only=True)``, which executes no code.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import torch
from annotated_types import Ge, Lt
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_sequence

from ..files import write_atomic
from . import frontend
from .inputs import InputSpec
from .novelty import Novelty
from .segmentation import SegmentationConfig

FORMAT = "terrain_classifier.model"
FORMAT_VERSION = 1


class ModelFileError(ValueError):
    """A model file that cannot be used, with the reason."""


@dataclass(frozen=True)
class NetConfig:
    """The network's shape (the field types and bounds are what the experiment config checks)."""

    __pydantic_config__ = {"extra": "forbid"}  # unknown keys are errors when the experiment config is read

    cell: Literal["gru", "lstm"] = "gru"
    hidden: Annotated[int, Ge(1)] = 48
    layers: Annotated[int, Ge(1)] = 1
    fc: Annotated[int, Ge(0)] = 32  # 0: no fully connected layer (plain RNN)
    dropout: Annotated[float, Ge(0), Lt(1)] = 0.1
    deltas: bool = True  # also feed each channel's change since the previous sample of the step
    norm: Literal["train", "causal_step", "step"] = "train"  # see normalise(); step is offline only
    predictor_hidden: Annotated[int, Ge(0)] = 0  # > 0: a pretrained predictor GRU runs first (semi-supervised)
    predictor_layers: Annotated[int, Ge(1)] = 1
    frontend: Literal["none", "stft"] = "none"  # stft: log band powers per frame (core/frontend.py)
    window: Annotated[int, Ge(4)] = 32  # stft: samples per frame
    hop: Annotated[int, Ge(1)] = 16  # stft: samples between frames (the GRU advances once per hop)
    bands: Annotated[int, Ge(1)] = 8  # stft: frequency bands per channel

    def __post_init__(self) -> None:
        if self.cell not in ("gru", "lstm"):
            raise ValueError(f"cell must be 'gru' or 'lstm', not {self.cell!r}")
        if self.hidden < 1 or self.layers < 1 or self.fc < 0 or not 0 <= self.dropout < 1:
            raise ValueError(f"bad network size: {self}")
        if self.norm not in NORMS:
            raise ValueError(f"norm must be one of {NORMS}, not {self.norm!r}")
        if self.predictor_hidden < 0 or self.predictor_layers < 1:
            raise ValueError(f"bad predictor size: {self}")
        if self.frontend == "stft":
            if self.hop > self.window:
                raise ValueError(
                    f"net.hop ({self.hop}) must not exceed net.window ({self.window}): samples would be skipped"
                )
            if self.bands > self.window // 2:
                raise ValueError(
                    f"net.bands ({self.bands}) exceeds the {self.window // 2} frequency bins "
                    f"of a {self.window}-sample window"
                )
            if self.norm != "train":
                raise ValueError(
                    f"net.frontend stft normalises by the training statistics: net.norm must be train, not {self.norm}"
                )

    @property
    def frames(self) -> bool:
        """Whether the RNN reads frames of the spectral front-end rather than samples."""
        return self.frontend != "none"


NORMS = ("train", "causal_step", "step")
STEP_EPS = 1e-4  # floor of a step's variance in training-normalised units: a flat channel stays 0


def normalise(
    step: torch.Tensor,
    mean: torch.Tensor,
    std: torch.Tensor,
    delta_std: torch.Tensor,
    deltas: bool,
    norm: str = "train",
) -> torch.Tensor:
    """Normalised samples of one step (T, inputs), with their deltas (0 at the step's first sample).

    ``train``: training-set statistics. ``causal_step``: then, at each sample, the step's own running
    mean and std so far (and the running RMS of the deltas), so trial-to-trial gains and offsets drop
    out and the node can do it online. ``step``: the paper's normalisation by the whole step's mean
    and std, which needs the step's end: offline comparison only.
    """
    z = (step - mean) / std
    d = torch.zeros_like(step)
    d[1:] = (step[1:] - step[:-1]) / delta_std
    if norm != "train":
        z64, d64 = z.double(), d.double()
        if norm == "causal_step":
            n = torch.arange(1, len(z) + 1, dtype=torch.float64, device=z.device)[:, None]
            m = torch.cumsum(z64, 0) / n
            v = (torch.cumsum(z64 * z64, 0) / n - m * m).clamp(min=0.0)
            r = torch.cumsum(d64 * d64, 0) / n
        else:
            m, v, r = z64.mean(0), z64.var(0, unbiased=False), (d64 * d64).mean(0)
        z = ((z64 - m) / torch.sqrt(v + STEP_EPS)).float()
        d = (d64 / torch.sqrt(r + STEP_EPS)).float()
    return torch.cat([z, d], dim=1) if deltas else z


class SpectralFrontend(nn.Module):
    """The causal spectral front-end in torch (core/frontend.py): normalised samples (T, C) ->
    raw features of each complete frame (frames, C * (bands + 1))."""

    def __init__(self, window: int, hop: int, bands: int) -> None:
        super().__init__()
        self.window, self.hop = window, hop
        self.register_buffer("band", torch.from_numpy(frontend.band_matrix(window, bands)).float())
        self.register_buffer("hann", torch.from_numpy(frontend.taper(window)).float())

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        if len(z) < self.window:
            raise ValueError(f"a step of {len(z)} samples is shorter than one {self.window}-sample window")
        frames = z.unfold(0, self.window, self.hop)  # (K, C, window)
        m = frames.mean(dim=-1, keepdim=True)
        spec = torch.fft.rfft((frames - m) * self.hann, dim=-1)
        power = (spec.real**2 + spec.imag**2) @ self.band
        return torch.cat([torch.log(power + frontend.POWER_EPS), m], dim=-1).reshape(len(frames), -1)


class StepInputs(nn.Module):
    """What turns a step's raw samples into what an RNN reads, for the classifier and the predictor
    alike: the training statistics (mean, std, delta_std buffers), and the front-end with the
    training statistics of its features (feat_mean, feat_std), all fixed after training (causal)."""

    def __init__(self, n_inputs: int, deltas: bool, norm: str, frames: tuple[int, int, int] | None) -> None:
        super().__init__()
        self.deltas, self.norm = deltas, norm
        self.spectral = SpectralFrontend(*frames) if frames else None
        self.n_features = frontend.n_features(n_inputs, frames[2]) if frames else (2 if deltas else 1) * n_inputs
        if frames:
            self.register_buffer("feat_mean", torch.zeros(self.n_features))
            self.register_buffer("feat_std", torch.ones(self.n_features))
        self.register_buffer("mean", torch.zeros(n_inputs))
        self.register_buffer("std", torch.ones(n_inputs))
        self.register_buffer("delta_std", torch.ones(n_inputs))

    def frame_features(self, step: torch.Tensor) -> torch.Tensor:
        """The front-end's features of a step's frames (frames, features), before their normalisation."""
        assert self.spectral is not None
        return self.spectral((step - self.mean) / self.std)

    def features(self, step: torch.Tensor) -> torch.Tensor:
        """What the RNN reads: normalised samples (and deltas), or normalised front-end frames."""
        if self.spectral is not None:
            return (self.frame_features(step) - self.feat_mean) / self.feat_std
        return normalise(step, self.mean, self.std, self.delta_std, self.deltas, self.norm)


class TerrainRNN(StepInputs):
    """RNN over a step's samples -> (FC tanh -> dropout) -> class logits from the last valid output."""

    def __init__(self, n_inputs: int, n_classes: int, net: NetConfig) -> None:
        super().__init__(n_inputs, net.deltas, net.norm, (net.window, net.hop, net.bands) if net.frames else None)
        self.net = net
        rnn_cls = nn.GRU if net.cell == "gru" else nn.LSTM
        n_features = self.n_features
        # the semi-supervised stack: the predictor's GRU, whose outputs the classifier RNN reads
        self.pre = (
            nn.GRU(n_features, net.predictor_hidden, num_layers=net.predictor_layers, batch_first=True)
            if net.predictor_hidden
            else None
        )
        rnn_inputs = net.predictor_hidden or n_features
        self.rnn = rnn_cls(rnn_inputs, net.hidden, num_layers=net.layers, batch_first=True)
        self.fc = nn.Linear(net.hidden, net.fc) if net.fc else None
        self.dropout = nn.Dropout(net.dropout)
        self.out = nn.Linear(net.fc or net.hidden, n_classes)

    def head(self, h: torch.Tensor) -> torch.Tensor:
        """Logits from the RNN's last output (batch, hidden); shared with streaming inference."""
        if self.fc is not None:
            h = torch.tanh(self.fc(h))
        return self.out(self.dropout(h))

    def encode(self, steps: list[torch.Tensor]) -> torch.Tensor:
        """The last valid RNN output of each step (batch, hidden), padding never entering."""
        if any(len(s) < 1 for s in steps):
            raise ValueError("a step with no samples cannot be classified")
        feats = [self.features(s) for s in steps]
        lengths = torch.tensor([len(f) for f in feats])
        x = pad_sequence(feats, batch_first=True)
        packed = pack_padded_sequence(x, lengths, batch_first=True, enforce_sorted=False)
        if self.pre is not None:
            packed, _ = self.pre(packed)
        _, state = self.rnn(packed)
        h = state[0] if isinstance(state, tuple) else state
        return h[-1]

    def forward(self, steps: list[torch.Tensor]) -> torch.Tensor:
        return self.head(self.encode(steps))


@dataclass
class TerrainModel:
    """A network with everything needed to run it on a robot."""

    net: TerrainRNN
    classes: list[str]
    spec: InputSpec
    channels: tuple[str, ...]
    segmentation: SegmentationConfig
    info: dict[str, Any] = field(default_factory=dict)  # provenance, metrics, training config
    novelty: Novelty | None = None  # the novelty statistics (None in files written before they were kept)

    @property
    def sample_rate_hz(self) -> float:
        return self.spec.sample_rate_hz

    @property
    def channel_index(self) -> np.ndarray:
        """Columns of the fused sample (spec order) that the network reads."""
        return np.array([self.spec.channels.index(c) for c in self.channels], dtype=np.int64)

    def metadata(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "classes": list(self.classes),
            "channels": list(self.channels),
            "net": asdict(self.net.net),
            "input_spec": self.spec.to_dict(),
            "segmentation": self.segmentation.to_dict(),
            "sample_rate_hz": self.sample_rate_hz,
            "normalisation": {
                "mean": [float(v) for v in self.net.mean],
                "std": [float(v) for v in self.net.std],
                "delta_std": [float(v) for v in self.net.delta_std],
            },
            **self.info,
            **({"novelty": self.novelty.summary()} if self.novelty is not None else {}),
        }

    @torch.no_grad()
    def predict_proba(self, steps: list[np.ndarray], batch_size: int = 64) -> np.ndarray:
        """Class probabilities for steps given as (T, len(channels)) arrays."""
        self.net.eval()
        out = []
        for i in range(0, len(steps), batch_size):
            batch = [torch.as_tensor(s, dtype=torch.float32) for s in steps[i : i + batch_size]]
            out.append(torch.softmax(self.net(batch), dim=1).numpy())
        return np.concatenate(out) if out else np.zeros((0, len(self.classes)), dtype=np.float32)

    def check_compatible(self, spec: InputSpec, segmentation: SegmentationConfig | None = None) -> None:
        """Refuse a spec (and segmentation) that does not give this model the inputs it was trained on."""
        problems = []
        missing = [c for c in self.channels if c not in spec.channels]
        if missing:
            problems.append(f"channels {missing} are not provided (the inputs give {list(spec.channels)})")
        if abs(spec.sample_rate_hz - self.sample_rate_hz) > 1e-6:
            problems.append(f"sample rate {spec.sample_rate_hz} Hz, model trained at {self.sample_rate_hz} Hz")
        if spec.clock != self.spec.clock:
            problems.append(f"clock source {spec.clock!r}, model trained on {self.spec.clock!r}")
        if segmentation is not None and segmentation != self.segmentation:
            mine, theirs = self.segmentation.to_dict(), segmentation.to_dict()
            diff = {k: (theirs[k], mine[k]) for k in mine if mine[k] != theirs[k]}
            problems.append(f"segmentation differs (given, model): {diff}")
        if problems:
            raise ModelFileError("model does not fit the inputs: " + "; ".join(problems))


def save_model(model: TerrainModel, path: str | Path) -> None:
    """Write the model file atomically: a temporary file in the same folder, then a rename."""
    arrays = model.novelty.arrays() if model.novelty is not None else None
    save_tagged(path, model.metadata(), model.net, {"novelty": arrays} if arrays else None)


def save_tagged(
    path: str | Path, metadata: dict[str, Any], net: nn.Module, extra: dict[str, Any] | None = None
) -> None:
    """A tagged file of plain data (format tag and version from ``metadata``, metadata as JSON, the
    weights, and ``extra`` entries of tensors), written atomically; what :func:`load_tagged` reads."""
    payload = {
        "format": metadata["format"],
        "format_version": metadata["format_version"],
        "metadata": json.dumps(metadata),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
        **(extra or {}),
    }
    write_atomic(path, lambda f: torch.save(payload, f))


_TORCH_ADVICE = (
    "Weights only load failed",
    "Please file an issue",
    "Check the documentation",
    "WeightsUnpickler error:",
)


def _refusal(e: Exception) -> str:
    """What the safe loader objected to, in one line, without torch's advice to load unsafely."""
    lines = [line.strip() for line in str(e).splitlines() if line.strip()]
    facts = [line for line in lines if not line.startswith(_TORCH_ADVICE)]
    if "GLOBAL" in " ".join(facts):
        return "it holds code or objects other than tensors and plain data: " + "; ".join(facts)
    return "; ".join(facts) or type(e).__name__


def load_tagged(path: Path, what: str, tag: str, version: int) -> dict[str, Any]:
    """torch.load with weights_only=True (no code runs), then the format tag and version checked."""
    if not path.is_file():
        raise ModelFileError(f"{path}: no such {what} file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # pickle.UnpicklingError, RuntimeError, EOFError, zip errors...
        raise ModelFileError(f"{path}: not a loadable {what} file (refused by the safe loader: {_refusal(e)})") from e
    if not isinstance(payload, dict) or payload.get("format") != tag:
        raise ModelFileError(f"{path}: not a terrain_classifier {what} file (no '{tag}' format tag)")
    if payload.get("format_version") != version:
        raise ModelFileError(
            f"{path}: {what} format version {payload.get('format_version')}, this version reads {version}"
        )
    return payload


def tagged_parts(payload: dict[str, Any]) -> tuple[dict[str, Any], tuple[str, ...], InputSpec, SegmentationConfig]:
    """The parts every tagged file holds: its metadata, channels, input spec and segmentation
    (KeyError, TypeError or ValueError when one is missing or invalid)."""
    meta = json.loads(payload["metadata"])
    return (
        meta,
        tuple(meta["channels"]),
        InputSpec.from_dict(meta["input_spec"]),
        SegmentationConfig.from_dict(meta["segmentation"]),
    )


def load_model(path: str | Path) -> TerrainModel:
    """Read a model file without executing code; refuse anything that is not a complete model."""
    path = Path(path)
    payload = load_tagged(path, "model", FORMAT, FORMAT_VERSION)
    try:
        meta, channels, spec, seg = tagged_parts(payload)
        classes = list(meta["classes"])
        net_cfg = NetConfig(**meta["net"])
    except (KeyError, TypeError, ValueError) as e:
        raise ModelFileError(f"{path}: model metadata is incomplete or invalid ({e!r})") from e
    if len(set(classes)) != len(classes) or not classes:
        raise ModelFileError(f"{path}: model classes {classes} are empty or repeated")
    net = TerrainRNN(len(channels), len(classes), net_cfg)
    state = payload.get("state_dict")
    if not isinstance(state, dict):
        raise ModelFileError(f"{path}: model file holds no weights")
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ModelFileError(f"{path}: weights do not match the model's own description: {e}") from e
    for name, tensor in net.state_dict().items():
        if not torch.isfinite(tensor).all():
            raise ModelFileError(f"{path}: weights {name} hold NaN or Inf")
    if not bool((net.std > 0).all() and (net.delta_std > 0).all()) or (net_cfg.frames and not (net.feat_std > 0).all()):
        raise ModelFileError(f"{path}: normalisation std must be positive")
    net.eval()
    info = {k: v for k, v in meta.items() if k not in _BUILT_IN_KEYS}
    novelty = None
    if "novelty" in meta:  # refuse a malformed entry at load, not at the first step
        try:
            arrays = {k: v.numpy() for k, v in payload["novelty"].items()}
            frames = net.n_features if net_cfg.frames else 0
            novelty = Novelty.from_dict({**meta["novelty"], **arrays}, net_cfg.hidden, frames)
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise ModelFileError(f"{path}: novelty statistics are invalid ({e})") from e
    model = TerrainModel(net, classes, spec, channels, seg, info, novelty)
    model.check_compatible(spec)
    return model


_BUILT_IN_KEYS = {
    "format",
    "format_version",
    "classes",
    "channels",
    "net",
    "input_spec",
    "segmentation",
    "sample_rate_hz",
    "normalisation",
    "novelty",
}
