"""The model file and what the runtime holds of it: numpy weights and the description to run them.

Format 2 (written since 0.2) is safetensors: the weights (and the novelty statistics) as tensors,
and a JSON metadata string in the header. Nothing in it can execute code, and it reads without
torch, so the node and ``terrain replay`` need numpy and safetensors only. Format 1 (a
``torch.save`` archive of plain data) still loads, through ``torch.load(weights_only=True)``, where
torch is installed; ``terrain convert`` rewrites it as format 2.

Predictor files (learning/semi.py) use the same tagged writer and reader with their own tag.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from annotated_types import MinLen

from ..files import finite_or_none, write_atomic
from . import frontend, rocket
from .documents import MAX_JSON_BYTES, DocumentError, load_json, short
from .estimate import UNKNOWN, EstimateSettings
from .inputs import InputSpec
from .names import Name
from .netconfig import NetConfig
from .novelty import Novelty
from .schema import validated
from .segmentation import SegmentationConfig

FORMAT = "terrain_classifier.model"
PREDICTOR_FORMAT = "terrain_classifier.predictor"  # learning/semi.py writes and reads these
# the package's tagged files, for a refusal that names what a file given in the wrong place is
KNOWN_FILES = {
    FORMAT: "model file (from terrain train: --model, --config)",
    PREDICTOR_FORMAT: "predictor file (from terrain pretrain: --predictor)",
}
FORMAT_VERSION = 2  # 1: torch.save archive (read with torch); 2: safetensors
PRIMARY = "primary"  # the model's own name among its fallbacks
_ZIP = b"PK\x03\x04"  # what a torch.save archive (format 1) starts with


class ModelFileError(ValueError):
    """A model file that cannot be used, with the reason."""


def expected_weights(config: NetConfig, n_inputs: int, n_classes: int) -> dict[str, tuple[int, ...]]:
    """The name and shape of every tensor a network of this description holds (the torch network's
    state dict: learning/network.py; a test keeps the two equal)."""
    shapes: dict[str, tuple[int, ...]] = {}
    if config.frames:
        n_features = frontend.n_features(n_inputs, config.band_columns)
        shapes |= {"spectral.band": (config.window // 2 + 1, config.band_columns), "spectral.hann": (config.window,)}
        if config.nyquist:
            shapes["spectral.keep"] = (n_inputs, config.band_columns)
        shapes |= {"feat_mean": (n_features,), "feat_std": (n_features,)}
    else:
        n_features = (2 if config.deltas else 1) * n_inputs
    shapes |= {"mean": (n_inputs,), "std": (n_inputs,), "delta_std": (n_inputs,)}

    def rnn(prefix: str, gates: int, inputs: int, hidden: int, layers: int) -> None:
        for k in range(layers):
            shapes[f"{prefix}.weight_ih_l{k}"] = (gates * hidden, inputs if k == 0 else hidden)
            shapes[f"{prefix}.weight_hh_l{k}"] = (gates * hidden, hidden)
            shapes[f"{prefix}.bias_ih_l{k}"] = (gates * hidden,)
            shapes[f"{prefix}.bias_hh_l{k}"] = (gates * hidden,)

    if config.predictor_hidden:
        rnn("pre", 3, n_features, config.predictor_hidden, config.predictor_layers)
    rnn("rnn", 3 if config.cell == "gru" else 4, config.predictor_hidden or n_features, config.hidden, config.layers)
    head = config.head_inputs(n_features, n_inputs)
    if config.fc:
        shapes |= {"fc.weight": (config.fc, head), "fc.bias": (config.fc,)}
    shapes |= {"out.weight": (n_classes, config.fc or head), "out.bias": (n_classes,)}
    if config.prototypes:
        pooled = config.pooled_features(n_features, n_inputs)
        shapes |= {"proto_points": (config.prototypes, pooled), "proto_out.weight": (n_classes, config.prototypes)}
        shapes |= {"proto_mean": (pooled,), "proto_std": (pooled,)}
    if config.rocket:
        sizes = rocket.shapes(config.rocket_span, config.rocket, n_inputs)
        shapes |= {"rocket_channels": sizes["channels"], "rocket_biases": sizes["biases"]}
        shapes["rocket_out.weight"] = (n_classes, sizes["biases"][0])
    return shapes


@dataclass(kw_only=True)
class ModelFile:
    """A model as the runtime runs it: numpy weights, keyed as the torch network's state dict."""

    classes: list[str]
    spec: InputSpec
    channels: tuple[str, ...]
    segmentation: SegmentationConfig
    config: NetConfig
    weights: dict[str, np.ndarray]
    info: dict[str, Any] = field(default_factory=dict)  # provenance, metrics, training config
    novelty: Novelty | None = None  # None in files written before the novelty statistics were kept
    format_version: int = FORMAT_VERSION  # of the file it was read from
    name: str = PRIMARY  # the fallbacks' names are their sensor subsets
    # degraded mode: models on sensor subsets, best first, for steps the inputs of this one lacked
    fallbacks: list[ModelFile] = field(default_factory=list)

    @property
    def sample_rate_hz(self) -> float:
        return self.spec.sample_rate_hz

    @property
    def false_flag_rate(self) -> float | None:
        """How often the novelty check flags a step of a known terrain, 1 - its quantile (what the
        terrain filter reads a flag as); None without a check."""
        return 1.0 - self.novelty.quantile if self.novelty is not None else None

    @property
    def estimate(self) -> EstimateSettings:
        """How the node filters this model's steps: its experiment's ``estimate`` section (checked when
        the file is read), the defaults for a model without one."""
        return EstimateSettings.of_model(self.info)

    def metadata(self) -> dict[str, Any]:
        """What the file's JSON metadata holds (``terrain info`` prints it)."""
        w = self.weights
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "classes": list(self.classes),
            "channels": list(self.channels),
            "net": asdict(self.config),
            "input_spec": self.spec.to_dict(),
            "segmentation": self.segmentation.to_dict(),
            "sample_rate_hz": self.sample_rate_hz,
            "normalisation": {k: [float(v) for v in w[k]] for k in ("mean", "std", "delta_std")},
            **self.info,
            **({"novelty": self.novelty.summary()} if self.novelty is not None else {}),
            **({"fallbacks": [f.fallback_entry() for f in self.fallbacks]} if self.fallbacks else {}),
        }

    def fallback_entry(self) -> dict[str, Any]:
        """What the metadata says of a fallback (its tensors are stored as ``fallback.<name>.*``)."""
        return {"name": self.name, "channels": list(self.channels), "net": asdict(self.config), "info": self.info}

    def check_compatible(self, spec: InputSpec, segmentation: SegmentationConfig | None = None) -> None:
        """Refuse a spec (and segmentation) that does not give this model the inputs it was trained on."""
        problems = []
        missing = [c for c in self.channels if c not in spec.channels]
        if missing:
            problems.append(f"channels {missing} are not provided (the inputs give {list(spec.channels)})")
        if abs(spec.sample_rate_hz - self.sample_rate_hz) > 1e-6:
            problems.append(f"sample rate {spec.sample_rate_hz} Hz, model trained at {self.sample_rate_hz} Hz")
        if spec.clock != self.spec.clock:
            problems.append(f"clock source {spec.clock!r}, model trained on {self.spec.clock!r}")
        if segmentation is not None and segmentation != self.segmentation:
            mine, theirs = self.segmentation.to_dict(), segmentation.to_dict()
            diff = {k: (theirs[k], mine[k]) for k in mine if mine[k] != theirs[k]}
            problems.append(f"segmentation differs (given, model): {diff}")
        if problems:
            raise ModelFileError("model does not fit the inputs: " + "; ".join(problems))


