"""The one training loop: Adam, gradient clipping, optional gain augmentation, learning-rate drop on
a validation plateau, early stopping, and the best state kept.

Supervised fitting, FE, FE+FT and predictor pretraining all run it; they differ only in their
:class:`Objective` (loss and validation metric) and in which parameters train (those with
``requires_grad``). Model selection sees the validation examples only, never a test fold.
"""

from __future__ import annotations

import contextlib
import copy
from dataclasses import dataclass, field
from typing import Literal, Protocol, TypeVar

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from .config import FitConfig

VAL_BATCH = 64


class Objective(Protocol):
    """What a training run optimises and how it is judged on the validation examples."""

    mode: Literal["max", "min"]  # whether a higher or a lower monitored value is better

    def loss(self, net: nn.Module, xs: list[torch.Tensor], y: torch.Tensor | None) -> torch.Tensor:
        """The training objective of one batch (what backward runs on)."""
        ...

    def validate(self, net: nn.Module, xs: list[torch.Tensor], y: torch.Tensor | None) -> dict[str, float]:
        """Validation figures; ``"monitor"`` is the value that selects the best epoch, ``"tiebreak"``
        (lower is better, optional) decides between epochs with equal monitor values."""
        ...


@dataclass
class Outcome:
    """The best epoch of a run: its state, its monitored value, and every epoch's figures."""

    state: dict[str, torch.Tensor]
    monitor: float
    epoch: int
    history: list[dict[str, float]] = field(default_factory=list)


def torch_device(cfg: FitConfig) -> torch.device:
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise ValueError("fit.device is cuda but no CUDA device is available: use fit.device auto or cpu")
    return torch.device("cuda" if cfg.device != "cpu" and torch.cuda.is_available() else "cpu")


def _better(figures: dict[str, float], best: dict[str, float] | None, mode: str) -> bool:
    if best is None:
        return True
    a, b = figures["monitor"], best["monitor"]
    if a != b:
        return a > b if mode == "max" else a < b
    return figures.get("tiebreak", 0.0) < best.get("tiebreak", 0.0)


def _train_mode(net: nn.Module) -> None:
    """Training mode, except for modules that are frozen (FE's predictor): they stay in eval mode."""
    net.train()
    for module in net.children():
        params = list(module.parameters())
        if params and not any(p.requires_grad for p in params):
            module.eval()


def _start(
    net: nn.Module, cfg: FitConfig, lr: float
) -> tuple[torch.optim.Optimizer, np.random.Generator, torch.Generator]:
    """A run's optimiser over the trainable parameters and its draws (batch order, augmentation) from
    ``cfg.seed``: :func:`train` and :func:`train_schedule` start alike, so a retraining reads the
    batches in the order its first run did."""
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=lr)
    return opt, np.random.default_rng(cfg.seed), torch.Generator().manual_seed(cfg.seed)


def _epoch(
    net: nn.Module,
    objective: Objective,
    xs: list[torch.Tensor],
    y: torch.Tensor | None,
    order: np.ndarray,
    cfg: FitConfig,
    opt: torch.optim.Optimizer,
    gen: torch.Generator,
) -> float:
    """One pass over the training examples in ``order``; the mean training loss."""
    params = [p for p in net.parameters() if p.requires_grad]
    total = 0.0
    for b in range(0, len(order), cfg.batch_size):
        idx = order[b : b + cfg.batch_size]
        batch = [xs[i] for i in idx]
        if cfg.augment_gain:  # trial-to-trial sensor and terrain amplitude variation
            gains = torch.exp(cfg.augment_gain * torch.randn(len(idx), batch[0].shape[1], generator=gen))
            batch = [x * g for x, g in zip(batch, gains.to(batch[0].device))]
        loss = objective.loss(net, batch, None if y is None else y[idx])
        opt.zero_grad()
        loss.backward()
        if cfg.grad_clip:
            nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        opt.step()
        total += float(loss.detach()) * len(idx)
    return total / max(len(order), 1)


Window = TypeVar("Window", torch.Tensor, np.ndarray)


def read_into(x: Window, successor: Window, offset: int) -> Window:
    """``x`` read from ``offset`` samples in, running on into ``successor`` (the next window of its
    recording): the same length, samples the two windows were cut apart at. Tensors or arrays."""
    cat = torch.cat if isinstance(x, torch.Tensor) else np.concatenate
    return cat([x[offset:], successor[:offset]])


