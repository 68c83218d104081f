"""The RNN classifier in torch (GRU or LSTM, then a fully connected tanh layer), for training.

The network reads whole steps of varying length through packed sequences, so padding never enters
the result, and classifies from the last valid output. Inputs are normalised with per-channel
statistics of the training set held in the model (causal, so the node can do the same online),
optionally then by the step's own running statistics (also causal). The runtime runs the same
network in numpy from the model file (core/modelfile.py, core/streaming.py); torch is for training.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_sequence

from ..core import frontend, rocket
from ..core.inputs import InputSpec
from ..core.modelfile import PRIMARY, ModelFile, load_model_file, save_model_file
from ..core.netconfig import STEP_EPS, NetConfig
from ..core.novelty import Novelty
from ..core.segmentation import SegmentationConfig
from ..core.stepstats import step_stats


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
    """The causal spectral front-end in torch (core/frontend.py): normalised samples (T, C) -> each
    complete frame's band powers and channel means (:meth:`parts`; ``features_of`` makes them the
    frame features). With ``keep_channels`` (``net.nyquist``), a (channels, bands) buffer of 1 and 0
    multiplies the band powers (frontend.band_keep; all 1 until training sets it from the robot file)."""

    def __init__(self, window: int, hop: int, bands: int, dc: bool, keep_channels: int = 0) -> None:
        super().__init__()
        self.window, self.hop = window, hop
        self.register_buffer("band", torch.from_numpy(frontend.band_matrix(window, bands, dc)).float())
        self.register_buffer("hann", torch.from_numpy(frontend.taper(window)).float())
        self.keep: torch.Tensor | None
        if keep_channels:
            self.register_buffer("keep", torch.ones(keep_channels, bands + dc))
        else:
            self.keep = None

    def parts(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Each complete frame's band powers (frames, C, bands) and channel means (frames, C, 1) of
        samples (T, C); of a padded batch (B, T, C), (B, frames, C, bands) and (B, frames, C, 1), the
        frames of each step the same values as alone (every frame is computed from its own samples)."""
        self.check_length(z.shape[-2])
        frames = z.unfold(-2, self.window, self.hop)  # (..., K, C, window)
        m = frames.mean(dim=-1, keepdim=True)
        spec = torch.fft.rfft((frames - m) * self.hann, dim=-1)
        power = (spec.real**2 + spec.imag**2) @ self.band
        return (power if self.keep is None else power * self.keep), m

    def check_length(self, samples: int) -> None:
        """Refuse a step too short for one frame."""
        if samples < self.window:
            raise ValueError(f"a step of {samples} samples is shorter than one {self.window}-sample window")


