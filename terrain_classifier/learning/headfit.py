"""``fit.head_refit``: after training, the network's head fitted again, to convergence, as the convex
problem it is once the RNN is fixed.

With ``net.fc: 0`` the head is linear in what it reads (the RNN's state at the step's end, the pooled
frame features, and with ``net.prototypes`` the kernel similarities), so fitting it is an L2
logistic regression. Gradient descent with early stopping on a validation split of a few dozen
windows leaves it where that split happened to like it; scikit-learn's solver takes it to the
optimum, with the L2 weight chosen by a grouped 3-fold over the training steps (a recording never on
both sides). The refitted head keeps the network's shape, so the model file, streaming and the node
are unchanged.

``fit.refit_inputs: kernel`` fits a kernel logistic regression instead: the kernel similarities as
they are and the state, standardised, at a small scale beside them. On Vulpi's inner folds the
standardised pooled features and similarities let the linear part overfit a few hundred windows,
where the kernel alone, as the RBF SVM baseline uses it, did not (docs/results/choosing.md).

``fit.refit_inputs: stacked`` (config/train.yaml) fits two blocks apart and mixes them on the same
grouped folds: the kernel similarities by hinge loss, the random convolutions (``net.rocket``) by
ridge; the GRU's state is not read (:func:`refit_stacked`).

``fit.refit_shifts: n`` gives the regression more rows than there are steps: each labelled step that
has a back-to-back successor (a wheeled robot's fixed windows) read again at n offsets into it, with
its class. A fixed window starts wherever the clock put it; the shifted reads are windows the
recording also holds. The prototypes stay the steps themselves.

``fit.refit_cv_prototypes: training``: in the grouped 3-fold that chooses C, each fold's held-out
steps lose their own kernel similarities (the prototypes drawn from them), as a step of a new
recording has no prototype of its own; with ``all`` a held-out step meets itself, at similarity 1,
so the folds score C on steps less new than a new recording's (docs/results/choosing.md).
"""

from __future__ import annotations

from typing import Any, get_args

import numpy as np
import torch

from .config import RefitCvPrototypes, RefitInputs
from .network import TerrainRNN
from .trainer import batches, read_into

C_GRID = (0.1, 1.0, 10.0)  # inverse L2 weights tried (scikit-learn's C, on standardised inputs)
KERNEL_C_GRID = (0.01, 0.1, 1.0, 10.0, 100.0)  # refit_inputs kernel: C tried (raw similarities)
# refit_inputs kernel: the standardised state's scale beside the raw kernel similarities, i.e. an L2
# weight on the state's weights 1 / scale^2 times the kernel's (chosen on Vulpi's inner folds, docs/results/choosing.md)
STATE_SCALE = 0.01
REFIT_INPUTS = get_args(RefitInputs)
CV_PROTOTYPES = get_args(RefitCvPrototypes)


def head_inputs(net: TerrainRNN, steps: list[np.ndarray]) -> np.ndarray:
    """What the head reads for each step: the linear head's inputs (state and pool), the kernel
    similarities, then the random-convolution features (steps, head + prototypes + features)."""
    out = []
    head = net.out.in_features
    with torch.no_grad():
        for b in batches([torch.from_numpy(np.ascontiguousarray(x)) for x in steps]):
            h = net.head_input(b)
            parts = [h[:, :head]]
            if net.proto_out is not None:
                parts.append(net.similarity(h[:, net.net.hidden : head]))
            parts.append(h[:, head:])
            out.append(torch.cat(parts, dim=1).double().numpy())
    return np.concatenate(out)


def shifted_reads(steps: list[np.ndarray], successors: np.ndarray, n: int) -> tuple[list[np.ndarray], np.ndarray]:
    """Each step with a successor (its index in ``steps``, or -1) read again from ``n`` offsets into it,
    at i / (n + 1) of its length: the same length, the samples of the two steps back to back. Returns
    the reads and, per read, the index of the step it was read from."""
    reads, origin = [], []
    for i, nxt in enumerate(successors):
        if nxt < 0 or n == 0:
            continue
        room = min(len(steps[i]), len(steps[nxt]))
        for o in sorted({int(round(k * len(steps[i]) / (n + 1))) for k in range(1, n + 1)}):
            if 1 <= o <= room:
                reads.append(read_into(steps[i], steps[nxt], o))
                origin.append(i)
    return reads, np.asarray(origin, dtype=int)


