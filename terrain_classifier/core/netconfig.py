"""The network's description: what the model file records and the experiment config's ``net`` section.

No torch here: the runtime reads it to run the network in numpy (core/streaming.py), training builds
the torch network from it (learning/network.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from annotated_types import Ge, Le, Lt

from .schema import CHECKED
from .stepstats import N_STATS

MAX_UNITS = 4096  # an RNN or layer wider than this is a typo (its weights alone would be hundreds of MB)


@dataclass(frozen=True)
class NetConfig:
    """The network's shape (the field types and bounds are what the experiment config checks)."""

    __pydantic_config__ = CHECKED  # unknown keys, NaN and infinities are errors when a file is read

    cell: Literal["gru", "lstm"] = "gru"  # the recurrent cell
    hidden: Annotated[int, Ge(1), Le(MAX_UNITS)] = 48  # its units
    layers: Annotated[int, Ge(1), Le(8)] = 1  # stacked recurrent layers
    fc: Annotated[int, Ge(0), Le(MAX_UNITS)] = 32  # 0: no fully connected layer (plain RNN)
    dropout: Annotated[float, Ge(0), Lt(1)] = 0.1  # before the output layer, in training
    deltas: bool = True  # also feed each channel's change since the previous sample of the step
    norm: Literal["train", "causal_step", "step"] = "train"  # see normalise(); step is offline only
    # > 0: a pretrained predictor GRU runs first (semi-supervised)
    predictor_hidden: Annotated[int, Ge(0), Le(MAX_UNITS)] = 0
    predictor_layers: Annotated[int, Ge(1), Le(8)] = 1  # the predictor GRU's layers
    frontend: Literal["none", "stft"] = "none"  # stft: log band powers per frame (core/frontend.py)
    window: Annotated[int, Ge(4), Le(4096)] = 32  # stft: samples per frame
    hop: Annotated[int, Ge(1), Le(4096)] = 16  # stft: samples between frames (the GRU advances once per hop)
    bands: Annotated[int, Ge(1), Le(256)] = 8  # stft: frequency bands per channel
    # stft: the DC bin's power as one more band (the frame's mean is removed first: what changes slower than a frame)
    dc: bool = False
    # mean: the head also reads the step's running mean of the (normalised) frame features, a
    # linear recurrence kept beside the GRU's state; logmean: the log of the step's running mean band
    # powers instead of the mean of their logs (Welch's estimate; normalised as the frame features)
    pool: Literal["none", "mean", "logmean"] = "none"
    # > 0: the head also scores the pooled features through an RBF kernel against this many training
    # windows (prototypes; all of them when there are fewer), one learnt weight per prototype and class
    prototypes: Annotated[int, Ge(0), Le(100_000)] = 0
    # the step's statistics (each channel's mean, std, min, max, skewness, kurtosis: core/stepstats.py)
    # beside the pooled features, for the linear head and the kernel; learnt by fit.head_refit only
    stats: bool = False
    # stft: each channel of a robot-file source that publishes slower than the fused rate (its rate_hz)
    # reads no band at or above that source's Nyquist frequency (the held readings' steps; the band's
    # power is set to the floor: core/frontend.band_keep, set at training and stored in the model)
    nyquist: bool = False
    # > 0: the head also reads about this many random-convolution features of the step (MiniRocket's
    # kernels read causally, each the share of the step's samples at which one convolution exceeds a
    # bias: core/rocket.py), drawn from the training steps; learnt by fit.head_refit only
    rocket: Annotated[int, Ge(0), Le(50_000)] = 0
    # set by training, 0 in a config: the step length in samples that the random convolutions'
    # dilations were spread over (the training steps' median)
    rocket_span: Annotated[int, Ge(0), Le(10_000_000)] = 0

    def __post_init__(self) -> None:
        """The relations between fields (each field's type and bounds are the pydantic model's: the
        experiment config and a model file's metadata are read through it, core/schema.py)."""
        if self.nyquist and self.frontend == "none":
            raise ValueError("net.nyquist leaves out bands of the front-end's frames: it needs net.frontend stft")
        if self.stats and self.pool == "none":
            raise ValueError(
                "net.stats are read beside the step's pooled frame features: it needs net.pool mean or logmean"
            )
        if self.pool != "none" and self.frontend == "none":
            raise ValueError(f"net.pool {self.pool} averages the front-end's frames: it needs net.frontend stft")
        if self.prototypes and self.pool == "none":
            raise ValueError(
                f"net.prototypes {self.prototypes} compares the step's pooled frame features: it needs net.pool "
                "mean or logmean"
            )
        if self.rocket_span and not self.rocket:
            raise ValueError("net.rocket_span is the random convolutions' step length: it needs net.rocket above 0")
        if self.rocket and self.fc:
            raise ValueError(f"net.rocket's features are read by a linear head: it needs net.fc 0, not {self.fc}")
        if self.frontend == "stft":
            if self.hop > self.window:
                raise ValueError(
                    f"net.hop ({self.hop}) must not exceed net.window ({self.window}): samples would be skipped"
                )
            if self.bands > self.window // 2:
                raise ValueError(
                    f"net.bands ({self.bands}) exceeds the {self.window // 2} frequency bins "
                    f"of a {self.window}-sample window"
                )
            if self.norm != "train":
                raise ValueError(
                    f"net.frontend stft normalises by the training statistics: net.norm must be train, not {self.norm}"
                )

    @property
    def band_columns(self) -> int:
        """Band powers per channel and frame: the ``bands``, and the DC bin with ``dc``."""
        return self.bands + self.dc

    @property
    def spectral(self) -> tuple[int, int, int, bool] | None:
        """The front-end's (window, hop, bands, dc), or None without one."""
        return (self.window, self.hop, self.bands, self.dc) if self.frames else None

    @property
    def frames(self) -> bool:
        """Whether the RNN reads frames of the spectral front-end rather than samples."""
        return self.frontend != "none"

    def pooled_features(self, n_features: int, n_inputs: int) -> int:
        """What the kernel reads: the pooled frame features, and with ``stats`` the step statistics."""
        return n_features + (N_STATS * n_inputs if self.stats else 0)

    def head_inputs(self, n_features: int, n_inputs: int) -> int:
        """What the head reads: the last layer's state, and with a ``pool`` the step's pooled frame
        features (and with ``stats`` the step statistics)."""
        return self.hidden + (self.pooled_features(n_features, n_inputs) if self.pool != "none" else 0)


STEP_EPS = 1e-4  # floor of a step's variance in training-normalised units: a flat channel stays 0
