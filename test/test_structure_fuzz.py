"""Structures a file can hold that the package never writes (hypothesis): property tables, model
metadata and tune journals with any JSON value at any place, keys dropped, YAML aliases, lines cut
or invented. Each read ends in its result or the reader's own one-line refusal (SchemaError,
ModelFileError, TuneRefused), never another exception, and leaves the file as it was; every case
runs under a 6 GB address-space cap and a 60 s alarm (a guard against a hang, not a timing)."""

from __future__ import annotations

import contextlib
import json
import math
import resource
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from terrain_classifier.core.documents import DocumentError, load_yaml
from terrain_classifier.core.modelfile import ModelFile, ModelFileError, load_model_file, read_tagged, write_tagged
from terrain_classifier.core.properties import NON_NEGATIVE, PropertyTable, load_properties
from terrain_classifier.core.schema import SchemaError
from terrain_classifier.resources import default_model_path

REPO = Path(__file__).resolve().parents[1]
MODEL = default_model_path()
CAP = 6 << 30
SETTINGS = settings(
    max_examples=120, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow], derandomize=False
)

scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(10**20), 10**20)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
)
values = st.recursive(
    scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=10), c, max_size=4), max_leaves=20
)


@contextlib.contextmanager
def capped() -> Iterator[None]:
    """The address-space cap and the alarm, for one case; both lifted after it."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (min(CAP, hard) if hard != resource.RLIM_INFINITY else CAP, hard))

    def hang(signum: int, frame: Any) -> None:
        raise TimeoutError("a case ran past 60 s")

    previous = signal.signal(signal.SIGALRM, hang)
    signal.alarm(60)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _leaves(data: Any, path: tuple = ()) -> list[tuple]:
    out = [path]
    if isinstance(data, dict):
        out += [p for k, v in data.items() for p in _leaves(v, (*path, k))]
    elif isinstance(data, list):
        out += [p for i, v in enumerate(data) for p in _leaves(v, (*path, i))]
    return out


def _replace(data: Any, path: tuple, value: Any, drop: bool) -> Any:
    if not path:
        return value
    head, rest = path[0], path[1:]
    if not rest and drop and isinstance(data, dict):
        data.pop(head)
        return data
    data[head] = _replace(data[head], rest, value, drop)
    return data


# --- property tables ----------------------------------------------------------------------------

TABLE = yaml.safe_load((REPO / "config" / "terrain_properties.yaml").read_text())


@st.composite
def tables(draw: Any) -> str:
    """The shipped table with one place given any value (or dropped), as YAML; sometimes its rows
    shared through an anchor and aliases."""
    doc = json.loads(json.dumps(TABLE))
    path = draw(st.sampled_from(_leaves(doc)))
    doc = _replace(doc, path, draw(values), drop=draw(st.booleans()) and bool(path))
    text = yaml.safe_dump(doc, sort_keys=False, allow_unicode=draw(st.booleans()))
    if draw(st.booleans()) and isinstance(doc, dict) and isinstance(doc.get("terrains"), dict) and doc["terrains"]:
        rows = list(doc["terrains"])
        row = yaml.safe_dump({"r": doc["terrains"][rows[0]]}, default_flow_style=True).strip()[4:-1]
        aliased = "\n".join(f"  {json.dumps(str(r))}: *row" for r in rows[1:])
        text = f"terrains:\n  {json.dumps(str(rows[0]))}: &row {row}\n{aliased}\n"
    return text


@seed(20261225)
@SETTINGS
@given(tables())
def test_any_property_table_is_read_or_refused_in_one_line(text: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.yaml"
        path.write_text(text)
        with capped():
            try:
                table = load_properties(path)
            except SchemaError as e:
                assert len(str(e).splitlines()) == 1 and len(str(e)) < 1000, str(e)
                table = None
        assert path.read_text() == text
    if isinstance(table, PropertyTable):  # what was taken is what the node may publish
        assert all(math.isfinite(v) for row in table.rows.values() for v in row)
        for i, name in enumerate(table.names):
            if name in NON_NEGATIVE:
                assert all(row[i] >= 0 for row in table.rows.values())


# --- model metadata -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def shipped() -> tuple[dict[str, Any], dict[str, Any]]:
    if MODEL is None:
        pytest.skip("no shipped model in models/")
    meta, tensors, _ = read_tagged(MODEL, "model", "terrain_classifier.model")
    return meta, tensors


@seed(20261226)
@SETTINGS
@given(st.data())
def test_any_model_metadata_is_loaded_or_refused_in_one_line(shipped: tuple, data: st.DataObject) -> None:
    meta, tensors = shipped
    meta = json.loads(json.dumps(meta))
    path = data.draw(st.sampled_from([p for p in _leaves(meta) if p and p[0] not in ("format", "format_version")]))
    value = data.draw(values)
    meta = _replace(meta, path, value, drop=data.draw(st.booleans()))
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "m.safetensors"
        write_tagged(file, meta, tensors)
        before = file.read_bytes()
        with capped():
            try:
                model = load_model_file(file)
            except ModelFileError as e:
                assert len(str(e).splitlines()) == 1, str(e)
                model = None
        assert file.read_bytes() == before
    if isinstance(model, ModelFile):  # taken: a model the runtime can run on
        assert model.classes and "unknown" not in model.classes
        assert model.novelty is None or len(model.novelty.means) == len(model.classes)


# --- tune journals ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def journal(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """A study's journal as terrain tune writes one: a setting, three trials (one pruned)."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    path = tmp_path_factory.mktemp("journal") / "mine.yaml.optuna.log"
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name="terrain-tune:mine.yaml", storage=JournalStorage(JournalFileBackend(str(path))), direction="maximize"
    )
    study.set_user_attr("setting", {"base": "/x.yaml", "fixed": [], "folds": 3, "seed": 0})

    def objective(trial: Any) -> float:
        x = trial.suggest_float("x", 0, 1)
        trial.set_user_attr("folds", [x])
        trial.report(x, 0)
        if trial.number == 1:
            raise optuna.TrialPruned()
        return x

    study.optimize(objective, n_trials=3)
    return path.read_bytes()


