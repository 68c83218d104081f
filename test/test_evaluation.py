"""k-fold evaluation: folds never split a group, the partition protocol, baselines, CLI output."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from test_importers import _write_wheeled  # noqa: I001

from terrain_classifier.cli import main
from terrain_classifier.core.robots import robot_spec
from terrain_classifier.data.bags import copy_bag
from terrain_classifier.data.datasets import Examples
from terrain_classifier.data.importers.wheeled import import_wheeled
from terrain_classifier.learning.features import fft_features, psd_features, stat_features
from terrain_classifier.learning.protocols import make_folds, partition_examples, time_blocks


def _steps(recordings: dict[str, tuple[str, int]]) -> Examples:
    out = Examples.empty(("a", "b"))
    for rec, (label, n) in recordings.items():
        for k in range(n):
            out.append(np.zeros((5, 2), np.float32), label, rec, (10.0 * k, 10.0 * k + 4))
    return out


def test_grouped_folds_never_split_a_recording() -> None:
    recs = {f"{c}{i}": (c, 6) for c in "abc" for i in range(5)}
    recs["d0"] = ("d", 10)  # one recording only: cut into time blocks
    ds = time_blocks(_steps(recs), folds=5)
    assert any("class d has 1 recording" in n for n in ds.notes)
    folds = make_folds(ds, 5, seed=0)
    seen = np.zeros(len(ds.labels), int)
    for train, test in folds:
        assert not {ds.groups[i] for i in train} & {ds.groups[i] for i in test}
        assert {ds.labels[i] for i in train} == {"a", "b", "c", "d"}  # d's blocks too
        seen[test] += 1
    assert (seen == 1).all()  # every example is tested exactly once
    with pytest.raises(ValueError, match="at least 5 recordings"):
        make_folds(time_blocks(_steps({"x": ("a", 3), "y": ("b", 3)}), 1), 5, 0)
    # more folds than a class has steps, even cut into time blocks: named, with the most that would do
    with pytest.raises(ValueError, match="12 folds need at least 12 steps of every class; d has 10: use --folds 10"):
        make_folds(time_blocks(_steps(recs), folds=12), 12, 0)


def test_partition_protocol(tmp_path: Path) -> None:
    src = tmp_path / "src"
    for run in (1, 2):
        _write_wheeled(src, "CONCRETE", run, 21.0, run)  # 4 partitions each
    _write_wheeled(src, "SAND", 1, 10.5, 7)  # 2 partitions
    import_wheeled(src, tmp_path / "bags")
    ds = partition_examples([tmp_path / "bags"], robot_spec("husky"))
    assert not ds.report.skipped_bags and ds.protocol == "partition"
    parts = {g for g in ds.groups}
    assert len(parts) == 10
    # homogeneous: the class with the fewest partitions gets 34 windows per partition (3.3 s / 0.1 s
    # + 1), the others about as many in all: 8 concrete partitions x round(34 * 2 / 8) windows
    counts = {c: ds.labels.count(c) for c in ds.classes}
    assert counts == {"concrete": 8 * 8, "sand": 2 * 34}
    assert all(80 <= len(x) <= 86 for x in ds.x)
    folds = make_folds(ds, 2, seed=21)
    for train, test in folds:
        assert not {ds.groups[i] for i in train} & {ds.groups[i] for i in test}
    assert sorted(np.concatenate([te for _, te in folds]).tolist()) == list(range(len(ds.labels)))


def test_partition_protocol_names_the_bags_it_cannot_use_as_it_should(tmp_path: Path) -> None:
    """A run shorter than one partition gives nothing: a reported skip saying so (it was left out
    without a word); a run whose IMU ticks at another rate than the robot file's is kept and named,
    as the grouped loader does."""
    src = tmp_path / "src"
    for run in (1, 2):
        _write_wheeled(src, "CONCRETE", run, 11.0, run)
    _write_wheeled(src, "SAND", 1, 11.0, 7)
    _write_wheeled(src, "SAND", 2, 3.0, 8)
    bags = tmp_path / "bags"
    import_wheeled(src, bags)  # (the import refuses a run at another rate than its robot file's)
    seen = [0]

    def every_other_imu(topic: str, _t: float) -> bool:
        seen[0] += topic == "/imu/data"
        return topic != "/imu/data" or seen[0] % 2 == 0

    copy_bag(bags / "sand_1", tmp_path / "sand_1", keep=every_other_imu)  # 25 Hz, not 50
    shutil.rmtree(bags / "sand_1")
    shutil.move(tmp_path / "sand_1", bags / "sand_1")
    ds = partition_examples([bags], robot_spec("husky"))
    assert list(ds.report.skipped_bags) == [str(bags / "sand_2")]
    assert "sand_2: 2.92 s of samples, shorter than one 5 s partition" in ds.report.skipped_bags[str(bags / "sand_2")]
    assert list(ds.report.off_rate_bags) == [str(bags / "sand_1")]
    assert "ticks at 25.0 Hz" in ds.report.off_rate_bags[str(bags / "sand_1")]
    assert set(ds.labels) == {"concrete", "sand"}  # the other-rate run is kept


def test_features() -> None:
    t = np.arange(256) / 100.0
    x = np.column_stack([np.sin(2 * np.pi * 22 * t), np.ones_like(t)])
    f = fft_features(x, bands=10)
    band = f[:20].reshape(10, 2)[:, 0]
    assert band.argmax() == 4  # 22 Hz: the fifth of ten 5 Hz bands
    for feats in (fft_features(x), psd_features(x), stat_features(x), psd_features(x[:5])):
        assert np.isfinite(feats).all()


def test_cli_evaluate_json_and_report(small_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "eval.json"
    rc = main(
        [
            "evaluate",
            str(small_dataset),
            "--folds",
            "2",
            "--models",
            "rnn,stats_svm",
            "--hidden",
            "8",
            "--fc",
            "0",
            "--epochs",
            "2",
            "--json",
            str(out),
            "--report",
            str(tmp_path / "rep"),
            "--quiet",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "Mean %" in text and "SD %" in text and "stats_svm" in text
    d = json.loads(out.read_text())
    assert d["protocol"]["name"] == "grouped" and d["protocol"]["folds"] == 2
    for m in d["models"].values():
        a = m["accuracy"]
        assert len(a["folds"]) == 2 and a["min"] <= a["mean"] <= a["max"] <= 1.0
        assert np.array(m["confusion"]).sum() == 3 * 8 * 4  # every step tested once
        assert m["classes"] == ["concrete", "grass", "sand"] and 0.0 <= m["macro_f1"] <= 1.0
    assert d["models"]["stats_svm"]["accuracy"]["mean"] > 0.6  # sand and concrete differ in level
    pair = d["paired"]["models"]["stats_svm"]  # the baseline against the RNN, example by example
    assert d["paired"]["reference"] == "gru8" and pair["examples"] == 3 * 8 * 4
    pooled = {name: np.trace(m["confusion"]) / pair["examples"] for name, m in d["models"].items()}
    assert pair["difference"] == pytest.approx(pooled["stats_svm"] - pooled["gru8"])
    for name, acc in d["paired"]["accuracy"].items():
        assert acc["accuracy"] == pytest.approx(pooled[name]) == pytest.approx(d["models"][name]["pooled_accuracy"])
    assert "minus gru8" in text
    pngs = sorted(p.name for p in (tmp_path / "rep").iterdir())
    assert pngs == ["confusion_gru8.png", "confusion_stats_svm.png", "pca_gru8.png"]


def test_cli_evaluate_exits_1_when_a_fold_failed_and_refuses_cuda_without_one(
    small_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run whose tasks failed in part still prints and writes its figures, over the folds that ran,
    and exits 1 saying so (it exited 0: a script took it for a whole run); fit.device cuda on a
    machine without CUDA is refused before the steps are loaded (each fold failed on it, exit 0)."""
    import torch

    from terrain_classifier.learning import crossval

    real = crossval.fit_predict
    folds: list[tuple] = []

    def second_fold_fails(choice, train, test, *rest):  # on every attempt (a task is tried again)
        key = tuple(test.spans)
        folds.extend([key] if key not in folds else [])
        if folds.index(key) == 1:
            raise ValueError("injected failure")
        return real(choice, train, test, *rest)

    monkeypatch.setattr(crossval, "fit_predict", second_fold_fails)
    out = tmp_path / "e.json"
    args = ["evaluate", str(small_dataset), "--folds", "3", "--models", "stats_svm", "--json", str(out), "--quiet"]
    assert main(args) == 1
    captured = capsys.readouterr()
    assert "failed: stats_svm fold 2: ValueError: injected failure" in captured.err
    assert captured.err.strip().splitlines()[-1].startswith("1 of 3 tasks failed (named above)")
    assert len(json.loads(out.read_text())["models"]["stats_svm"]["accuracy"]["folds"]) == 2
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert main(["evaluate", str(small_dataset), "--device", "cuda", "--models", "rnn"]) == 2
    captured = capsys.readouterr()
    assert "fit.device is cuda but no CUDA device is available" in captured.err and "protocol:" not in captured.out


