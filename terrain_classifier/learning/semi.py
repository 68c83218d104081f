"""Semi-supervised training (the paper's headline): a predictor RNN learns from unlabelled bags to
predict the next sample; a classifier RNN + FC trained on a few labels reads its outputs (FE), then
the whole stack is fine-tuned at a lower learning rate (FE+FT).

The predictor file holds the GRU, its next-sample head and the normalisation (training statistics,
causal), loaded without executing code. The classifier built on it (training.fit with a predictor)
is one ordinary model file whose network runs the predictor's GRU first; the node and replay run
it statefully, both RNNs advancing per sample.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence, pad_sequence

from ..core.inputs import InputSpec
from ..core.modelfile import PREDICTOR_FORMAT, ModelFileError, read_tagged, tagged_parts, write_tagged
from ..core.segmentation import SegmentationConfig
from ..data.datasets import Examples, grouped_split
from .config import ExperimentConfig
from .network import StepInputs
from .normalisation import set_normalisation
from .trainer import batches, torch_device, train

PREDICTOR_VERSION = 2  # 1: torch archive (still read, with torch); 2: safetensors


@dataclass(frozen=True)
class PredictorConfig:
    hidden: int = 48
    layers: int = 1
    deltas: bool = True
    norm: str = "train"  # train | causal_step (as NetConfig.norm; the classifier on top uses the same)
    frontend: str = "none"  # stft: the predictor reads front-end frames and predicts the next frame
    window: int = 32
    hop: int = 16
    bands: int = 8
    dc: bool = False

    @classmethod
    def for_experiment(cls, exp: ExperimentConfig, hidden: int | None = None) -> PredictorConfig:
        """The predictor of an experiment: net.hidden units (unless given), its inputs and normalisation."""
        n = exp.net
        return cls(hidden or n.hidden, 1, n.deltas, n.norm, n.frontend, n.window, n.hop, n.bands, n.dc)


class PredictorRNN(StepInputs):
    """GRU over normalised samples (or front-end frames) whose head predicts the next normalised
    sample (or frame), as the change from the current one, so an untrained head starts from the
    copy-the-last guess."""

    def __init__(self, n_inputs: int, cfg: PredictorConfig) -> None:
        frames = (cfg.window, cfg.hop, cfg.bands, cfg.dc) if cfg.frontend == "stft" else None
        super().__init__(n_inputs, cfg.deltas, cfg.norm, frames)
        self.cfg = cfg
        self.rnn = nn.GRU(self.n_features, cfg.hidden, num_layers=cfg.layers, batch_first=True)
        self.head = nn.Linear(cfg.hidden, self.n_features if frames else n_inputs)

    def _inputs_and_targets(self, step: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """What the GRU reads and what it predicts (the next row of), in normalised units."""
        f = self.features(step)
        return f, f if self.spectral is not None else (step - self.mean) / self.std

    def losses(self, steps: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean squared error of predicting z[t+1] from the state at t, and of copying z[t] (baseline),
        over every pair of consecutive samples (or frames) of the steps (normalised units)."""
        pairs = [self._inputs_and_targets(s) for s in steps]
        feats = [f for f, _ in pairs]
        lengths = torch.tensor([len(f) for f in feats])
        packed = pack_padded_sequence(
            pad_sequence(feats, batch_first=True), lengths, batch_first=True, enforce_sorted=False
        )
        out, _ = self.rnn(packed)
        h, _ = pad_packed_sequence(out, batch_first=True)
        z = pad_sequence([t for _, t in pairs], batch_first=True)
        pred = z[:, : h.shape[1]] + self.head(h)  # residual: the head predicts the change to the next sample
        mask = (torch.arange(z.shape[1])[None, :] < (lengths[:, None] - 1)).to(z.device)  # pairs t, t+1
        n = mask.sum().clamp(min=1) * z.shape[2]
        err = ((pred[:, :-1] - z[:, 1:]) ** 2 * mask[:, :-1, None]).sum() / n
        copy_err = ((z[:, :-1] - z[:, 1:]) ** 2 * mask[:, :-1, None]).sum() / n
        return err, copy_err


@dataclass
class Predictor:
    net: PredictorRNN
    spec: InputSpec
    channels: tuple[str, ...]
    segmentation: SegmentationConfig
    info: dict[str, Any] = field(default_factory=dict)

    def metadata(self) -> dict[str, Any]:
        return {
            "format": PREDICTOR_FORMAT,
            "format_version": PREDICTOR_VERSION,
            "channels": list(self.channels),
            "predictor": asdict(self.net.cfg),
            "input_spec": self.spec.to_dict(),
            "segmentation": self.segmentation.to_dict(),
            **self.info,
        }


