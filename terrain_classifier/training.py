"""Fitting the RNN classifier: Adam with L2, learning-rate drop on plateau, early stopping.

Model selection uses a validation split carved from the training data, grouped by recording, never
the test data. Progress (epoch, loss, validation accuracy) goes to a tqdm bar on stderr.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from .datasets import StepSet, grouped_split
from .inputs import InputSpec
from .model import NetConfig, TerrainModel, TerrainRNN
from .segmentation import SegmentationConfig


@dataclass(frozen=True)
class FitConfig:
    lr: float = 5e-3
    batch_size: int = 64
    l2: float = 1e-4  # on weights (not biases), as in the paper
    max_epochs: int = 40
    patience: int = 15  # epochs without validation improvement before stopping
    lr_drop_patience: int = 5  # epochs without improvement before the learning rate drops
    lr_drop_factor: float = 0.2
    min_lr: float = 5e-5
    val_fraction: float = 0.2
    grad_clip: float = 1.0
    seed: int = 0
    threads: int = 0  # torch threads; 0 keeps torch's default
    device: str = "auto"  # auto (CUDA when present), cpu, cuda
    augment_gain: float = 0.0  # sigma of a log-normal gain per channel and step, drawn anew each epoch

    def __post_init__(self) -> None:
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"fit.device must be auto, cpu or cuda, not {self.device!r}")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FitConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown training settings {sorted(unknown)}; known: {sorted(known)}")
        return cls(**d)

    def torch_device(self) -> torch.device:
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ValueError("fit.device is cuda but no CUDA device is available")
        return torch.device("cuda" if self.device != "cpu" and torch.cuda.is_available() else "cpu")


@dataclass
class FitResult:
    model: TerrainModel
    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = 0
    val_accuracy: float = float("nan")
    seconds: float = 0.0


def channel_stats(steps: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and std over all samples of the training steps (a floor keeps std > 0)."""
    x = np.concatenate(steps).astype(np.float64)
    mean, std = x.mean(axis=0), x.std(axis=0)
    std = np.where(std > 1e-6 * max(1.0, float(np.abs(mean).max())), std, 1.0)
    return mean.astype(np.float32), std.astype(np.float32)


def _l2(net: nn.Module) -> torch.Tensor:
    return sum((p**2).sum() for n, p in net.named_parameters() if "weight" in n)  # type: ignore[return-value]


def fit(
    data: StepSet,
    spec: InputSpec,
    seg: SegmentationConfig,
    channels: tuple[str, ...],
    net_cfg: NetConfig,
    cfg: FitConfig,
    classes: list[str] | None = None,
    progress: bool = True,
    info: dict[str, Any] | None = None,
) -> FitResult:
    """Train on ``data`` (validation carved from it by recording) and return the best model."""
    if len(data.steps) < 2:
        raise ValueError(f"too few usable steps to train on ({data.summary()})")
    started = time.perf_counter()
    torch.manual_seed(cfg.seed)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    labels = [str(s.label) for s in data.steps]
    classes = sorted(set(labels)) if classes is None else list(classes)
    unknown = set(labels) - set(classes)
    if unknown:
        raise ValueError(f"labels {sorted(unknown)} are not among the classes {classes}")
    cols = [spec.channels.index(c) for c in channels]
    xs_np = [s.data[:, cols] for s in data.steps]
    y = torch.tensor([classes.index(lab) for lab in labels])
    tr, va = grouped_split(data.groups, labels, cfg.val_fraction, cfg.seed)
    mean, std = channel_stats([xs_np[i] for i in tr])
    _, delta_std = channel_stats([np.diff(xs_np[i], axis=0) for i in tr if len(xs_np[i]) > 1])
    device = cfg.torch_device()
    xs = [torch.from_numpy(np.ascontiguousarray(x)).to(device) for x in xs_np]
    y = y.to(device)

    net = TerrainRNN(len(channels), len(classes), net_cfg)
    net.mean.copy_(torch.from_numpy(mean))
    net.std.copy_(torch.from_numpy(std))
    net.delta_std.copy_(torch.from_numpy(delta_std))
    net.to(device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, mode="max", factor=cfg.lr_drop_factor, patience=cfg.lr_drop_patience, min_lr=cfg.min_lr
    )
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    best_state, best_acc, best_loss, best_epoch = copy.deepcopy(net.state_dict()), -1.0, np.inf, 0
    history: list[dict[str, float]] = []
    xva, yva = [xs[i] for i in va], y[va]
    bar = tqdm(range(1, cfg.max_epochs + 1), desc="train", unit="epoch", disable=not progress, leave=False)
    for epoch in bar:
        net.train()
        order = rng.permutation(tr)
        total, count = 0.0, 0
        for b in range(0, len(order), cfg.batch_size):
            idx = order[b : b + cfg.batch_size]
            batch = [xs[i] for i in idx]
            if cfg.augment_gain:  # trial-to-trial sensor and terrain amplitude variation
                gains = torch.exp(cfg.augment_gain * torch.randn(len(idx), len(channels), generator=gen)).to(device)
                batch = [x * g for x, g in zip(batch, gains)]
            logits = net(batch)
            loss = nn.functional.cross_entropy(logits, y[idx])
            obj = loss + cfg.l2 * _l2(net) if cfg.l2 else loss
            opt.zero_grad()
            obj.backward()
            if cfg.grad_clip:
                nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
            opt.step()
            total += loss.item() * len(idx)
            count += len(idx)
        train_loss = total / max(count, 1)
        with torch.no_grad():
            net.eval()
            val_logits = torch.cat([net(xva[i : i + 64]) for i in range(0, len(xva), 64)])
            val_loss = float(nn.functional.cross_entropy(val_logits, yva))
            val_acc = float((val_logits.argmax(1) == yva).float().mean())
        sched.step(val_acc)
        lr = opt.param_groups[0]["lr"]
        history.append(
            {"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss, "val_accuracy": val_acc, "lr": lr}
        )
        bar.set_postfix(loss=f"{train_loss:.3f}", val_acc=f"{val_acc:.3f}", lr=f"{lr:.1e}")
        if val_acc > best_acc or (val_acc == best_acc and val_loss < best_loss):
            best_state, best_acc, best_loss, best_epoch = copy.deepcopy(net.state_dict()), val_acc, val_loss, epoch
        if epoch - best_epoch >= cfg.patience:
            break
    bar.close()
    net.load_state_dict(best_state)
    net.to("cpu")
    net.eval()
    meta = dict(info or {})
    meta.setdefault("training", {}).update(
        {
            "fit": asdict(cfg),
            "device": str(device),
            "best_epoch": best_epoch,
            "epochs_run": len(history),
            "val_accuracy": best_acc,
            "train_steps": int(len(tr)),
            "val_steps": int(len(va)),
            "recordings": sorted(set(data.groups)),
        }
    )
    model = TerrainModel(net, classes, spec, tuple(channels), seg, meta)
    return FitResult(model, history, best_epoch, best_acc, time.perf_counter() - started)
