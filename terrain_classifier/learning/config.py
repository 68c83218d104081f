"""The experiment config: one typed, validated description of what is trained and how.

Five sections (data, segmentation, net, fit, estimate), each a frozen dataclass whose field types and bounds
are checked by pydantic when the config is read: from YAML (config/train.yaml, or the config
stored in a model file), then ``section.key=value`` overrides and the CLI's flags. A bad value is
one line that names the key, what was given and what is allowed (:class:`ConfigError`). The whole
config is stored in every model file, so ``terrain train DATA --config MODEL`` retrains the
same experiment.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from annotated_types import Ge, Gt, Le, Lt

from ..core.documents import DocumentError, load_yaml, read_yaml, short
from ..core.estimate import EstimateSettings
from ..core.inputs import InputSpec, topic_problem
from ..core.netconfig import NetConfig
from ..core.novelty import NoveltyInputs
from ..core.robots import RobotFileError, is_robot_file, load_robot, robot_spec
from ..core.schema import CHECKED, bool_read_as_number
from ..core.segmentation import SegmentationConfig
from ..data.bags import ground_truth_topic
from ..resources import find_shared

# the config each shipped robot's data is read with when no --config is given; any other robot (a robot
# FILE) gets DyRET's, the front-end GRU that trains in minutes, with its own robot file's segmentation
# the experiment's defaults, the one place they are set: every key of every section but segmentation
# (a robot file's); a config file without a base is read over it (test_config checks it is complete)
DEFAULTS = "config/train.yaml"
ROBOT_CONFIGS = {"dyret": DEFAULTS, "husky": "config/vulpi.yaml", "husky_borealtc": "config/borealtc.yaml"}
OTHER_ROBOTS_CONFIG = ROBOT_CONFIGS["dyret"]


class ConfigError(ValueError):
    """A config value or file that cannot be used; the message is one line naming the key."""


# the values of fit.refit_inputs and fit.refit_cv_prototypes (learning/headfit.py checks against these)
RefitInputs = Literal["all", "kernel", "stacked"]
RefitCvPrototypes = Literal["all", "training"]


@dataclass(frozen=True)
class DataConfig:
    __pydantic_config__ = CHECKED  # unknown keys, NaN and infinities are errors when a file is read

    robot: str = "dyret"  # a robot name (config/robots/NAME.yaml) or a robot file: topics, fields, channels, rate
    sensors: str | tuple[str, ...] = "all"  # a subset name of the robot, or channel names
    # for bags that labels.yaml does not name; empty: the robot's own, /ROBOT/ground_truth/step
    # (/dyret/ground_truth/step for DyRET), so no DyRET name reaches another robot's model
    label_topic: str = ""

    def __post_init__(self) -> None:
        problem = topic_problem(self.label_topic) if self.label_topic else None
        if problem:  # a label topic no bag can hold: every bag without a labels.yaml entry would be skipped
            raise ValueError(f"data.label_topic: {problem}")


@dataclass(frozen=True)
class FitConfig:
    __pydantic_config__ = CHECKED  # unknown keys, NaN and infinities are errors when a file is read

    lr: Annotated[float, Gt(0), Le(1)] = 5e-3  # Adam's learning rate
    batch_size: Annotated[int, Ge(1), Le(65_536)] = 64  # steps per batch
    l2: Annotated[float, Ge(0), Le(1)] = 1e-4  # on weights (not biases), as in the paper
    max_epochs: Annotated[int, Ge(1), Le(100_000)] = 40  # at most; early stopping by patience
    patience: Annotated[int, Ge(1), Le(100_000)] = 15  # epochs without validation improvement before stopping
    # epochs without improvement before the learning rate drops
    lr_drop_patience: Annotated[int, Ge(0), Le(100_000)] = 5
    lr_drop_factor: Annotated[float, Gt(0), Lt(1)] = 0.2  # the learning rate's factor at each drop
    min_lr: Annotated[float, Ge(0), Le(1)] = 5e-5  # the drops stop here
    val_fraction: Annotated[float, Gt(0), Le(0.5)] = 0.2  # of the training groups, for model selection
    grad_clip: Annotated[float, Ge(0), Le(1e6)] = 1.0  # 0: no clipping
    seed: Annotated[int, Ge(0), Le(2**32 - 1)] = 0  # weights, batches, augmentation and the validation split
    threads: Annotated[int, Ge(0), Le(1024)] = 0  # torch threads; 0 keeps torch's default
    device: Literal["auto", "cpu", "cuda"] = "auto"  # auto: CUDA when present
    augment_gain: Annotated[float, Ge(0), Le(1)] = 0.0  # sigma of a log-normal gain per channel and example
    # networks trained from seeds seed, seed + 1, ... on the same data and merged into one whose
    # logits are their mean (learning/ensemble.py; supervised training only); 1: one network
    ensemble: Annotated[int, Ge(1), Le(16)] = 1
    # after training, the (linear) head fitted again to convergence: an L2 logistic regression on the
    # training steps, its weight by a grouped 3-fold (learning/headfit.py); needs net.fc 0
    head_refit: bool = False
    # what the refit reads: all (the state, the pooled features and the kernel similarities, each
    # standardised) or kernel (the raw kernel similarities and the state at a small scale: a kernel
    # logistic regression with the GRU's state beside it; needs net.prototypes) or stacked (the kernel
    # similarities by hinge loss and net.rocket's convolutions by ridge, mixed on grouped inner folds,
    # the state not read; learning/headfit.py)
    refit_inputs: RefitInputs = "all"
    # the refit's rows: each labelled step and, where it has a back-to-back successor of its class (a
    # wheeled robot's fixed windows), n more reads of it shifted into that successor (learning/headfit.py)
    refit_shifts: Annotated[int, Ge(0), Le(15)] = 0
    # the kernel similarities that the refit's grouped 3-fold (its choices) reads: all (every
    # prototype, a held-out step's own among them) or training (those of the fold's training steps
    # only, as a new recording has none of its own; without net.prototypes, none to hide; learning/headfit.py)
    refit_cv_prototypes: RefitCvPrototypes = "all"
    # after early stopping chose the epoch on the validation split, each network trained again from its
    # initial weights on the training and validation steps together, for that many epochs, the
    # learning rate following the first run's (supervised training only)
    retrain_all: bool = False
    ft_lr_factor: Annotated[float, Gt(0), Le(1)] = 0.1  # FE+FT: fine-tuning learning rate / lr
    novelty_quantile: Annotated[float, Gt(0), Lt(1)] = 0.99  # of validation novelty scores: the unknown threshold
    # what the novelty score reads (core/novelty.py); auto: the state and the mean frame features with a
    # front-end, the state alone without one; frames: the mean frame features alone (nothing learnt: a
    # held-out threshold with retrain_all too; fewer known steps flagged, fewer novel ones, docs/estimate.md)
    novelty_inputs: Literal["auto", NoveltyInputs] = "auto"
    # where that quantile is taken: the validation split's scores (about 25 steps on Vulpi grouped, so
    # the 0.99 quantile is about their largest), or crossfit: every labelled step's score under
    # statistics fitted without its recording (a grouped 5-fold; needs 3 or more recordings)
    novelty_threshold: Literal["validation", "crossfit"] = "validation"


# keys that tied on inner folds, were never taken by a shipped config, and were taken out of the code
# (CHANGELOG 0.3.0): a file that gives one at the value where it did nothing still reads
RETIRED = {"fit.augment_shift": 0.0, "fit.frame_loss": 0.0}

# keys of a config file given in seconds: each is the net key beside it in samples, scaled to the
# robot file's sample_rate_hz when the config is read (so one experiment fits a robot at any rate);
# a model file keeps the samples (core/netconfig.py)
IN_SECONDS = {
    "window_s": ("window", "stft: seconds per frame; read as net.window = round(window_s x robot's sample_rate_hz)"),
    "hop_s": ("hop", "stft: seconds between frames; read as net.hop = round(hop_s x robot's sample_rate_hz)"),
}

SECTIONS = {
    "data": DataConfig,
    "segmentation": SegmentationConfig,
    "net": NetConfig,
    "fit": FitConfig,
    "estimate": EstimateSettings,  # how the node filters the model's steps (core/estimate.py), kept in the model
}


@dataclass(frozen=True)
class ExperimentConfig:
    __pydantic_config__ = CHECKED  # unknown keys, NaN and infinities are errors when a file is read

    data: DataConfig = field(default_factory=DataConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    net: NetConfig = field(default_factory=NetConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    estimate: EstimateSettings = field(default_factory=EstimateSettings)

    def __post_init__(self) -> None:
        if self.fit.head_refit and self.net.fc:
            raise ValueError(f"fit.head_refit refits a linear head: it needs net.fc 0, not {self.net.fc}")
        if self.fit.refit_shifts and not self.fit.head_refit:
            raise ValueError(
                f"fit.refit_shifts {self.fit.refit_shifts} adds rows to the head's refit: it needs fit.head_refit true"
            )
        # fit.refit_cv_prototypes training hides the held-out steps' prototypes where there are any
        # (net.prototypes 0: none to hide, as terrain tune may choose)
        if self.fit.refit_inputs == "kernel" and not (self.fit.head_refit and self.net.prototypes):
            raise ValueError(
                "fit.refit_inputs kernel refits the kernel head: it needs fit.head_refit true and net.prototypes "
                f"above 0 (head_refit {str(self.fit.head_refit).lower()}, prototypes {self.net.prototypes})"
            )
        if self.net.rocket and not (self.fit.head_refit and self.fit.refit_inputs == "stacked"):
            raise ValueError(
                "net.rocket's weights are learnt by the stacked head refit only: it needs fit.head_refit true "
                "and fit.refit_inputs stacked"
            )
        if self.fit.refit_inputs == "stacked" and self.fit.refit_shifts:
            raise ValueError("fit.refit_inputs stacked reads each step once: it needs fit.refit_shifts 0")
        if self.net.rocket_span:
            raise ValueError("net.rocket_span is set by training (the steps' median length): leave it out of a config")
        if self.net.stats and not self.fit.head_refit:
            raise ValueError("net.stats' weights are learnt by the head refit only: it needs fit.head_refit true")
        if self.fit.novelty_inputs in ("state+frames", "frames") and not self.net.frames:
            raise ValueError(
                f"fit.novelty_inputs {self.fit.novelty_inputs} reads the front-end's frames: it needs net.frontend "
                "stft, not none (allowed without one: auto, state)"
            )
        if self.net.nyquist:
            spec = self.spec
            if all(r is None for r in spec.channel_rates(self.channels)):
                raise ValueError(
                    f"net.nyquist leaves out the bands of a source slower than the fused rate, and robot "
                    f"{self.data.robot}'s file gives no rate_hz below {spec.sample_rate_hz:g} Hz for a source "
                    f"of data.sensors {self.data.sensors}: set net.nyquist false"
                )
        if self.net.frames:  # a front-end window must fit in the shortest step the segmenter passes
            rate, seg = robot_spec(self.data.robot).sample_rate_hz, self.segmentation
            window_s = self.net.window / rate
            # contact steps are at least min_duration_s long; fixed windows are period_s long
            key, shortest = (
                ("period_s", seg.period_s) if seg.mode == "fixed" else ("min_duration_s", seg.min_duration_s)
            )
            if window_s > shortest:
                raise ValueError(
                    f"net.window of {self.net.window} samples is {window_s:g} s at {rate:g} Hz, longer than "
                    f"segmentation.{key} ({shortest:g} s): no step would fill a window"
                )

    @property
    def novelty_inputs(self) -> str:
        """What the novelty score reads, ``fit.novelty_inputs`` with ``auto`` resolved."""
        if self.fit.novelty_inputs != "auto":
            return self.fit.novelty_inputs
        return "state+frames" if self.net.frames else "state"

    @property
    def spec(self) -> InputSpec:
        return robot_spec(self.data.robot)

    @property
    def channels(self) -> tuple[str, ...]:
        return self.spec.resolve_channels(self.data.sensors)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if isinstance(self.data.sensors, tuple):
            d["data"]["sensors"] = list(self.data.sensors)
        return d


def _one_line(e: Any, source: str) -> ConfigError:
    """A pydantic ValidationError as one line: key, given value, what is allowed."""
    err = e.errors(include_url=False)[0]
    key = ".".join(str(p) for p in err["loc"] if not isinstance(p, int))
    section = key.split(".")[0]
    if err["type"] in ("unexpected_keyword_argument", "extra_forbidden"):
        known = [f.name for f in fields(SECTIONS[section])] if section in SECTIONS else list(SECTIONS)
        return ConfigError(f"{source}: unknown key {key}; known: {', '.join(known)}")
    if err["type"] == "value_error":  # a relation between keys (SegmentationConfig.__post_init__)
        return ConfigError(f"{source}: {err['msg'].removeprefix('Value error, ')}")
    return ConfigError(f"{source}: {key} = {short(err['input'])} is not allowed: {err['msg'].lower()}")


def _over(base: dict[str, Any], section: str, keys: dict[str, Any]) -> dict[str, Any]:
    """``keys`` over a base's section: a net key given in samples replaces the base's in seconds, and
    the other way round (IN_SECONDS), so a config can say either over a base that says the other."""
    merged = dict(base)
    if section == "net":
        for key, (samples, _) in IN_SECONDS.items():
            if key in keys:
                merged.pop(samples, None)
            if samples in keys:
                merged.pop(key, None)
    return {**merged, **keys}


def _check_one_way(net: Any, source: str) -> None:
    """Refuse a net section that gives a key of IN_SECONDS both in seconds and in samples."""
    for key, (samples, _) in IN_SECONDS.items():
        if isinstance(net, dict) and key in net and samples in net:
            raise ConfigError(f"{source}: net.{key} and net.{samples} both given: one of them (seconds or samples)")


def _in_samples(net: dict[str, Any], rate_hz: float, source: str) -> dict[str, Any]:
    """The net section with ``window_s`` and ``hop_s`` (IN_SECONDS) as samples at ``rate_hz``."""
    _check_one_way(net, source)
    net = dict(net)
    for key, (samples, _) in IN_SECONDS.items():
        if key not in net:
            continue
        seconds = net.pop(key)
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not 0 < seconds <= 60:
            raise ConfigError(f"{source}: net.{key} = {seconds!r} is not allowed: a number of seconds in (0, 60]")
        net[samples] = max(1, round(seconds * rate_hz))
    return net


def validate(raw: dict[str, Any], source: str) -> ExperimentConfig:
    """The typed config from a mapping of sections; every key checked against its type and bounds."""
    from pydantic import TypeAdapter, ValidationError

    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: expected a mapping of sections {list(SECTIONS)}, found {type(raw).__name__}")
    unknown = sorted(set(raw) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"{source}: unknown section {unknown[0]}; known: {', '.join(SECTIONS)}")
    for name, value in raw.items():
        if value is not None and not isinstance(value, dict):
            raise ConfigError(f"{source}: section {name} must be a mapping of keys, not {value!r}")
    sections = {k: dict(v) for k, v in raw.items() if v is not None}
    for key, off in RETIRED.items():  # a config (or a model file's) from before: read at its no-op value only
        section, name = key.split(".")
        if name in sections.get(section, {}) and sections[section].pop(name) != off:
            raise ConfigError(
                f"{source}: {key} was retired in 0.3.0 (it tied on inner folds: docs/results/choosing.md); "
                f"leave it out (it is read only at {off}, where it did nothing)"
            )
    robot = (sections.get("data") or {}).get("robot", DataConfig.robot)
    try:  # the robot file's segmentation is the default; the config's segmentation keys override it
        robot_file = load_robot(str(robot))
    except RobotFileError as e:
        raise ConfigError(f"{source}: data.robot: {e}") from None
    sections["segmentation"] = {**robot_file.segmentation, **(sections.get("segmentation") or {})}
    if "net" in sections:
        sections["net"] = _in_samples(sections["net"], robot_file.spec.sample_rate_hz, source)
    try:
        exp = TypeAdapter(ExperimentConfig).validate_python(sections)
    except ValidationError as e:
        raise _one_line(e, source) from None
    if (found := bool_read_as_number(sections, exp)) is not None:
        raise ConfigError(f"{source}: {found} = true/false is not allowed: a number belongs here")
    if not exp.data.sensors:
        raise ConfigError(f"{source}: data.sensors is empty: name channels, or a subset such as all or imu")
    if not exp.data.label_topic:
        exp = replace(exp, data=replace(exp.data, label_topic=ground_truth_topic(robot_file.name)))
    try:
        exp.spec.resolve_channels(exp.data.sensors)  # a subset or channel the robot does not have
    except ValueError as e:
        raise ConfigError(f"{source}: data.sensors: {e}") from None
    return exp


def apply_overrides(raw: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """``section.key=value`` items (values in YAML syntax) over a mapping of sections."""
    out = copy.deepcopy(raw)
    for item in overrides:
        key, sep, value = item.partition("=")
        section, dot, name = key.partition(".")
        if not sep or not dot or not name:
            raise ConfigError(f"override {item!r} is not of the form section.key=value")
        if section not in SECTIONS:
            raise ConfigError(f"override {item!r}: unknown section {section}; known: {', '.join(SECTIONS)}")
        try:
            parsed = load_yaml(value)
        except (yaml.YAMLError, DocumentError):
            parsed = value
        out.setdefault(section, {})
        if not isinstance(out[section], dict):
            out[section] = {}
        out[section] = _over(out[section], section, {name: parsed})
    return out


def read_config_file(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The sections of a YAML config file, or the config stored in a model file (any other suffix).

    A YAML file may name a ``base`` config (a path relative to its own folder): the file's keys then
    override the base's, section by section, so a config for a robot like another one holds only
    what differs (config/borealtc.yaml: config/vulpi.yaml at the BorealTC Husky's rates). A file
    without one is read over the shipped defaults (DEFAULTS, config/train.yaml), so no key of an
    experiment comes from anywhere else."""
    p = Path(path)
    if not p.is_file():
        where = f" (the base of {_seen[-1]})" if _seen else ""
        raise ConfigError(f"{p}: no such config file{where}")
    if p.suffix not in (".yaml", ".yml"):
        from ..core.modelfile import load_model_file

        stored = load_model_file(p).info.get("experiment")
        if not isinstance(stored, dict):
            raise ConfigError(f"{p}: this model file holds no experiment config (written before configs were kept)")
        return stored
    try:
        raw = read_yaml(p) or {}
    except DocumentError as e:
        raise ConfigError(str(e)) from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{p}: expected a mapping of sections {list(SECTIONS)}, found {type(raw).__name__}")
    _check_one_way(raw.get("net"), str(p))  # here, where the file is named: merged with a base it cannot be seen
    robot_file = _robot_file_named(raw, p)
    if robot_file is not None:
        raw["data"]["robot"] = str(robot_file)
    if "base" not in raw:  # every file's chain of bases ends in the shipped defaults (DEFAULTS)
        defaults = find_shared(DEFAULTS)
        if defaults is None:
            raise ConfigError(
                f"{p}: the shipped {DEFAULTS} (what a config without a base is read over) is not installed"
            )
        if defaults.resolve() == p.resolve():
            return raw
        base_path = defaults.resolve()
    else:
        base = raw.pop("base")
        if not isinstance(base, str) or not base.strip() or Path(base).suffix not in (".yaml", ".yml"):
            raise ConfigError(f"{p}: base must name a YAML config file (a path relative to {p.parent}), not {base!r}")
        base_path = (p.parent / base).resolve()
    if base_path in (*_seen, p.resolve()):
        chain = " -> ".join(f.name for f in (*_seen, p.resolve(), base_path))
        raise ConfigError(f"{p}: base {base} makes a loop of bases ({chain})")
    merged = read_config_file(base_path, (*_seen, p.resolve()))
    for name, section in raw.items():
        if section is None:  # a section left empty ("fit:") changes nothing of the base's
            merged.setdefault(name, None)
        elif isinstance(section, dict) and isinstance(merged.get(name), dict):
            merged[name] = _over(merged[name], name, section)
        else:  # not a mapping (or a new section): validate() names what is wrong with it
            merged[name] = section
    return merged


