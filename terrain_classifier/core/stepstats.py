"""The step statistics (``net.stats``): each channel's mean, std, min, max, skewness and kurtosis over
a step's normalised samples, what the PSD + SVM baseline reads beside its spectrum (the level and
the shape of a signal's distribution are not in its spectrum).

They come from running sums of powers of each sample's offset from the step's first sample, so the
node keeps them in O(1) per sample and the batch path (training, replay) computes the same sums over
the whole step: both end in :func:`from_sums`. The offset keeps the sums' cancellation relative to
the step's own spread, not its level, and a flat channel gives exactly 0 (skewness and kurtosis 0,
as scipy's NaN becomes in the baseline's features).
"""

from __future__ import annotations

import numpy as np

N_STATS = 6  # per channel: mean, std, min, max, skewness, excess kurtosis
FLAT_VAR = 1e-12  # a variance (training-normalised units) at or below this is a flat channel


def from_sums(n: int, first: np.ndarray, sums: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(channels * 6) statistics, grouped as [means, stds, mins, maxs, skews, kurtoses], from a step's
    ``n`` samples: its ``first`` sample, the ``sums`` (4, channels) of the 1st to 4th powers of each
    sample's offset from it, and each channel's ``lo`` / ``hi``."""
    a1, a2, a3, a4 = (np.asarray(sums, dtype=np.float64) / max(n, 1))[:4]
    m2 = np.maximum(a2 - a1 * a1, 0.0)
    m3 = a3 - 3.0 * a1 * a2 + 2.0 * a1**3
    m4 = a4 - 4.0 * a1 * a3 + 6.0 * a1 * a1 * a2 - 3.0 * a1**4
    flat = m2 <= FLAT_VAR
    safe = np.where(flat, 1.0, m2)
    skew = np.where(flat, 0.0, m3 / safe**1.5)
    kurt = np.where(flat, 0.0, m4 / (safe * safe) - 3.0)
    return np.concatenate([first + a1, np.sqrt(m2), lo, hi, skew, kurt])


def step_stats(samples: np.ndarray) -> np.ndarray:
    """The statistics of a whole step (samples, channels) of normalised samples, at least one."""
    f = np.asarray(samples, dtype=np.float64)
    d = f - f[0]
    d2 = d * d
    sums = np.stack([d.sum(0), d2.sum(0), (d2 * d).sum(0), (d2 * d2).sum(0)])
    return from_sums(len(f), f[0], sums, f.min(0), f.max(0))


class RunningStats:
    """:func:`step_stats` of the samples so far, one sample at a time (the streaming runtime's)."""

    def __init__(self, channels: int) -> None:
        self.channels = channels
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self.first = np.zeros(self.channels)
        self.sums = np.zeros((4, self.channels))
        self.lo = np.full(self.channels, np.inf)
        self.hi = np.full(self.channels, -np.inf)
        self._rows = tuple(self.sums)  # views of the sums' rows, made once: added to in place
        self._scratch = tuple(np.zeros((4, self.channels)))  # the sample, its offset, its square, a product

    def update(self, sample: np.ndarray) -> None:
        """Add one sample (channels,): in-place operations on preallocated float64 rows (the sample is
        cast once; mixed-precision operations cost twice as much), nothing allocated."""
        f, d, d2, t = self._scratch
        f[:] = sample
        if self.n == 0:
            self.first[:] = f
        s1, s2, s3, s4 = self._rows
        np.subtract(f, self.first, out=d)
        s1 += d
        np.multiply(d, d, out=d2)
        s2 += d2
        s3 += np.multiply(d2, d, out=t)
        s4 += np.multiply(d2, d2, out=t)
        np.minimum(self.lo, f, out=self.lo)
        np.maximum(self.hi, f, out=self.hi)
        self.n += 1

    def features(self) -> np.ndarray:
        """The statistics so far (zeros before the first sample)."""
        if self.n == 0:
            return np.zeros(N_STATS * self.channels)
        return from_sums(self.n, self.first, self.sums, self.lo, self.hi)
