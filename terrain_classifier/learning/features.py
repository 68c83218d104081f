"""Fixed-size feature vectors of a step or window, for the classical baselines (SVM, MLP).

- ``fft``: magnitude spectrum of each channel (mean removed, Hann window), averaged into ``bands``
  equal frequency bands up to Nyquist, log-scaled; the frequency-domain input of the models the
  paper compares against;
- ``psd``: Welch power spectral density of each channel (segments of ``nperseg`` samples, 50 %
  overlap, averaged), log-scaled; steadier than one FFT on short windows;
- ``stats``: per-channel mean, std, min, max, skewness and kurtosis.
The spectral ones include the ``stats`` of each channel too (the level of a signal is not in its
spectrum). Every function takes one (samples, channels) array of any length >= 2.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
from scipy import signal, stats


def stat_features(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    with warnings.catch_warnings():  # constant channels: scipy warns, nan_to_num gives 0
        warnings.simplefilter("ignore", RuntimeWarning)
        skew = np.nan_to_num(stats.skew(x, axis=0))
        kurt = np.nan_to_num(stats.kurtosis(x, axis=0))
    return np.concatenate([x.mean(0), x.std(0), x.min(0), x.max(0), skew, kurt])


def fft_features(x: np.ndarray, bands: int = 32) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    centred = x - x.mean(0)
    mag = np.abs(np.fft.rfft(centred * np.hanning(len(x))[:, None], axis=0))[1:]  # drop DC
    idx = np.arange(len(mag)) * bands // len(mag)  # the band of each frequency bin
    banded = np.zeros((bands, x.shape[1]))
    np.add.at(banded, idx, mag)
    counts = np.bincount(idx, minlength=bands)[:, None]
    banded = np.divide(banded, counts, out=np.zeros_like(banded), where=counts > 0)
    return np.concatenate([np.log1p(banded).ravel(), stat_features(x)])


def psd_features(x: np.ndarray, nperseg: int = 32) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if len(x) < nperseg:
        x = np.pad(x, ((0, nperseg - len(x)), (0, 0)), mode="edge")
    _, p = signal.welch(x, nperseg=nperseg, axis=0)
    return np.concatenate([np.log(p + 1e-12).ravel(), stat_features(x)])


FEATURES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "fft": fft_features,
    "psd": psd_features,
    "stats": stat_features,
}


def feature_matrix(steps: list[np.ndarray], kind: str) -> np.ndarray:
    if kind not in FEATURES:
        raise ValueError(f"unknown feature kind {kind!r}; known: {sorted(FEATURES)}")
    return np.stack([FEATURES[kind](s) for s in steps])