def test_examples_classes_columns_subset() -> None:
    ds = Examples.empty(("p", "q"))
    for k, (lab, rec) in enumerate([("b", "x"), ("a", "y"), ("b", "z")]):
        ds.append(np.full((2, 2), k, np.float32) + [0, 10], lab, rec, (k, k + 1))
    assert ds.classes == ["a", "b"]
    assert [x[0, 0] for x in ds.columns(("q",))] == [10, 11, 12]
    sub = ds.subset([2, 0])
    assert sub.labels == ["b", "b"] and sub.groups == ["z", "x"] and sub.spans == [(2, 3), (0, 1)]
    with pytest.raises(ValueError, match="not in the data"):
        ds.columns(("r",))


def test_paper_grid_and_configs() -> None:
    from terrain_classifier.learning.config import ConfigError, ExperimentConfig, load_experiment
    from terrain_classifier.learning.zoo import paper_grid

    grid = paper_grid(ExperimentConfig())
    assert len(grid) == 18 and len({c.name for c in grid}) == 18
    nets = [c.exp.net for c in grid if c.exp is not None]
    assert {(n.cell, n.hidden) for n in nets} == {(c, h) for c in ("gru", "lstm") for h in (50, 100, 350)}
    assert {c.exp.fit.l2 for c in grid if c.exp} == {0.0, 0.005} and {n.fc for n in nets} == {0, 100}
    assert {n.frontend for n in nets} == {"none"}  # the paper's per-sample RNN, whatever the default
    vulpi = load_experiment(Path(__file__).resolve().parents[1] / "config" / "vulpi.yaml")
    assert vulpi.data.robot == "husky" and vulpi.segmentation.mode == "fixed" and vulpi.spec.sample_rate_hz == 50.0
    with pytest.raises(ConfigError, match="data.robot: unknown robot 'tank'"):
        load_experiment(None, ["data.robot=tank"])


