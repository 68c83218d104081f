"""Training configuration: config/train.yaml, with ``section.key=value`` overrides from the CLI."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ..core.inputs import InputSpec, robot_spec
from ..core.model import NetConfig
from ..core.segmentation import SegmentationConfig
from ..resources import find_shared
from .training import FitConfig

DEFAULT_TRAIN_CONFIG = find_shared("config/train.yaml")
SECTIONS = ("data", "segmentation", "net", "fit")


@dataclass
class TrainConfig:
    robot: str
    sensors: str | list[str]
    label_topic: str
    segmentation: SegmentationConfig
    net: NetConfig
    fit: FitConfig
    raw: dict[str, Any]

    @property
    def spec(self) -> InputSpec:
        return robot_spec(self.robot)


def apply_overrides(cfg: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    out = copy.deepcopy(cfg)
    for item in overrides:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ValueError(f"override {item!r} is not of the form section.key=value")
        key, value = item.split("=", 1)
        section, name = key.split(".", 1)
        if section not in SECTIONS:
            raise ValueError(f"override {item!r}: unknown section {section!r}; known: {list(SECTIONS)}")
        out.setdefault(section, {})[name] = yaml.safe_load(value)
    return out


def load_train_config(path: str | Path | None = None, overrides: list[str] | None = None) -> TrainConfig:
    p = Path(path) if path else DEFAULT_TRAIN_CONFIG
    if p is not None and p.is_file():
        raw = yaml.safe_load(p.read_text()) or {}
    elif path is None:
        raw = {}  # installed without the config folder: built-in defaults
    else:
        raise FileNotFoundError(f"{p}: no such config file")
    if not isinstance(raw, dict) or set(raw) - set(SECTIONS):
        raise ValueError(f"{p}: expected sections {list(SECTIONS)}, found {list(raw)}")
    raw = apply_overrides(raw, overrides or [])
    data = raw.get("data") or {}
    unknown = set(data) - {"robot", "sensors", "label_topic"}
    if unknown:
        raise ValueError(f"unknown data settings {sorted(unknown)}; known: ['label_topic', 'robot', 'sensors']")
    robot_spec(data.get("robot", "dyret"))  # an unknown robot is refused here, with the known ones
    try:
        net = NetConfig(**(raw.get("net") or {}))
    except TypeError as e:
        raise ValueError(f"bad net settings: {e}") from e
    return TrainConfig(
        robot=data.get("robot", "dyret"),
        sensors=data.get("sensors", "all"),
        label_topic=data.get("label_topic", "/dyret/ground_truth/step"),
        segmentation=SegmentationConfig.from_dict(raw.get("segmentation") or {}),
        net=net,
        fit=FitConfig.from_dict(raw.get("fit") or {}),
        raw=raw,
    )
