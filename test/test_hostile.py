"""Files a hostile or careless user can hand the package: alias bombs and deep nesting in every YAML,
model metadata of the wrong structure, damaged CSV logs and tune journals, true/false where a number
belongs. Each ends in one line and exit 2, under a 1 GB address-space cap where it once grew without
end, with every input unchanged."""

from __future__ import annotations

import json
import resource
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from test_input_safety import hashes  # noqa: I001
from test_robots import COLUMNS, QUAD, _write_log

from terrain_classifier.cli import main
from terrain_classifier.core.modelfile import ModelFileError, load_model_file, read_tagged, write_tagged
from terrain_classifier.data.simulate import simulate_dataset
from terrain_classifier.resources import default_model_path

REPO = Path(__file__).resolve().parents[1]
MODEL = default_model_path()
TERRAIN = Path(sys.executable).parent / "terrain"
TABLE = REPO / "config" / "terrain_properties.yaml"
GB = 1 << 30

BOMB = "\n".join(
    ["a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    + [f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi")]
)


def run(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code or 0)


def capped(argv: list[str], cap: int = GB) -> subprocess.CompletedProcess:
    """``terrain ARGV`` in a process of at most ``cap`` bytes of address space (a guard of 120 s
    against a hang, not a timing)."""

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    return subprocess.run(
        [str(TERRAIN), *argv], capture_output=True, text=True, timeout=120, preexec_fn=limit, check=False
    )


def one_line(p: subprocess.CompletedProcess, match: str) -> None:
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in p.stderr, p.stderr[-2000:]


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    data = tmp_path_factory.mktemp("hostile") / "data"
    simulate_dataset(data, ["grass", "sand"], [5], trials=2, steps=3, seed=4, progress=False)
    return data


@pytest.mark.parametrize(
    ("kind", "text", "match"),
    [
        ("bomb", BOMB, "values once its aliases are expanded"),
        ("deep", "[" * 100_000, "not valid YAML"),
        ("deep mapping", "".join(f"{' ' * i}k:\n" for i in range(80)), "nested more than 64 deep"),
        ("recursive", "a: &x [1, *x]\n", "an alias inside its own anchor"),
        ("large", "terrains:\n" + "".join(f"  t{i}: {{friction: 0.5}}\n" for i in range(100_000)), "bytes (at most"),
    ],
)
def test_a_hostile_yaml_file_is_one_line_under_a_1_gb_cap(walk: Path, tmp_path: Path, kind, text, match) -> None:
    """As a property table (replay), a robot file and a config (info): each refused in one line; an
    alias bomb ran without end and grew past 500 MB, 100,000 '[' was a RecursionError."""
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    before = hashes(bad, walk)
    bag = str(walk / "grass_s5_t00")
    one_line(capped(["replay", bag, "--properties", str(bad)]), match)
    one_line(capped(["info", str(bad)]), match)
    config = tmp_path / "config.yaml"
    config.write_text(f"base: {bad.name}\n")
    one_line(capped(["info", str(config)]), match)
    assert hashes(bad, walk) == before


def test_yaml_that_is_not_utf8_or_a_link_loop_names_the_file(walk: Path, tmp_path: Path) -> None:
    latin = tmp_path / "latin.yaml"
    latin.write_bytes("terrains:\n  grass: {friction: 0.5}  # gr\u00e4s\n".encode("latin-1"))
    loop = tmp_path / "loop.yaml"
    loop.symlink_to(tmp_path / "loop2.yaml")
    (tmp_path / "loop2.yaml").symlink_to(loop)
    bag = str(walk / "grass_s5_t00")
    one_line(capped(["replay", bag, "--properties", str(latin)]), f"{latin}: not UTF-8 text (byte 0xe4")
    one_line(capped(["replay", bag, "--properties", str(loop)]), "a loop of symbolic links")
    one_line(capped(["replay", str(loop)]), "a loop of symbolic links")  # was 'no such file'
    one_line(capped(["info", str(loop)]), "a loop of symbolic links")


@pytest.mark.parametrize(
    ("where", "edit", "match"),
    [
        ("robot", lambda r: r | {"sample_rate_hz": True}, "sample_rate_hz = true/false is not allowed"),
        ("config", lambda c: c | {"net": {"hidden": True}}, "net.hidden = true/false is not allowed"),
        ("config", lambda c: c | {"data": {"sensors": []}}, "data.sensors is empty"),
        ("properties", lambda t: {"terrains": {**t["terrains"], "grass": {"friction": True, "speed_limit": 0.4}}},
         "terrains.grass.friction = true/false"),
        ("properties", lambda t: {"terrains": {**t["terrains"], "grass": {"friction": -0.1, "speed_limit": 0.4}}},
         "terrains.grass.friction = -0.1: a friction is at least 0"),
    ],
)  # fmt: skip
def test_true_where_a_number_belongs_is_refused(walk: Path, tmp_path: Path, where, edit, match, capsys) -> None:
    """pydantic reads true as 1: sample_rate_hz: true was 1 Hz, net.hidden: true one unit, friction:
    true a friction of 1.0; a negative friction was taken."""
    if where == "robot":
        raw = edit(yaml.safe_load((REPO / "config" / "robots" / "dyret.yaml").read_text()))
        argv = ["info", str(tmp_path / "r.yaml")]
    elif where == "config":
        raw = edit({"fit": {"max_epochs": 1}})
        argv = ["info", str(tmp_path / "r.yaml")]
    else:
        raw = edit(yaml.safe_load(TABLE.read_text()))
        argv = ["replay", str(walk / "grass_s5_t00"), "--properties", str(tmp_path / "r.yaml")]
    (tmp_path / "r.yaml").write_text(yaml.safe_dump(raw))
    assert run(argv) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1, err
    assert "data.sensors: config" not in err, err  # the refusal once came wrapped in another's prefix


