"""An ensemble of RNNs as one RNN: ``fit.ensemble`` networks trained from different seeds on the same
data, merged into one network whose state is theirs side by side.

N GRUs (or LSTMs) of H units reading the same inputs are one GRU of N x H units whose weight
matrices are block-diagonal within each gate; a head that averages the members' logits is one linear
layer over the joined states (each member's weights / N, the pooled features' weights averaged).
So the merged network computes exactly the mean of the members' logits, and the model file, the
numpy runtime, streaming and the node need nothing new: they run a wider RNN. On small training
sets (Vulpi grouped: about 250 windows) averaging seeds steadies what one network learns.
"""

from __future__ import annotations

from dataclasses import replace

import torch

from .network import TerrainRNN


def _gates(net: TerrainRNN) -> int:
    return 3 if net.net.cell == "gru" else 4


def _rnn_block(members: list[torch.Tensor], gates: int, hidden: int, shared_input: bool) -> torch.Tensor:
    """One RNN weight or bias (gates x hidden rows) of every member -> the merged one: member k's rows
    of each gate go to rows k x hidden.. of that gate; its columns to columns k x hidden.. unless the
    input is shared (the first layer's input weights: every member reads the same features)."""
    n, first = len(members), members[0]
    rows_out = gates * n * hidden
    if first.ndim == 1:
        out = torch.zeros(rows_out, dtype=first.dtype)
    else:
        out = torch.zeros(rows_out, first.shape[1] * (1 if shared_input else n), dtype=first.dtype)
    for k, w in enumerate(members):
        for g in range(gates):
            rows = slice(g * n * hidden + k * hidden, g * n * hidden + (k + 1) * hidden)
            part = w[g * hidden : (g + 1) * hidden]
            if w.ndim == 1:
                out[rows] = part
            elif shared_input:
                out[rows, :] = part
            else:
                out[rows, k * w.shape[1] : (k + 1) * w.shape[1]] = part
    return out


def merge(members: list[TerrainRNN]) -> TerrainRNN:
    """One network computing the mean of ``members``' logits (same shape, inputs and normalisation:
    trained on the same data from different seeds). Supervised networks only (no predictor)."""
    if not members:
        raise ValueError("an ensemble needs at least one network")
    first = members[0]
    if len(members) == 1:
        return first
    if any(m.pre is not None for m in members):
        raise ValueError("an ensemble merges supervised networks only (no predictor)")
    if any(m.net != first.net for m in members):
        raise ValueError("the networks of an ensemble must have the same configuration")
    n, h, fc, gates = len(members), first.net.hidden, first.net.fc, _gates(first)
    cfg = replace(first.net, hidden=n * h, fc=n * fc)
    n_inputs, n_classes = len(first.mean), first.out.out_features
    merged = TerrainRNN(n_inputs, n_classes, cfg)
    state = merged.state_dict()
    for name, buffer in first.named_buffers():  # the same training statistics in every member
        state[name] = buffer.clone()
    states = [m.state_dict() for m in members]
    for name in [k for k in states[0] if k.startswith("rnn.")]:
        shared = name.startswith("rnn.weight_ih_l0")
        state[name] = _rnn_block([s[name] for s in states], gates, h, shared)
    pooled = slice(h, None)  # the head's columns after the state: the pooled frame features, if any
    if fc:
        w = torch.zeros_like(state["fc.weight"])
        for k, m in enumerate(members):
            w[k * fc : (k + 1) * fc, k * h : (k + 1) * h] = m.fc.weight[:, :h]
            w[k * fc : (k + 1) * fc, n * h :] = m.fc.weight[:, pooled]
        state["fc.weight"] = w
        state["fc.bias"] = torch.cat([m.fc.bias for m in members]).detach()
        state["out.weight"] = torch.cat([m.out.weight for m in members], dim=1).detach() / n
    else:
        w = torch.zeros_like(state["out.weight"])
        for k, m in enumerate(members):
            w[:, k * h : (k + 1) * h] = m.out.weight[:, :h] / n
            w[:, n * h :] += m.out.weight[:, pooled] / n
        state["out.weight"] = w
    state["out.bias"] = torch.stack([m.out.bias for m in members]).mean(0).detach()
    if first.proto_out is not None:  # the same prototypes (the first member's buffers): the mean weights
        state["proto_out.weight"] = torch.stack([m.proto_out.weight for m in members]).mean(0).detach()
    merged.load_state_dict({k: v.detach() for k, v in state.items()}, strict=True)
    return merged.eval()
