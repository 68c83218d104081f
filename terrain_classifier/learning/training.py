"""Fitting the classifier: supervised, FE (a classifier on a frozen predictor) and FE+FT (then the
whole stack fine-tuned), all through the one trainer.

Model selection uses validation examples (given, or carved from the training examples by group),
never the test data. The model file holds the whole experiment config it was trained with.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import torch
from torch import nn

from ..core import frontend, rocket
from ..core.novelty import Novelty
from ..data.datasets import Examples, grouped_split
from .config import ExperimentConfig, FitConfig
from .ensemble import merge
from .headfit import refit_head
from .network import TerrainModel, TerrainRNN
from .normalisation import channel_stats, set_normalisation
from .trainer import Classify, Outcome, batches, torch_device, train, train_schedule

if TYPE_CHECKING:
    from .semi import Predictor

Mode = Literal["supervised", "fe", "fe-ft"]
MODES: tuple[Mode, ...] = ("supervised", "fe", "fe-ft")


@dataclass
class FitResult:
    model: TerrainModel
    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = 0
    val_accuracy: float = float("nan")
    seconds: float = 0.0


def set_band_keep(net: nn.Module, exp: ExperimentConfig) -> None:
    """``net.nyquist``: the front-end's band mask from the robot file's source rates (before the
    front-end's training statistics, which read the masked bands)."""
    spectral = getattr(net, "spectral", None)
    if spectral is None or spectral.keep is None:
        return
    spec = exp.spec
    rates = spec.channel_rates(exp.channels)
    keep = frontend.band_keep(exp.net.window, exp.net.bands, exp.net.dc, spec.sample_rate_hz, rates)
    spectral.keep.copy_(torch.from_numpy(keep).float())


def set_prototypes(net: TerrainRNN, steps: list[np.ndarray], seed: int) -> np.ndarray:
    """The kernel head's prototypes (``net.prototypes`` of the training steps, drawn at random when
    there are more) and the standardisation of the pooled features, from the training steps'
    pooled features. Returns, per prototype, the index of the step it is."""
    with torch.no_grad():
        pooled = torch.cat([net.pooled([torch.from_numpy(np.ascontiguousarray(x)) for x in b]) for b in batches(steps)])
    mean, std = channel_stats([pooled.double().numpy()])
    n = net.proto_points.shape[0]
    pick = np.sort(np.random.default_rng(seed).choice(len(steps), size=n, replace=False))
    with torch.no_grad():
        net.proto_mean.copy_(torch.from_numpy(mean))
        net.proto_std.copy_(torch.from_numpy(std))
        net.proto_points.copy_((pooled[pick] - net.proto_mean) / net.proto_std)
    return pick


def _objective(cfg: FitConfig) -> Classify:
    """The supervised objective of a member's runs (the first, and fit.retrain_all's again)."""
    return Classify(cfg.l2)


def _phases(cfg: FitConfig, first: Outcome, best: Outcome, ft_lr: float) -> list[tuple[list[float], bool]]:
    """The epochs a member's runs chose, as ``fit.retrain_all`` repeats them: (learning rate per
    epoch, predictor trainable) per phase. One phase for supervised and FE (``first.epoch`` epochs at
    the rates that run used); FE+FT, when fine-tuning was kept, a second from FE's best epoch on,
    the predictor trainable, at the fine-tuning run's rates."""
    fe = [cfg.lr] + [h["lr"] for h in first.history[: first.epoch - 1]]
    ft_epochs = best.epoch - len(first.history)  # > 0 only when FE+FT kept its fine-tuning
    if ft_epochs <= 0:
        return [(fe, False)]
    ft_history = best.history[len(first.history) :]
    return [(fe, False), ([ft_lr] + [h["lr"] for h in ft_history[: ft_epochs - 1]], True)]


def _retrained(
    net: TerrainRNN,
    n_inputs: int,
    n_classes: int,
    exp: ExperimentConfig,
    cfg: FitConfig,
    phases: list[tuple[list[float], bool]],
    xs: list[torch.Tensor],
    y: torch.Tensor,
    split: tuple[np.ndarray, np.ndarray],
    predictor: Predictor | None,
) -> TerrainRNN:
    """``fit.retrain_all``: a network of ``net``'s seed and buffers (normalisation, prototypes; on a
    predictor, its stack as FE began) trained on the training and validation steps for the epochs
    and at the rates ``net``'s runs chose (:func:`_phases`)."""
    torch.manual_seed(cfg.seed)
    again = build_net(n_inputs, n_classes, exp, predictor)
    again.load_state_dict({n: b for n, b in net.named_buffers()}, strict=False)
    again.to(xs[0].device)
    for lrs, predictor_trainable in phases:
        if again.pre is not None:
            again.pre.requires_grad_(predictor_trainable)
        train_schedule(again, _objective(cfg), xs, y, np.concatenate(split), cfg, lrs)
    if again.pre is not None:
        again.pre.requires_grad_(False)
    return again.to("cpu").eval()


def set_rocket(net: TerrainRNN, steps: list[np.ndarray], seed: int) -> None:
    """``net.rocket``'s random convolutions drawn from the training ``steps`` in the network's
    normalised units (core/rocket.py), into its buffers."""
    front = net.convolutions
    assert front is not None
    z = [net.samples(torch.from_numpy(np.ascontiguousarray(x))).numpy() for x in steps]
    drawn = rocket.draw(z, net.net.rocket, seed, net.net.rocket_span)
    with torch.no_grad():
        net.rocket_channels.copy_(torch.from_numpy(drawn.channels))
        net.rocket_biases.copy_(torch.from_numpy(drawn.biases))


def for_refit(
    net: TerrainRNN, steps: list[np.ndarray], seed: int, stats: bool, prototypes: int, convolutions: int = 0
) -> tuple[TerrainRNN, np.ndarray | None]:
    """``net``'s head rebuilt for :func:`headfit.refit_head` to fit on ``steps``: the same RNN and
    training statistics; with ``stats`` the step statistics beside the pooled features (their
    weights 0: ``net`` trained without them); and the kernel's ``prototypes`` drawn again from
    ``steps`` in that space (with ``fit.retrain_all``, every labelled step, as the network learnt
    from). Gradient descent never sees the statistics: with them in the head from the start,
    training lowered the held-out figures (docs/results/choosing.md, 2026-12-17 (ce42328)). With
    ``convolutions`` (``net.rocket``), that many random-convolution features too, drawn from
    ``steps`` (:func:`set_rocket`), their weights 0."""
    span = rocket.median_length(steps) if convolutions else 0
    cfg = replace(net.net, stats=stats, prototypes=prototypes if net.net.prototypes else 0, rocket=convolutions,
                  rocket_span=span)  # fmt: skip
    wide = TerrainRNN(len(net.mean), net.out.out_features, cfg)
    kept = {k: v for k, v in net.state_dict().items() if not k.startswith(("out.", "proto_", "rocket_"))}
    missing = set(wide.load_state_dict(kept, strict=False).missing_keys)
    assert all(k.startswith(("out.", "proto_", "rocket_")) for k in missing), missing
    with torch.no_grad():
        wide.out.weight.zero_()
        wide.out.weight[:, : net.out.in_features] = net.out.weight
        wide.out.bias.copy_(net.out.bias)
    pick = set_prototypes(wide, steps, seed) if wide.proto_out is not None else None
    if convolutions:
        set_rocket(wide, steps, seed)
    return wide.eval(), pick


def check_predictor(predictor: Predictor, exp: ExperimentConfig) -> None:
    """A predictor can carry a classifier only for the inputs, steps and channels it was trained on."""
    if predictor.spec.to_dict() != exp.spec.to_dict() or predictor.segmentation != exp.segmentation:
        raise ValueError("the predictor's input spec or segmentation differs from this experiment's config")
    if tuple(predictor.channels) != exp.channels:
        raise ValueError(
            f"the predictor reads {len(predictor.channels)} channels ({', '.join(predictor.channels)}), "
            f"data.sensors gives {len(exp.channels)}: train with the predictor's sensors"
        )
    if exp.net.nyquist:
        raise ValueError(
            "net.nyquist is not available on a predictor (its front-end reads every band): set net.nyquist false"
        )


def build_net(n_inputs: int, n_classes: int, exp: ExperimentConfig, predictor: Predictor | None) -> TerrainRNN:
    """The classifier network; on a predictor, its GRU (frozen) and normalisation come first."""
    if predictor is None:
        return TerrainRNN(n_inputs, n_classes, exp.net)
    pre = predictor.net
    net_cfg = replace(
        exp.net,
        deltas=pre.deltas,
        norm=pre.norm,
        predictor_hidden=pre.rnn.hidden_size,
        predictor_layers=pre.rnn.num_layers,
        frontend=pre.cfg.frontend,
        window=pre.cfg.window,
        hop=pre.cfg.hop,
        bands=pre.cfg.bands,
        dc=pre.cfg.dc,
    )
    net = TerrainRNN(n_inputs, n_classes, net_cfg)
    assert net.pre is not None
    net.pre.load_state_dict(pre.rnn.state_dict())
    for name in ("mean", "std", "delta_std", *(("feat_mean", "feat_std") if net_cfg.frames else ())):
        getattr(net, name).copy_(getattr(pre, name))
    net.pre.requires_grad_(False)
    return net


def min_samples(exp: ExperimentConfig) -> int:
    """The fewest samples an example needs: one front-end window, or one sample."""
    return exp.net.window if exp.net.frames else 1


def long_enough(examples: Examples, exp: ExperimentConfig) -> Examples:
    """The examples the network can read (a step shorter than one front-end window has no frame)."""
    need = min_samples(exp)
    keep = [i for i, x in enumerate(examples.x) if len(x) >= need]
    if len(keep) == len(examples):
        return examples
    out = examples.subset(keep)
    out.report = replace(out.report, skipped_steps=out.report.skipped_steps.copy())
    out.report.skipped_steps["too_short_for_frontend"] += len(examples) - len(keep)
    return out


def successors(examples: Examples, among: np.ndarray, gap_s: float = 0.1) -> np.ndarray:
    """Per example, the index of the window that follows it back to back (same recording and class,
    starting at most ``gap_s`` after it ends, no overlap), both in ``among``; else -1."""
    out = np.full(len(examples), -1)
    by_recording: dict[str, list[int]] = {}
    for i in among:
        by_recording.setdefault(examples.recordings[i], []).append(int(i))
    for idx in by_recording.values():
        idx.sort(key=lambda i: examples.spans[i][0])
        for a, b in zip(idx, idx[1:]):
            gap = examples.spans[b][0] - examples.spans[a][1]
            if 0 <= gap <= gap_s and examples.labels[a] == examples.labels[b]:
                out[a] = b
    return out


def _examples(
    examples: Examples, val: Examples | None, exp: ExperimentConfig
) -> tuple[list[np.ndarray], list[str], list[str], tuple[np.ndarray, np.ndarray], np.ndarray]:
    """Arrays, labels and groups of the training (then validation) examples, the (train, val)
    indices, and each example's successor (:func:`successors`, within its own side of the split)."""
    if len(examples) < 2:
        raise ValueError(f"too few usable examples to train on ({examples.summary()})")
    if any(lab is None for lab in examples.labels):
        raise ValueError("the training examples must all be labelled")
    examples, val = long_enough(examples, exp), None if val is None else long_enough(val, exp)
    xs, labels = examples.columns(exp.channels), [str(lab) for lab in examples.labels]
    if val is None:
        split = grouped_split(examples.groups, exp.fit.val_fraction, exp.fit.seed, labels)
        nexts = np.full(len(examples), -1)
        for side in split:
            nexts[side] = successors(examples, side)[side]
        return xs, labels, examples.groups, split, nexts
    if not len(val):
        raise ValueError("the validation set is empty")
    split = (np.arange(len(xs)), np.arange(len(xs), len(xs) + len(val)))
    nexts = successors(examples, split[0])
    val_nexts = successors(val, np.arange(len(val)))
    nexts = np.concatenate([nexts, np.where(val_nexts >= 0, val_nexts + len(xs), -1)])
    labels += [str(lab) for lab in val.labels]
    return xs + val.columns(exp.channels), labels, examples.groups + val.groups, split, nexts


def novelty_states(net: TerrainRNN, xs: list[np.ndarray], inputs: str) -> np.ndarray:
    """What the novelty score reads of each step (``inputs``): the network's final state, the step's
    mean frame features, or both."""
    hs, frames = [], []
    with torch.no_grad():
        for batch in batches([torch.from_numpy(x) for x in xs]):
            h, feats = net.encode_with_features(batch)
            hs.append(h.numpy())
            frames += [f.double().mean(0).numpy() for f in feats]
    h, f = np.concatenate(hs), np.stack(frames)
    return {"state": h, "state+frames": np.concatenate([h, f], axis=1), "frames": f}[inputs]


def crossfit_scores(states: np.ndarray, labels: np.ndarray, groups: list[str]) -> np.ndarray | None:
    """Each step's novelty score under class means and covariance fitted without its recording (a
    grouped 5-fold, or one fold per recording below 5): as a step of a new recording meets the
    statistics. None with fewer than 3 recordings."""
    from sklearn.model_selection import GroupKFold

    n_groups = len(set(groups))
    if n_groups < 3:
        return None
    out = np.empty(len(states))
    for a, b in GroupKFold(min(5, n_groups)).split(states, labels, groups):
        out[b] = Novelty.statistics(states[a], labels[a], quantile=1.0).scores(states[b])  # no threshold needed
    return out


def fit_novelty(
    net: TerrainRNN,
    xs: list[np.ndarray],
    labels: np.ndarray,
    groups: list[str],
    split: tuple[np.ndarray, np.ndarray],
    cfg: FitConfig,
    inputs: str = "state",
) -> tuple[Novelty, dict[str, float | None]]:
    """The novelty statistics of a trained network: class means and covariance of what it scores
    (``inputs``) on the training split, the threshold a quantile (``cfg.novelty_quantile``) of the
    validation split's scores or, with ``cfg.novelty_threshold`` crossfit, of every step's
    :func:`crossfit_scores`. Returns it, and the threshold each way would give (None: not available)."""
    states = novelty_states(net, xs, inputs)
    train, val = split
    novelty = Novelty.fit(states[train], labels[train], states[val], cfg.novelty_quantile, inputs)
    crossfit = crossfit_scores(states, labels, groups)
    both = {
        "validation": novelty.threshold,
        "crossfit": None if crossfit is None else float(np.quantile(crossfit, cfg.novelty_quantile)),
    }
    if cfg.novelty_threshold == "crossfit":
        check_crossfit(cfg, groups)
        novelty = replace(novelty, threshold=both["crossfit"])
    return novelty, both


def check_crossfit(cfg: FitConfig, groups: list[str]) -> None:
    """``fit.novelty_threshold crossfit`` holds out recordings: it needs 3 or more (checked before training)."""
    if cfg.novelty_threshold == "crossfit" and len(set(groups)) < 3:
        raise ValueError(
            f"fit.novelty_threshold crossfit needs labelled steps of 3 or more recordings, not "
            f"{len(set(groups))}: set fit.novelty_threshold validation"
        )


def _fine_tune(
    net: TerrainRNN, first: Outcome, run: Callable[[float, str], Outcome], exp: ExperimentConfig
) -> tuple[Outcome, dict[str, Any]]:
    """FE+FT: the whole stack from FE's best state at ft_lr_factor x the learning rate; FE's weights
    are kept unless fine-tuning reaches at least FE's validation accuracy."""
    assert net.pre is not None
    net.load_state_dict(first.state)
    net.pre.requires_grad_(True)
    ft = run(exp.fit.lr * exp.fit.ft_lr_factor, "fine-tune")
    stage = {"best_epoch": ft.epoch, "val_accuracy": ft.monitor, "epochs": len(ft.history)}
    if ft.monitor >= first.monitor:
        best = Outcome(ft.state, ft.monitor, len(first.history) + ft.epoch)
    else:
        best = Outcome(first.state, first.monitor, first.epoch)
    best.history = first.history + ft.history
    return best, stage


@dataclass
class _Prepared:
    """The labelled steps as the training stages read them: numpy for the statistics and the refit,
    tensors on the training device for the networks."""

    xs_np: list[np.ndarray]
    labels: list[str]
    groups: list[str]
    split: tuple[np.ndarray, np.ndarray]  # (training, validation) indices
    nexts: np.ndarray  # each step's back-to-back successor in its recording and side of the split, or -1
    classes: list[str]
    device: torch.device
    xs: list[torch.Tensor]
    y: torch.Tensor

    @property
    def val(self) -> tuple[list[torch.Tensor], torch.Tensor]:
        return [self.xs[i].cpu() for i in self.split[1]], self.y.cpu()[self.split[1]]


@dataclass
class _Member:
    net: TerrainRNN
    best: Outcome
    stages: dict[str, Any]


def _check_request(exp: ExperimentConfig, predictor: Predictor | None, mode: Mode) -> None:
    """A mode, predictor and config that go together, refused before any data is read."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, not {mode!r}")
    if (predictor is None) != (mode == "supervised"):
        raise ValueError("modes fe and fe-ft need a predictor; supervised takes none")
    supervised_only = {  # every one named at once (config/vulpi.yaml sets both), not one per run
        "fit.ensemble=1": exp.fit.ensemble > 1,  # a predictor's stack is not merged
        "net.nyquist=false": exp.net.nyquist,  # the predictor's front-end reads every band
    }
    if predictor is not None and any(supervised_only.values()):
        sets = " ".join(f"--set {k}" for k, on in supervised_only.items() if on)
        raise ValueError(f"mode {mode} trains one network on a predictor's stack; set for it: {sets}")
    if predictor is not None:
        check_predictor(predictor, exp)


def _prepare(examples: Examples, val: Examples | None, exp: ExperimentConfig, classes: list[str] | None) -> _Prepared:
    """Stage 1: the training and validation steps, their classes, on the training device."""
    xs_np, labels, groups, split, nexts = _examples(examples, val, exp)
    check_crossfit(exp.fit, groups)
    classes = sorted(set(labels)) if classes is None else list(classes)
    if len(classes) < 2:  # a one-class model would publish that class, probability 1, on any ground
        raise ValueError(f"a terrain classifier needs labelled steps of at least two terrains; found {classes}")
    if set(labels) - set(classes):
        raise ValueError(f"labels {sorted(set(labels) - set(classes))} are not among the classes {classes}")
    device = torch_device(exp.fit)
    xs = [torch.from_numpy(np.ascontiguousarray(x)).to(device) for x in xs_np]
    y = torch.tensor([classes.index(lab) for lab in labels]).to(device)
    return _Prepared(xs_np, labels, groups, split, nexts, classes, device, xs, y)


def _train_members(
    data: _Prepared, exp: ExperimentConfig, predictor: Predictor | None, mode: Mode, progress: bool
) -> tuple[list[_Member], list[TerrainRNN], np.ndarray | None]:
    """Stage 2: each network of the ensemble trained (and fine-tuned, and retrained on every step
    with ``fit.retrain_all``); with retrain_all, each as early stopping chose it too; the
    prototypes' steps."""
    cfg, split = exp.fit, data.split
    members: list[_Member] = []
    proto_steps = None  # per prototype, its step's position among the steps the refit reads
    chosen: list[TerrainRNN] = []  # fit.retrain_all: each member as early stopping chose it
    if exp.net.prototypes > len(split[0]):  # a kernel head on every training window when there are fewer
        exp_net = replace(exp, net=replace(exp.net, prototypes=len(split[0])))
    else:
        exp_net = exp
    exp_net = replace(exp_net, net=replace(exp_net.net, stats=False, rocket=0))  # added after training: for_refit
    for k in range(cfg.ensemble):  # member k: seed + k (its initial weights, batch order, augmentation)
        member_cfg = replace(cfg, seed=cfg.seed + k)
        torch.manual_seed(member_cfg.seed)
        net = build_net(len(exp.channels), len(data.classes), exp_net, predictor)
        if predictor is None and not members:
            set_band_keep(net, exp)
            set_normalisation(net, [data.xs_np[i] for i in split[0]])
        elif predictor is None:  # the same training steps: the first member's statistics
            net.load_state_dict({n: b for n, b in members[0].net.named_buffers()}, strict=False)
        if net.proto_out is not None and not members:  # shared by every member (the first's buffers)
            proto_steps = set_prototypes(net, [data.xs_np[i] for i in split[0]], cfg.seed)
        net.to(data.device)

        def run(lr: float, desc: str, net: TerrainRNN = net, member_cfg: FitConfig = member_cfg) -> Outcome:
            return train(net, _objective(member_cfg), data.xs, data.y, split, member_cfg, lr=lr, desc=desc,
                         progress=progress)  # fmt: skip

        best = first = run(cfg.lr, "train")
        stages = {"first": {"best_epoch": first.epoch, "val_accuracy": first.monitor, "epochs": len(first.history)}}
        if mode == "fe-ft":
            best, stages["fine_tune"] = _fine_tune(net, first, run, exp)
        net.load_state_dict(best.state)
        if cfg.retrain_all:  # again from the same start, on every labelled step
            chosen.append(net.to("cpu").eval())
            phases = _phases(member_cfg, first, best, cfg.lr * exp.fit.ft_lr_factor)
            net = _retrained(net, len(exp.channels), len(data.classes), exp_net, member_cfg, phases, data.xs, data.y,
                             split, predictor)  # fmt: skip
            stages["retrain_all"] = {
                "epochs": sum(len(lrs) for lrs, _ in phases),
                "steps": len(split[0]) + len(split[1]),
            }
            if len(phases) > 1:  # FE+FT: of which the predictor trainable
                stages["retrain_all"]["fine_tune_epochs"] = len(phases[1][0])
        members.append(_Member(net.to("cpu").eval(), best, stages))
    return members, chosen, proto_steps


def _merged(members: list[_Member], chosen: list[TerrainRNN], data: _Prepared) -> tuple[_Member, float | None]:
    """Stage 3: the ensemble's members merged into one network (its validation accuracy), and with
    retrain_all the validation accuracy of the networks before they saw the validation split."""
    val_x, val_y = data.val
    held_out = None
    if chosen:
        with torch.no_grad():
            held_out = Classify().validate(merge(chosen), val_x, val_y)["val_accuracy"]
    if len(members) == 1:
        return members[0], held_out
    net = merge([m.net for m in members])
    with torch.no_grad():
        merged_val = Classify().validate(net, val_x, val_y)["val_accuracy"]
    stages = {"members": [m.stages for m in members], "merged_val_accuracy": merged_val}
    best = members[0].best
    return _Member(net, Outcome(net.state_dict(), merged_val, best.epoch, best.history), stages), held_out


def _refitted(
    model: _Member, data: _Prepared, exp: ExperimentConfig, proto_steps: np.ndarray | None, held_out: float | None
) -> _Member:
    """Stage 4: the step statistics and prototypes for the refit, the head refitted to convergence
    (``fit.head_refit``, learning/headfit.py), and the validation figure that stands."""
    cfg, split = exp.fit, data.split
    net, best, stages = model.net, model.best, model.stages
    # the steps the head learns from: those the network trained on; the stacked refit reads every
    # labelled step (its choices are made on its own grouped folds), so the validation figure that
    # stands is the one before it
    every = cfg.retrain_all or (cfg.head_refit and cfg.refit_inputs == "stacked")
    seen = np.concatenate(split) if every else split[0]
    if every and held_out is None:
        held_out = best.monitor
    seen_x = [data.xs_np[i] for i in seen]
    if exp.net.stats or exp.net.rocket or (cfg.retrain_all and cfg.head_refit and exp.net.prototypes):  # for the refit
        net, proto_steps = for_refit(net, seen_x, cfg.seed, exp.net.stats, min(exp.net.prototypes, len(seen)),
                                     exp.net.rocket)  # fmt: skip
    if cfg.head_refit:  # the head to convergence on the training steps (learning/headfit.py)
        seen_y, seen_groups = data.y.cpu().numpy()[seen], [data.groups[i] for i in seen]
        at = {int(i): p for p, i in enumerate(seen)}  # successors as positions in seen_x
        seen_nexts = np.array([at.get(int(data.nexts[i]), -1) for i in seen])
        refit = refit_head(net, seen_x, seen_y, seen_groups, cfg.seed, cfg.refit_inputs, seen_nexts, cfg.refit_shifts,
                           proto_steps, cfg.refit_cv_prototypes)  # fmt: skip
        with torch.no_grad():
            refit["val_accuracy"] = Classify().validate(net, *data.val)["val_accuracy"]
        stages["head_refit"] = refit
        best = Outcome(net.state_dict(), refit["val_accuracy"], best.epoch, best.history)
    if held_out is not None:  # the split is in the training data now: its figure is the one before
        stages["retrain_all_val_accuracy_before"] = held_out
        best = Outcome(net.state_dict(), held_out, best.epoch, best.history)
    return _Member(net, best, stages)


def fit(
    examples: Examples,
    exp: ExperimentConfig,
    *,
    val: Examples | None = None,
    classes: list[str] | None = None,
    predictor: Predictor | None = None,
    mode: Mode = "supervised",
    progress: bool = True,
    provenance: dict[str, Any] | None = None,
) -> FitResult:
    """Train a classifier on labelled ``examples`` and return the best model (by validation accuracy).

    ``val``: the validation examples; without it, ``fit.val_fraction`` of the groups is held out.
    ``mode`` fe / fe-ft need a ``predictor`` (from :func:`semi.pretrain`); supervised takes none.
    The stages, in order: prepare the steps, train the members, merge them, refit the head, fit
    the novelty check; the model file records what each did (``training.stages``)."""
    _check_request(exp, predictor, mode)
    started = time.perf_counter()
    if exp.fit.threads:
        torch.set_num_threads(exp.fit.threads)
    data = _prepare(examples, val, exp, classes)
    members, chosen, proto_steps = _train_members(data, exp, predictor, mode, progress)
    model, held_out = _merged(members, chosen, data)
    model = _refitted(model, data, exp, proto_steps, held_out)
    net, best, stages = model.net, model.best, model.stages
    novelty, thresholds = fit_novelty(net, data.xs_np, data.y.cpu().numpy(), data.groups, data.split, exp.fit,
                                      exp.novelty_inputs)  # fmt: skip
    stages["novelty_thresholds"] = thresholds  # what each fit.novelty_threshold would give (terrain info)
    recordings = sorted(set(examples.recordings) | set(val.recordings if val is not None else []))
    training = {"device": str(data.device), "mode": mode, "stages": stages, "best_epoch": best.epoch}
    training |= {"epochs_run": len(best.history), "val_accuracy": best.monitor, "recordings": recordings}
    training |= {"train_steps": len(data.split[0]), "val_steps": len(data.split[1])}
    meta = {"experiment": exp.to_dict(), "training": training, "provenance": provenance or {}}
    result = TerrainModel(net, data.classes, exp.spec, exp.channels, exp.segmentation, meta, novelty)
    return FitResult(result, best.history, best.epoch, best.monitor, time.perf_counter() - started)


def check_fallbacks(exp: ExperimentConfig, subsets: list[str]) -> None:
    """Fallbacks are named sensor subsets of the robot, each once, each reading other channels than the
    primary model (one that reads the same would never be chosen: ValueError naming the bad one)."""
    known = sorted(exp.spec.subsets)
    bad = [s for s in subsets if s not in known]
    if bad:
        raise ValueError(f"--fallbacks {bad[0]!r} is not a sensor subset of robot {exp.spec.robot}; known: {known}")
    twice = sorted({s for s in subsets if subsets.count(s) > 1})
    if twice:
        raise ValueError(f"--fallbacks names {twice[0]!r} twice")
    same = [s for s in subsets if exp.spec.subsets[s] == exp.channels]
    if same:
        raise ValueError(
            f"--fallbacks {same[0]!r} reads the primary model's own channels (data.sensors "
            f"{exp.data.sensors}): a fallback is for when one of them is silent"
        )


def fit_fallbacks(
    examples: Examples,
    exp: ExperimentConfig,
    subsets: list[str],
    progress: bool = True,
    provenance: dict[str, Any] | None = None,
) -> list[TerrainModel]:
    """The degraded mode's models: the same experiment on each sensor subset of the robot (the same
    data and seed), best validation accuracy first. Novelty statistics are the primary's only."""
    check_fallbacks(exp, subsets)
    models = []
    for subset in subsets:
        sub_exp = replace(exp, data=replace(exp.data, sensors=subset))
        result = fit(examples, sub_exp, progress=progress, provenance=provenance)
        info = {"val_accuracy": result.val_accuracy, "best_epoch": result.best_epoch, "sensors": subset}
        models.append(replace(result.model, name=subset, novelty=None, info=info))
    return sorted(models, key=lambda m: -m.info["val_accuracy"])