def _metadata(tmp_path: Path, change) -> Path:
    meta, tensors, _ = read_tagged(MODEL, "model", "terrain_classifier.model")
    path = tmp_path / "m.safetensors"
    meta = change(json.loads(json.dumps(meta)))
    if "novelty.means" in meta:  # a tensor to change, not metadata
        tensors = tensors | {"novelty.means": tensors["novelty.means"][: meta.pop("novelty.means")]}
    if "deep" in meta:  # nesting json.dumps itself cannot write: the text made by hand
        from safetensors.numpy import save_file

        depth = meta.pop("deep")
        text = json.dumps(meta)[:-1] + ', "deep": ' + "[" * depth + "]" * depth + "}"
        header = {"format": meta["format"], "format_version": str(meta["format_version"]), "metadata": text}
        save_file(tensors, str(path), metadata=header)
        return path
    write_tagged(path, meta, tensors)
    return path


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda m: m | {"fallbacks": 5}, "fallbacks is not a list"),
        (lambda m: m | {"fallbacks": [{**m["fallbacks"][0], "info": 3}]}, "info is not a mapping"),
        (lambda m: m | {"fallbacks": [m["fallbacks"][0], m["fallbacks"][0]]}, "two fallbacks named"),
        (lambda m: m | {"classes": [*m["classes"][:-1], "unknown"]}, "a model class is named 'unknown'"),
        (lambda m: m | {"novelty.means": 5}, "5 class means for 6 classes"),
        (lambda m: m | {"segmentation": 7}, "model metadata is incomplete or invalid"),
        (lambda m: m | {"experiment": {**m["experiment"], "estimate": [1]}}, "the estimate settings are invalid"),
        (lambda m: m | {"experiment": 3}, "experiment is not a mapping"),
        (lambda m: m | {"deep": 5000}, "nested more than 64 deep"),
    ],
)
def test_model_metadata_of_the_wrong_structure_is_refused(tmp_path: Path, change, match) -> None:
    """A number where a list or a mapping belongs was a TypeError in core/modelfile.py; metadata 5,000
    deep a RecursionError; a novelty table of another class count and a class named unknown loaded."""
    assert MODEL is not None
    if "fallbacks" in match or "info" in match:
        assert read_tagged(MODEL, "model", "terrain_classifier.model")[0]["fallbacks"]  # the shipped one has some
    path = _metadata(tmp_path, change)
    with pytest.raises(ModelFileError, match=match):
        load_model_file(path)
    one_line(capped(["info", str(path)]), match)


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
@pytest.mark.parametrize("dtype", ["int64", "bool", "uint8", "float16"])
def test_weights_of_another_dtype_are_refused(tmp_path: Path, dtype: str) -> None:
    """RNN weights as int64, bool or uint8 were taken and predicted."""
    meta, tensors, _ = read_tagged(MODEL, "model", "terrain_classifier.model")
    name = next(k for k in tensors if not k.startswith(("novelty.", "fallback.")) and "weight" in k)
    write_tagged(tmp_path / "m.safetensors", meta, tensors | {name: tensors[name].astype(dtype)})
    with pytest.raises(ModelFileError, match=f"weights {name} are {dtype}, expected float32 or float64"):
        load_model_file(tmp_path / "m.safetensors")


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_a_key_given_twice_in_a_safetensors_header_is_refused(tmp_path: Path) -> None:
    """safetensors reads a header with a tensor given twice and keeps one of them without a word."""
    assert MODEL is not None
    raw = MODEL.read_bytes()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8 : 8 + n])
    name = next(k for k in header if k != "__metadata__")
    text = raw[8 : 8 + n].decode().rstrip()
    twice = text[:-1] + f',"{name}":' + json.dumps(header[name]) + "}"
    bad = tmp_path / "twice.safetensors"
    bad.write_bytes(struct.pack("<Q", len(twice)) + twice.encode() + raw[8 + n :])
    with pytest.raises(ModelFileError, match=f"key '{name}' given twice"):
        load_model_file(bad)


def _csv_inputs(root: Path) -> tuple[Path, Path, Path]:
    robot, columns, logs = root / "quad.yaml", root / "columns.yaml", root / "logs"
    robot.write_text(yaml.safe_dump(QUAD, sort_keys=False))
    columns.write_text(yaml.safe_dump({**COLUMNS, "label": {"column": "terrain"}}))
    _write_log(logs / "a.csv", ["grass"] * 3, 1, True)
    return robot, columns, logs


