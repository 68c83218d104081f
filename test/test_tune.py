"""``terrain tune``: a study over the few keys that move accuracy, each trial scored on grouped inner
folds of the data given (nothing else is read), resumed from its journal file, its best trial
written as a config that loads over its base; data a study cannot score is refused in one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from terrain_classifier.cli import main
from terrain_classifier.data.simulate import simulate_dataset
from terrain_classifier.learning.config import load_experiment
from terrain_classifier.learning.tuning import SPACE

ROOT = Path(__file__).resolve().parents[1]
QUICK = ["--set", "fit.max_epochs=2", "--quiet"]


def _run(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code or 0)


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tune") / "DATA"
    simulate_dataset(out, terrains=["grass", "sand"], speeds=[5], trials=3, steps=4, seed=21, progress=False)
    return out


def test_a_study_writes_a_config_and_resumes(data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mine.yaml"
    assert _run(["tune", str(data), "--trials", "3", "--out", str(out), *QUICK]) == 0
    printed = capsys.readouterr().out
    journal = tmp_path / "mine.yaml.optuna.log"
    assert journal.is_file() and f"study {journal}: 3 trials" in printed and "best trials" in printed
    text = out.read_text()
    assert "Chosen by terrain tune" in text and "grouped inner folds" in text and "mean held-out accuracy" in text
    exp = load_experiment(out)  # base + the chosen keys, read as any config
    base = load_experiment(ROOT / "config" / "train.yaml", ["fit.max_epochs=2"])
    chosen = {k: v for k, v in (line.strip().split(": ", 1) for line in text.splitlines() if line.startswith("  "))}
    assert set(chosen) == {k.split(".")[1] for k, _, _ in SPACE} | {"max_epochs"}
    assert exp.fit.max_epochs == 2 and exp.data == base.data and exp.segmentation == base.segmentation
    assert exp.net.cell == chosen["cell"] and exp.net.hidden == int(chosen["hidden"])
    assert exp.net.window == round(float(chosen["window_s"]) * 100)  # seconds, at DyRET's 100 Hz
    # the same command with more trials resumes the study: the first three kept, new draws after
    first = _journal_params(journal)
    assert _run(["tune", str(data), "--trials", "5", "--out", str(out), *QUICK]) == 0
    assert f"study {journal}: 5 trials" in capsys.readouterr().out
    again = _journal_params(journal)
    assert again[:3] == first and len(again) == 5 and again[3] not in first
    # another setting over the same journal is refused, the journal left as it was
    size = journal.stat().st_size
    assert _run(["tune", str(data), "--trials", "6", "--out", str(out), "--set", "fit.max_epochs=3", "--quiet"]) == 2
    assert "holds a study with another fixed" in capsys.readouterr().err and journal.stat().st_size == size


def _journal_trials(journal: Path) -> list:
    """The study's trials, read back from its journal file with Optuna."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    storage = JournalStorage(JournalFileBackend(str(journal)))
    return optuna.load_study(study_name=optuna.get_all_study_names(storage)[0], storage=storage).trials


def _journal_params(journal: Path) -> list[dict]:
    return [t.params for t in _journal_trials(journal)]


def test_data_a_study_cannot_score_is_refused(data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    once = tmp_path / "ONCE"
    simulate_dataset(once, terrains=["grass", "sand"], speeds=[5], trials=1, steps=4, seed=22, progress=False)
    cases = [
        ([str(once), "--trials", "2"], "class grass is in one recording"),
        ([str(data)], "give --budget (30m) or --trials (N)"),
        ([str(data), "--budget", "soon"], "'soon' is not a duration"),
        ([str(data), "--trials", "2", "--config", str(ROOT / "models" / "dyret_gru.safetensors")],
         "terrain tune starts from a YAML config"),
    ]  # fmt: skip
    for argv, why in cases:
        out = tmp_path / "x.yaml"
        assert _run(["tune", *argv, "--out", str(out), "--quiet"]) == 2, argv
        err = capsys.readouterr().err
        assert why in err and err.strip().splitlines()[-1].startswith(("terrain tune: error:", "usage")), err
        assert not out.exists() and not (tmp_path / "x.yaml.optuna.log").exists()


def test_on_ray_the_folds_run_as_tasks_and_score_as_serially(data: Path, tmp_path: Path) -> None:
    """--ray: a trial's folds run as Ray tasks on a local Ray; the same draws score the same."""
    pytest.importorskip("ray")
    serial, on_ray = tmp_path / "serial.yaml", tmp_path / "ray.yaml"
    assert _run(["tune", str(data), "--trials", "2", "--out", str(serial), *QUICK]) == 0
    assert _run(["tune", str(data), "--trials", "2", "--out", str(on_ray), "--ray", *QUICK]) == 0
    a = _journal_trials(tmp_path / "serial.yaml.optuna.log")
    b = _journal_trials(tmp_path / "ray.yaml.optuna.log")
    assert [t.params for t in a] == [t.params for t in b]
    assert [t.user_attrs["folds"] for t in a] == [t.user_attrs["folds"] for t in b]
    assert [t.value for t in a] == [t.value for t in b]


def test_a_trial_behind_the_median_stops_after_its_first_fold(
    data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The pruner's wiring: with the fold scores set (four trials at 0.9 on every fold, then 0.1),
    the fifth trial stops after its first fold, pruned, and the config is the best complete one's."""
    import terrain_classifier.learning.tuning as tuning

    calls: list[int] = []

    def scored(exp, examples, train, test, seed) -> float:
        calls.append(len(calls))
        return 0.9 if len(calls) <= 4 * 3 else 0.1

    monkeypatch.setattr(tuning, "fold_accuracy", scored)
    out = tmp_path / "pruned.yaml"
    assert _run(["tune", str(data), "--trials", "5", "--out", str(out), *QUICK]) == 0
    trials = _journal_trials(tmp_path / "pruned.yaml.optuna.log")
    assert [t.state.name for t in trials] == ["COMPLETE"] * 4 + ["PRUNED"]
    assert trials[4].user_attrs["folds"] == [0.1] and len(calls) == 13  # one fold of the fifth, not three
    assert "mean held-out accuracy 90.00 %" in out.read_text()


def test_tune_with_test_reports_the_chosen_config_on_recordings_it_never_read(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--test: the study reads DATA alone; then the chosen config and its base are trained on DATA and
    scored on TEST, the figure to report. A TEST recording that is in DATA is refused before the study."""
    data, test = tmp_path / "data", tmp_path / "test"
    simulate_dataset(data, terrains=["grass", "sand"], speeds=[5], trials=3, steps=4, seed=21, progress=False)
    simulate_dataset(test, terrains=["grass", "sand"], speeds=[5], trials=1, steps=4, seed=22, progress=False)
    out = tmp_path / "mine.yaml"
    assert _run(["tune", str(data), "--trials", "1", "--out", str(out), "--test", str(test), *QUICK]) == 0
    printed = capsys.readouterr().out
    assert "on TEST (8 steps of recordings the study never read), trained on DATA:" in printed
    assert "tuned" in printed and "base (train.yaml)" in printed and "minus tuned" in printed
    assert "--test TEST" in out.read_text()  # the written config says how to report it
    bag = next(p for p in sorted(data.iterdir()) if p.is_dir())
    again = tmp_path / "again.yaml"
    assert _run(["tune", str(data), "--trials", "1", "--out", str(again), "--test", str(bag), *QUICK]) == 2
    assert "never both" in capsys.readouterr().err and not again.exists()
