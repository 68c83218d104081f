"""The experiment config: every kind of bad value is one line and exit 2; the robot travels with the data."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_importers import _write_wheeled  # noqa: I001

from terrain_classifier.cli import main
from terrain_classifier.core.modelfile import ModelFileError, load_model_file, write_tagged
from terrain_classifier.core.streaming import StreamingRNN
from terrain_classifier.data.importers.wheeled import import_wheeled
from terrain_classifier.learning.config import ConfigError, ExperimentConfig, experiment_for, load_experiment
from terrain_classifier.learning.crossval import load_protocol
from terrain_classifier.learning.network import save_model
from terrain_classifier.learning.semi import Predictor, PredictorConfig, PredictorRNN
from terrain_classifier.learning.training import check_predictor, fit

CONFIG = Path(__file__).resolve().parents[1] / "config"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("fit.lr=abc", "fit.lr = 'abc' is not allowed: input should be a valid number"),
        ("fit.lr=2", "fit.lr = 2 is not allowed: input should be less than or equal to 1"),
        ("fit.val_fraction=0", "fit.val_fraction = 0 is not allowed: input should be greater than 0"),
        ("fit.val_fraction=0.9", "fit.val_fraction = 0.9 is not allowed: input should be less than or equal to 0.5"),
        ("fit.max_epochs=2.5", "fit.max_epochs = 2.5 is not allowed: input should be a valid integer"),
        ("fit.device=tpu", "fit.device = 'tpu' is not allowed: input should be 'auto', 'cpu' or 'cuda'"),
        ("net.cell=rnn", "net.cell = 'rnn' is not allowed: input should be 'gru' or 'lstm'"),
        ("net.hidden=0", "net.hidden = 0 is not allowed: input should be greater than or equal to 1"),
        ("net.deltas=maybe", "net.deltas = 'maybe' is not allowed: input should be a valid boolean"),
        ("segmentation.period_s=-1", "segmentation.period_s = -1 is not allowed: input should be greater than 0"),
        ("segmentation.off_threshold=20", "off_threshold must be below on_threshold"),
        ("fit.foo=1", "unknown key fit.foo; known: lr, batch_size"),
        ("trainer.lr=1", "unknown section trainer; known: data, segmentation, net, fit"),
        ("fit.lr", "not of the form section.key=value"),
        ("data.sensors=legs", "unknown sensor subset 'legs'"),
        ("data.robot=tank", "data.robot: unknown robot 'tank'; known: dyret, husky"),
        ("net.nyquist=2", "net.nyquist = 2 is not allowed: input should be a valid boolean"),
        ("net.nyquist=true", "robot dyret's file gives no rate_hz below 100 Hz for a source of data.sensors all"),
        ("data.label_topic=terrain", "data.label_topic: 'terrain' is not absolute (bags hold fully qualified names"),
        ("data.label_topic=/ground truth", "data.label_topic: '/ground truth' is not a ROS topic name: the token"),
    ],
)
def test_bad_values_are_one_line_naming_the_key(override: str, message: str) -> None:
    with pytest.raises(ConfigError) as e:
        load_experiment(None, [override])
    assert message in str(e.value) and "\n" not in str(e.value)


def test_nyquist_needs_a_slow_source_and_the_front_end() -> None:
    """net.nyquist reads the robot file's source rates: only a source slower than the fused rate has
    bands to leave out (the Husky's wheels at 15 Hz on a 50 Hz clock; none among its IMU's)."""
    vulpi = load_experiment(CONFIG / "vulpi.yaml", ["net.nyquist=true"])
    assert vulpi.net.nyquist and vulpi.spec.source("wheels").rate_hz == 15.0
    with pytest.raises(ConfigError, match="robot husky's file gives no rate_hz below 50 Hz .* data.sensors imu"):
        load_experiment(CONFIG / "vulpi.yaml", ["net.nyquist=true", "data.sensors=imu"])
    with pytest.raises(
        ConfigError, match="net.nyquist leaves out bands of the front-end's frames: it needs net.frontend stft"
    ):
        load_experiment(CONFIG / "vulpi.yaml", ["net.nyquist=true", "net.frontend=none", "net.pool=none",
                                                 "net.prototypes=0", "net.stats=false", "fit.refit_inputs=all",
                                                 "fit.refit_shifts=0"])  # fmt: skip


def test_nyquist_is_refused_on_a_predictor() -> None:
    """A predictor's front-end reads every band, so a classifier on top of it cannot leave the held
    wheels' bands out: the same predictor that a plain Husky config accepts is refused with nyquist."""
    plain = load_experiment(CONFIG / "vulpi.yaml", ["net.nyquist=false"])
    net = PredictorRNN(len(plain.channels), PredictorConfig.for_experiment(plain, 8))
    predictor = Predictor(net, plain.spec, plain.channels, plain.segmentation)
    check_predictor(predictor, plain)
    with pytest.raises(ValueError, match="net.nyquist is not available on a predictor .*: set net.nyquist false"):
        check_predictor(predictor, load_experiment(CONFIG / "vulpi.yaml", ["net.nyquist=true"]))


