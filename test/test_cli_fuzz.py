"""The CLI against mutated inputs (hypothesis): valid files with bytes flipped, cut short, a field set
to an extreme or a value of the wrong type, or the output pointed at an input. Every case must end
in exit 0 or 2 (never a traceback), leave every input byte for byte as it was, and leave no partial
output: an output is complete or absent."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, event, given, seed, settings
from hypothesis import strategies as st
from test_robots import COLUMNS, QUAD, _write_log  # noqa: I001

from terrain_classifier.cli import main
from terrain_classifier.core.modelfile import load_model_file, read_tagged, write_tagged
from terrain_classifier.data.bags import GROUND_TRUTH_TOPIC, copy_bag
from terrain_classifier.data.simulate import simulate_dataset
from terrain_classifier.resources import default_model_path

REPO = Path(__file__).resolve().parents[1]
CASES = 200
EXTREMES = [-1, 0, 1e308, -1e308, 1e9, 10**12, "text", "", None, [], {}, True, "a;b=c", "x" * 300]


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small copy of each input the fast commands read: bags with labels.yaml, a bag without a label
    topic, the shipped model, a robot file with its CSV logs and columns map, an experiment config."""
    root = tmp_path_factory.mktemp("pristine")
    simulate_dataset(root / "data", ["grass", "sand"], [5], trials=1, steps=2, seed=5, progress=False)
    copy_bag(root / "data" / "grass_s5_t00", root / "field", keep=lambda topic, _t: topic != GROUND_TRUTH_TOPIC)
    shutil.copy(default_model_path(), root / "model.safetensors")
    (root / "quad.yaml").write_text(yaml.safe_dump(QUAD, sort_keys=False))
    (root / "columns.yaml").write_text(yaml.safe_dump({**COLUMNS, "label": {"folder": True}}))
    _write_log(root / "logs" / "grass" / "a.csv", ["grass"] * 2, 1, False)
    (root / "exp.yaml").write_text(f"base: {REPO / 'config' / 'train.yaml'}\nnet:\n  hidden: 16\nfit:\n  lr: 0.01\n")
    return root


def _json(p: Path) -> None:
    json.loads(p.read_text())


def _bags(p: Path) -> None:
    assert (p / "labels.yaml").is_file() and all((b / "metadata.yaml").is_file() for b in p.iterdir() if b.is_dir())


def _bag(p: Path) -> None:
    assert (p / "metadata.yaml").is_file()


COMMANDS: list[tuple[list[str], list[str], list[str], Callable[[Path], None] | None]] = [
    (["replay", "data/grass_s5_t00", "--model", "model.safetensors", "--json", "OUT"],
     ["data/grass_s5_t00/metadata.yaml", "data/grass_s5_t00/grass_s5_t00.mcap", "data/labels.yaml",
      "model.safetensors"], ["data", "data/grass_s5_t00"], _json),
    (["convert", "model.safetensors", "OUT"], ["model.safetensors"], [], lambda p: load_model_file(p) and None),
    (["info", "model.safetensors"], ["model.safetensors"], [], None),
    (["info", "quad.yaml"], ["quad.yaml"], [], None),
    (["info", "exp.yaml"], ["exp.yaml"], [], None),
    (["import", "csv", "logs", "--robot", "quad.yaml", "--columns", "columns.yaml", "--out", "OUT"],
     ["logs/grass/a.csv", "quad.yaml", "columns.yaml"], ["logs", "logs/grass"], _bags),
    (["label", "field", "--at", "0=grass,2.5=sand", "--out", "OUT"], ["field/metadata.yaml", "field/field.mcap"],
     ["field"], _bag),
]  # fmt: skip
"""argv (OUT: the output), the files it reads, the folders it reads, how a complete output is checked"""


def _leaves(data: Any, path: tuple = ()) -> list[tuple]:
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in _leaves(v, (*path, k))] or [path]
    if isinstance(data, list) and data:
        return [p for i, v in enumerate(data) for p in _leaves(v, (*path, i))]
    return [path]


def _set(data: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    data[path[0]] = _set(data[path[0]], path[1:], value)
    return data


def _mutate(file: Path, kind: str, draw: Any) -> None:
    """Change one input file: flip bytes, cut it short, or set one of its fields to an extreme."""
    raw = file.read_bytes()
    if kind == "flip" and raw:
        data = bytearray(raw)
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] ^= draw(st.integers(1, 255))
        file.write_bytes(bytes(data))
    elif kind == "cut":
        file.write_bytes(raw[: draw(st.integers(0, max(len(raw) - 1, 0)))])
    elif kind == "field" and file.suffix in (".yaml", ".yml"):
        doc = yaml.safe_load(raw)
        path = draw(st.sampled_from(_leaves(doc)))
        file.write_text(yaml.safe_dump(_set(doc, path, draw(st.sampled_from(EXTREMES)))))
    elif kind == "field" and file.suffix == ".safetensors":
        meta, tensors, _ = read_tagged(file, "model", "terrain_classifier.model")
        path = draw(st.sampled_from(_leaves(meta)))
        write_tagged(file, _set(meta, path, draw(st.sampled_from(EXTREMES))), tensors)
    elif kind == "field" and file.suffix == ".csv":
        lines = raw.decode().splitlines()
        row = draw(st.integers(0, len(lines) - 1))
        cells = lines[row].split(",")
        cells[draw(st.integers(0, len(cells) - 1))] = str(draw(st.sampled_from(EXTREMES)))
        lines[row] = ",".join(cells)
        file.write_text("\n".join(lines) + "\n")


def _hashes(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in root.rglob("*") if p.is_file()
    }


@seed(20261221)  # the same cases on every run
@settings(max_examples=CASES, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_mutated_inputs_end_in_exit_0_or_2_with_inputs_unchanged(pristine: Path, data: st.DataObject) -> None:
    argv, reads, folders, complete = data.draw(st.sampled_from(COMMANDS), label="command")
    kind = data.draw(st.sampled_from(["field", "flip", "cut", "output at an input", "none"]), label="mutation")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "case"
        shutil.copytree(pristine, root)
        out = root / "out" / "result"
        if kind == "output at an input":
            out = root / data.draw(st.sampled_from([*reads, *folders]), label="output")
        elif kind != "none":
            _mutate(root / data.draw(st.sampled_from(reads), label="file"), kind, data.draw)
        before = _hashes(root)
        args = [str(out) if a == "OUT" else str(root / a) if (root / a).exists() else a for a in argv]
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = main(args)
            except SystemExit as e:  # argparse's refusals
                code = e.code
        assert code in (0, 2), (args, kind, err.getvalue()[-2000:])
        event(f"{argv[0]} {argv[1]}, {kind}: exit {code}")  # pytest --hypothesis-show-statistics lists them
        after = _hashes(root)
        written = {k for k in after if not (root / k).is_relative_to(root / "out")}
        assert {k: after[k] for k in written} == before, (args, kind, "an input changed")
        leftovers = [p for p in root.rglob("*") if ".partial" in p.name or p.name.endswith(".tmp")]
        assert not leftovers, (args, kind, leftovers)
        if "OUT" in argv and code != 0:
            assert not (root / "out").exists() or not any((root / "out").iterdir()), (args, kind, "partial output")
        if "OUT" in argv and code == 0 and kind != "output at an input":
            assert complete is not None
            complete(out)