def write_tagged(path: str | Path, metadata: dict[str, Any], tensors: dict[str, np.ndarray]) -> None:
    """A safetensors file: ``tensors``, and in its header the format tag, version and ``metadata``
    as strict JSON (a NaN or infinite figure in it, such as a loss with nothing to measure, as null);
    written atomically (what :func:`read_tagged` reads)."""
    from safetensors.numpy import save

    header = {
        "format": str(metadata["format"]),
        "format_version": str(metadata["format_version"]),
        "metadata": json.dumps(finite_or_none(metadata), allow_nan=False),
    }
    data = save({k: np.ascontiguousarray(v) for k, v in tensors.items()}, metadata=header)
    write_atomic(path, lambda f: f.write(data))


def file_format(path: str | Path) -> int:
    """1 for a torch.save archive, 2 for a safetensors file, 0 for anything else (by content)."""
    with open(path, "rb") as f:
        head = f.read(9)
    if head.startswith(_ZIP):
        return 1
    if len(head) == 9 and head[8:9] == b"{":
        size = int.from_bytes(head[:8], "little")
        if 8 + size <= Path(path).stat().st_size:
            return 2
    return 0


def read_tagged(path: Path, what: str, tag: str) -> tuple[dict[str, Any], dict[str, np.ndarray], int]:
    """(metadata, tensors, format version) of a tagged file, its tag checked; no code runs."""
    if not path.is_file():
        raise ModelFileError(f"{path}: {'a folder, not a' if path.is_dir() else 'no such'} {what} file")
    version = file_format(path)
    if version == 0:  # a text file, a raw pickle, a truncated download: never handed to a loader
        with open(path, "rb") as f:
            head = f.read(9)
        cut = (
            " (a safetensors header longer than the file: cut short in a copy or download?)"
            if head[8:9] == b"{"
            else ""
        )
        raise ModelFileError(
            f"{path}: not a loadable {what} file: neither safetensors (format 2) nor a torch archive (format 1){cut}"
        )
    if version == 2:
        header, tensors = _read_safetensors(path, what)
    else:
        header, tensors = _read_torch_archive(path, what)
    if header.get("format") != tag:
        found = KNOWN_FILES.get(str(header.get("format")))  # the other kind of this package's files
        hint = f": it is a {found}" if found else ""
        raise ModelFileError(f"{path}: not a terrain_classifier {what} file (no '{tag}' format tag){hint}")
    if str(header.get("format_version")) != str(version):
        raise ModelFileError(
            f"{path}: {what} format version {header.get('format_version')}, this version reads 1 and 2"
        )
    if not isinstance(header.get("metadata"), str):
        raise ModelFileError(f"{path}: {what} metadata is missing (no JSON text in the header)")
    try:
        meta = load_json(header["metadata"])
    except DocumentError as e:
        raise ModelFileError(f"{path}: {what} metadata: {e}") from None
    if not isinstance(meta, dict):
        raise ModelFileError(f"{path}: {what} metadata is not a mapping")
    return meta, tensors, version


