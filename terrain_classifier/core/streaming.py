"""Stateful per-sample inference and the step result: the node's and replay's shared pipeline.

:class:`StreamingRNN` takes one sample at a time (numpy, amortised O(1) per sample): the RNN
advances per sample, or with the front-end once per frame from a ring buffer, and gives the class
probabilities at a step's end from the state it holds, never re-running the step. It computes
exactly what the batch forward of the torch network (learning/network.py) does, from the model
file's numpy weights: no torch on the robot.
:class:`StepClassifier` puts messages through the StepCutter and the streaming RNN, then the
novelty check and the terrain filter.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import frontend, rocket
from .estimate import UNKNOWN, Estimate
from .fusion import DEFAULT_WAIT_S
from .inputs import InputSpec, MessageDecoder
from .modelfile import PRIMARY, ModelFile
from .netconfig import STEP_EPS
from .novelty import Novelty
from .properties import PropertyTable
from .segmentation import StepCutter, StepEnd
from .stepstats import RunningStats

NO_MODEL = "none"  # the model of a step no model could classify (published UNKNOWN)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    """The logistic function through tanh: two ufuncs, stable for large |x|, no scipy on the robot."""
    return 0.5 + 0.5 * np.tanh(0.5 * x)


class StreamingRNN:
    """The model's front-end, RNN and head as a per-sample state machine (the RNN steps once per
    sample, or with the front-end once per frame)."""

    def __init__(self, model: ModelFile) -> None:
        cfg, w = model.config, model.weights
        self.cell = cfg.cell
        self.deltas = cfg.deltas
        self.norm = cfg.norm
        if self.norm == "step":
            raise ValueError(
                "this model normalises each step by its own whole-step statistics (norm: step), which needs "
                "the step's end: it cannot run online; train with norm train or causal_step"
            )
        f32 = lambda name: np.asarray(w[name], dtype=np.float32)  # noqa: E731
        self.mean, self.std, self.delta_std = f32("mean"), f32("std"), f32("delta_std")
        # every recurrent layer in order: the predictor's (semi-supervised stack), then the classifier's
        stacks = [("pre", "gru", cfg.predictor_hidden, cfg.predictor_layers)] if cfg.predictor_hidden else []
        stacks.append(("rnn", self.cell, cfg.hidden, cfg.layers))
        self.layers: list[tuple[str, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        for prefix, cell, hidden, layers in stacks:
            for k in range(layers):
                names = [f"{prefix}.{kind}_l{k}" for kind in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")]
                self.layers.append((cell, hidden, *(f32(n) for n in names)))
        self.hidden = cfg.hidden
        self.frames = cfg.frames  # the spectral front-end: the RNN advances once per hop
        if self.frames:
            self.window, self.hop = cfg.window, cfg.hop
            self.band = frontend.band_matrix(self.window, cfg.bands, cfg.dc)
            self.hann = frontend.taper(self.window)
            self.keep = np.asarray(w["spectral.keep"], dtype=np.float64) if cfg.nyquist else None  # net.nyquist
            self.feat_mean, self.feat_std = f32("feat_mean"), f32("feat_std")
            self._order = np.arange(self.window)
            # the last window of normalised samples; a step's first frame is read only once the step has
            # filled every slot, so nothing is cleared between steps
            self.ring = np.zeros((self.window, len(self.mean)), dtype=np.float32)
        self.pool = cfg.pool  # what else the head reads: the step's mean frame features (mean, logmean)
        self.stats = RunningStats(len(self.mean)) if cfg.stats else None  # and the step statistics
        self.fc = (f32("fc.weight"), f32("fc.bias")) if cfg.fc else None
        self.out = (f32("out.weight"), f32("out.bias"))
        self.proto = None  # the kernel head: prototypes, their squared norms, standardisation, weights
        if cfg.prototypes:
            points = f32("proto_points")  # float32, as the network computes the kernel: half the bytes read
            scale = (f32("proto_mean"), f32("proto_std"))  # at a step's end, where the matrix is out of cache
            self.proto = (points, (points * points).sum(1), *scale, f32("proto_out.weight"))
        # what a step's end reads that changes only once per frame (the pooled spectrum, its part of the
        # kernel's distances, the novelty score) is computed at each frame instead (:meth:`_at_frame`):
        # a step's result then waits for its statistics' part alone. ``novelty``: set by the step
        # classifier for the model it scores
        self.novelty: Novelty | None = None
        self._spectral: tuple[np.ndarray, np.ndarray, np.float32] | None = None
        self._novelty_score = math.nan
        self.convolutions = None  # net.rocket: the random-convolution features' running counts and weights
        # a head whose convolutions' weights are all 0 (the stacked refit gave the similarities the
        # whole mix) adds exactly 0 from them: they are not counted
        if cfg.rocket and np.any(w["rocket_out.weight"]):
            front = rocket.Rocket.of(cfg.rocket_span, cfg.rocket, w["rocket_channels"], w["rocket_biases"])
            self.convolutions = rocket.RunningRocket(front)
            self.rocket_out = f32("rocket_out.weight")
        self._zeros = np.zeros_like(self.mean)  # the delta at a step's first sample
        self.reset()

    def reset(self) -> None:
        self.h = [np.zeros(layer[1], dtype=np.float32) for layer in self.layers]
        self.c = [np.zeros(layer[1], dtype=np.float32) for layer in self.layers]
        self.prev: np.ndarray | None = None
        self.count = 0
        n = len(self.mean)
        self.s1, self.s2, self.sd = np.zeros(n), np.zeros(n), np.zeros(n)
        self.steps = 0  # RNN updates: one per sample, or one per front-end frame
        self._at_steps = -1  # the frame that _spectral and _novelty_score were computed at
        self.frame_sum = np.zeros(len(self.feat_mean)) if self.frames else None  # novelty score, pool: mean
        if self.pool == "logmean":  # the step's sums of band powers and channel means
            self.power_sum = np.zeros((len(self.mean), self.band.shape[1]))
            self.mean_sum = np.zeros((len(self.mean), 1))
        if self.stats is not None:
            self.stats.reset()
        if self.convolutions is not None:
            self.convolutions.reset()

    def update(self, x: np.ndarray) -> None:
        """Advance by one sample (the model's channels, raw units)."""
        x = np.asarray(x, dtype=np.float32)
        if self.frames:
            self._frame_update(x)
            return
        f = (x - self.mean) / self.std
        if self.convolutions is not None:
            self.convolutions.update(f)
        d = self._zeros if self.prev is None else (x - self.prev) / self.delta_std
        self.prev = x
        if self.norm == "causal_step":  # the step's running statistics, as normalise() computes them
            n = self.count + 1
            f64, d64 = f.astype(np.float64), d.astype(np.float64)
            self.s1 += f64
            self.s2 += f64 * f64
            self.sd += d64 * d64
            m = self.s1 / n
            v = np.maximum(self.s2 / n - m * m, 0.0)
            f = ((f64 - m) / np.sqrt(v + STEP_EPS)).astype(np.float32)
            d = (d64 / np.sqrt(self.sd / n + STEP_EPS)).astype(np.float32)
        if self.deltas:
            f = np.concatenate([f, d])
        self._advance(f)
        self.count += 1

    def _frame_update(self, x: np.ndarray) -> None:
        """Ring-buffer one sample; at the end of a frame, its features advance the RNN (O(window) once per hop)."""
        f = (x - self.mean) / self.std
        self.ring[self.count % self.window] = f
        if self.stats is not None:
            self.stats.update(f)
        if self.convolutions is not None:
            self.convolutions.update(f)
        self.count += 1
        if self.count >= self.window and (self.count - self.window) % self.hop == 0:
            frame = self.ring[(self._order + self.count) % self.window]  # oldest first
            power, mean = frontend.frame_power(frame, self.hann, self.band)
            if self.keep is not None:
                power = power * self.keep
            if self.pool == "logmean":
                self.power_sum += power
                self.mean_sum += mean
            f = self._normalised(frontend.features_of(power, mean))
            self.frame_sum += f
            self._advance(f)
            self._at_frame()

    def _at_frame(self) -> None:
        """After a frame: what a step ending now reads that only a frame changes, the pooled spectrum
        with its part of the kernel's distances, and the novelty score. The same operations as at the
        step's end, done earlier."""
        self._spectral = self._spectral_part()
        if self.novelty is not None:
            self._novelty_score = self.novelty.score(self.novelty_input(self.novelty.inputs))
        self._at_steps = self.steps

    def _spectral_part(self) -> tuple[np.ndarray, np.ndarray, np.float32] | None:
        """The pooled spectrum, and with the kernel head its standardised form's dot product with each
        prototype's spectral columns and its squared norm (0-length and 0 without a kernel head)."""
        pooled = self._pooled_spectrum()
        if pooled is None:
            return None
        if self.proto is None:
            return pooled, np.zeros(0, np.float32), np.float32(0.0)
        points, _, mean, std, _ = self.proto
        k = len(pooled)
        z = (pooled - mean[:k]) / std[:k]
        return pooled, points[:, :k] @ z, z @ z

    def _pooled_spectrum(self) -> np.ndarray | None:
        """The step's pooled frame features (``pool``: mean or logmean) in training units; None without."""
        if self.pool == "mean":
            return self._frame_mean()
        if self.pool == "logmean":
            n = max(self.steps, 1)
            return self._normalised(frontend.features_of(self.power_sum / n, self.mean_sum / n))
        return None

    def novelty_score(self) -> float:
        """The ``novelty`` score of the state now (computed at the last frame when there is one); NaN
        for a model that is not scored."""
        if self.novelty is None:
            return math.nan
        if self._at_steps == self.steps:  # only a frame sets it (_at_frame)
            return self._novelty_score
        return self.novelty.score(self.novelty_input(self.novelty.inputs))

    def _normalised(self, features: np.ndarray) -> np.ndarray:
        """Front-end features in the training statistics' units (float32, as the network computes them)."""
        return (features.astype(np.float32) - self.feat_mean) / self.feat_std

    def _advance(self, f: np.ndarray) -> None:
        """One step of every recurrent layer on input ``f``."""
        self.steps += 1
        for k, (cell, H, w_ih, w_hh, b_ih, b_hh) in enumerate(self.layers):
            gi = w_ih @ f + b_ih
            gh = w_hh @ self.h[k] + b_hh
            if cell == "gru":
                rz = _sigmoid(gi[: 2 * H] + gh[: 2 * H])  # reset and update gates in one call
                n = np.tanh(gi[2 * H :] + rz[:H] * gh[2 * H :])
                self.h[k] = n + rz[H:] * (self.h[k] - n)
            else:
                g = gi + gh
                i, fg, o = _sigmoid(g[:H]), _sigmoid(g[H : 2 * H]), _sigmoid(g[3 * H :])
                self.c[k] = fg * self.c[k] + i * np.tanh(g[2 * H : 3 * H])
                self.h[k] = o * np.tanh(self.c[k])
            f = self.h[k]

    def novelty_input(self, inputs: str) -> np.ndarray:
        """What the novelty score reads at a step's end: the last layer's state, and for
        ``state+frames`` the step's mean (normalised) frame features beside it; for ``frames`` those
        features alone."""
        if inputs == "frames" and self.frame_sum is not None:
            return self._frame_mean()
        if inputs == "state+frames" and self.frame_sum is not None and self.steps:
            return np.concatenate([self.h[-1], self._frame_mean()])
        return self.h[-1]

    def _frame_mean(self) -> np.ndarray:
        """The step's mean normalised frame features so far (zeros before its first frame)."""
        assert self.frame_sum is not None
        return self.frame_sum / max(self.steps, 1)

    def probabilities(self) -> np.ndarray:
        """Class probabilities from the current state (float64, sums to 1)."""
        h = self.h[-1].astype(np.float64)
        # computed at the step's last frame (only a frame sets _at_steps), else now
        spectral = self._spectral if self._at_steps == self.steps else self._spectral_part()
        pooled = None
        if spectral is not None:
            pooled, dot, zz = spectral
            k = len(pooled)
            if self.stats is not None:  # float32, as the network's head reads them
                pooled = np.concatenate([pooled, self.stats.features().astype(np.float32)])
            h = np.concatenate([h, pooled])
        if self.fc is not None:
            h = np.tanh(self.fc[0] @ h + self.fc[1])
        logits = self.out[0] @ h + self.out[1]
        if self.proto is not None and pooled is not None:  # the kernel head (learning/network.py similarity)
            points, norms, mean, std, weight = self.proto
            if len(pooled) > k:  # the statistics' part of the distances
                z = (pooled[k:] - mean[k:]) / std[k:]
                dot, zz = dot + points[:, k:] @ z, zz + z @ z
            d2 = np.maximum(zz - 2.0 * dot + norms, 0.0)
            logits = logits + weight @ np.exp(-d2 / points.shape[1])
        if self.convolutions is not None:  # float32, as the network's head reads them
            logits = logits + self.rocket_out @ self.convolutions.features().astype(np.float32)
        e = np.exp(logits - logits.max())
        return e / e.sum()


@dataclass
class StepResult:
    """One step: its time span and, unless skipped, the class and probabilities."""

    start: float
    end: float
    samples: int
    label: str = ""  # predicted class, or UNKNOWN below min_confidence; '' when skipped
    probability: float = float("nan")
    probabilities: dict[str, float] = field(default_factory=dict)
    skipped: str = ""
    estimate: Estimate | None = None  # the filtered terrain after this step (core/estimate.py)
    novelty: float = float("nan")  # how unlike the training terrains the step is (core/novelty.py)
    model: str = ""  # which model classified it: primary, a fallback's subset, or NO_MODEL (unknown)
    missing: tuple[str, ...] = ()  # sources silent during the step (degraded mode)

    @property
    def degraded(self) -> bool:
        return self.model not in ("", PRIMARY)

    @property
    def ok(self) -> bool:
        return not self.skipped

    def to_dict(self) -> dict[str, Any]:
        return {
            "start": self.start,
            "end": self.end,
            "samples": self.samples,
            "label": self.label,
            "probability": self.probability,
            "probabilities": self.probabilities,
            "skipped": self.skipped,
            "estimate": self.estimate.label if self.estimate else "",
            "estimate_probability": self.estimate.probability if self.estimate else float("nan"),
            "steps_since_change": self.estimate.steps_since_change if self.estimate else -1,
            "changed_from": self.estimate.changed_from if self.estimate else "",
            "properties": dict(self.estimate.properties) if self.estimate else {},
            "novelty": self.novelty,
            "model": self.model,
            "degraded": self.degraded,
            "missing": list(self.missing),
        }


@dataclass
class _Run:
    """One model of the step classifier (the primary or a fallback) streaming through a step."""

    model: ModelFile
    rnn: StreamingRNN
    columns: np.ndarray  # of the fused sample
    missing_since: float | None = None  # stamp of the first sample of the current run without its inputs
    broken: bool = False  # its inputs were missing longer than the limit in this step

    def reset(self) -> None:
        self.rnn.reset()
        self.missing_since = None
        self.broken = False


DEFAULT_SILENT_AFTER_S = 0.1  # a source missing this long in a step takes the models that need it out


class StepClassifier:
    """Messages in, one StepResult per step out: fusion, segmentation, streaming RNN.

    Degraded mode (``degraded``, on in the node and replay): a source that is stale or silent does not
    stop the pipeline. The fused samples carry NaN for it; each model (the primary and the model
    file's fallbacks, streaming side by side from a step's first missing value on; before it only the
    primary runs and the fallbacks take the kept samples then) skips the samples it cannot read, and
    is out for the step once its inputs have been missing for ``silent_after_s``. A step is classified by the
    first model still in (the primary, else the fallbacks best first), or published ``unknown``
    (uniform probabilities, model ``none``) when none is, so steps keep coming."""

    def __init__(
        self,
        model: ModelFile,
        spec: InputSpec | None = None,
        min_confidence: float = 0.0,
        switch_probability: float | None = None,
        layouts: Callable[[str], dict[str, int] | None] | None = None,
        degraded: bool = True,
        silent_after_s: float = DEFAULT_SILENT_AFTER_S,
        wait_s: float = DEFAULT_WAIT_S,
        properties: PropertyTable | None = None,
    ) -> None:
        """``switch_probability``: the terrain filter's prior, None for the model's own (its estimate
        settings, core/estimate.py).
        ``properties``: each terrain's properties; the estimate carries their belief-weighted values
        (core/properties.py; a table without a row for one of the model's classes is refused).
        ``layouts``: where the CDR fast path finds message layouts (MessageDecoder; the node: rclpy's).
        ``wait_s``: how far (stamps) a topic may lag the others and still give the samples in-order
        delivery gives (core/fusion.py)."""
        spec = spec or model.spec
        model.check_compatible(spec)
        self.model = model
        self.spec = spec
        self.degraded = degraded
        self.silent_after_s = float(silent_after_s)
        limit = self.silent_after_s if degraded else math.inf
        self.cutter = StepCutter(spec, model.segmentation, fill_missing=degraded, silent_after_s=limit, wait_s=wait_s)
        models = [model, *model.fallbacks] if degraded else [model]
        self.runs = [_Run(m, StreamingRNN(m), np.array([spec.channels.index(c) for c in m.channels])) for m in models]
        self.rnn = self.runs[0].rnn  # the primary's
        self.rnn.novelty = model.novelty
        self.columns = self.runs[0].columns
        self._samples = 0  # of the open step
        self._missing_at_start: Counter[str] = Counter()
        self._runs_stale = True  # a step closed since the runs were last cleared (_reset_runs); the first: made so
        self._held: list[tuple[float, np.ndarray]] = []  # samples after a step's end, not yet taken (push)
        # the open step's samples while every source is there: the fallbacks take them only once one
        # is missing (_catch_up), so a healthy step costs one model's work, not one per model; at most
        # a step's samples (segmentation.max_duration_s); None: the fallbacks take samples as they come.
        # Set for each step by _clear_runs
        self._kept: list[np.ndarray] | None = None
        self.last_model = PRIMARY  # of the last published step (diagnostics)
        self.last_missing: tuple[str, ...] = ()
        self.min_confidence = float(min_confidence)
        self.novelty = model.novelty
        # with a novelty check (and the model's settings not turning it off), the filter has an
        # `unknown` state, fed the check's flags
        self.filter = model.estimate.make_filter(model.classes, model.false_flag_rate, switch_probability)
        if properties is not None:
            properties.check_classes(model.classes)
        self.properties = properties
        self._decode = MessageDecoder(spec, layouts)
        self.results: Counter[str] = Counter()
        self.update_seconds = 0.0
        self.updates = 0

    @property
    def topics(self) -> tuple[str, ...]:
        return self.spec.topics

    def push_msg(self, topic: str, msg: Any) -> list[StepResult]:
        """Take one ROS message (rclpy or rosbags) of one of the spec's topics."""
        return self.push(*self._decode(topic, msg))

    def reads_raw(self, topic: str) -> bool:
        """Whether ``topic``'s messages can be taken as CDR bytes (:meth:`push_raw`)."""
        return self._decode.reads_raw(topic)

    def push_raw(self, topic: str, raw: bytes | memoryview) -> list[StepResult]:
        """Take one message of one of the spec's topics as its CDR bytes."""
        return self.push(*self._decode.decode_raw(topic, raw))

    def push(self, source: int, stamp: float, values: Sequence[float]) -> list[StepResult]:
        """Take one message's values; return the steps it closed (usually none, at most a few).

        The samples that follow a step's end in the same message are taken at the next call (or
        :meth:`reset`) instead, so that the step's result leaves before the work of the next step
        begins: the node publishes it that much sooner. The results are the same either way."""
        self._settle()
        results = []
        for closed, sample in self.cutter.push(source, stamp, values):
            if closed is not None:
                self._settle()
                results.append(self._close(closed))
            if sample is not None:
                self._held.append((self.cutter.last_t, sample))
                if not results:
                    self._settle()
        return results

    def _settle(self) -> None:
        """The held samples into the models (see :meth:`push`)."""
        if not self._held:
            return
        t0 = time.perf_counter()
        for t, sample in self._held:
            self._update(t, sample)
        self.updates += len(self._held)
        self._held.clear()
        self.update_seconds += time.perf_counter() - t0

    def _update(self, t: float, sample: np.ndarray) -> None:
        self._clear_runs()
        self._samples += 1
        if not self.degraded:
            self.rnn.update(sample[self.columns])
            return
        healthy = math.isfinite(sample.sum())  # the usual case: every source there, no check per model
        if self._kept is not None:
            if healthy:  # the primary classifies this step unless a source goes missing: only it runs
                self.rnn.update(sample[self.columns])
                self._kept.append(sample)
                return
            self._catch_up()
        for run in self.runs:
            if run.broken:
                continue
            x = sample[run.columns]
            if healthy or np.isfinite(x).all():
                run.rnn.update(x)
                run.missing_since = None
            elif run.missing_since is None:
                run.missing_since = t
            elif t - run.missing_since > self.silent_after_s:
                run.broken = True

    def _catch_up(self) -> None:
        """The fallbacks take the step's samples so far (kept while every source was there) and from
        now on every sample, as the primary does: from the step's first missing value on, any of the
        models may be the one that classifies it. A step's runs start from zero, so a fallback that
        takes its samples late ends in the same state as one that took them as they came."""
        assert self._kept is not None
        for sample in self._kept:
            for run in self.runs[1:]:
                run.rnn.update(sample[run.columns])
        self._kept = None

    def reset(self) -> StepResult | None:
        self._settle()
        closed = self.cutter.reset()
        result = self._close(closed) if closed is not None else None
        self._reset_runs()
        return result

    def _reset_runs(self) -> None:
        """A new step: its counts now; each run's state is cleared when next read (:meth:`_clear_runs`),
        so that a step's result leaves before the work of clearing it (about 0.1 ms for three runs)."""
        self._samples = 0
        self._missing_at_start = Counter(self.cutter.fuser.missing)
        self._runs_stale = True

    def _clear_runs(self) -> None:
        if self._runs_stale:
            for run in self.runs:
                run.reset()
            self._runs_stale = False
            self._kept = [] if len(self.runs) > 1 else None  # fallbacks: degraded mode only

    def _close(self, closed: StepEnd) -> StepResult:
        self._clear_runs()
        n = self._samples
        if closed.ok and n == 0:
            closed = StepEnd(closed.start, closed.end, "empty")
        run = next((r for r in self.runs if not r.broken and r.rnn.count), None)
        if closed.ok and run is not None and run.rnn.steps == 0:  # shorter than one front-end window
            closed = StepEnd(closed.start, closed.end, "too_short_for_frontend")
        missing = self._missing_sources()
        if not closed.ok:
            self._reset_runs()
            self.results[f"skipped_{closed.skipped}"] += 1
            return StepResult(closed.start, closed.end, n, skipped=closed.skipped, missing=missing)
        if run is None:  # no model has its inputs: unknown, so that consumers see the step
            self._reset_runs()
            uniform = np.full(len(self.model.classes), 1.0 / len(self.model.classes))
            return self._publish(closed, n, uniform, NO_MODEL, missing)
        p = run.rnn.probabilities()
        score = run.rnn.novelty_score()  # the primary's alone (its run holds the novelty statistics)
        self._reset_runs()
        if not np.isfinite(p).all():  # cannot happen with finite inputs and weights; never publish NaN
            self.results["skipped_nonfinite"] += 1
            return StepResult(closed.start, closed.end, n, skipped="nonfinite")
        return self._publish(closed, n, p, run.model.name, missing, score)

    def _missing_sources(self) -> tuple[str, ...]:
        """Sources that were missing for longer than the limit in the step just closed."""
        limit = self.silent_after_s * self.spec.sample_rate_hz
        now = self.cutter.fuser.missing
        return tuple(s for s in now if now[s] - self._missing_at_start[s] > limit)

    def _publish(
        self, closed: StepEnd, n: int, p: np.ndarray, model: str, missing: tuple[str, ...], score: float = math.nan
    ) -> StepResult:
        best = int(np.argmax(p))
        label = self.model.classes[best] if p[best] >= self.min_confidence and model != NO_MODEL else UNKNOWN
        flagged = bool(score > self.novelty.threshold) if self.novelty is not None and math.isfinite(score) else None
        if flagged:
            label = UNKNOWN  # unlike every training terrain
            self.results["novel"] += 1
        self.results["published"] += 1
        if model != PRIMARY:
            self.results[f"degraded_{model}"] += 1
        self.last_model, self.last_missing = model, missing
        estimate = self.filter.update(p if model != NO_MODEL else None, flagged)
        if self.properties is not None:
            values = self.properties.of(self.filter.states, self.filter.belief, estimate.label)
            estimate = estimate._replace(properties=values)
        if estimate.changed_from:
            self.results["changes"] += 1
        probabilities = {c: float(v) for c, v in zip(self.model.classes, p)}
        return StepResult(
            closed.start, closed.end, n, label, float(p[best]), probabilities, "", estimate, score, model, missing
        )