def config_files(path: str | Path) -> list[Path]:
    """The files a YAML config reads: itself, its chain of bases (ending in the shipped defaults), and
    each robot file they name (not checked: what cannot be read is refused when the config is
    loaded); a model file alone."""
    files, p = [], Path(path)
    while p.is_file() and p not in files:
        files.append(p)
        if p.suffix not in (".yaml", ".yml"):
            break
        try:
            raw = read_yaml(p) or {}
        except (DocumentError, OSError):
            break
        robot_file = _robot_file_named(raw, p)
        files += [robot_file] if robot_file is not None else []
        base = raw.get("base") if isinstance(raw, dict) else None
        if isinstance(base, str):
            p = p.parent / base
        elif (defaults := find_shared(DEFAULTS)) is not None and defaults.resolve() != p.resolve():
            p = defaults  # what a config without a base is read over
        else:
            break
    return files


def _robot_file_named(raw: Any, config: Path) -> Path | None:
    """The robot file a config's ``data.robot`` names, read relative to the config (an absolute path
    stays as it is); None when it names a shipped robot, or none."""
    data = raw.get("data") if isinstance(raw, dict) else None
    if isinstance(data, dict) and isinstance(data.get("robot"), str) and is_robot_file(data["robot"]):
        return config.parent / data["robot"]
    return None