def _folds(y: np.ndarray, groups: list[str], seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """A grouped 3-fold over the training steps; with fewer than 3 groups a stratified 2-fold; none
    when a class has a single step."""
    from sklearn.model_selection import GroupKFold, StratifiedKFold

    if len(set(groups)) >= 3:
        return list(GroupKFold(3).split(y, y, groups))
    if np.unique(y, return_counts=True)[1].min() >= 2:
        return list(StratifiedKFold(2, shuffle=True, random_state=seed).split(y, y))
    return []


def _scaling(x: np.ndarray, hidden: int, head: int, inputs: str) -> tuple[np.ndarray, np.ndarray]:
    """The shift and scale that make the regression's inputs ``(x - shift) * scale``: ``all``, every
    column standardised; ``kernel``, the state standardised then x :data:`STATE_SCALE`, the pooled
    features left out (scale 0: their weights are 0) and the kernel similarities as they are (a kernel
    logistic regression: standardising each similarity blew up far prototypes' tiny ones)."""
    mu, sd = x.mean(0), x.std(0)
    sd = np.where(sd > 1e-9, sd, 1.0)
    if inputs == "all":
        return mu, 1.0 / sd
    shift, scale = np.zeros(x.shape[1]), np.zeros(x.shape[1])
    shift[:hidden], scale[:hidden], scale[head:] = mu[:hidden], STATE_SCALE / sd[:hidden], 1.0
    return shift, scale


def refit_head(
    net: TerrainRNN,
    steps: list[np.ndarray],
    y: np.ndarray,
    groups: list[str],
    seed: int,
    inputs: str = "all",
    successors: np.ndarray | None = None,
    shifts: int = 0,
    prototype_steps: np.ndarray | None = None,
    cv_prototypes: str = "all",
) -> dict[str, Any]:
    """Fit ``net``'s head (``out`` and ``proto_out``) to the training ``steps`` (labels ``y``, class
    indices) in place, reading ``inputs`` (:func:`_scaling`), with ``shifts`` reads of each step into
    its successor (:func:`shifted_reads`) as more rows; returns the C chosen and each C's grouped
    3-fold accuracy. The folds are drawn on the steps; a shifted read sits in its step's fold. With
    ``cv_prototypes`` training, a fold's held-out steps' own prototypes (``prototype_steps``: per
    prototype, the index in ``steps`` of the step it is, -1 for none) are left out of that fold."""
    from sklearn.linear_model import LogisticRegression

    if net.fc is not None:
        raise ValueError("fit.head_refit refits a linear head: it needs net.fc 0")
    if inputs == "stacked":
        return refit_stacked(net, steps, y, groups, seed, prototype_steps if cv_prototypes == "training" else None)
    if net.rocket_out is not None:
        raise ValueError("net.rocket's features are fitted by fit.refit_inputs stacked")
    if inputs not in REFIT_INPUTS or (inputs == "kernel" and net.proto_out is None):
        raise ValueError(f"fit.refit_inputs {inputs!r} does not fit this network (kernel needs net.prototypes)")
    if cv_prototypes not in CV_PROTOTYPES or (
        cv_prototypes == "training" and net.proto_out is not None and prototype_steps is None
    ):
        raise ValueError(f"fit.refit_cv_prototypes {cv_prototypes!r} needs the prototypes' steps")
    if net.proto_out is None:  # no prototype to hide
        cv_prototypes = "all"
    reads, origin = shifted_reads(steps, successors, shifts) if successors is not None else ([], np.zeros(0, int))
    x = head_inputs(net, steps + reads)
    rows_of = np.concatenate([np.arange(len(steps)), origin])  # per row, the step it is (or was read from)
    y_rows = y[rows_of]
    head = net.out.in_features
    shift, scale = _scaling(x, net.net.hidden, head, inputs)
    used = np.flatnonzero(scale)  # a column at scale 0 (kernel: the pooled features) has weight 0: left out
    z = (x[:, used] - shift[used]) * scale[used]
    grid = KERNEL_C_GRID if inputs == "kernel" else C_GRID

    def model(c: float) -> Any:
        return LogisticRegression(C=c, max_iter=5000)

    def fold_inputs(b: np.ndarray) -> np.ndarray:
        """The inputs with held-out steps ``b``'s own prototypes dropped (their columns 0: weight 0)."""
        if cv_prototypes == "all":
            return z
        out = z.copy()
        out[:, np.searchsorted(used, head + np.flatnonzero(np.isin(prototype_steps, b)))] = 0.0
        return out

    scores: dict[str, float] = {}
    folds = [(np.flatnonzero(np.isin(rows_of, a)), b) for a, b in _folds(y, groups, seed)]  # scored on steps
    inputs_of = [fold_inputs(b) for _, b in folds]
    for c in grid if folds else ():
        right = sum(
            int((model(c).fit(zf[a], y_rows[a]).predict(zf[b]) == y[b]).sum()) for (a, b), zf in zip(folds, inputs_of)
        )
        scores[str(c)] = right / sum(len(b) for _, b in folds)
    best = max(grid, key=lambda c: scores[str(c)]) if folds else 1.0  # the first (strongest L2) on a tie
    lr = model(best).fit(z, y_rows)
    n_classes = net.out.out_features
    coef = np.zeros((n_classes, x.shape[1]))
    intercept = np.full(n_classes, -1e3)  # a class without a training step is never the result
    rows = lr.classes_.astype(int)
    if len(rows) == 2:  # scikit-learn's binary model: one row, the logit of the second class
        coef[np.ix_(rows, used)] = np.stack([-lr.coef_[0] / 2, lr.coef_[0] / 2])
        intercept[rows] = [-lr.intercept_[0] / 2, lr.intercept_[0] / 2]
    else:
        coef[np.ix_(rows, used)], intercept[rows] = lr.coef_, lr.intercept_
    w = coef * scale  # back to the network's own units
    b = intercept - w @ shift
    with torch.no_grad():
        net.out.weight.copy_(torch.from_numpy(w[:, :head]))
        net.out.bias.copy_(torch.from_numpy(b))
        if net.proto_out is not None:
            net.proto_out.weight.copy_(torch.from_numpy(w[:, head:]))
    return {
        "C": best,
        "inner_accuracy": scores,
        "inputs": inputs,
        "shifted_reads": len(reads),
        "cv_prototypes": cv_prototypes,
    }


# fit.refit_inputs stacked: the ridge penalties tried, times the rows (on standardised columns); the
# hinge-loss machine's C tried on the raw kernel similarities; the similarities' share of the mixed
# decision tried on the grouped inner folds
RIDGE_GRID = tuple(10.0**k for k in range(-4, 3))
HINGE_C_GRID = (0.1, 1.0, 10.0, 100.0)
MIX_GRID = (0.0, 0.25, 0.5, 0.75, 1.0)


def _blocks(net: TerrainRNN) -> dict[str, slice]:
    """The column blocks of :func:`head_inputs` that the stacked refit fits apart: ``kernel`` the
    kernel similarities (without ``net.prototypes``: the state and the pool), ``rocket`` the
    random-convolution features."""
    head = net.out.in_features
    if net.proto_out is not None:
        width = head + net.proto_out.in_features
        blocks = {"kernel": slice(head, width)}
    else:
        width = head
        blocks = {"kernel": slice(0, head)}
    if net.rocket_out is not None:
        blocks["rocket"] = slice(width, width + net.rocket_out.in_features)
    return blocks


class _Ridge:
    """Ridge regressions of one-hot targets (+-1) on standardised columns, one Cholesky factor per
    penalty: the decision values of the fitted rows' complement, or the weights in raw units. With
    fewer rows than columns it solves the same problem in the rows' space (the dual: a rows x rows
    factor), as a few hundred steps against 4,000 random convolutions have."""

    def __init__(
        self, x: np.ndarray, targets: np.ndarray, products: tuple[np.ndarray, np.ndarray] | None = None
    ) -> None:
        """``products``: ``x.T @ x`` and ``x.T @ targets`` of these rows where the caller has them (the
        refit sums its folds' parts once, where each fold's own product cost as much again); the
        columns' means and spreads are always taken from ``x`` itself."""
        self.mu, sd = x.mean(0), x.std(0)
        self.scale = np.divide(1.0, sd, out=np.zeros_like(sd), where=sd > 1e-9)  # a constant column weighs 0
        self.y_mean = targets.mean(0)
        self.rows, centred = len(x), targets - self.y_mean
        self.dual = len(x) < x.shape[1]
        if self.dual:
            z = (x - self.mu) * self.scale
            self.z, self.gram, self.zy = z, z @ z.T, centred
        elif products is not None:  # the centred products from the raw ones, then scaled
            xx, xt = products
            s = self.scale
            self.gram = (xx - self.rows * np.outer(self.mu, self.mu)) * s[:, None] * s[None, :]
            self.zy = (xt - self.rows * np.outer(self.mu, self.y_mean)) * s[:, None]
        else:
            z = (x - self.mu) * self.scale
            self.gram, self.zy = z.T @ z, z.T @ centred

    def weights(self, alpha: float) -> np.ndarray:
        from scipy.linalg import cho_factor, cho_solve

        a = self.gram.copy()
        a[np.diag_indices_from(a)] += alpha * self.rows
        solved = cho_solve(cho_factor(a, overwrite_a=True), self.zy)
        return self.z.T @ solved if self.dual else solved

    def decision(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        return ((x - self.mu) * self.scale) @ w + self.y_mean

    def raw(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The weights (classes, columns) and bias (classes,) on the raw columns."""
        coef = (w * self.scale[:, None]).T
        return coef, self.y_mean - coef @ self.mu


class _Hinge:
    """One-vs-rest linear machines of squared hinge loss (scikit-learn's LinearSVC, liblinear) on the
    raw kernel similarities: a kernel SVM whose support is the prototypes, as the RBF SVM baseline
    draws its boundaries, with a decision linear in the similarities (the head's ``proto_out``)."""

    def __init__(self, x: np.ndarray, y: np.ndarray, n_classes: int) -> None:
        self.x, self.y, self.n_classes = x, y, n_classes

    def fit(self, c: float) -> tuple[np.ndarray, np.ndarray]:
        """The weights (classes, columns) and bias (classes,); a class without a row gets bias -1e3."""
        from sklearn.svm import LinearSVC

        coef = np.zeros((self.n_classes, self.x.shape[1]))
        bias = np.full(self.n_classes, -1e3)
        present = np.unique(self.y)
        if len(present) == 1:
            bias[present] = 1.0
            return coef, bias
        # the primal (Newton) solver: a few iterations for many rows of a few hundred columns, where the
        # dual took thousands at C 10 and above
        svm = LinearSVC(C=c, dual=False, max_iter=20000).fit(self.x, self.y)
        rows = svm.classes_.astype(int)
        if len(rows) == 2:  # one machine: the decision of the second class against the first
            coef[rows] = np.stack([-svm.coef_[0] / 2, svm.coef_[0] / 2])
            bias[rows] = [-svm.intercept_[0] / 2, svm.intercept_[0] / 2]
        else:
            coef[rows], bias[rows] = svm.coef_, svm.intercept_
        return coef, bias


def _temperature(d: np.ndarray, y: np.ndarray) -> float:
    """The factor on mixed decision values whose softmax has the least log loss on held-out rows."""
    from scipy.optimize import minimize_scalar

    def loss(log_t: float) -> float:
        z = np.exp(log_t) * d
        z = z - z.max(1, keepdims=True)
        return float(-(z[np.arange(len(y)), y] - np.log(np.exp(z).sum(1))).mean())

    return float(np.exp(minimize_scalar(loss, bounds=(-5.0, 8.0), method="bounded").x))


def refit_stacked(
    net: TerrainRNN,
    steps: list[np.ndarray],
    y: np.ndarray,
    groups: list[str],
    seed: int,
    prototype_steps: np.ndarray | None = None,
) -> dict:
    """``fit.refit_inputs: stacked``: the head as two linear machines, each on its block of columns
    (:func:`_blocks`): the raw kernel similarities by one-vs-rest squared hinge loss (:class:`_Hinge`),
    the random convolutions, standardised, by ridge regressions of one-hot targets (:class:`_Ridge`);
    their decision values, each divided by its spread, are mixed and scaled into logits. Each block's
    penalty, the mix and the scale are chosen on a grouped 3-fold over the training steps (a recording
    never on both sides; with ``prototype_steps``, per prototype the index of the step it is, a
    held-out step's own prototype left out, as ``fit.refit_cv_prototypes: training``); then each
    block is fitted on every step.

    The GRU's state and the pool are not read beside the similarities (their weights are 0): the
    network trained on these same steps, so the inner folds would score its state in-sample and
    choose it for that (docs/results/choosing.md, 2026-12-25). Without ``net.prototypes`` the first
    block is the state and the pool, by ridge. The ridge costs one Gram matrix and a few Cholesky
    factors per fold, the hinge machines read a few hundred columns: both linear in the steps. The
    result stays a linear head of the network's shape (``out``, ``proto_out``, ``rocket_out``), so
    the runtime needs nothing new."""
    x = head_inputs(net, steps)
    n_classes = net.out.out_features
    targets = np.where(np.arange(n_classes)[None, :] == y[:, None], 1.0, -1.0)
    blocks = _blocks(net)
    hinge = net.proto_out is not None  # the kernel block: the similarities, by hinge loss
    grids = {n: (HINGE_C_GRID if n == "kernel" and hinge else RIDGE_GRID) for n in blocks}
    folds = _folds(y, groups, seed)
    held: dict[str, dict[float, np.ndarray]] = {n: {a: np.zeros((len(y), n_classes)) for a in grids[n]} for n in blocks}
    # a ridge block read in the columns' space on every fold: its products summed from the folds' parts
    parts = {
        n: [(x[b, c].T @ x[b, c], x[b, c].T @ targets[b]) for _, b in folds]
        for n, c in blocks.items()
        if not (n == "kernel" and hinge) and folds and min(len(a) for a, _ in folds) >= c.stop - c.start
    }
    total = {n: (sum(p[0] for p in ps), sum(p[1] for p in ps)) for n, ps in parts.items()}
    for k, (a, b) in enumerate(folds):
        for name, cols in blocks.items():
            if name == "kernel" and hinge:
                sims = x[:, cols].copy()
                if prototype_steps is not None:  # a step of a new recording has no prototype of its own
                    sims[:, np.isin(prototype_steps, b)] = 0.0
                machine = _Hinge(sims[a], y[a], n_classes)
                for c in grids[name]:
                    coef, bias = machine.fit(c)
                    held[name][c][b] = sims[b] @ coef.T + bias
                continue
            products = (
                (total[name][0] - parts[name][k][0], total[name][1] - parts[name][k][1]) if name in parts else None
            )
            ridge = _Ridge(x[a, cols], targets[a], products)
            for alpha in grids[name]:
                held[name][alpha][b] = ridge.decision(x[b, cols], ridge.weights(alpha))
    scored = np.concatenate([b for _, b in folds]) if folds else np.zeros(0, int)

    def accuracy(d: np.ndarray) -> float:
        return float((d[scored].argmax(1) == y[scored]).mean()) if len(scored) else 0.0

    def strongest(name: str, a: float) -> tuple[float, float]:  # the most accurate, then the most regularised
        return accuracy(held[name][a]), -a if name == "kernel" and hinge else a

    # without folds every penalty scores 0: the most regularised of each grid, as before the hinge block
    penalties = {n: max(grids[n], key=lambda a, n=n: strongest(n, a)) for n in blocks}
    spread = {n: float(held[n][penalties[n]][scored].std()) or 1.0 if len(scored) else 1.0 for n in blocks}
    mixes = MIX_GRID if "rocket" in blocks else (1.0,)

    def mixed(share: float, d: dict[str, np.ndarray]) -> np.ndarray:
        out = share * d["kernel"] / spread["kernel"]
        return out + (1.0 - share) * d["rocket"] / spread["rocket"] if "rocket" in d else out

    chosen = {n: held[n][penalties[n]] for n in blocks}
    scores = {str(m): accuracy(mixed(m, chosen)) for m in mixes}
    share = max(mixes, key=lambda m: (scores[str(m)], -abs(m - 0.5)))  # the most even mix on a tie
    scale = _temperature(mixed(share, chosen)[scored], y[scored]) if len(scored) else 1.0
    weight = np.zeros((n_classes, x.shape[1]))
    bias = np.zeros(n_classes)
    for name, cols in blocks.items():
        if name == "kernel" and hinge:
            coef, b = _Hinge(x[:, cols], y, n_classes).fit(penalties[name])
        else:
            ridge = _Ridge(x[:, cols], targets, total.get(name))
            coef, b = ridge.raw(ridge.weights(penalties[name]))
        factor = scale * (share if name == "kernel" else 1.0 - share) / spread[name]
        weight[:, cols], bias = factor * coef, bias + factor * b
    head = net.out.in_features
    with torch.no_grad():
        net.out.weight.copy_(torch.from_numpy(weight[:, :head]))
        net.out.bias.copy_(torch.from_numpy(bias))
        end = head
        if net.proto_out is not None:
            end = head + net.proto_out.in_features
            net.proto_out.weight.copy_(torch.from_numpy(weight[:, head:end]))
        if net.rocket_out is not None:
            net.rocket_out.weight.copy_(torch.from_numpy(weight[:, end:]))
    return {
        "inputs": "stacked",
        "penalty": {n: penalties[n] for n in blocks},
        "kernel_loss": "hinge" if hinge else "ridge",
        "inner_accuracy": {n: accuracy(chosen[n]) for n in blocks} | {f"mix {m}": v for m, v in scores.items()},
        "kernel_share": share,
        "temperature": scale,
    }
