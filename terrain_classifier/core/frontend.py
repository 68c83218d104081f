"""The causal spectral front-end: every ``hop`` samples, over the last ``window`` samples of each
channel, the log power in ``bands`` frequency bands (Hann window, mean removed) and the window's
mean. The GRU then advances once per frame instead of once per sample, and sees vibration
frequency directly, as the spectral baselines do.

Frame k of a step covers samples [k * hop, k * hop + window): it is complete at the sample that
brings the step's count to window + k * hop. Both implementations (torch for training, numpy for
the node) take their constants from here, so they compute the same features.
"""

from __future__ import annotations

import numpy as np

POWER_EPS = 1e-4  # floor of a band's power (normalised units): a flat channel gives log(eps), not -inf


def band_matrix(window: int, bands: int, dc: bool = False) -> np.ndarray:
    """(window // 2 + 1, bands + dc): averages the power of the rFFT bins above DC into equal-width
    bands; with ``dc``, the DC bin's own power first. The frame's mean is removed before the taper, so
    that bin holds no level: it is what changes slower than the frame (a bowl or a bump), which
    Welch's estimate keeps as its first bin."""
    m = np.zeros((window // 2 + 1, bands + dc))
    if dc:
        m[0, 0] = 1.0
    for b, group in enumerate(band_bins(window, bands)):
        m[group, b + dc] = 1.0 / len(group)
    return m


def band_bins(window: int, bands: int) -> list[np.ndarray]:
    """The rFFT bins above DC of each of the ``bands`` equal-width bands."""
    return np.array_split(np.arange(1, window // 2 + 1), bands)


def band_keep(window: int, bands: int, dc: bool, sample_rate_hz: float, rates: list[float | None]) -> np.ndarray:
    """(channels, bands + dc) of 1.0 and 0.0 (``net.nyquist``): 0 for a band of a channel whose source
    publishes at ``rates[c]`` Hz (None: the fused ``sample_rate_hz``; InputSpec.channel_rates), and
    whose lowest bin lies at or above that source's Nyquist frequency. Between its messages the
    source's reading is held, so the fused samples' power there is the hold's steps, not the
    terrain's; a band's power times 0 is the floor, a constant feature that the training statistics
    make 0. The DC band is always kept."""
    keep = np.ones((len(rates), bands + dc))
    lowest = [group[0] * sample_rate_hz / window for group in band_bins(window, bands)]
    for c, rate in enumerate(rates):
        if rate is not None:
            keep[c, dc:] = [float(f < rate / 2) for f in lowest]
    return keep


def taper(window: int) -> np.ndarray:
    """The Hann taper, scaled so that the band powers do not depend on the window length."""
    w = np.hanning(window + 2)[1:-1]
    return w / np.sqrt(np.sum(w * w))


def n_features(n_channels: int, bands: int) -> int:
    """Features per frame: each channel's ``bands`` band powers (counting a DC band) and its mean."""
    return n_channels * (bands + 1)


def frame_power(frame: np.ndarray, hann: np.ndarray, band: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One frame (window, channels) of normalised samples -> its band powers (channels, bands) and
    each channel's mean (channels, 1)."""
    f = frame.T.astype(np.float64)
    m = f.mean(axis=1, keepdims=True)
    spec = np.fft.rfft((f - m) * hann, axis=1)
    return (spec.real**2 + spec.imag**2) @ band, m


def features_of(power: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Band powers (channels, bands) and means (channels, 1) -> (channels * (bands + 1)) features:
    per channel its log band powers, then its mean. For one frame, or (``pool: logmean``) for a step's
    frames averaged so far, Welch's estimate: log of the mean power, steadier than the mean log."""
    return np.concatenate([np.log(power + POWER_EPS), mean], axis=1).reshape(-1)


def frame_features(frame: np.ndarray, hann: np.ndarray, band: np.ndarray) -> np.ndarray:
    """One frame (window, channels) of normalised samples -> (channels * (bands + 1)) features."""
    return features_of(*frame_power(frame, hann, band))


def frame_count(samples: int, window: int, hop: int) -> int:
    """Frames a step of ``samples`` samples gives (0 when it is shorter than one window)."""
    return 0 if samples < window else (samples - window) // hop + 1