def train(
    net: nn.Module,
    objective: Objective,
    xs: list[torch.Tensor],
    y: torch.Tensor | None,
    split: tuple[np.ndarray, np.ndarray],
    cfg: FitConfig,
    lr: float | None = None,
    desc: str = "train",
    progress: bool = True,
) -> Outcome:
    """Train ``net``'s trainable parameters on ``xs[split[0]]``, select on ``xs[split[1]]``.

    ``y`` holds one target per example (class indices), or None for a self-supervised objective. The
    net is left in its last state; the best state is in the returned :class:`Outcome`."""
    lr = cfg.lr if lr is None else lr
    train_idx, val_idx = split
    opt, rng, gen = _start(net, cfg, lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, mode=objective.mode, factor=cfg.lr_drop_factor, patience=cfg.lr_drop_patience, min_lr=min(cfg.min_lr, lr)
    )
    xva, yva = [xs[i] for i in val_idx], None if y is None else y[val_idx]
    best: dict[str, float] | None = None
    out = Outcome(copy.deepcopy(net.state_dict()), float("nan"), 0)
    bar = tqdm(range(1, cfg.max_epochs + 1), desc=desc, unit="epoch", disable=not progress, leave=False)
    with _frames_kept(net, xs):
        for epoch in bar:
            _train_mode(net)
            train_loss = _epoch(net, objective, xs, y, rng.permutation(train_idx), cfg, opt, gen)
            with torch.no_grad():
                net.eval()
                figures = objective.validate(net, xva, yva)
            sched.step(figures["monitor"])
            lr_now = opt.param_groups[0]["lr"]
            out.history.append({"epoch": epoch, "train_loss": train_loss, **figures, "lr": lr_now})
            bar.set_postfix(loss=f"{train_loss:.3f}", val=f"{figures['monitor']:.4f}", lr=f"{lr_now:.1e}")
            if _better(figures, best, objective.mode):
                best = figures
                out.state, out.monitor, out.epoch = copy.deepcopy(net.state_dict()), figures["monitor"], epoch
            if epoch - out.epoch >= cfg.patience:
                break
    bar.close()
    return out


def train_schedule(
    net: nn.Module,
    objective: Objective,
    xs: list[torch.Tensor],
    y: torch.Tensor | None,
    idx: np.ndarray,
    cfg: FitConfig,
    lrs: list[float],
) -> None:
    """Train ``net`` on ``xs[idx]`` for ``len(lrs)`` epochs, epoch k at learning rate ``lrs[k]``: a
    schedule another run chose on its validation split (fit.retrain_all), no selection here."""
    opt, rng, gen = _start(net, cfg, lrs[0] if lrs else cfg.lr)
    with _frames_kept(net, xs):
        for lr in lrs:
            for group in opt.param_groups:
                group["lr"] = lr
            _train_mode(net)
            _epoch(net, objective, xs, y, rng.permutation(idx), cfg, opt, gen)
    net.eval()


def _frames_kept(net: nn.Module, xs: list[torch.Tensor]) -> contextlib.AbstractContextManager:
    """The examples' front-end frames computed once for the run (StepInputs.frames_kept), where the
    network has a front-end (the predictor's, a classifier's)."""
    keep = getattr(net, "frames_kept", None)
    return keep(xs) if keep is not None else contextlib.nullcontext()


def batches(xs: list[torch.Tensor], size: int = VAL_BATCH) -> list[list[torch.Tensor]]:
    return [xs[i : i + size] for i in range(0, len(xs), size)]


def l2_penalty(net: nn.Module) -> torch.Tensor:
    """Sum of squared weights (not biases) of the trainable parameters, as in the paper."""
    return sum((p**2).sum() for n, p in net.named_parameters() if "weight" in n and p.requires_grad)  # type: ignore[return-value]


@dataclass
class Classify:
    """Cross-entropy (+ L2) on class indices; selection by validation accuracy, then loss."""

    l2: float = 0.0
    mode: Literal["max", "min"] = "max"

    def loss(self, net: nn.Module, xs: list[torch.Tensor], y: torch.Tensor | None) -> torch.Tensor:
        assert y is not None
        loss = nn.functional.cross_entropy(net(xs), y)
        return loss + self.l2 * l2_penalty(net) if self.l2 else loss

    def validate(self, net: nn.Module, xs: list[torch.Tensor], y: torch.Tensor | None) -> dict[str, float]:
        assert y is not None
        logits = torch.cat([net(b) for b in batches(xs)])
        loss = float(nn.functional.cross_entropy(logits, y))
        acc = float((logits.argmax(1) == y).float().mean())
        return {"monitor": acc, "tiebreak": loss, "val_accuracy": acc, "val_loss": loss}
