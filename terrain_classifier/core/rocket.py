"""The random-convolution front-end (``net.rocket``): MiniRocket's kernels, read causally.

Each feature is the proportion of a step's samples at which one fixed convolution of the
normalised signals exceeds a bias (the "proportion of positive values", PPV, of Dempster et al.,
MiniRocket, KDD 2021). A kernel is 9 taps, ``dilation`` samples apart, weighted -1 except 2 at three
of them (the 84 choices of three), summed over a subset of the channels. Every output reads the
present sample and the 8 dilated ones before it (causal, where MiniRocket centres its kernels), so a
step's feature is a running count that the node keeps as samples arrive (:class:`RunningRocket`)
and training computes for a whole step at once (:func:`step_features`): the same integers, so the
same features to the last bit.

As MiniRocket pads half of its kernels, half of the (dilation, kernel) pairs read zeros (the
training mean) before the step's first sample and count an output at every sample; the others count
only outputs whose 9 taps all lie in the step (none, so 0, for a kernel wider than the step).

Exactness: the normalised samples are rounded to a grid of :data:`GRID` (2^-8, about 0.004 of a
training standard deviation) and bounded (:data:`BOUND`), so every convolution is a sum of small
multiples of the grid, which float32 holds exactly whatever the order of the additions: a comparison
with a bias never depends on how numpy or BLAS ordered the sum.

The dilations, each kernel's channels and the biases are drawn at training (:func:`draw`) from the
training steps, as MiniRocket does: dilations spread exponentially up to the span of a median step,
more features at the smaller ones, biases at quantiles of one random training step's outputs.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass

import numpy as np

TAPS = 9
KERNELS = np.array(list(itertools.combinations(range(TAPS), 3)))  # (84, 3): the taps weighted 2
WEIGHTS = np.full((len(KERNELS), TAPS), -1.0)
WEIGHTS[np.arange(len(KERNELS))[:, None], KERNELS] = 2.0
TAP_WEIGHTS = np.ascontiguousarray(WEIGHTS.T, dtype=np.float32)  # (9, 84): each tap's weight in each kernel
GRID = 2.0**-8  # normalised samples are rounded to multiples of this (exact sums, above)
BOUND = 2.0**7  # and bounded to +-this many training standard deviations
MAX_DILATIONS = 32  # MiniRocket's: this many exponentially spread dilations (fewer once rounded)
BLOCK = 8  # the node counts a block of this many samples at once (and the rest at a step's end)
ROOM = 64  # blocks of channel sums the node's buffer holds beyond the span (RunningRocket)
SLICED_ROWS = 256  # rows counted at once from which a dilation at a time is faster (_counts)


def quantised(z: np.ndarray) -> np.ndarray:
    """Normalised samples on the grid the convolutions are exact on (float32: an output, at most 81
    taps of weight at most 2, is below 2**23 grid steps, so float32 holds every partial sum exactly)."""
    return (np.round(np.clip(np.asarray(z, dtype=np.float32), -BOUND, BOUND) / GRID) * GRID).astype(np.float32)


@dataclass(frozen=True)
class Rocket:
    """The drawn front-end: ``dilations`` (D,) and ``per_dilation`` (D,), the biases per kernel at
    each (:func:`dilations_for`); ``channels`` (D, 84, C), each (dilation, kernel)'s channel mask;
    ``biases`` (features,), ordered dilation, kernel, bias. Every other (dilation, kernel) pair is
    padded (:attr:`padded`), as MiniRocket's."""

    dilations: np.ndarray
    per_dilation: np.ndarray
    channels: np.ndarray
    biases: np.ndarray

    @classmethod
    def of(cls, length: int, n_features: int, channels: np.ndarray, biases: np.ndarray) -> Rocket:
        """The front-end a model file holds: its masks and biases, its dilations from ``length``
        (``net.rocket_span``) and ``n_features`` (``net.rocket``)."""
        dilations, per = dilations_for(length, n_features)
        return cls(dilations, per, np.asarray(channels, np.float32), np.asarray(biases, np.float32))

    @functools.cached_property
    def padded(self) -> np.ndarray:
        """(D, 84): 1 where a (dilation, kernel) reads zeros before the step and counts from its first sample."""
        return padded_pairs(len(self.dilations)).astype(np.float32)

    @property
    def n_features(self) -> int:
        return int(self.biases.size)

    @property
    def span(self) -> int:
        """Samples one output of the widest kernel reads."""
        return int(8 * self.dilations.max() + 1)

    @functools.cached_property
    def masks(self) -> np.ndarray:
        """(C, D * 84): every (dilation, kernel)'s channel mask as a column, so that one product
        ``samples @ masks`` sums each pair's channels once per sample (:func:`channel_sums`); an
        output is then 9 rows of those sums, weighted: C x D x 84 products per sample, not 9 x that."""
        n_pairs = self.channels.shape[0] * self.channels.shape[1]
        return np.ascontiguousarray(self.channels.reshape(n_pairs, -1).T, dtype=np.float32)

    @functools.cached_property
    def lags(self) -> np.ndarray:
        """(D, 9): how many samples before an output each of its taps lies."""
        return (TAPS - 1 - np.arange(TAPS))[None, :] * self.dilations[:, None]

    @functools.cached_property
    def kernel_of(self) -> np.ndarray:
        """Per feature, its (dilation, kernel) as dilation * 84 + kernel."""
        pairs = np.arange(len(self.dilations) * len(KERNELS)).reshape(len(self.dilations), len(KERNELS))
        return np.concatenate([np.repeat(pairs[i], b) for i, b in enumerate(self.per_dilation)])

    @functools.cached_property
    def padded_of(self) -> np.ndarray:
        """Per feature, whether it counts from the step's first sample."""
        return self.padded.ravel()[self.kernel_of] > 0

    @functools.cached_property
    def first_of(self) -> np.ndarray:
        """Per feature, the index in the step of its kernel's first output with every tap in the step."""
        return np.repeat(8 * self.dilations, len(KERNELS))[self.kernel_of]


