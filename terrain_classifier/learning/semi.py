"""Semi-supervised training (the paper's headline): a predictor RNN learns from unlabelled bags to
predict the next sample; a classifier RNN + FC trained on a few labels reads its outputs (FE), then
the whole stack is fine-tuned at a lower learning rate (FE+FT).

The predictor file holds the GRU, its next-sample head and the normalisation (training statistics,
causal), loaded without executing code. The classifier built on it (training.fit with a predictor)
is one ordinary model file whose network runs the predictor's GRU first; the node and replay run
it statefully, both RNNs advancing per sample.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence, pad_sequence
from tqdm import tqdm

from ..core.inputs import InputSpec
from ..core.model import ModelFileError, load_tagged, normalise, save_atomic
from ..core.segmentation import SegmentationConfig
from ..data.datasets import StepSet, grouped_split
from .training import FitConfig, set_normalisation

PREDICTOR_FORMAT = "terrain_classifier.predictor"
PREDICTOR_VERSION = 1


@dataclass(frozen=True)
class PredictorConfig:
    hidden: int = 48
    layers: int = 1
    deltas: bool = True
    norm: str = "train"  # train | causal_step (as NetConfig.norm; the classifier on top uses the same)


class PredictorRNN(nn.Module):
    """GRU over normalised samples whose head predicts the next normalised sample (as the change
    from the current one, so an untrained head starts from the copy-last-sample guess)."""

    def __init__(self, n_inputs: int, cfg: PredictorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.deltas = cfg.deltas
        self.norm = cfg.norm
        n_features = 2 * n_inputs if cfg.deltas else n_inputs
        self.rnn = nn.GRU(n_features, cfg.hidden, num_layers=cfg.layers, batch_first=True)
        self.head = nn.Linear(cfg.hidden, n_inputs)
        self.register_buffer("mean", torch.zeros(n_inputs))
        self.register_buffer("std", torch.ones(n_inputs))
        self.register_buffer("delta_std", torch.ones(n_inputs))

    def losses(self, steps: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean squared error of predicting z[t+1] from the state at t, and of copying z[t] (baseline),
        over every sample pair of the steps (normalised units)."""
        feats = [normalise(s, self.mean, self.std, self.delta_std, self.deltas, self.norm) for s in steps]
        lengths = torch.tensor([len(s) for s in steps])
        packed = pack_padded_sequence(
            pad_sequence(feats, batch_first=True), lengths, batch_first=True, enforce_sorted=False
        )
        out, _ = self.rnn(packed)
        h, _ = pad_packed_sequence(out, batch_first=True)
        z = pad_sequence([(s - self.mean) / self.std for s in steps], batch_first=True)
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