def default_config_path(robot: str = "dyret") -> Path | None:
    """The config shipped for a robot's data (config/train.yaml for DyRET and any robot FILE,
    config/vulpi.yaml for Husky); None when the package is installed without its config folder."""
    return find_shared(ROBOT_CONFIGS.get(robot, OTHER_ROBOTS_CONFIG))


def load_experiment(
    path: str | Path | None = None, overrides: list[str] | None = None, robot: str | None = None
) -> ExperimentConfig:
    """The config of ``path`` (default: the shipped config of ``robot``), with ``overrides`` applied.

    The shipped configs are the one source of the defaults: installed without them, a run without
    ``path`` is refused (the typed models' defaults are what a model file written before a key
    existed means by its absence, not an experiment)."""
    p = Path(path) if path else default_config_path(robot or "dyret")
    if p is None:
        wanted = ROBOT_CONFIGS.get(robot or "dyret", OTHER_ROBOTS_CONFIG)
        raise ConfigError(f"no --config given and the shipped {wanted} is not installed: pass --config FILE")
    raw = read_config_file(p)
    if robot:
        raw = apply_overrides(raw, [f"data.robot={robot}"])
    return validate(apply_overrides(raw, overrides or []), "config")


def experiment_for(
    data: list[str | Path], path: str | Path | None, overrides: list[str], robot: str | None = None
) -> ExperimentConfig:
    """The config for training or evaluating on ``data``: the robot recorded with the data (labels.yaml)
    picks the default config when neither ``path`` nor ``robot`` is given; a config for another
    robot than the data's is refused with the option that fixes it."""
    from ..data.bags import recorded_robot

    recorded = recorded_robot(list(data))
    try:
        exp = load_experiment(path, overrides, robot or (None if path else recorded))
    except ConfigError as e:
        if robot or path or not recorded or "unknown robot" not in str(e):
            raise
        raise ConfigError(
            f"the data was recorded by robot {recorded} (labels.yaml), which has no file in config/robots: "
            "pass --robot FILE (its robot file)"
        ) from None
    if recorded is not None and exp.spec.robot != recorded:
        fix = f"--config {ROBOT_CONFIGS.get(recorded, 'FILE (a config for that robot)')}" if path else ""
        fix = fix or f"--robot {recorded} (or no --robot)"
        raise ConfigError(
            f"the data was recorded by robot {recorded} (labels.yaml) but the config is for {exp.spec.robot}: "
            f"pass {fix}"
        )
    return exp