def features_of(power: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
    """frontend.features_of in torch, over leading dimensions: (..., C, bands) and (..., C, 1) ->
    (..., C * (bands + 1))."""
    x = torch.cat([torch.log(power + frontend.POWER_EPS), mean], dim=-1)
    return x.reshape(*x.shape[:-2], -1)


@dataclass(frozen=True)
class Kept:
    """What a network reads of one training step that no parameter changes (StepInputs.frames_kept)."""

    parts: tuple[torch.Tensor, torch.Tensor] | None  # the front-end's band powers and means, or None without one
    features: torch.Tensor  # what the RNN reads (StepInputs.features)
    pooled: torch.Tensor | None = None  # TerrainRNN: the pool (and step statistics) its head reads beside the state


class StepInputs(nn.Module):
    """What turns a step's raw samples into what an RNN reads, for the classifier and the predictor
    alike: the training statistics (mean, std, delta_std buffers), and the front-end with the
    training statistics of its features (feat_mean, feat_std), all fixed after training (causal)."""

    def __init__(
        self, n_inputs: int, deltas: bool, norm: str, frames: tuple[int, int, int, bool] | None, nyquist: bool = False
    ) -> None:
        super().__init__()
        self.deltas, self.norm = deltas, norm
        self.spectral = SpectralFrontend(*frames, keep_channels=n_inputs if nyquist else 0) if frames else None
        columns = frames[2] + frames[3] if frames else 0  # the bands, and the DC band with dc
        self.n_features = frontend.n_features(n_inputs, columns) if frames else (2 if deltas else 1) * n_inputs
        if frames:
            self.register_buffer("feat_mean", torch.zeros(self.n_features))
            self.register_buffer("feat_std", torch.ones(self.n_features))
        self.register_buffer("mean", torch.zeros(n_inputs))
        self.register_buffer("std", torch.ones(n_inputs))
        self.register_buffer("delta_std", torch.ones(n_inputs))
        self._kept: dict[int, tuple[torch.Tensor, Kept]] = {}  # frames_kept

    def samples(self, step: torch.Tensor) -> torch.Tensor:
        """A step's samples in the training statistics' units: what the front-end and the step
        statistics read (the node's ring buffer holds the same)."""
        return (step - self.mean) / self.std

    def frame_parts(self, step: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Each frame's band powers and channel means (SpectralFrontend.parts) of a step's samples."""
        assert self.spectral is not None
        kept = self.kept(step)
        if kept is not None and kept.parts is not None:
            return kept.parts
        return self.spectral.parts(self.samples(step))

    def kept(self, step: torch.Tensor) -> Kept | None:
        """What :meth:`frames_kept` computed of ``step`` (None outside the block, or for a step it did
        not see)."""
        kept = self._kept.get(id(step))
        return kept[1] if kept is not None and kept[0] is step else None

    @contextlib.contextmanager
    def frames_kept(self, steps: list[torch.Tensor]) -> Iterator[None]:
        """While the block runs (training), what the network reads of each of ``steps`` that does not
        train (:meth:`_keep`) computed once, not in every epoch: the front-end and the inputs'
        statistics are fixed buffers, so they are the same values to the last bit. A step the block
        makes anew (a gain-augmented copy) is computed as before. Nothing is kept after the block."""
        with torch.no_grad():
            self._kept = {id(s): (s, self._keep(s)) for s in steps}
        try:
            yield
        finally:
            self._kept = {}

    def _keep(self, step: torch.Tensor) -> Kept:
        parts = self.spectral.parts(self.samples(step)) if self.spectral is not None else None
        if parts is None:
            return Kept(None, self.features(step))
        return Kept(parts, self.normalised_frames(features_of(*parts)))

    def frame_features(self, step: torch.Tensor) -> torch.Tensor:
        """The front-end's features of a step's frames (frames, features), before their normalisation."""
        return features_of(*self.frame_parts(step))

    def normalised_frames(self, x: torch.Tensor) -> torch.Tensor:
        """Front-end features (..., features) in the training statistics' units: what the RNN reads."""
        return (x - self.feat_mean) / self.feat_std

    def features(self, step: torch.Tensor) -> torch.Tensor:
        """What the RNN reads: normalised samples (and deltas), or normalised front-end frames."""
        kept = self.kept(step)
        if kept is not None:
            return kept.features
        if self.spectral is not None:
            return self.normalised_frames(self.frame_features(step))
        return normalise(step, self.mean, self.std, self.delta_std, self.deltas, self.norm)


class TerrainRNN(StepInputs):
    """RNN over a step's samples -> (FC tanh -> dropout) -> class logits from the last valid output
    (with a ``pool`` beside it, and with ``prototypes`` the kernel head's logits added)."""

    def __init__(self, n_inputs: int, n_classes: int, net: NetConfig) -> None:
        super().__init__(n_inputs, net.deltas, net.norm, net.spectral, net.nyquist)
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
        head = net.head_inputs(n_features, n_inputs)
        self.fc = nn.Linear(head, net.fc) if net.fc else None
        self.dropout = nn.Dropout(net.dropout)
        self.out = nn.Linear(net.fc or head, n_classes)
        self.proto_out = nn.Linear(net.prototypes, n_classes, bias=False) if net.prototypes else None
        if self.proto_out is not None:  # the prototypes: set from the training windows (training.set_prototypes)
            nn.init.zeros_(self.proto_out.weight)  # training starts from the plain head
            pooled = net.pooled_features(n_features, n_inputs)
            self.register_buffer("proto_points", torch.zeros(net.prototypes, pooled))
            self.register_buffer("proto_mean", torch.zeros(pooled))
            self.register_buffer("proto_std", torch.ones(pooled))
        self.rocket_out: nn.Linear | None = None  # net.rocket: drawn from the training steps (set_rocket)
        if net.rocket:
            sizes = rocket.shapes(net.rocket_span, net.rocket, n_inputs)
            self.register_buffer("rocket_channels", torch.zeros(sizes["channels"]))
            self.register_buffer("rocket_biases", torch.zeros(sizes["biases"]))
            self.rocket_out = nn.Linear(sizes["biases"][0], n_classes, bias=False)
            nn.init.zeros_(self.rocket_out.weight)

    @property
    def convolutions(self) -> rocket.Rocket | None:
        """The random-convolution front-end (core/rocket.py) of ``net.rocket``, or None."""
        if self.rocket_out is None:
            return None
        channels, biases = self.rocket_channels.cpu().numpy(), self.rocket_biases.cpu().numpy()
        return rocket.Rocket.of(self.net.rocket_span, self.net.rocket, channels, biases)

    def rocket_features(self, steps: list[torch.Tensor]) -> torch.Tensor:
        """Each step's random-convolution features (batch, features), computed in numpy as the
        streaming runtime computes them (core/rocket.py), float32 as the rest of the head."""
        front = self.convolutions
        assert front is not None
        rows = rocket.steps_features(front, [self.samples(s).detach().cpu().numpy() for s in steps])
        return torch.from_numpy(rows.astype(np.float32)).to(self.rocket_biases.device)

    def head(self, h: torch.Tensor) -> torch.Tensor:
        """Logits from what the head reads (..., head inputs: :meth:`head_input`); the
        random-convolution features, last, are read by their own weights only."""
        width = self.fc.in_features if self.fc is not None else self.out.in_features
        h, convolved = h[..., :width], h[..., width:]
        logits = self.out(self.dropout(torch.tanh(self.fc(h)) if self.fc is not None else h))
        if self.proto_out is not None:
            logits = logits + self.proto_out(self.similarity(h[..., self.net.hidden :]))
        if self.rocket_out is not None:
            logits = logits + self.rocket_out(convolved)
        return logits

    def similarity(self, pooled: torch.Tensor) -> torch.Tensor:
        """RBF kernel of pooled frame features (..., features) with every prototype (..., prototypes):
        exp(-|z - p|^2 / features), z and p standardised by the training windows' pooled features
        (scikit-learn's ``gamma='scale'`` on standardised inputs). The kernel, not the linear head, is
        what lets a classifier of a few hundred windows draw the RBF SVM's boundaries (docs/results/choosing.md)."""
        z = (pooled - self.proto_mean) / self.proto_std
        p = self.proto_points
        d2 = (z * z).sum(-1, keepdim=True) - 2.0 * z @ p.T + (p * p).sum(-1)
        return torch.exp(-d2.clamp(min=0.0) / p.shape[1])

    def pooled(self, steps: list[torch.Tensor]) -> torch.Tensor:
        """The step-end pooled frame features of each step (batch, features), and with ``stats`` the
        step statistics: what the kernel reads, as :meth:`head_input` computes them, without running
        the RNN."""
        if self.net.pool == "logmean":
            pooled = self._logmean_at(*self._batch_frames(steps))
        else:
            pooled = torch.stack([self.features(s).mean(0) for s in steps])
        return self._with_stats(pooled, steps)

    def _with_stats(self, pooled: torch.Tensor, steps: list[torch.Tensor]) -> torch.Tensor:
        """``pooled`` (batch, features), and with ``stats`` each step's statistics after it: computed in
        numpy (core/stepstats.py, as the streaming runtime does), float32 as the rest of the head."""
        if not self.net.stats:
            return pooled
        rows = [step_stats(self.samples(s).detach().cpu().numpy()) for s in steps]
        stats = torch.from_numpy(np.stack(rows).astype(np.float32)).to(pooled.device)
        return torch.cat([pooled, stats], dim=1)

    def _logmean_at(self, power: torch.Tensor, mean: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
        """``pool: logmean``'s features at each step's end from a padded batch's band powers and means
        (:meth:`_batch_frames`): the running means at its last complete frame (batch, features), the
        last row of :meth:`_running_logmean`'s, computed the same way (same rounding)."""
        i, last, n = torch.arange(len(frames)), frames - 1, frames.to(power.dtype)[:, None, None]
        return self.normalised_frames(features_of(power.cumsum(1)[i, last] / n, mean.cumsum(1)[i, last] / n))

    def _batch_frames(self, steps: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The front-end's band powers and channel means of a batch of steps in one pass, padded to the
        longest, (batch, frames, C, bands) and (batch, frames, C, 1), and each step's number of complete
        frames (batch,): what :meth:`frame_parts` gives step by step, in tensor work rather than a
        Python loop (training reads thousands of steps per epoch)."""
        spectral = self.spectral
        assert spectral is not None
        spectral.check_length(min(len(s) for s in steps))
        power, mean = spectral.parts(self.samples(pad_sequence(steps, batch_first=True)))
        return power, mean, torch.tensor([frontend.frame_count(len(s), spectral.window, spectral.hop) for s in steps])

    def encode(self, steps: list[torch.Tensor]) -> torch.Tensor:
        """The last valid RNN output of each step (batch, hidden), padding never entering."""
        return self.encode_with_features(steps)[0]

    def head_input(self, steps: list[torch.Tensor]) -> torch.Tensor:
        """What the head reads for each step: the RNN's last output, and with a ``pool`` the step's
        pooled frame features beside it (the streaming RNN keeps their running sums): ``mean`` the
        mean of the (normalised) frame features, ``logmean`` the normalised features of the mean band
        powers and channel means; with ``rocket``, the random-convolution features last."""
        h = self._state_and_pool(steps)
        return h if self.rocket_out is None else torch.cat([h, self.rocket_features(steps)], dim=1)

    def _state_and_pool(self, steps: list[torch.Tensor]) -> torch.Tensor:
        """:meth:`head_input` without the random-convolution features."""
        kept = [self.kept(s) for s in steps]
        if all(k is not None for k in kept):  # training: all fixed but the RNN and the head
            h = self._last_output([k.features for k in kept])
            return h if self.net.pool == "none" else torch.cat([h, torch.stack([k.pooled for k in kept])], dim=1)
        if self.spectral is not None and self.net.pool != "mean":  # the batch's spectra once, for the RNN and the pool
            _refuse_empty(steps)
            power, mean, frames = self._batch_frames(steps)
            h = self._last_output_padded(self.normalised_frames(features_of(power, mean)), frames)
            if self.net.pool == "none":
                return h
            return torch.cat([h, self._with_stats(self._logmean_at(power, mean, frames), steps)], dim=1)
        h, feats = self.encode_with_features(steps)
        if self.net.pool == "mean":
            h = torch.cat([h, self._with_stats(torch.stack([f.mean(0) for f in feats]), steps)], dim=1)
        return h

    def _keep(self, step: torch.Tensor) -> Kept:
        kept = super()._keep(step)
        if self.net.pool == "none":
            return kept
        if self.net.pool == "logmean":
            assert kept.parts is not None
            power, mean = kept.parts
            pooled = self._logmean_at(power[None], mean[None], torch.tensor([len(power)]))[0]
        else:
            pooled = kept.features.mean(0)
        return replace(kept, pooled=self._with_stats(pooled[None], [step])[0])

    def _running_logmean(self, steps: list[torch.Tensor]) -> list[torch.Tensor]:
        """``pool: logmean``'s features of each step after each of its frames (frames, features),
        normalised by the frame features' training statistics."""
        out = []
        for s in steps:
            power, m = self.frame_parts(s)
            n = torch.arange(1, len(power) + 1, dtype=power.dtype, device=power.device)[:, None, None]
            out.append(self.normalised_frames(features_of(torch.cumsum(power, 0) / n, torch.cumsum(m, 0) / n)))
        return out

    def encode_with_features(self, steps: list[torch.Tensor]) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """:meth:`encode`, and what the RNN read of each step (:meth:`features`), computed once."""
        _refuse_empty(steps)
        feats = [self.features(s) for s in steps]
        return self._last_output(feats), feats

    def _last_output(self, feats: list[torch.Tensor]) -> torch.Tensor:
        """The RNN's last valid output (batch, hidden) over each step's features, padding never entering."""
        return self._last_output_padded(*self._padded(feats))

    def _last_output_padded(self, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """:meth:`_last_output` of a padded batch (batch, updates, features) and its lengths: what
        lies beyond a step's length is never read."""
        _, state = self.rnn(self._packed(x, lengths))
        h = state[0] if isinstance(state, tuple) else state
        return h[-1]

    @staticmethod
    def _padded(feats: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """A batch of steps' features padded to the longest (batch, updates, features), and their lengths."""
        return pad_sequence(feats, batch_first=True), torch.tensor([len(f) for f in feats])

    def _packed(self, x: torch.Tensor, lengths: torch.Tensor) -> Any:
        """What the RNN reads of a padded batch, packed (padding never enters), through the
        predictor first when there is one."""
        packed = pack_padded_sequence(x, lengths, batch_first=True, enforce_sorted=False)
        return self.pre(packed)[0] if self.pre is not None else packed

    def forward(self, steps: list[torch.Tensor]) -> torch.Tensor:
        return self.head(self.head_input(steps))


def _refuse_empty(steps: list[torch.Tensor]) -> None:
    if any(len(s) < 1 for s in steps):
        raise ValueError("a step with no samples cannot be classified")


@dataclass
class TerrainModel:
    """A torch network with everything needed to run it on a robot (:meth:`runtime`)."""

    net: TerrainRNN
    classes: list[str]
    spec: InputSpec
    channels: tuple[str, ...]
    segmentation: SegmentationConfig
    info: dict[str, Any] = field(default_factory=dict)  # provenance, metrics, training config
    novelty: Novelty | None = None
    name: str = PRIMARY
    fallbacks: list[TerrainModel] = field(default_factory=list)  # on sensor subsets, best first

    @property
    def sample_rate_hz(self) -> float:
        return self.spec.sample_rate_hz

    def runtime(self) -> ModelFile:
        """What the model file holds and the node runs: the same model with numpy weights."""
        weights = {k: v.detach().cpu().numpy().copy() for k, v in self.net.state_dict().items()}
        return ModelFile(
            classes=list(self.classes),
            spec=self.spec,
            channels=tuple(self.channels),
            segmentation=self.segmentation,
            config=self.net.net,
            weights=weights,
            info=dict(self.info),
            novelty=self.novelty,
            name=self.name,
            fallbacks=[f.runtime() for f in self.fallbacks],
        )

    def metadata(self) -> dict[str, Any]:
        return self.runtime().metadata()

    @torch.no_grad()
    def predict_proba(self, steps: list[np.ndarray], batch_size: int = 64) -> np.ndarray:
        """Class probabilities for steps given as (T, len(channels)) arrays."""
        self.net.eval()
        out = []
        for i in range(0, len(steps), batch_size):
            batch = [torch.as_tensor(s, dtype=torch.float32) for s in steps[i : i + batch_size]]
            out.append(torch.softmax(self.net(batch), dim=1).numpy())
        return np.concatenate(out) if out else np.zeros((0, len(self.classes)), dtype=np.float32)


def from_runtime(model: ModelFile) -> TerrainModel:
    """The torch network of a model file's weights (checked against its description when read)."""
    net = TerrainRNN(len(model.channels), len(model.classes), model.config)
    net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in model.weights.items()}, strict=True)
    net.eval()
    fallbacks = [from_runtime(f) for f in model.fallbacks]
    return TerrainModel(
        net,
        model.classes,
        model.spec,
        model.channels,
        model.segmentation,
        dict(model.info),
        model.novelty,
        model.name,
        fallbacks,
    )


def load_model(path: str | Path) -> TerrainModel:
    """A model file as a torch network (for evaluation and retraining; the node reads
    :func:`~terrain_classifier.core.modelfile.load_model_file` without torch)."""
    return from_runtime(load_model_file(path))


def save_model(model: TerrainModel, path: str | Path) -> None:
    """Write the model file (safetensors, format 2) atomically."""
    save_model_file(model.runtime(), path)