def padded_pairs(n_dilations: int) -> np.ndarray:
    """(D, 84): which (dilation, kernel) pairs are padded, every other one as MiniRocket's."""
    return (np.arange(n_dilations)[:, None] + np.arange(len(KERNELS))[None, :]) % 2 == 0


def shapes(length: int, n_features: int, n_channels: int) -> dict[str, tuple[int, ...]]:
    """The shapes of a drawn front-end's masks and biases (the model file's ``rocket.*`` tensors)."""
    dilations, per = dilations_for(length, n_features)
    return {"channels": (len(dilations), len(KERNELS), n_channels), "biases": (int(len(KERNELS) * per.sum()),)}


def dilations_for(length: int, n_features: int) -> tuple[np.ndarray, np.ndarray]:
    """MiniRocket's dilations for steps of ``length`` samples and about ``n_features`` features: up
    to :data:`MAX_DILATIONS` spread exponentially from 1 to the widest whose kernel fits the step, and
    the biases per kernel at each (more at the small dilations the rounding repeats)."""
    top = max((length - 1) / (TAPS - 1), 1.0)
    per_kernel = max(1, n_features // len(KERNELS))
    spread = np.floor(2.0 ** np.linspace(0.0, np.log2(top), min(MAX_DILATIONS, per_kernel))).astype(np.int64)
    dilations, repeats = np.unique(spread, return_counts=True)
    per = repeats * (per_kernel // len(spread))
    per[: per_kernel % len(spread)] += 1  # the remainder to the smallest dilations
    return dilations, per


def draw(steps: list[np.ndarray], n_features: int, seed: int, length: int) -> Rocket:
    """The front-end drawn from normalised training ``steps`` (T, C): dilations for steps of
    ``length`` samples (:func:`median_length`); for each (dilation, kernel) a random subset of 1 to
    min(C, 9) channels (their count exponentially distributed, as MiniRocket's) and biases at
    low-discrepancy quantiles of one random training step's outputs."""
    rng = np.random.default_rng(seed)
    dilations, per = dilations_for(length, n_features)
    n_channels = steps[0].shape[1]
    mask = np.zeros((len(dilations), len(KERNELS), n_channels), dtype=np.float32)
    padded = padded_pairs(len(dilations))
    top = np.log2(min(n_channels, TAPS) + 1)
    # MiniRocket's low-discrepancy quantiles, one sequence over every feature: kernels differ in theirs
    quantiles = iter(np.split((np.arange(1, len(KERNELS) * per.sum() + 1) * (np.sqrt(5.0) - 1) / 2) % 1.0,
                              np.cumsum(np.repeat(per, len(KERNELS)))[:-1]))  # fmt: skip
    biases = []
    for i, d in enumerate(dilations):
        for k in range(len(KERNELS)):
            count = min(int(2.0 ** rng.uniform(0.0, top)), n_channels)
            mask[i, k, rng.choice(n_channels, size=count, replace=False)] = 1.0
            step = quantised(steps[int(rng.integers(len(steps)))])
            if padded[i, k]:
                step = _with_zeros(step, 8 * int(d))
            out = _outputs(step, int(d), combined(mask[i, k : k + 1], WEIGHTS[k : k + 1]))[:, 0]
            q = next(quantiles)
            biases.append(np.quantile(out, q).astype(np.float32) if len(out) else np.zeros(per[i], np.float32))
    return Rocket(dilations, per, mask, np.concatenate(biases))


def median_length(steps: list[np.ndarray]) -> int:
    """The step length the dilations are spread over: the training steps' median, in samples."""
    return int(np.median([len(s) for s in steps]))


def _outputs(z: np.ndarray, dilation: int, weights: np.ndarray) -> np.ndarray:
    """Every output at one dilation whose taps all lie in quantised samples ``z`` (T, C): (T - 8d,
    kernels), through ``weights`` (C * 9, kernels), each kernel's taps on each of its channels
    (:func:`combined`). Used to draw the biases."""
    span = 8 * dilation + 1
    if len(z) < span:
        return np.zeros((0, weights.shape[1]))
    taps = np.lib.stride_tricks.sliding_window_view(z, span, axis=0)[..., ::dilation]  # (T', C, 9)
    return taps.reshape(len(taps), -1) @ weights


def combined(mask: np.ndarray, kernels: np.ndarray = WEIGHTS) -> np.ndarray:
    """The (C * 9, kernels) weights of kernels (kernels, 9) summed over the channels of ``mask``
    (kernels, C): one product computes every output."""
    return (mask[:, :, None] * kernels[:, None, :]).reshape(len(kernels), -1).T.astype(np.float32)


def channel_sums(rocket: Rocket, q: np.ndarray) -> np.ndarray:
    """Each (dilation, kernel)'s sum over its channels of quantised samples ``q`` (..., rows, C):
    (..., rows, D, 84), float32 and exact (at most 9 channels of at most 2^15 grid steps)."""
    return (q @ rocket.masks).reshape(*q.shape[:-1], *rocket.channels.shape[:2])


def _counts(rocket: Rocket, y: np.ndarray, new: int, start: int) -> np.ndarray:
    """How many of the outputs at the last ``new`` rows of channel sums ``y`` (..., rows, D, 84)
    (:func:`channel_sums`) are above each bias (..., features). ``y`` holds at least
    :attr:`Rocket.span` - 1 rows before them (zeros before the step's first sample); ``start`` is the
    first new row's index in the step. An output is its kernel's 9 taps, weighted -1 or 2, each the
    row ``lag`` samples before it; a kernel that is not padded counts only the outputs whose taps all
    lie in the step. Many rows at once (training's batches of steps) are counted a dilation at a
    time (:func:`_counts_sliced`), a node's block of a few (:func:`_counts_gathered`) in one pass:
    the same integers either way."""
    rows = new * int(np.prod(y.shape[:-3], dtype=np.int64))
    return _counts_sliced(rocket, y, new, start) if rows >= SLICED_ROWS else _counts_gathered(rocket, y, new, start)


def _counts_gathered(rocket: Rocket, y: np.ndarray, new: int, start: int) -> np.ndarray:
    """:func:`_counts` for a few rows: every dilation's 9 taps gathered at once."""
    rows, n_dilations = y.shape[-3], y.shape[-2]
    at = rows - new + np.arange(new)[:, None]  # (new, 1): each output's row
    pair = np.arange(n_dilations)[None, :]
    o = np.zeros((*y.shape[:-3], new, n_dilations, len(KERNELS)), np.float32)
    for j in range(TAPS):  # 9 weighted rows of sums: exact in float32, in any order
        o += TAP_WEIGHTS[j] * y[..., at - rocket.lags[None, :, j], pair, :]
    o = o.reshape(*o.shape[:-2], -1)[..., rocket.kernel_of]  # (..., new, features)
    above = o > rocket.biases
    counted = rocket.padded_of | (start + np.arange(new)[:, None] >= rocket.first_of)  # (new, features)
    if not counted.all():
        above &= counted
    small = np.uint8 if new < 256 else np.int64  # a block's counts fit a byte: the faster sum
    return np.add.reduce(above.view(np.uint8), axis=-2, dtype=small).astype(np.float64)


def _counts_sliced(rocket: Rocket, y: np.ndarray, new: int, start: int) -> np.ndarray:
    """:func:`_counts` for many rows: at each dilation, its 9 taps as slices of ``y`` summed in
    place, and each kernel's outputs compared with its own biases only (a dilation's features are
    its 84 kernels' ``per_dilation`` biases each); the outputs a kernel that is not padded does not
    count (its first 8d of the step) are counted, then taken off."""
    rows, lead, n_kernels = y.shape[-3], y.shape[:-3], len(KERNELS)
    out = np.empty((*lead, rocket.n_features), np.float64)
    small = np.uint8 if new < 256 else np.int64
    acc = np.empty((*lead, new, n_kernels), np.float32)
    tap = np.empty_like(acc)
    at = 0
    for i, dilation in enumerate(rocket.dilations):
        lags = rocket.lags[i]
        np.multiply(y[..., rows - new - lags[0] : rows - lags[0], i, :], TAP_WEIGHTS[0], out=acc)
        for j in range(1, TAPS):  # exact in float32, in any order
            np.multiply(y[..., rows - new - lags[j] : rows - lags[j], i, :], TAP_WEIGHTS[j], out=tap)
            acc += tap
        width = n_kernels * int(rocket.per_dilation[i])
        above = (acc[..., None] > rocket.biases[at : at + width].reshape(n_kernels, -1)).view(np.uint8)
        counts = np.add.reduce(above, axis=-3, dtype=small).astype(np.float64)  # (..., 84, per)
        early = min(new, max(0, 8 * int(dilation) - start))  # rows with taps before the step
        if early:
            unpadded = rocket.padded[i] == 0
            counts[..., unpadded, :] -= np.add.reduce(above[..., :early, unpadded, :], axis=-3, dtype=small)
        out[..., at : at + width] = counts.reshape(*lead, width)
        at += width
    return out


def _with_zeros(q: np.ndarray, rows: int) -> np.ndarray:
    """Quantised samples (..., T, C) after ``rows`` zeros: what a padded kernel reads before a step."""
    return np.concatenate([np.zeros((*q.shape[:-2], rows, q.shape[-1]), q.dtype), q], axis=-2)


def _denominators(rocket: Rocket, n: int) -> np.ndarray:
    """Per feature, the outputs a step of ``n`` samples counts: ``n`` padded, ``n - 8d`` not."""
    return np.where(rocket.padded_of, float(n), np.maximum(n - rocket.first_of, 0).astype(np.float64))


def _features(rocket: Rocket, counts: np.ndarray, n: int) -> np.ndarray:
    """Counts (..., features) after ``n`` samples as proportions (0 where no output was counted)."""
    denom = _denominators(rocket, n)
    return np.divide(counts, denom, out=np.zeros_like(counts), where=denom > 0)


def step_features(rocket: Rocket, z: np.ndarray) -> np.ndarray:
    """The features of a whole step of normalised samples ``z`` (T, C), or of a batch of steps of
    one length (N, T, C) (float64)."""
    q = _with_zeros(quantised(z), rocket.span - 1)
    return _features(rocket, _counts(rocket, channel_sums(rocket, q), z.shape[-2], 0), z.shape[-2])


def steps_features(rocket: Rocket, steps: list[np.ndarray], cells: float = 2e7) -> np.ndarray:
    """:func:`step_features` of each of ``steps`` (N, features): steps of one length in batches of
    at most about ``cells`` outputs (memory)."""
    out = np.zeros((len(steps), rocket.n_features))
    by_length: dict[int, list[int]] = {}
    for i, s in enumerate(steps):
        by_length.setdefault(len(s), []).append(i)
    for length, index in by_length.items():
        batch = max(1, int(cells // (length * rocket.n_features)))
        for k in range(0, len(index), batch):
            part = index[k : k + batch]
            out[part] = step_features(rocket, np.stack([steps[i] for i in part]))
    return out


class RunningRocket:
    """:func:`step_features` as samples arrive: the samples not yet counted, and the channel sums
    (:func:`channel_sums`) of the last :attr:`Rocket.span` - 1 samples and those since, are kept;
    every :data:`BLOCK` samples (and when the features are read) the new samples' sums and outputs
    are counted in one pass, so the cost per sample is the vectorised count's share. The sums sit in
    a buffer :data:`ROOM` blocks longer than the span, moved back once it is full."""

    def __init__(self, rocket: Rocket) -> None:
        self.rocket = rocket
        self.keep = rocket.span - 1
        self.raw = np.zeros((BLOCK, rocket.channels.shape[2]), dtype=np.float32)
        self.sums = np.zeros((self.keep + ROOM * BLOCK, *rocket.channels.shape[:2]), dtype=np.float32)
        self.moved = False  # whether sums[:keep] holds moved rows, not the zeros before a step
        self.reset()

    def reset(self) -> None:
        self.count = 0  # samples of the step
        if self.moved:  # what padded kernels read before the step: zeros (3 MB: only when moved over)
            self.sums[: self.keep] = 0.0
            self.moved = False
        self.filled = self.keep  # rows of sums in use
        self.pending = 0  # samples in raw, not yet counted
        self.counts = np.zeros(self.rocket.n_features)

    def update(self, z: np.ndarray) -> None:
        """One normalised sample (C,)."""
        self.raw[self.pending] = z  # quantised with the block, when counted
        self.pending += 1
        self.count += 1
        if self.pending == BLOCK:
            self._flush()

    def _flush(self) -> None:
        if not self.pending:
            return
        if self.filled + self.pending > len(self.sums):  # full: the last span's sums to the front
            self.sums[: self.keep] = self.sums[self.filled - self.keep : self.filled]
            self.filled, self.moved = self.keep, True
        end = self.filled + self.pending
        self.sums[self.filled : end] = channel_sums(self.rocket, quantised(self.raw[: self.pending]))
        self.counts += _counts(self.rocket, self.sums[:end], self.pending, self.count - self.pending)
        self.filled, self.pending = end, 0

    def features(self) -> np.ndarray:
        """The step's features so far (as :func:`step_features` of the samples since the reset)."""
        self._flush()
        return _features(self.rocket, self.counts, self.count)