def pretrain(
    data: StepSet,
    spec: InputSpec,
    seg: SegmentationConfig,
    channels: tuple[str, ...],
    cfg: PredictorConfig,
    fit_cfg: FitConfig,
    progress: bool = True,
    info: dict[str, Any] | None = None,
) -> PretrainResult:
    """Train the predictor on steps with or without labels; early stopping on a grouped validation split."""
    if len(data.steps) < 2 or len({s.recording for s in data.steps}) < 2:
        raise ValueError(f"pretraining needs steps from at least two recordings ({data.summary()})")
    started = time.perf_counter()
    torch.manual_seed(fit_cfg.seed)
    if fit_cfg.threads:
        torch.set_num_threads(fit_cfg.threads)
    cols = [spec.channels.index(c) for c in channels]
    xs_np = [s.data[:, cols] for s in data.steps if len(s.data) >= 2]
    groups = [s.recording for s in data.steps if len(s.data) >= 2]
    tr, va = grouped_split(groups, ["any"] * len(groups), fit_cfg.val_fraction, fit_cfg.seed)
    net = PredictorRNN(len(channels), cfg)
    set_normalisation(net, [xs_np[i] for i in tr])
    device = fit_cfg.torch_device()
    net.to(device)
    xs = [torch.from_numpy(np.ascontiguousarray(x)).to(device) for x in xs_np]
    opt = torch.optim.Adam(net.parameters(), lr=fit_cfg.lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, factor=fit_cfg.lr_drop_factor, patience=fit_cfg.lr_drop_patience, min_lr=fit_cfg.min_lr
    )
    rng = np.random.default_rng(fit_cfg.seed)
    best_state, best, best_copy, best_epoch = copy.deepcopy(net.state_dict()), np.inf, np.nan, 0
    history: list[dict[str, float]] = []
    bar = tqdm(range(1, fit_cfg.max_epochs + 1), desc="pretrain", unit="epoch", disable=not progress, leave=False)
    for epoch in bar:
        net.train()
        order = rng.permutation(tr)
        total = 0.0
        for b in range(0, len(order), fit_cfg.batch_size):
            idx = order[b : b + fit_cfg.batch_size]
            loss, _ = net.losses([xs[i] for i in idx])
            opt.zero_grad()
            loss.backward()
            if fit_cfg.grad_clip:
                nn.utils.clip_grad_norm_(net.parameters(), fit_cfg.grad_clip)
            opt.step()
            total += loss.item() * len(idx)
        with torch.no_grad():
            net.eval()
            pairs = [net.losses([xs[i] for i in va[k : k + 64]]) for k in range(0, len(va), 64)]
            weights = [len(va[k : k + 64]) for k in range(0, len(va), 64)]
            val = float(np.average([p[0].item() for p in pairs], weights=weights))
            val_copy = float(np.average([p[1].item() for p in pairs], weights=weights))
        sched.step(val)
        history.append({"epoch": epoch, "train_mse": total / len(tr), "val_mse": val, "val_copy_mse": val_copy})
        bar.set_postfix(val_mse=f"{val:.4f}", copy=f"{val_copy:.4f}")
        if val < best:
            best_state, best, best_copy, best_epoch = copy.deepcopy(net.state_dict()), val, val_copy, epoch
        if epoch - best_epoch >= fit_cfg.patience:
            break
    bar.close()
    net.load_state_dict(best_state)
    net.to("cpu")
    net.eval()
    meta = dict(info or {})
    meta["training"] = {
        "fit": asdict(fit_cfg),
        "best_epoch": best_epoch,
        "val_mse": best,
        "val_copy_last_mse": best_copy,
        "train_steps": int(len(tr)),
        "val_steps": int(len(va)),
    }
    predictor = Predictor(net, spec, tuple(channels), seg, meta)
    return PretrainResult(predictor, history, best, best_copy, time.perf_counter() - started)


def save_predictor(predictor: Predictor, path: str | Path) -> None:
    """Atomic write (temporary file, then rename), plain data only."""
    payload = {
        "format": PREDICTOR_FORMAT,
        "format_version": PREDICTOR_VERSION,
        "metadata": json.dumps(predictor.metadata()),
        "state_dict": {k: v.detach().cpu().clone() for k, v in predictor.net.state_dict().items()},
    }
    save_atomic(payload, path)


def load_predictor(path: str | Path) -> Predictor:
    """Read a predictor file with the safe loader; refuse anything else with the reason."""
    path = Path(path)
    payload = load_tagged(path, "predictor", PREDICTOR_FORMAT, PREDICTOR_VERSION)
    try:
        meta = json.loads(payload["metadata"])
        channels = tuple(meta["channels"])
        cfg = PredictorConfig(**meta["predictor"])
        spec = InputSpec.from_dict(meta["input_spec"])
        seg = SegmentationConfig.from_dict(meta["segmentation"])
        net = PredictorRNN(len(channels), cfg)
        net.load_state_dict(payload["state_dict"], strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise ModelFileError(f"{path}: predictor file is incomplete or inconsistent ({e})") from e
    if not all(torch.isfinite(t).all() for t in net.state_dict().values()):
        raise ModelFileError(f"{path}: predictor weights hold NaN or Inf")
    net.eval()
    keys = {"format", "format_version", "channels", "predictor", "input_spec", "segmentation"}
    return Predictor(net, spec, channels, seg, {k: v for k, v in meta.items() if k not in keys})
