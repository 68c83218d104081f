"""Fitting the RNN classifier: Adam with L2, learning-rate drop on plateau, early stopping.

Model selection uses a validation split carved from the training data, grouped by recording, never
the test data. Progress (epoch, loss, validation accuracy) goes to a tqdm bar on stderr.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from ..core.inputs import InputSpec
from ..core.model import NetConfig, TerrainModel, TerrainRNN
from ..core.segmentation import SegmentationConfig
from ..data.datasets import StepSet, grouped_split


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


def set_normalisation(net: nn.Module, steps: list[np.ndarray]) -> None:
    """A network's mean, std and delta_std buffers from its training steps (causal: fixed after training)."""
    mean, std = channel_stats(steps)
    _, delta_std = channel_stats([np.diff(x, axis=0) for x in steps if len(x) > 1])
    net.mean.copy_(torch.from_numpy(mean))
    net.std.copy_(torch.from_numpy(std))
    net.delta_std.copy_(torch.from_numpy(delta_std))


def _l2(net: nn.Module) -> torch.Tensor:
    return sum((p**2).sum() for n, p in net.named_parameters() if "weight" in n)  # type: ignore[return-value]


@dataclass
class _Loop:
    """What the epoch loop needs: tensors on the device, indices, labels."""

    xs: list[torch.Tensor]
    y: torch.Tensor
    train: np.ndarray
    val: np.ndarray
    n_channels: int
    device: torch.device