@st.composite
def journals(draw: Any, good: bytes) -> bytes:
    lines = good.splitlines(keepends=True)
    kind = draw(st.sampled_from(["cut", "flip", "invent", "drop", "swap"]))
    if kind == "cut":
        return good[: draw(st.integers(0, len(good) - 1))]
    if kind == "flip":
        raw = bytearray(good)
        for _ in range(draw(st.integers(1, 4))):
            raw[draw(st.integers(0, len(raw) - 1))] ^= draw(st.integers(1, 255))
        return bytes(raw)
    if kind == "invent":
        entry = draw(st.dictionaries(st.sampled_from(["op_code", "worker_id", "study_id", "trial_id", "value"]),
                                     values, max_size=5))  # fmt: skip
        if draw(st.booleans()):
            entry["op_code"] = draw(st.integers(-2, 14))
        line = (json.dumps(entry) + "\n").encode()
        lines.insert(draw(st.integers(0, len(lines))), line)
    elif kind == "drop" and len(lines) > 1:
        lines.pop(draw(st.integers(0, len(lines) - 1)))
    elif kind == "swap" and len(lines) > 1:
        i = draw(st.integers(0, len(lines) - 2))
        lines[i], lines[i + 1] = lines[i + 1], lines[i]
    return b"".join(lines)


@seed(20261227)
@settings(max_examples=100, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_any_tune_journal_is_resumed_or_refused_in_one_line(journal: bytes, data: st.DataObject) -> None:
    from terrain_classifier.learning.tuning import TuneRefused, _stored_study

    damaged = data.draw(journals(journal))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mine.yaml.optuna.log"
        path.write_bytes(damaged)
        with capped():
            try:
                _stored_study(path, "terrain-tune:mine.yaml")
            except TuneRefused as e:
                assert len(str(e).splitlines()) == 1, str(e)
        assert path.read_bytes() == damaged


def test_yaml_bounds_hold_for_generated_aliases() -> None:
    """The alias count is of the expanded document: nine levels of nine aliases is refused, one level
    of nine (a config sharing a block) is read."""
    shared = "base: &b {lr: 0.01}\n" + "".join(f"s{i}: *b\n" for i in range(9))
    assert load_yaml(shared)["s8"] == {"lr": 0.01}
    bomb = "\n".join(
        ["a: &a [x, x, x, x, x, x, x, x, x]"]
        + [f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi")]
    )
    with pytest.raises(DocumentError, match="once its aliases are expanded"):
        load_yaml(bomb)