@dataclass
class PretrainResult:
    predictor: Predictor
    history: list[dict[str, float]]
    val_mse: float
    val_copy_mse: float
    seconds: float


@dataclass
class PredictNext:
    """The predictor's objective: next-sample MSE; selection by the lowest validation MSE."""

    mode: Literal["max", "min"] = "min"

    def loss(self, net: nn.Module, xs: list[torch.Tensor], y: torch.Tensor | None) -> torch.Tensor:
        return net.losses(xs)[0]

    def validate(self, net: nn.Module, xs: list[torch.Tensor], y: torch.Tensor | None) -> dict[str, float]:
        parts = [(net.losses(b), len(b)) for b in batches(xs)]
        weights = [n for _, n in parts]
        mse = float(np.average([float(err) for (err, _), _ in parts], weights=weights))
        copy_mse = float(np.average([float(copy) for (_, copy), _ in parts], weights=weights))
        return {"monitor": mse, "val_mse": mse, "val_copy_mse": copy_mse}


def pretrain(
    examples: Examples,
    exp: ExperimentConfig,
    cfg: PredictorConfig,
    progress: bool = True,
    provenance: dict[str, Any] | None = None,
) -> PretrainResult:
    """Train the predictor on examples with or without labels; early stopping on a grouped validation split."""
    need = cfg.window + cfg.hop if cfg.frontend == "stft" else 2  # one pair of consecutive samples or frames
    usable = examples.subset([i for i, x in enumerate(examples.x) if len(x) >= need])
    if len(usable) < 2 or len(set(usable.groups)) < 2:
        raise ValueError(f"pretraining needs steps from at least two recordings ({examples.summary()})")
    started, fit_cfg = time.perf_counter(), exp.fit
    torch.manual_seed(fit_cfg.seed)
    if fit_cfg.threads:
        torch.set_num_threads(fit_cfg.threads)
    xs_np = usable.columns(exp.channels)
    split = grouped_split(usable.groups, fit_cfg.val_fraction, fit_cfg.seed)
    net = PredictorRNN(len(exp.channels), cfg)
    set_normalisation(net, [xs_np[i] for i in split[0]])
    device = torch_device(fit_cfg)
    net.to(device)
    xs = [torch.from_numpy(np.ascontiguousarray(x)).to(device) for x in xs_np]
    best = train(net, PredictNext(), xs, None, split, fit_cfg, desc="pretrain", progress=progress)
    net.load_state_dict(best.state)
    net.to("cpu").eval()
    copy_mse = best.history[best.epoch - 1]["val_copy_mse"]
    training = {
        "best_epoch": best.epoch,
        "val_mse": best.monitor,
        "val_copy_last_mse": copy_mse,
        "train_steps": len(split[0]),
        "val_steps": len(split[1]),
    }
    meta = {"experiment": exp.to_dict(), "training": training, "provenance": provenance or {}}
    predictor = Predictor(net, exp.spec, exp.channels, exp.segmentation, meta)
    return PretrainResult(predictor, best.history, best.monitor, copy_mse, time.perf_counter() - started)


def save_predictor(predictor: Predictor, path: str | Path) -> None:
    """Atomic write (temporary file, then rename): safetensors, as model files."""
    write_tagged(
        path, predictor.metadata(), {k: v.detach().cpu().numpy() for k, v in predictor.net.state_dict().items()}
    )


def load_predictor(path: str | Path) -> Predictor:
    """Read a predictor file with the safe loader; refuse anything else with the reason."""
    path = Path(path)
    meta, tensors, _ = read_tagged(path, "predictor", PREDICTOR_FORMAT)
    try:
        channels, spec, seg = tagged_parts(meta)
        cfg = PredictorConfig(**meta["predictor"])
        net = PredictorRNN(len(channels), cfg)
        net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in tensors.items()}, strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise ModelFileError(f"{path}: predictor file is incomplete or inconsistent ({e})") from e
    if not all(torch.isfinite(t).all() for t in net.state_dict().values()):
        raise ModelFileError(f"{path}: predictor weights hold NaN or Inf")
    net.eval()
    keys = {"format", "format_version", "channels", "predictor", "input_spec", "segmentation"}
    return Predictor(net, spec, channels, seg, {k: v for k, v in meta.items() if k not in keys})
