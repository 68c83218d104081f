"""No command changes its own inputs; every file read is checked at the edge; bad input ends in one
line and exit 2, never a traceback, a changed input or a half-written output."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from test_robots import COLUMNS, QUAD, _write_log  # noqa: I001

from terrain_classifier.cli import main
from terrain_classifier.core.modelfile import read_tagged, write_tagged
from terrain_classifier.data.simulate import simulate_dataset
from terrain_classifier.resources import default_model_path

REPO = Path(__file__).resolve().parents[1]
MODEL = default_model_path()
BIN = Path(sys.executable).parent


def hashes(*roots: Path) -> dict[str, str]:
    """sha256 of every file under ``roots`` (and of each root that is a file), by path."""
    out = {}
    for root in roots:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        out |= {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}
    return out


def run(argv: list[str]) -> int:
    """``terrain ARGV`` in this process: its exit status, argparse's refusals included."""
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code or 0)


def _csv_inputs(root: Path) -> tuple[Path, Path, Path]:
    """A robot file (test_robots' quadruped), its columns map, and a folder of one CSV log of grass."""
    robot, columns, logs = root / "quad.yaml", root / "columns.yaml", root / "logs"
    robot.write_text(yaml.safe_dump(QUAD, sort_keys=False))
    columns.write_text(yaml.safe_dump({**COLUMNS, "label": {"folder": True}}))
    _write_log(logs / "grass" / "a.csv", ["grass"] * 2, 1, False)
    return robot, columns, logs


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One of each kind of input a command reads, in a folder of its own."""
    root = tmp_path_factory.mktemp("inputs")
    data = root / "data"
    simulate_dataset(data, ["grass", "sand"], [5], trials=2, steps=2, seed=1, progress=False)
    robot = root / "dyret_copy.yaml"
    shutil.copy(REPO / "config" / "robots" / "dyret.yaml", robot)
    base = root / "base.yaml"
    shutil.copy(REPO / "config" / "train.yaml", base)
    config = root / "mine.yaml"
    config.write_text("base: base.yaml\nfit:\n  max_epochs: 1\n")
    model = root / "model.safetensors"
    shutil.copy(MODEL, model)
    predictor = root / "predictor.safetensors"
    assert main(["pretrain", str(data), "--out", str(predictor), "--epochs", "1", "--hidden", "4", "--quiet"]) == 0
    quad, columns, logs = _csv_inputs(root)
    bag = data / "grass_s5_t00"
    return {
        "data": data,
        "bag": bag,
        "bag file": bag / "grass_s5_t00.mcap",
        "labels.yaml": data / "labels.yaml",
        "config": config,
        "config base": base,
        "robot file": robot,
        "model": model,
        "predictor": predictor,
        "csv logs": logs,
        "csv file": logs / "grass" / "a.csv",
        "columns map": columns,
        "quad robot": quad,
    }


# (command with its inputs, the output option) -> the inputs its output is pointed at in turn
def _commands(i: dict[str, Path]) -> list[tuple[list[str], str, list[str]]]:
    d, b = str(i["data"]), str(i["bag"])
    train = ["train", d, "--config", str(i["config"]), "--robot", str(i["robot file"]), "--quiet"]
    semi = ["train", d, "--predictor", str(i["predictor"]), "--mode", "fe", "--quiet"]
    csv = ["import", "csv", str(i["csv logs"]), "--robot", str(i["quad robot"]), "--columns", str(i["columns map"])]
    files = ["bag file", "labels.yaml", "config", "config base", "robot file"]
    return [
        (train, "--out", files),
        (semi, "--out", ["bag file", "labels.yaml", "predictor"]),
        (["pretrain", d, "--config", str(i["config"]), "--quiet"], "--out", ["bag file", "labels.yaml", "config"]),
        (["train", d, "--config", str(i["model"]), "--quiet"], "--out", ["model", "bag file"]),
        (["evaluate", d, "--config", str(i["config"]), "--robot", str(i["robot file"]), "--quiet"], "--json", files),
        (["evaluate", d, "--quiet"], "--report", ["data", "bag"]),
        (["evaluate", d, "--quiet"], "--cache", ["data", "bag"]),
        (["replay", b, "--model", str(i["model"])], "--json", ["bag file", "labels.yaml", "model"]),
        (["label", b, "--at", "0=grass"], "--out", ["bag", "data"]),
        (["convert", str(i["model"])], "", ["model"]),
        ([*csv], "--out", ["csv logs", "csv file", "columns map", "quad robot"]),
    ]


def _cases() -> list[tuple[int, str]]:
    fake = {k: Path(k) for k in ("data", "bag", "config", "model", "predictor", "csv logs", "quad robot")}
    fake |= {k: Path(k) for k in ("robot file", "columns map")}
    return [(n, kind) for n, (_, _, kinds) in enumerate(_commands(fake)) for kind in kinds]


@pytest.mark.parametrize(("n", "kind"), _cases())
def test_an_output_pointed_at_an_input_is_refused_and_the_input_unchanged(
    n: int, kind: str, inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each command that writes, its output at each kind of input it reads (and inside a folder
    input: a bag, a data folder), directly and through a symbolic link and ``..``: refused in one line
    before any work, every input byte for byte as it was (it was replaced: train --out BAG/BAG.mcap)."""
    argv, option, _ = _commands(inputs)[n]
    target = inputs[kind]
    before = hashes(inputs["data"], *(p for p in inputs.values() if p.is_file()), inputs["csv logs"])
    link = tmp_path / "link"
    link.symlink_to(target)
    inside = target / "new" if target.is_dir() else None
    for out in [target, link, target.parent / ".." / target.parent.name / target.name, *([inside] if inside else [])]:
        code = run([*argv, *([option] if option else []), str(out)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2, (argv, out)
        assert err and "Traceback" not in "\n".join(err)
        # the guard's line, or the file-or-folder check's (a file path given where a folder was named)
        assert any(w in err[-1] for w in ("input", "is a folder", "is a file")), err[-1]
    assert hashes(inputs["data"], *(p for p in inputs.values() if p.is_file()), inputs["csv logs"]) == before
    leftovers = [p for p in inputs["data"].rglob("*") if p.name.startswith(".") or p.name == "new"]
    assert not leftovers


def test_an_output_beside_the_inputs_is_written(inputs: dict[str, Path], tmp_path: Path) -> None:
    """The guard refuses only what overlaps: a file next to a config, a JSON beside the data."""
    assert run(["replay", str(inputs["bag"]), "--model", str(inputs["model"]), "--json", str(tmp_path / "r.json")]) == 0
    assert json.loads((tmp_path / "r.json").read_text())["steps"]
    assert run(["convert", str(inputs["model"]), str(tmp_path / "copy.safetensors")]) == 0


def test_a_csv_import_that_fails_on_its_last_file_leaves_nothing(tmp_path: Path, capsys) -> None:
    """A time of 1e30 in the last row of the second file: one line naming the file and row, exit 2,
    nothing at --out (it was a struct.error traceback with the first bag written and no labels.yaml,
    and a rerun refused because the output existed)."""
    robot, columns, logs = _csv_inputs(tmp_path)
    _write_log(logs / "grass" / "b.csv", ["grass"] * 2, 2, False)
    good = (logs / "grass" / "b.csv").read_text().splitlines()
    last = good[-1].split(",")
    argv = ["import", "csv", str(logs), "--robot", str(robot), "--columns", str(columns), "--out", str(tmp_path / "o")]
    for value, message in (("1e30", "is beyond a ROS time stamp"), ("3e12", "is beyond a ROS time stamp")):
        cells = list(last)
        cells[0] = value
        (logs / "grass" / "b.csv").write_text("\n".join([*good[:-1], ",".join(cells)]) + "\n")
        assert run(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"b.csv:{len(good)}:" in err[0] and message in err[0], err
        assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".o.*"))
    (logs / "grass" / "b.csv").write_text("\n".join(good) + "\n")
    assert run(argv) == 0 and sorted(p.name for p in (tmp_path / "o").iterdir()) == [
        "grass_a",
        "grass_b",
        "labels.yaml",
    ]


def test_a_csv_cell_that_does_not_fit_its_field_is_refused(tmp_path: Path) -> None:
    """sensor_msgs/Range: a float32 range and a uint8 radiation type; a cell beyond float32, a
    fraction or a negative number for the uint8 is refused naming the file, line and column."""
    import numpy as np

    from terrain_classifier.core.robots import load_robot
    from terrain_classifier.data.importers import ImportFormatError
    from terrain_classifier.data.importers.csvlogs import Log, _check_cells

    robot = {
        "robot": "ranger", "sample_rate_hz": 10.0, "clock": "r",
        "sources": [{"name": "r", "topic": "/r", "msg_type": "sensor_msgs/msg/Range",
                     "fields": ["range", "radiation_type"], "channels": ["range", "kind"]}],
        "segmentation": {"mode": "fixed", "channel": "range"},
    }  # fmt: skip
    (tmp_path / "r.yaml").write_text(yaml.safe_dump(robot))
    ranger = load_robot(tmp_path / "r.yaml")
    columns = {"range": "R", "kind": "K"}

    def check(r: float, k: float) -> None:
        log = Log(Path("a.csv"), np.array([0.0, 0.1]), {"range": np.array([1.0, r]), "kind": np.array([0.0, k])},
                  [2, 3], [])  # fmt: skip
        _check_cells(log, ranger, columns)

    check(2.5, 1)
    for r, k, match in ((1e39, 1, r"a.csv:3: column R: 1e\+39 does not fit .* range \(float32\)"),
                        (1.0, 0.5, "column K: 0.5 does not fit"), (1.0, -1, "column K: -1.0 does not fit"),
                        (1.0, 256, "column K: 256.0 does not fit .* radiation_type \\(uint8\\)")):  # fmt: skip
        with pytest.raises(ImportFormatError, match=match):
            check(r, k)


def test_an_interrupted_import_leaves_nothing_at_the_target(tmp_path: Path, monkeypatch) -> None:
    """Ctrl-C while the second bag is written: the stage is removed, --out does not exist."""
    from terrain_classifier.data import simulate as sim

    calls = []
    real = sim.write_bag

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(sim, "write_bag", interrupted)
    with pytest.raises(KeyboardInterrupt):
        simulate_dataset(tmp_path / "sim", ["grass"], [5], trials=3, steps=2, progress=False)
    assert not (tmp_path / "sim").exists() and not list(tmp_path.iterdir())


def test_bags_added_to_a_folder_keep_its_labels(tmp_path: Path) -> None:
    """simulate into a folder that holds bags: the new bags are moved in, labels.yaml names them all."""
    out = tmp_path / "sim"
    simulate_dataset(out, ["grass"], [5], trials=1, steps=2, progress=False)
    simulate_dataset(out, ["sand"], [5], trials=1, steps=2, progress=False)
    labels = yaml.safe_load((out / "labels.yaml").read_text())["labels"]
    assert labels == {"grass_s5_t00": "grass", "sand_s5_t00": "sand"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim"]


def test_damaged_records_are_counted_as_damaged(tmp_path: Path, capsys) -> None:
    """sqlite3 rows whose bytes were cut short: replay leaves them out and says how many per topic,
    where they were counted as non-finite samples."""
    import sqlite3

    out = tmp_path / "s"
    simulate_dataset(out, ["grass"], [5], trials=1, steps=3, storage="sqlite3", progress=False)
    db = sqlite3.connect(out / "grass_s5_t00" / "grass_s5_t00.db3")
    topic = db.execute("select id from topics where name = '/dyret/sensor/contact/fl'").fetchone()[0]
    cut = db.execute("update messages set data = x'0001' where topic_id = ? and id % 40 = 0", (topic,)).rowcount
    db.commit()
    db.close()
    assert cut > 0
    assert run(["replay", str(out), "--json", str(tmp_path / "r.json")]) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["damaged"] == {"/dyret/sensor/contact/fl": cut}
    assert not any(k.startswith("nonfinite") for k in report["dropped"])
    assert f"damaged messages (cannot be decoded, left out): {{'/dyret/sensor/contact/fl': {cut}}}" in (
        capsys.readouterr().err
    )


def _terrain(*argv: str, cap_kb: int | None = None) -> subprocess.CompletedProcess:
    """``terrain ARGV`` as a process, under an address-space cap (ulimit -v, KiB) when given."""
    cmd = " ".join(f"'{a}'" for a in [str(BIN / "terrain"), *argv])
    limit = f"ulimit -v {cap_kb}; " if cap_kb else ""
    return subprocess.run(["bash", "-c", limit + "exec " + cmd], capture_output=True, text=True, timeout=300)


def _out_of_range(inputs: dict[str, Path], root: Path) -> list[tuple[str, list[str]]]:
    """(what, argv) for robot files, configs and model files with a value out of range."""
    robot = yaml.safe_load(inputs["robot file"].read_text())
    cases = []
    for key, value in (
        ("sample_rate_hz", 1e9),
        ("staleness_s", 1e12),
        ("sample_rate_hz", ".inf"),
        ("segmentation", {**robot["segmentation"], "max_duration_s": 1e9}),
    ):
        path = root / f"robot_{len(cases)}.yaml"
        path.write_text(yaml.safe_dump({**robot, key: value}).replace("'.inf'", ".inf"))
        out = str(root / "m.safetensors")
        cases += [(f"robot {key}", ["train", str(inputs["data"]), "--robot", str(path), "--out", out, "--quiet"])]
        cases += [(f"robot {key} (info)", ["info", str(path)])]
    for section, key, value in (("net", "hidden", 10**9), ("fit", "batch_size", 10**12), ("net", "window", 10**7)):
        path = root / f"config_{key}.yaml"
        path.write_text(f"base: {REPO / 'config' / 'train.yaml'}\n{section}:\n  {key}: {value}\n")
        cases += [(f"config {key}", ["train", str(inputs["data"]), "--config", str(path), "--out", out, "--quiet"])]
        cases += [(f"config {key} (evaluate)", ["evaluate", str(inputs["data"]), "--config", str(path), "--quiet"])]
    meta, tensors, _ = read_tagged(inputs["model"], "model", "terrain_classifier.model")
    for name, bad in (
        ("rate as text", {"input_spec": {**meta["input_spec"], "sample_rate_hz": "100"}}),
        ("negative rate", {"input_spec": {**meta["input_spec"], "sample_rate_hz": -100.0}}),
        ("huge rate", {"input_spec": {**meta["input_spec"], "sample_rate_hz": 1e12}}),
        ("huge net", {"net": {**meta["net"], "hidden": 10**8}}),
    ):
        path = root / f"model_{name.replace(' ', '_')}.safetensors"
        write_tagged(path, {**meta, **bad}, tensors)
        cases += [(f"model {name}", ["replay", str(inputs["bag"]), "--model", str(path)])]
        cases += [(f"model {name} (info)", ["info", str(path)])]
    return cases


def test_out_of_range_files_end_in_one_line_under_a_6_gb_cap(inputs: dict[str, Path], tmp_path: Path) -> None:
    """Every command, given a robot file, config or model file whose values are out of range, ends in
    one line and exit 2 under a 6 GB address-space cap (a sample_rate_hz of 1e9 filled memory until
    the kernel killed the process; a model's rate as text loaded without a word)."""
    for what, argv in _out_of_range(inputs, tmp_path):
        done = _terrain(*argv, cap_kb=6_000_000)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2, (what, done.stderr[-2000:])
        assert lines and "Traceback" not in done.stderr and "error:" in lines[-1], (what, lines)
        assert not (tmp_path / "m.safetensors").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--ros-args", "--params-file", "/nonexistent/params.yaml"], "Couldn't parse params file"),
        (["--ros-args", "--params-file", "BROKEN"], "Couldn't parse params file"),
        (["--ros-args", "-r", "__ns:=bad//ns"], "Couldn't parse remap rule"),
        (["--bogus"], "unknown argument '--bogus'"),
    ],
)
def test_the_node_refuses_bad_ros_arguments_in_one_line(argv: list[str], message: str, tmp_path: Path) -> None:
    """rcl's refusal of the node's ROS arguments: one line naming it, exit 2 (an RCLError traceback, 1)."""
    broken = tmp_path / "broken.yaml"
    broken.write_text("a: [\n")
    argv = [str(broken) if a == "BROKEN" else a for a in argv]
    done = subprocess.run([str(BIN / "classifier_node"), *argv], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("terrain_classifier: ") and message in done.stderr


def test_terrain_play_refuses_bad_ros_arguments_in_one_line(inputs: dict[str, Path]) -> None:
    done = _terrain("play", str(inputs["bag"]), "--ros-args", "-r", "__ns:=bad//ns")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("terrain play: error: Couldn't parse remap rule")


def test_classifier_node_help_prints_its_parameters_without_starting() -> None:
    from terrain_classifier.ros.node import PARAMETERS

    done = subprocess.run([str(BIN / "classifier_node"), "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.startswith("usage: classifier_node")
    for p in PARAMETERS:
        assert f"\n  {p.name} (default " in done.stdout


@pytest.mark.skipif(MODEL is None, reason="no shipped model in models/")
def test_a_parameter_the_node_does_not_have_is_named(tmp_path: Path) -> None:
    """``model_pth:`` in a parameter file ran the shipped model without a word: it is named in a
    warning at start-up and on /diagnostics (WARN), the node otherwise as before."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus

    from terrain_classifier.ros.live import use_local_dds
    from terrain_classifier.ros.node import UNDECLARED, ClassifierNode

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"terrain_classifier": {"ros__parameters": {"model_pth": "x", "reliable": True}}}))
    use_local_dds()
    context = rclpy.Context()
    rclpy.init(args=["classifier_node", "--ros-args", "--params-file", str(params)], context=context)
    try:
        node = ClassifierNode(context=context)
        sent = []
        node.pub_diag.publish = sent.append
        assert node.undeclared == ["model_pth"] and node.get_parameter("reliable").value is True
        node._diagnostics()
        status = sent[-1].status[0]
        assert status.level == DiagnosticStatus.WARN and f"{UNDECLARED}: model_pth" in status.message
        assert {v.key: v.value for v in status.values}[UNDECLARED] == "model_pth"
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_names_that_reach_topics_and_files_are_names(tmp_path: Path) -> None:
    """A terrain or robot name is printable text of at most 64 characters, without separators."""
    from terrain_classifier.core.names import name_problem
    from terrain_classifier.core.robots import RobotFileError, load_robot

    assert name_problem("gravel_fine-2", "terrain") is None and name_problem("wet grass", "terrain") is None
    for bad in ("grass;3=sand", "a/b", "x\n", "", "g" * 65, " lead", "tail "):
        assert name_problem(bad, "terrain"), bad
    robot = yaml.safe_load((REPO / "config" / "robots" / "dyret.yaml").read_text())
    (tmp_path / "r.yaml").write_text(yaml.safe_dump({**robot, "robot": "dyret/../x"}))
    with pytest.raises(RobotFileError, match="robot: the name 'dyret/../x' is not a name"):
        load_robot(tmp_path / "r.yaml")
    (tmp_path / "labels.yaml").write_text("labels:\n  a: 'grass;3=sand'\n")
    from terrain_classifier.data.bags import BagError, read_labels_file

    with pytest.raises(BagError, match="labels.a: the terrain label 'grass;3=sand' is not a name"):
        read_labels_file(tmp_path)


def test_a_robot_file_named_in_a_config_is_read_beside_the_config(tmp_path: Path, monkeypatch) -> None:
    from terrain_classifier.learning.config import load_experiment

    folder = tmp_path / "cfg"
    folder.mkdir()
    shutil.copy(REPO / "config" / "robots" / "dyret.yaml", folder / "mine.yaml")
    (folder / "exp.yaml").write_text(f"base: {REPO / 'config' / 'train.yaml'}\ndata:\n  robot: mine.yaml\n")
    monkeypatch.chdir(tmp_path)  # not the config's folder
    assert load_experiment(folder / "exp.yaml").spec.robot == "dyret"
    assert os.getcwd() == str(tmp_path)