def test_bad_files_and_sections(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    for text, message in (
        ("fit: [1, 2]", "section fit must be a mapping"),
        ("- 1\n- 2", "expected a mapping of sections"),
        ("fit: {lr: 0.1\n", "not valid YAML"),
        ("net: {hidden: -3}", "net.hidden = -3 is not allowed"),
        ("net:\n  hidden: 64\n  hidden: 32\n", r"not valid YAML \(key 'hidden' given twice \(line 3\)\)"),
    ):
        bad.write_text(text)
        with pytest.raises(ConfigError, match=message):
            load_experiment(bad)
    with pytest.raises(ConfigError, match="no such config file"):
        load_experiment(tmp_path / "missing.yaml")
    (tmp_path / "m.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a loadable model file"):
        load_experiment(tmp_path / "m.pt")


def test_a_config_file_that_is_a_list_is_one_line_from_the_cli(small_dataset: Path, tmp_path: Path, capsys) -> None:
    """`terrain train --config` with a YAML list: exit 2 and one line (it was an AttributeError
    traceback: the overrides were applied to the file's contents before they were checked)."""
    bad = tmp_path / "list.yaml"
    bad.write_text("- a\n- b\n")
    assert main(["train", str(small_dataset), "--out", str(tmp_path / "m.safetensors"), "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith(
        "list.yaml: expected a mapping of sections ['data', 'segmentation', 'net', 'fit', 'estimate'], found list"
    )


def test_a_key_given_twice_is_refused_in_every_file_the_package_reads(tmp_path: Path) -> None:
    """Robot files, columns maps and labels.yaml refuse a key given twice, naming it and its line
    (PyYAML keeps the last one: a terrain label or a topic edited in one copy and overridden)."""
    from terrain_classifier.core.robots import RobotFileError, load_robot
    from terrain_classifier.data.bags import BagError, read_labels_file

    robot = tmp_path / "quad.yaml"
    robot.write_text(
        Path("config/robots/husky.yaml").read_text().replace("clock: imu\n", "clock: imu\nclock: wheels\n")
    )
    with pytest.raises(RobotFileError, match=r"quad.yaml: not valid YAML \(key 'clock' given twice \(line \d+\)\)"):
        load_robot(robot)
    (tmp_path / "labels.yaml").write_text("robot: dyret\nlabels:\n  run1: grass\n  run1: sand\n")
    with pytest.raises(BagError, match=r"key 'run1' given twice \(line 4\)"):
        read_labels_file(tmp_path)


def test_a_config_with_a_base_overrides_its_keys_section_by_section(tmp_path: Path) -> None:
    """config/borealtc.yaml is config/vulpi.yaml (its base) with the robot and the front-end's sizes
    changed; every other key is the base's. A base that is missing, no YAML file, or leads back to
    the file itself is one line naming it."""
    vulpi, boreal = load_experiment(CONFIG / "vulpi.yaml"), load_experiment(CONFIG / "borealtc.yaml")
    assert (boreal.data.robot, boreal.spec.sample_rate_hz) == ("husky_borealtc", 100.0)
    assert (boreal.net.window, boreal.net.hop, boreal.net.bands) == (64, 32, 32)  # 0.64 s / 0.32 s, 1.56 Hz bands
    assert replace(boreal.net, window=32, hop=16, bands=16) == vulpi.net and boreal.fit == vulpi.fit
    assert boreal.data == replace(vulpi.data, robot="husky_borealtc")
    (tmp_path / "a.yaml").write_text("base: b.yaml\nnet: {hidden: 8}\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    (tmp_path / "c.yaml").write_text("base: missing.yaml\n")
    (tmp_path / "d.yaml").write_text("base: [1]\n")
    (tmp_path / "e.yaml").write_text(f"base: {CONFIG / 'train.yaml'}\nnet: {{hidden: 8}}\n")  # an absolute path
    for name, message in (
        ("a.yaml", r"b.yaml: base a.yaml makes a loop of bases \(a.yaml -> b.yaml -> a.yaml\)"),
        ("c.yaml", r"missing.yaml: no such config file \(the base of .*c.yaml\)"),
        ("d.yaml", r"d.yaml: base must name a YAML config file \(a path relative to .*\), not \[1\]"),
    ):
        with pytest.raises(ConfigError, match=message):
            load_experiment(tmp_path / name)
    train = load_experiment(CONFIG / "train.yaml")
    assert load_experiment(tmp_path / "e.yaml") == replace(train, net=replace(train.net, hidden=8))
    (tmp_path / "f.yaml").write_text(f"base: {CONFIG / 'vulpi.yaml'}\nfit:\n")  # an empty section keeps the base's
    assert load_experiment(tmp_path / "f.yaml") == vulpi


def test_the_front_end_in_seconds_fits_any_robot_rate(tmp_path: Path) -> None:
    """net.window_s and net.hop_s are read as samples at the robot file's rate: config/train.yaml's
    0.64 s / 0.32 s frames are 64 / 32 samples on DyRET (100 Hz) and 32 / 16 on the Husky (50 Hz),
    the sizes the configs gave in samples before. Samples still read, over a base in seconds or
    from --set; both in one file, or seconds that are no duration, are one line."""
    dyret = load_experiment(CONFIG / "train.yaml")
    husky = load_experiment(CONFIG / "train.yaml", robot="husky")
    assert (dyret.net.window, dyret.net.hop) == (64, 32) and (husky.net.window, husky.net.hop) == (32, 16)
    assert husky.data.robot == "husky" and replace(husky.net, window=64, hop=32) == dyret.net
    assert load_experiment(CONFIG / "train.yaml", ["net.window=40"]).net.window == 40  # samples over seconds
    assert load_experiment(CONFIG / "train.yaml", ["net.window_s=0.5"]).net.window == 50
    (tmp_path / "samples.yaml").write_text(f"base: {CONFIG / 'vulpi.yaml'}\nnet: {{window: 40, hop: 20}}\n")
    assert (
        load_experiment(tmp_path / "samples.yaml").net.window,
        load_experiment(tmp_path / "samples.yaml").net.hop,
    ) == (40, 20)
    (tmp_path / "both.yaml").write_text("net: {window: 24, window_s: 0.5}\n")
    with pytest.raises(ConfigError, match=r"both.yaml: net.window_s and net.window both given"):
        load_experiment(tmp_path / "both.yaml")
    for bad in ("0", "-1", "true", "fast", "100"):
        with pytest.raises(ConfigError, match=r"net.hop_s = .* is not allowed: a number of seconds in \(0, 60\]"):
            load_experiment(CONFIG / "train.yaml", [f"net.hop_s={bad}"])


def test_shipped_configs_read_and_round_trip() -> None:
    for name, robot in (("train.yaml", "dyret"), ("vulpi.yaml", "husky"), ("borealtc.yaml", "husky_borealtc")):
        exp = load_experiment(CONFIG / name)
        assert exp.data.robot == robot
        assert load_experiment_from(exp.to_dict()) == exp
    from terrain_classifier.learning.network import load_model
    from terrain_classifier.resources import default_model_path

    shipped = load_model(default_model_path()).net.net  # the shipped model has the shipped config's network
    assert shipped.rocket_span > 0  # set by training: the training steps' median length
    assert replace(load_experiment(None).net, rocket_span=shipped.rocket_span) == shipped and shipped.frontend == "stft"


def load_experiment_from(d: dict) -> ExperimentConfig:
    from terrain_classifier.learning.config import validate

    return validate(d, "test")


def test_cli_bad_values_exit_2_with_one_line(small_dataset: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "m.pt"
    for args in (["--set", "fit.lr=abc"], ["--set", "fit.val_fraction=0"], ["--hidden", "x"], ["--robot", "husky"]):
        assert main(["train", str(small_dataset), "--out", str(out), "--quiet", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("terrain train: error: ") and "\n" not in err and "Traceback" not in err, err
    assert not out.exists()
    for args in (["--folds", "1"], ["--label-fractions", "0.7"], ["--label-fractions", "a"], ["--models", "cnn"]):
        code = main(["evaluate", str(small_dataset), "--quiet", *args]) if args[0] == "--models" else None
        if code is None:
            with pytest.raises(SystemExit) as e:
                main(["evaluate", str(small_dataset), "--quiet", *args])
            code = e.value.code
        assert code == 2, args
        assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["evaluate", "DATA", "--models", ","], "argument --models: ',' names nothing"),
        (["evaluate", "DATA", "--models", "rnn,psd_svm,rnn"], "argument --models: 'rnn,psd_svm,rnn': rnn given twice"),
        (["evaluate", "DATA", "--label-fractions", "0.1,0.10"], "'0.1,0.10': 0.1 given twice"),
        (
            ["simulate", "--out", "OUT", "--terrains", "grass,grass"],
            "argument --terrains: 'grass,grass': grass given twice",
        ),
        (["simulate", "--out", "OUT", "--speeds", "5,05"], "argument --speeds: '5,05': 5 given twice"),
    ],
)
def test_a_list_option_naming_nothing_or_an_item_twice_is_refused(
    args: list[str], message: str, small_dataset: Path, tmp_path: Path, capsys
) -> None:
    """`--models ,` ran no model and printed an empty table; a label fraction given twice was 'the tasks
    of a run need names of their own'; a terrain or speed given twice made simulate stop half-way on
    'exists; refusing to overwrite a bag'. Each is now refused when the arguments are read."""
    argv = [str(small_dataset) if a == "DATA" else str(tmp_path / "out") if a == "OUT" else a for a in args]
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith(message)
    assert not (tmp_path / "out").exists()


def test_simulate_into_a_folder_holding_one_of_its_bags_writes_nothing(tmp_path: Path, capsys) -> None:
    """One of the bags to write is there already: refused before any is written (the run stopped
    at it and left the bags before it, without labels.yaml)."""
    out = tmp_path / "sim"

    def simulate(trials: int) -> int:
        args = ["--terrains", "grass", "--speeds", "5", "--trials", str(trials), "--steps", "2", "--quiet"]
        return main(["simulate", "--out", str(out), *args])

    assert simulate(1) == 0
    before = sorted(p.name for p in out.iterdir())
    code = simulate(3)
    assert code == 2 and sorted(p.name for p in out.iterdir()) == before
    assert (
        capsys.readouterr()
        .err.strip()
        .endswith("grass_s5_t00 exists; refusing to overwrite bags (write to another --out)")
    )


@pytest.fixture(scope="module")
def husky_bags(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = tmp_path_factory.mktemp("vulpi") / "src"
    for cls in ("CONCRETE", "SAND"):
        for run in (1, 2, 3):
            _write_wheeled(src, cls, run, 11.0, run + (10 if cls == "SAND" else 0))
    out = src.parent / "bags"
    import_wheeled(src, out)
    return out


def test_nyquist_model_leaves_out_the_held_wheels_bands(husky_bags: Path, tmp_path: Path) -> None:
    """Trained with net.nyquist, the model keeps which bands it reads (spectral.keep: the wheels' bands
    from 7.8 Hz, above their 7.5 Hz Nyquist, left out), loads it back, and the node runs it as the
    batch does; a file whose mask is not 0 or 1 is refused."""
    exp = experiment_for([husky_bags], CONFIG / "vulpi.yaml", ["net.nyquist=true", "fit.max_epochs=2",
                         "fit.ensemble=2", "fit.threads=1"])  # fmt: skip
    examples = load_protocol([husky_bags], exp, "grouped", 2)
    model = fit(examples, exp, progress=False).model
    save_model(model, tmp_path / "m.safetensors")
    runtime = load_model_file(tmp_path / "m.safetensors")
    keep = runtime.weights["spectral.keep"]
    wheels = [exp.channels.index(c) for c in exp.spec.source("wheels").channels]
    assert keep.shape == (10, 17) and np.delete(keep, wheels, axis=0).all()  # 16 bands and DC, per channel
    np.testing.assert_array_equal(keep[wheels], np.broadcast_to([1.0] * 5 + [0.0] * 12, (4, 17)))  # DC, 1.6-6.3 Hz
    steps = examples.columns(exp.channels)[:6]
    stream = StreamingRNN(runtime)
    for step, expected in zip(steps, model.predict_proba(steps)):
        for x in step:
            stream.update(x)
        np.testing.assert_allclose(stream.probabilities(), expected, atol=1e-5)
        stream.reset()
    half = {**runtime.weights, "spectral.keep": keep * 0.5}
    write_tagged(tmp_path / "half.safetensors", runtime.metadata(), half)
    with pytest.raises(ModelFileError, match="spectral.keep must hold 0 .* or 1 only"):
        load_model_file(tmp_path / "half.safetensors")


def test_the_robot_comes_with_the_data(husky_bags: Path, small_dataset: Path) -> None:
    exp = experiment_for([husky_bags], None, [])
    assert exp.data.robot == "husky" and exp.segmentation.mode == "fixed"  # config/vulpi.yaml's settings
    assert experiment_for([small_dataset], None, []).data.robot == "dyret"
    with pytest.raises(ConfigError, match="recorded by robot husky .* pass --config config/vulpi.yaml"):
        experiment_for([husky_bags], CONFIG / "train.yaml", [])
    with pytest.raises(ConfigError, match=r"recorded by robot husky .* pass --robot husky \(or no --robot\)"):
        experiment_for([husky_bags], None, [], robot="dyret")


@pytest.mark.parametrize(
    "protocol", [["--protocol", "grouped"], ["--protocol", "partition"], ["--label-fractions", "0.2"]]
)
def test_robot_mismatch_is_one_line_under_every_protocol(husky_bags: Path, capsys, protocol: list[str]) -> None:
    rc = main(["evaluate", str(husky_bags), "--config", str(CONFIG / "train.yaml"), "--quiet", *protocol])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "recorded by robot husky" in err and "--config config/vulpi.yaml" in err and "\n" not in err


def test_replay_refuses_bags_of_another_robot(husky_bags: Path, capsys) -> None:
    assert main(["replay", str(husky_bags)]) == 2  # the shipped model reads DyRET's inputs
    err = capsys.readouterr().err.strip()
    assert "recorded by robot husky" in err and "model reads dyret" in err and "\n" not in err


def test_frontend_window_and_hop_are_checked_against_rate_and_step_length() -> None:
    stft = ["net.frontend=stft"]
    with pytest.raises(
        ConfigError, match=r"net.window of 256 samples is 2.56 s at 100 Hz, longer than .*min_duration_s \(1.5 s\)"
    ):
        load_experiment(None, [*stft, "net.window=256", "net.bands=8"])
    # fixed windows (husky.yaml) are period_s long, whatever min_duration_s says (1.0 s there)
    with pytest.raises(ConfigError, match=r"0.64 s at 50 Hz, longer than segmentation.period_s \(0.5 s\)"):
        load_experiment(CONFIG / "vulpi.yaml", ["segmentation.period_s=0.5"])
    assert load_experiment(CONFIG / "vulpi.yaml", ["segmentation.period_s=0.7"]).segmentation.period_s == 0.7
    with pytest.raises(ConfigError, match=r"net.hop \(40\) must not exceed net.window \(32\)"):
        load_experiment(None, [*stft, "net.window=32", "net.hop=40"])
    with pytest.raises(ConfigError, match=r"net.bands \(20\) exceeds the 16 frequency bins"):
        load_experiment(None, [*stft, "net.window=32", "net.hop=8", "net.bands=20"])
    with pytest.raises(ConfigError, match="net.frontend = 'fft' is not allowed: input should be 'none' or 'stft'"):
        load_experiment(None, ["net.frontend=fft"])
    with pytest.raises(ConfigError, match="net.norm must be train"):
        load_experiment(None, [*stft, "net.norm=causal_step"])
    with pytest.raises(ConfigError, match="net.pool mean averages the front-end's frames: it needs net.frontend stft"):
        load_experiment(None, ["net.frontend=none", "net.pool=mean"])
    with pytest.raises(ConfigError, match="net.pool logmean averages the front-end's frames: it needs net.frontend"):
        load_experiment(None, ["net.frontend=none", "net.pool=logmean"])
    allowed = "input should be 'none', 'mean' or 'logmean'"
    with pytest.raises(ConfigError, match=f"net.pool = 'max' is not allowed: {allowed}"):
        load_experiment(None, [*stft, "net.pool=max"])
    with pytest.raises(ConfigError, match="net.prototypes 64 compares the step's pooled frame features: it needs"):
        load_experiment(None, [*stft, "net.pool=none", "net.prototypes=64", "net.stats=false"])
    with pytest.raises(ConfigError, match="net.prototypes = -1 is not allowed"):
        load_experiment(None, [*stft, "net.pool=logmean", "net.prototypes=-1"])
    with pytest.raises(ConfigError, match="net.dc = 'maybe' is not allowed"):
        load_experiment(None, [*stft, "net.dc=maybe"])
    with pytest.raises(ConfigError, match="net.stats = 'maybe' is not allowed"):
        load_experiment(None, [*stft, "net.stats=maybe"])
    with pytest.raises(ConfigError, match="net.stats are read beside the step's pooled frame features"):
        load_experiment(None, [*stft, "net.pool=none", "net.stats=true"])
    refit = ["net.pool=logmean", "net.fc=0", "net.stats=true", "net.rocket=0"]
    with pytest.raises(ConfigError, match="net.stats' weights are learnt by the head refit only"):
        load_experiment(None, [*stft, *refit, "fit.head_refit=false"])
    assert load_experiment(None, [*stft, *refit, "fit.head_refit=true"]).net.stats
    assert load_experiment(None, [*stft, "net.window=150"]).net.window == 150  # 1.5 s: exactly the shortest step


def test_a_step_shorter_than_the_window_is_a_counted_skip(tmp_path: Path) -> None:
    import torch

    from terrain_classifier.core.netconfig import NetConfig
    from terrain_classifier.core.segmentation import SegmentationConfig
    from terrain_classifier.data.simulate import simulate_walk
    from terrain_classifier.learning.network import TerrainModel, TerrainRNN
    from terrain_classifier.replay import replay

    bag = simulate_walk(tmp_path / "walk", ["grass"], 3, speed=5, seed=4)
    seg = SegmentationConfig(mode="fixed", period_s=1.0, min_duration_s=0.5, max_duration_s=2.0)
    exp = ExperimentConfig(segmentation=seg)
    torch.manual_seed(0)
    net = TerrainRNN(len(exp.channels), 2, NetConfig(frontend="stft", window=150, hop=10, bands=8))
    model = TerrainModel(net, ["grass", "sand"], exp.spec, exp.channels, seg)  # built by hand: no config check
    report = replay(model.runtime(), [bag])
    assert not report.steps and report.skipped["too_short_for_frontend"] >= 5  # 1 s windows of 100 samples


def test_ros_args_are_refused_outside_terrain_play(small_dataset: Path, capsys) -> None:
    """`--ros-args` go to rclpy in `terrain play` (a remapping); elsewhere they would be ignored, so
    they are refused in one line."""
    assert main(["replay", str(small_dataset), "--ros-args", "-r", "/a:=/b"]) == 2
    assert capsys.readouterr().err.strip() == "terrain replay: error: --ros-args go with terrain play only"


def test_the_shipped_defaults_set_every_key_and_a_config_without_a_base_reads_over_them(tmp_path: Path) -> None:
    """config/train.yaml is the one source of the experiment's defaults: it sets every key of every
    section but segmentation (the robot file's), so no experiment takes a value from the code; a
    config file without a base is read over it (it was read over the code's defaults, a per-sample
    GRU where the shipped config runs the front-end)."""
    from dataclasses import fields

    from terrain_classifier.learning.config import IN_SECONDS, SECTIONS, read_config_file

    shipped = read_config_file(CONFIG / "train.yaml")
    given = {
        s: set(keys or {}) | {IN_SECONDS[k][0] for k in keys or {} if k in IN_SECONDS} for s, keys in shipped.items()
    }
    unset = [f"{s}.{f.name}" for s, cls in SECTIONS.items() if s != "segmentation" for f in fields(cls)
             if f.name not in given.get(s, set())]  # fmt: skip
    assert unset == []
    (tmp_path / "mine.yaml").write_text("net:\n  hidden: 24\n")
    train = load_experiment(CONFIG / "train.yaml")
    assert load_experiment(tmp_path / "mine.yaml") == replace(train, net=replace(train.net, hidden=24))