@pytest.mark.parametrize("damage", ["short last row", "endless line", "nul byte"])
def test_a_damaged_csv_log_is_one_line(tmp_path: Path, damage: str) -> None:
    """A last row cut short was an IndexError; one enormous field read the file whole (4 GB, 30 s)
    before csv's 'field larger than field limit'."""
    robot, columns, logs = _csv_inputs(tmp_path)
    log = logs / "a.csv"
    if damage == "short last row":
        with open(log, "a") as f:
            f.write("99999999.0,1.0\n")
        match = "no terrain label"
    elif damage == "endless line":
        with open(log, "a") as f:
            f.write("1" * (3 << 20))
        match = "a line longer than 1,048,576 characters"
    else:
        with open(log, "a") as f:
            f.write('"a\0b",1\n')
        match = "a.csv"
    before = hashes(logs)
    out = tmp_path / "out"
    p = capped(["import", "csv", str(logs), "--robot", str(robot), "--columns", str(columns), "--out", str(out)])
    one_line(p, match)
    assert hashes(logs) == before and not out.exists()


def _tune(data: Path, out: Path, *more: str) -> list[str]:
    return ["tune", str(data), "--trials", "1", "--folds", "2", "--out", str(out), "--quiet",
            "--set", "fit.max_epochs=1", *more]  # fmt: skip


def test_a_damaged_or_foreign_tune_journal_is_refused_unchanged(walk: Path, tmp_path: Path, capsys) -> None:
    """A journal cut mid-line, with an op code Optuna does not know, or of a study on other data:
    optuna's reader stopped on 'AssertionError: Should not reach.' after appending to the file, and
    a study resumed on other data ranked old and new scores together. --out in a folder not made yet
    was refused after the bags were read, naming the journal; the folder is made, as train does."""
    out = tmp_path / "new" / "mine.yaml"
    journal = tmp_path / "new" / "mine.yaml.optuna.log"
    assert run(_tune(walk, out)) == 0
    good = journal.read_bytes()
    capsys.readouterr()
    for damaged, match in (
        (good[: len(good) - 7], "cut short"),
        (good + b'{"op_code": 99, "worker_id": "x"}\n', "not an Optuna journal operation"),
    ):
        journal.write_bytes(damaged)
        assert run(_tune(walk, out)) == 2
        err = capsys.readouterr().err
        assert match in err and "give another --out" in err, err
        assert journal.read_bytes() == damaged
    journal.write_bytes(good)
    other = tmp_path / "other"  # the same names and labels, other samples
    simulate_dataset(other, ["grass", "sand"], [5], trials=2, steps=3, seed=99, progress=False)
    assert run(_tune(other, out)) == 2
    assert "holds a study with other data" in capsys.readouterr().err and journal.read_bytes() == good


def test_a_tune_journal_that_is_an_input_is_refused_before_reading(walk: Path, tmp_path: Path, capsys) -> None:
    """The journal beside --out linked to the run's own --config: it was written into the config."""
    config = tmp_path / "base.yaml"
    config.write_text("fit:\n  max_epochs: 1\n")
    out = tmp_path / "mine.yaml"
    (tmp_path / "mine.yaml.optuna.log").symlink_to(config)
    assert run(["tune", str(walk), "--trials", "1", "--out", str(out), "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert "--out's study journal" in err and "is the input" in err, err
    assert config.read_text() == "fit:\n  max_epochs: 1\n"


def test_an_empty_output_path_is_refused(walk: Path, capsys) -> None:
    """replay --out '' was ignored (nothing written, nothing said)."""
    with pytest.raises(SystemExit) as e:
        main(["replay", str(walk / "grass_s5_t00"), "--out", ""])
    assert e.value.code == 2 and "an empty path" in capsys.readouterr().err


def test_a_bit_flipped_inside_an_mcap_chunk_is_damage(walk: Path, tmp_path: Path) -> None:
    """rosbags writes every chunk's CRC as 0: a bit flipped inside a chunk of a bag this package wrote
    moved one message 16,777,216 s without a word. The package's bags carry each chunk's CRC now."""
    from terrain_classifier.data.bags import sign_mcap_chunks

    bag = tmp_path / "grass_s5_t00"
    shutil.copytree(walk / "grass_s5_t00", bag)
    mcap = bag / "grass_s5_t00.mcap"
    raw = bytearray(mcap.read_bytes())
    i = 8
    while raw[i] != 0x06:  # the first chunk record
        i += 9 + struct.unpack_from("<Q", raw, i + 1)[0]
    assert struct.unpack_from("<I", raw, i + 9 + 24)[0] != 0  # signed when written
    assert sign_mcap_chunks(mcap) >= 1 and mcap.read_bytes() == raw  # signing again changes nothing
    raw[i + 9 + 200] ^= 0x10  # inside its first records
    mcap.write_bytes(bytes(raw))
    one_line(capped(["replay", str(bag)]), "bag is damaged (ReaderError: Chunk checksum mismatch.)")