def _epochs(
    net: TerrainRNN, loop: _Loop, cfg: FitConfig, lr: float, progress: bool, desc: str, history: list[dict[str, float]]
) -> tuple[dict[str, torch.Tensor], float, int]:
    """Adam with L2, LR drop on plateau, early stopping on the validation accuracy; the best state."""
    params = [p for p in net.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, mode="max", factor=cfg.lr_drop_factor, patience=cfg.lr_drop_patience, min_lr=min(cfg.min_lr, lr)
    )
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    best_state, best_acc, best_loss, best_epoch = copy.deepcopy(net.state_dict()), -1.0, np.inf, 0
    xs, y = loop.xs, loop.y
    xva, yva = [xs[i] for i in loop.val], y[loop.val]
    bar = tqdm(range(1, cfg.max_epochs + 1), desc=desc, unit="epoch", disable=not progress, leave=False)
    for epoch in bar:
        net.train()
        if net.pre is not None and not net.pre.weight_hh_l0.requires_grad:
            net.pre.eval()  # frozen (FE): no dropout there anyway, but keep it out of training mode
        order = rng.permutation(loop.train)
        total, count = 0.0, 0
        for b in range(0, len(order), cfg.batch_size):
            idx = order[b : b + cfg.batch_size]
            batch = [xs[i] for i in idx]
            if cfg.augment_gain:  # trial-to-trial sensor and terrain amplitude variation
                gains = torch.exp(cfg.augment_gain * torch.randn(len(idx), loop.n_channels, generator=gen))
                batch = [x * g for x, g in zip(batch, gains.to(loop.device))]
            logits = net(batch)
            loss = nn.functional.cross_entropy(logits, y[idx])
            obj = loss + cfg.l2 * _l2(net) if cfg.l2 else loss
            opt.zero_grad()
            obj.backward()
            if cfg.grad_clip:
                nn.utils.clip_grad_norm_(params, cfg.grad_clip)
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
        lr_now = opt.param_groups[0]["lr"]
        history.append(
            {"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss, "val_accuracy": val_acc, "lr": lr_now}
        )
        bar.set_postfix(loss=f"{train_loss:.3f}", val_acc=f"{val_acc:.3f}", lr=f"{lr_now:.1e}")
        if val_acc > best_acc or (val_acc == best_acc and val_loss < best_loss):
            best_state, best_acc, best_loss, best_epoch = copy.deepcopy(net.state_dict()), val_acc, val_loss, epoch
        if epoch - best_epoch >= cfg.patience:
            break
    bar.close()
    return best_state, best_acc, best_epoch


MODES = ("supervised", "fe", "fe-ft")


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
    val_data: StepSet | None = None,
    predictor: Any = None,
    mode: str = "supervised",
    ft_lr_factor: float = 0.1,
) -> FitResult:
    """Train on ``data`` and return the best model.

    Validation: ``val_data`` when given, else carved from ``data`` by recording. With a
    ``predictor`` (semi.Predictor) and mode ``fe``, the predictor's GRU is frozen under a new
    classifier RNN + FC; ``fe-ft`` then fine-tunes the whole stack at ``ft_lr_factor`` x the
    learning rate. The normalisation is then the predictor's, which its GRU was trained on.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, not {mode!r}")
    if (predictor is None) != (mode == "supervised"):
        raise ValueError("modes fe and fe-ft need a predictor; supervised takes none")
    if len(data.steps) < 2:
        raise ValueError(f"too few usable steps to train on ({data.summary()})")
    started = time.perf_counter()
    torch.manual_seed(cfg.seed)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    steps = data.steps + (val_data.steps if val_data is not None else [])
    labels = [str(s.label) for s in steps]
    classes = sorted(set(labels)) if classes is None else list(classes)
    unknown = set(labels) - set(classes)
    if unknown:
        raise ValueError(f"labels {sorted(unknown)} are not among the classes {classes}")
    cols = [spec.channels.index(c) for c in channels]
    xs_np = [s.data[:, cols] for s in steps]
    if val_data is not None:
        if not val_data.steps:
            raise ValueError("the validation set is empty")
        tr, va = np.arange(len(data.steps)), np.arange(len(data.steps), len(steps))
    else:
        tr, va = grouped_split(data.groups, labels, cfg.val_fraction, cfg.seed)
    device = cfg.torch_device()
    if predictor is not None:
        if tuple(predictor.channels) != tuple(channels):
            raise ValueError(f"the predictor reads {list(predictor.channels)}, the classifier {list(channels)}")
        net_cfg = replace(
            net_cfg,
            deltas=predictor.net.deltas,
            norm=predictor.net.norm,
            predictor_hidden=predictor.net.rnn.hidden_size,
            predictor_layers=predictor.net.rnn.num_layers,
        )
    net = TerrainRNN(len(channels), len(classes), net_cfg)
    if predictor is not None:
        net.pre.load_state_dict(predictor.net.rnn.state_dict())
        for name in ("mean", "std", "delta_std"):
            getattr(net, name).copy_(getattr(predictor.net, name))
        net.pre.requires_grad_(False)
    else:
        set_normalisation(net, [xs_np[i] for i in tr])
    net.to(device)
    loop = _Loop(
        [torch.from_numpy(np.ascontiguousarray(x)).to(device) for x in xs_np],
        torch.tensor([classes.index(lab) for lab in labels]).to(device),
        np.asarray(tr),
        np.asarray(va),
        len(channels),
        device,
    )
    history: list[dict[str, float]] = []
    best_state, best_acc, best_epoch = _epochs(net, loop, cfg, cfg.lr, progress, "train", history)
    stages = {"first": {"best_epoch": best_epoch, "val_accuracy": best_acc, "epochs": len(history)}}
    if mode == "fe-ft":
        net.load_state_dict(best_state)
        net.pre.requires_grad_(True)
        ft_history: list[dict[str, float]] = []
        ft_state, ft_acc, ft_epoch = _epochs(net, loop, cfg, cfg.lr * ft_lr_factor, progress, "fine-tune", ft_history)
        stages["fine_tune"] = {"best_epoch": ft_epoch, "val_accuracy": ft_acc, "epochs": len(ft_history)}
        if ft_acc >= best_acc:  # fine-tuning starts from the FE optimum: keep it unless it helped
            best_state, best_acc, best_epoch = ft_state, ft_acc, len(history) + ft_epoch
        history += ft_history
    net.load_state_dict(best_state)
    net.to("cpu")
    net.eval()
    meta = dict(info or {})
    meta.setdefault("training", {}).update(
        {
            "fit": asdict(cfg),
            "device": str(device),
            "mode": mode,
            "stages": stages,
            "best_epoch": best_epoch,
            "epochs_run": len(history),
            "val_accuracy": best_acc,
            "train_steps": int(len(tr)),
            "val_steps": int(len(va)),
            "recordings": sorted({s.recording for s in steps}),
        }
    )
    model = TerrainModel(net, classes, spec, tuple(channels), seg, meta)
    return FitResult(model, history, best_epoch, best_acc, time.perf_counter() - started)