def test_partition_protocol_is_refused_for_contact_steps(
    small_dataset: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """DyRET's steps are cut at foot contacts; the partition protocol's fixed windows are not what its
    node classifies, so an evaluation under it would score a model the node never runs."""
    assert main(["evaluate", str(small_dataset), "--protocol", "partition", "--models", "psd_svm", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "robot dyret cuts its steps at foot contacts" in err and "use --protocol grouped" in err
    assert "\n" not in err


def _outcomes(right: list[list[bool]]) -> list:
    """Fold outcomes whose examples are right or wrong as given (class 'a' always the truth)."""
    from terrain_classifier.learning.crossval import FoldOutcome

    return [FoldOutcome(float(np.mean(r)), ["a"] * len(r), ["a" if ok else "b" for ok in r], 0.0) for r in right]


def test_paired_comparison_counts_tests_and_resamples_groups() -> None:
    """compare.paired: the difference and the one-sided counts from the examples; McNemar's exact p
    from them; the interval around the difference, wider when the same examples come in fewer,
    larger groups (a recording's windows are not independent); None when a fold is missing."""
    from scipy import stats

    from terrain_classifier.learning.compare import accuracy_interval, against_reference, paired

    rng = np.random.default_rng(3)
    a_right = rng.random((2, 60)) < 0.8
    b_right = a_right.copy()
    b_right[0, :9] = True  # b right on up to 9 more, wrong on 3 that a got
    b_right[1, :3] = False
    a, b = _outcomes(a_right.tolist()), _outcomes(b_right.tolist())
    folds = [(np.arange(60, 120), np.arange(60)), (np.arange(60), np.arange(60, 120))]
    only_b, only_a = int(np.sum(b_right & ~a_right)), int(np.sum(a_right & ~b_right))
    fine = paired(a, b, folds, [f"g{i}" for i in range(120)])  # every example its own group
    coarse = paired(a, b, folds, [f"g{i // 20}" for i in range(120)])  # six groups of 20
    for r in (fine, coarse):
        assert (r["only_b_right"], r["only_a_right"]) == (only_b, only_a) and r["examples"] == 120
        assert r["difference"] == pytest.approx((only_b - only_a) / 120)
        assert r["mcnemar_p"] == pytest.approx(stats.binomtest(min(only_a, only_b), only_a + only_b).pvalue)
        assert r["ci95"][0] <= r["difference"] <= r["ci95"][1]
    assert (fine["groups"], coarse["groups"]) == (120, 6)
    assert coarse["ci95"][1] - coarse["ci95"][0] > fine["ci95"][1] - fine["ci95"][0]
    same = paired(a, a, folds, [f"g{i}" for i in range(120)])
    assert same["difference"] == 0.0 and same["ci95"] == [0.0, 0.0] and same["mcnemar_p"] == 1.0
    assert paired(a, b[:1], folds, [f"g{i}" for i in range(120)]) is None  # a failed fold: nothing lines up
    run = against_reference({"rnn": a, "svm": b}, "rnn", folds, [f"g{i}" for i in range(120)])
    assert run["reference"] == "rnn" and list(run["models"]) == ["svm"] and run["models"]["svm"] == fine
    own = run["accuracy"]["rnn"]
    assert own["accuracy"] == pytest.approx(a_right.mean()) and own["ci95"][0] < a_right.mean() < own["ci95"][1]
    assert accuracy_interval(a[:1], folds, [f"g{i}" for i in range(120)]) is None
    perfect = _outcomes([[True] * 60, [True] * 60])  # right everywhere: the interval is the figure itself
    assert accuracy_interval(perfect, folds, [f"g{i}" for i in range(120)])["ci95"] == [1.0, 1.0]
    assert accuracy_interval(perfect, folds, ["one"] * 120)["ci95"] is None  # one group: nothing to resample


def _split_by_recording(data: Path, out: Path) -> tuple[Path, Path]:
    """DATA's bags in two folders (symbolic links, each with its part of labels.yaml): a quarter held out."""
    import yaml

    labels = yaml.safe_load((data / "labels.yaml").read_text())
    names = sorted(labels["labels"])
    parts = {"train": [n for i, n in enumerate(names) if i % 4], "test": [n for i, n in enumerate(names) if not i % 4]}
    for side, chosen in parts.items():
        (out / side).mkdir(parents=True)
        for n in chosen:
            (out / side / n).symlink_to(data / n)
        part = {**labels, "labels": {n: labels["labels"][n] for n in chosen}}
        (out / side / "labels.yaml").write_text(yaml.safe_dump(part))
    return out / "train", out / "test"


def test_evaluate_on_held_out_recordings_is_train_then_replay(
    small_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--test trains on DATA and scores TEST's recordings: the same classes, step by step, as
    `terrain train DATA` then `terrain replay TEST --json`; a recording in both, or a copy of one, is
    refused before anything trains."""
    train, test = _split_by_recording(small_dataset, tmp_path / "split")
    short = ["--set", "fit.max_epochs=3", "--set", "net.rocket=300"]
    ev = tmp_path / "eval.json"
    assert main(["evaluate", str(train), "--test", str(test), "--models", "rnn,psd_svm", "--json", str(ev),
                 "--quiet", *short]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "held out: trained on 72 examples of DATA, tested on 24 of TEST" in out and "minus gru48" in out
    d = json.loads(ev.read_text())
    rnn = d["models"]["gru48"]
    assert d["protocol"]["folds"] == 1 and np.array(rnn["confusion"]).sum() == 24
    model = tmp_path / "m.safetensors"
    assert main(["train", str(train), "--out", str(model), "--quiet", *short]) == 0
    rj = tmp_path / "replay.json"
    assert main(["replay", str(test), "--model", str(model), "--json", str(rj)]) == 0
    steps = [s for s in json.loads(rj.read_text())["steps"] if s["truth"]]
    assert len(steps) == 24
    by_replay = np.mean([max(s["probabilities"], key=s["probabilities"].get) == s["truth"] for s in steps])
    assert by_replay == pytest.approx(rnn["pooled_accuracy"])
    copy = tmp_path / "copy"
    shutil.copytree(next(p for p in sorted(train.iterdir()) if p.is_dir()).resolve(), copy)  # a copy of a bag
    capsys.readouterr()
    assert main(["evaluate", str(train), "--test", str(copy), "--quiet"]) == 2
    assert "a recording is trained on or tested on, never both" in capsys.readouterr().err


def test_the_pace_probe_says_a_folds_time_before_the_run(small_dataset: Path) -> None:
    """The line evaluate and tune print before they start: a tenth of the first fold trained for 1
    and 2 epochs, the difference one epoch; a fold at most the rest plus every epoch, scaled to the
    fold's steps. A fold below MIN_STEPS is not probed (the probe would take about what it runs)."""
    from terrain_classifier.learning.config import load_experiment
    from terrain_classifier.learning.crossval import load_protocol
    from terrain_classifier.learning.pace import MIN_STEPS, Pace, probe

    assert Pace(2.0, 3.0, 10.0, 40).epoch_s == 1.0 and Pace(2.0, 3.0, 10.0, 40).fold_s == 10 * (1 + 40)
    assert Pace(3.0, 2.0, 10.0, 40).fold_s == 30.0  # 2 epochs faster than 1: no epoch cost is read
    exp = load_experiment(Path(__file__).resolve().parents[1] / "config" / "train.yaml", ["fit.max_epochs=3"])
    examples = load_protocol([small_dataset], exp, "grouped", 2)
    train, test = make_folds(examples, 2, 0)[0]
    assert len(train) < MIN_STEPS and probe(exp, examples, train, test) is None
    pace = probe(exp, examples, train, test, min_steps=0)
    assert pace is not None and pace.max_epochs == 3 and pace.scale == len(train) / len(train[::10])
    assert pace.one_epoch_s > 0 and pace.two_epochs_s > 0 and pace.fold_s > 0
    line = pace.line(2, "the RNN's 2 fold(s)")
    assert line.startswith("pace: 1 and 2 epochs on a tenth") and "the RNN's 2 fold(s) at most about" in line
