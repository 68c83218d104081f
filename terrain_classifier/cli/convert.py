"""``terrain convert``: a model file rewritten as format 2 (safetensors)."""

from __future__ import annotations

import argparse
from typing import Any

from .common import out_file


def add(sub: Any) -> None:
    c = sub.add_parser("convert", help="rewrite a model file as format 2 (safetensors, readable without torch)")
    c.add_argument("model", help="a model file of either format")
    c.add_argument("out", type=out_file, help="the new file")
    c.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..core.modelfile import load_model_file, save_model_file

    model = load_model_file(args.model)
    save_model_file(model, args.out)
    print(f"wrote {args.out} (format 2, safetensors) from {args.model} (format {model.format_version})")
    return 0
