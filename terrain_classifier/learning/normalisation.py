"""A network's normalisation from its training steps: per-channel mean and std of the samples and
of their deltas, and of the front-end's frame features; fixed after training, so the node's
normalisation is causal."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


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
    if getattr(net, "spectral", None) is not None:  # the front-end's features, over the training frames
        with torch.no_grad():
            frames = [net.frame_features(torch.from_numpy(np.ascontiguousarray(x))).numpy() for x in steps]
        feat_mean, feat_std = channel_stats(frames)
        net.feat_mean.copy_(torch.from_numpy(feat_mean))
        net.feat_std.copy_(torch.from_numpy(feat_std))