def _check_safetensors_header(path: Path, what: str) -> None:
    """The header as this package reads JSON (bounded, a key given twice refused: safetensors keeps
    one of them without a word), before the library reads it."""
    with open(path, "rb") as f:
        size = int.from_bytes(f.read(8), "little")
        if size > MAX_JSON_BYTES:
            raise ModelFileError(f"{path}: a safetensors header of {size:,} bytes (at most {MAX_JSON_BYTES:,})")
        raw = f.read(size)
    try:
        load_json(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ModelFileError(f"{path}: not a readable {what} file (damaged safetensors: a header not UTF-8)") from None
    except DocumentError as e:
        raise ModelFileError(f"{path}: not a readable {what} file (damaged safetensors header: {e})") from None


def _read_safetensors(path: Path, what: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    from safetensors import safe_open

    _check_safetensors_header(path, what)
    try:
        with safe_open(str(path), framework="numpy") as f:
            header = dict(f.metadata() or {})
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (a safe_open handle, not a dict)
    except Exception as e:  # SafetensorError, a header that is not JSON, a truncated body
        raise ModelFileError(f"{path}: not a readable {what} file (damaged safetensors: {e})") from e
    return header, tensors


_TORCH_ADVICE = (
    "Weights only load failed",
    "Please file an issue",
    "Check the documentation",
    "WeightsUnpickler error:",
)


def _refusal(e: Exception) -> str:
    """What the safe loader objected to, in one line, without torch's advice to load unsafely."""
    lines = [line.strip() for line in str(e).splitlines() if line.strip()]
    facts = [line for line in lines if not line.startswith(_TORCH_ADVICE)]
    if "GLOBAL" in " ".join(facts):
        return "it holds code or objects other than tensors and plain data: " + "; ".join(facts)
    return "; ".join(facts) or type(e).__name__


def _read_torch_archive(path: Path, what: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Format 1: torch.load with weights_only=True (no code runs); the tensors as numpy arrays."""
    try:
        import torch
    except ImportError:
        raise ModelFileError(
            f"{path}: not a safetensors {what} file; reading an old (format 1, torch) file needs torch: "
            "convert it once where torch is installed (terrain convert OLD NEW)"
        ) from None
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # pickle.UnpicklingError, RuntimeError, EOFError, zip errors...
        raise ModelFileError(f"{path}: not a loadable {what} file (refused by the safe loader: {_refusal(e)})") from e
    if not isinstance(payload, dict):
        raise ModelFileError(f"{path}: not a terrain_classifier {what} file (not a mapping)")
    tensors: dict[str, np.ndarray] = {}
    for group, prefix in (("state_dict", ""), ("novelty", "novelty.")):
        entries = payload.get(group) or {}
        if not isinstance(entries, dict) or not all(isinstance(v, torch.Tensor) for v in entries.values()):
            raise ModelFileError(f"{path}: {what} file entry {group!r} is not a mapping of tensors")
        tensors |= {prefix + k: v.numpy() for k, v in entries.items()}
    return {k: payload.get(k) for k in ("format", "format_version", "metadata")}, tensors


def tagged_parts(meta: dict[str, Any]) -> tuple[tuple[str, ...], InputSpec, SegmentationConfig]:
    """The parts every tagged file's metadata holds: channels, input spec and segmentation, each
    checked strictly by its typed model (ValueError naming the key when one is missing or invalid)."""
    from .robots import spec_from_dict

    missing = [k for k in ("channels", "input_spec", "segmentation") if k not in meta]
    if missing:
        raise ValueError(f"{missing[0]} is missing")
    channels = validated(Channels, meta["channels"], "channels", strict=True)
    spec = spec_from_dict(meta["input_spec"], "input_spec")
    seg = validated(SegmentationConfig, meta["segmentation"], "segmentation", strict=True)
    if "sample_rate_hz" in meta and meta["sample_rate_hz"] != spec.sample_rate_hz:
        raise ValueError(
            f"sample_rate_hz = {meta['sample_rate_hz']!r} is not the input spec's {spec.sample_rate_hz:g} Hz"
        )
    spec.resolve_channels(channels)  # every channel the network reads is one the spec gives
    return channels, spec, seg


Channels = Annotated[tuple[Annotated[str, MinLen(1)], ...], MinLen(1)]
Classes = Annotated[tuple[Name, ...], MinLen(1)]


def check_weights(path: Path, tensors: dict[str, np.ndarray], shapes: dict[str, tuple[int, ...]]) -> None:
    """The tensors must be exactly those of the description, with its shapes, and finite."""
    missing, extra = sorted(set(shapes) - set(tensors)), sorted(set(tensors) - set(shapes))
    if missing or extra:
        raise ModelFileError(
            f"{path}: weights do not match the model's own description (missing {missing}, unexpected {extra})"
        )
    for name, shape in shapes.items():
        if tuple(tensors[name].shape) != shape:
            raise ModelFileError(f"{path}: weights {name} have shape {tuple(tensors[name].shape)}, expected {shape}")
        if tensors[name].dtype not in (np.float32, np.float64):  # what training writes and the runtime computes in
            raise ModelFileError(f"{path}: weights {name} are {tensors[name].dtype}, expected float32 or float64")
        if not np.isfinite(tensors[name]).all():
            raise ModelFileError(f"{path}: weights {name} hold NaN or Inf")


def check_positive(path: Path, weights: dict[str, np.ndarray], config: NetConfig) -> None:
    """Every normalisation std of a network is positive (a division by it must not give Inf)."""
    positive = ["std", "delta_std"] + ["feat_std"] * config.frames + ["proto_std"] * bool(config.prototypes)
    if not all((weights[k] > 0).all() for k in positive):
        raise ModelFileError(f"{path}: normalisation std must be positive")
    if config.nyquist and not np.isin(weights["spectral.keep"], (0.0, 1.0)).all():
        raise ModelFileError(f"{path}: weights spectral.keep must hold 0 (a band left out) or 1 only")
    if config.rocket:
        mask = weights["rocket_channels"]
        if not np.isin(mask, (0.0, 1.0)).all() or not (mask.sum(-1) >= 1).all():
            raise ModelFileError(f"{path}: weights rocket_channels must hold 0 or 1, at least one channel per kernel")
        if config.rocket_span == 0:
            raise ModelFileError(f"{path}: net.rocket_span must be set in a model with net.rocket")


def load_model_file(path: str | Path) -> ModelFile:
    """Read a model file (format 2, or format 1 with torch) without executing code; refuse anything
    that is not a complete model, with the reason."""
    path = Path(path)
    meta, tensors, version = read_tagged(path, "model", FORMAT)
    try:  # metadata of another structure than the package writes (a number where a list belongs): one line
        return _model_from(path, meta, tensors, version)
    except (TypeError, AttributeError, KeyError, IndexError) as e:
        raise ModelFileError(f"{path}: model metadata is of the wrong structure ({short(str(e))})") from None


def _model_from(path: Path, meta: dict[str, Any], tensors: dict[str, np.ndarray], version: int) -> ModelFile:
    try:
        channels, spec, seg = tagged_parts(meta)
        classes = list(validated(Classes, meta.get("classes"), "classes", strict=True))
        config = validated(NetConfig, meta.get("net"), "net", strict=True)
    except (KeyError, TypeError, ValueError) as e:
        raise ModelFileError(f"{path}: model metadata is incomplete or invalid ({e})") from e
    if len(set(classes)) != len(classes) or not classes:
        raise ModelFileError(f"{path}: model classes {short(classes)} are empty or repeated")
    if UNKNOWN in classes:
        raise ModelFileError(f"{path}: a model class is named {UNKNOWN!r}, the node's word for a step it will not name")
    weights = {k: v for k, v in tensors.items() if not k.startswith(("novelty.", "fallback."))}
    check_weights(path, weights, expected_weights(config, len(channels), len(classes)))
    check_positive(path, weights, config)
    novelty = None
    if "novelty" in meta:  # refuse a malformed entry at load, not at the first step
        try:
            arrays = {k.removeprefix("novelty."): v for k, v in tensors.items() if k.startswith("novelty.")}
            frames = frontend.n_features(len(channels), config.band_columns) if config.frames else 0
            novelty = Novelty.from_dict({**meta["novelty"], **arrays}, config.hidden, frames)
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise ModelFileError(f"{path}: novelty statistics are invalid ({short(str(e))})") from None
        if len(novelty.means) != len(classes):
            raise ModelFileError(
                f"{path}: novelty statistics hold {len(novelty.means)} class means for {len(classes)} classes"
            )
    if not isinstance(meta.get("experiment", {}), dict):
        raise ModelFileError(f"{path}: model metadata experiment is not a mapping ({short(meta['experiment'])})")
    entries = meta.get("fallbacks", [])
    if not isinstance(entries, list):
        raise ModelFileError(f"{path}: model metadata fallbacks is not a list ({short(entries)})")
    info = {k: v for k, v in meta.items() if k not in _BUILT_IN_KEYS}
    fallbacks = [_fallback(path, entry, tensors, classes, spec, seg) for entry in entries]
    names = [f.name for f in fallbacks]
    if len(set(names)) != len(names) or PRIMARY in names:
        twice = next(n for n in names if names.count(n) > 1 or n == PRIMARY)
        raise ModelFileError(f"{path}: two fallbacks named {twice!r} (or one named as the primary model)")
    model = ModelFile(
        classes=classes,
        spec=spec,
        channels=channels,
        segmentation=seg,
        config=config,
        weights=weights,
        info=info,
        novelty=novelty,
        format_version=version,
        fallbacks=fallbacks,
    )
    try:  # the terrain filter's settings, read now: a bad section refuses the file at load, not at configure
        _ = model.estimate
    except (TypeError, ValueError, AttributeError) as e:
        raise ModelFileError(f"{path}: the estimate settings are invalid ({e})") from e
    model.check_compatible(spec)
    return model


def _fallback(
    path: Path,
    entry: Any,
    tensors: dict[str, np.ndarray],
    classes: list[str],
    spec: InputSpec,
    seg: SegmentationConfig,
) -> ModelFile:
    """One fallback model of a file: its entry in the metadata and its ``fallback.<name>.`` tensors."""
    try:
        if not isinstance(entry, dict):
            raise TypeError(f"not a mapping: {entry!r}")
        name = validated(Name, entry.get("name"), "name", strict=True)
        channels = validated(Channels, entry.get("channels"), "channels", strict=True)
        config = validated(NetConfig, entry.get("net"), "net", strict=True)
        spec.resolve_channels(channels)
    except (KeyError, TypeError, ValueError) as e:
        raise ModelFileError(f"{path}: a fallback entry is incomplete or invalid ({e})") from e
    prefix = f"fallback.{name}."
    weights = {k.removeprefix(prefix): v for k, v in tensors.items() if k.startswith(prefix)}
    check_weights(path, weights, expected_weights(config, len(channels), len(classes)))
    check_positive(path, weights, config)
    info = entry.get("info", {})
    if not isinstance(info, dict):
        raise ModelFileError(f"{path}: fallback {name}: info is not a mapping ({short(info)})")
    return ModelFile(
        classes=classes,
        spec=spec,
        channels=channels,
        segmentation=seg,
        config=config,
        weights=weights,
        info=info,
        name=name,
    )


def save_model_file(model: ModelFile, path: str | Path) -> None:
    """Write a model file (format 2), atomically: a temporary file in the same folder, then a rename."""
    tensors = dict(model.weights)
    if model.novelty is not None:
        tensors |= {f"novelty.{k}": v for k, v in model.novelty.arrays().items()}
    for f in model.fallbacks:
        tensors |= {f"fallback.{f.name}.{k}": v for k, v in f.weights.items()}
    write_tagged(path, model.metadata(), tensors)


_BUILT_IN_KEYS = {
    "format",
    "format_version",
    "classes",
    "channels",
    "net",
    "input_spec",
    "segmentation",
    "sample_rate_hz",
    "normalisation",
    "novelty",
    "fallbacks",
}
