"""``terrain info``: a model, predictor, robot file or experiment config, checked and printed."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ..files import finite_or_none


def add(sub: Any) -> None:
    i = sub.add_parser(
        "info",
        help="print a model or predictor file's metadata as JSON, or a robot file or experiment config, checked",
    )
    i.add_argument(
        "model",
        metavar="FILE",
        help="a model or predictor file; a robot file (or a robot's name: dyret, husky) or an experiment "
        "config (.yaml), checked and printed as the commands read it",
    )
    i.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..core.modelfile import PREDICTOR_FORMAT, ModelFileError, load_model_file, read_tagged
    from ..core.robots import known_robots

    path = Path(args.model)
    if path.suffix in (".yaml", ".yml") or (not path.exists() and args.model in known_robots()):
        info = _yaml_info(args.model)  # a robot file or an experiment config, as the commands would read it
        print(json.dumps(finite_or_none(info), indent=2, allow_nan=False))
        return 0
    formats = {1: "1 (torch archive; terrain convert rewrites it)", 2: "2 (safetensors)"}
    try:
        model = load_model_file(args.model)
        info = {"file_format": formats[model.format_version], **model.metadata()}
    except ModelFileError as refused:  # a predictor file (terrain pretrain) has metadata to show too
        try:
            meta, tensors, version = read_tagged(Path(args.model), "predictor", PREDICTOR_FORMAT)
        except ModelFileError:
            raise refused from None
        weights = sum(int(t.size) for t in tensors.values())
        info = {"file_format": f"predictor, {formats[version]}", "weights": weights, **meta}
    print(json.dumps(finite_or_none(info), indent=2, allow_nan=False))
    return 0


def _yaml_info(name_or_path: str) -> dict[str, Any]:
    """A robot file (a name in config/robots, or a YAML file with ``sources``) checked and resolved: its
    input spec, channels and default segmentation; else an experiment config as train would use it
    (its ``base`` applied, every key checked), with the channels it reads."""
    from ..core.documents import DocumentError, read_yaml
    from ..core.robots import load_robot
    from ..learning.config import load_experiment

    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and not path.is_file():
        raise ValueError(f"{path}: no such file")
    robot_file = not path.exists()  # a shipped robot's name
    if not robot_file:
        try:
            raw = read_yaml(path)
        except DocumentError as e:
            raise ValueError(str(e)) from None
        robot_file = isinstance(raw, dict) and "sources" in raw
    if robot_file:
        robot = load_robot(name_or_path)
        spec = robot.spec
        return {"file_format": "robot file", "path": str(robot.path), "robot": robot.name,
                "sample_rate_hz": spec.sample_rate_hz, "clock": spec.clock, "channels": list(spec.channels),
                "input_spec": spec.to_dict(), "segmentation": robot.segmentation}  # fmt: skip
    exp = load_experiment(path)
    return {"file_format": "experiment config", "path": str(path), "channels": list(exp.channels), **exp.to_dict()}
