"""Ctrl-C stops any command: the handler raises terrain_classifier.interrupt.Interrupted, which no
library's ``except KeyboardInterrupt`` swallows (scikit-learn's MLP took a Ctrl-C as "stop training"
and the evaluation went on), and the CLI ends on it in one line, exit 130."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from terrain_classifier import interrupt
from terrain_classifier.cli import main


def _fit_until_alarm(handler) -> float:
    """An MLP fit that would take minutes, with SIGALRM (standing in for SIGINT) after 0.3 s going to
    ``handler``; returns the seconds until the fit ended or raised."""
    from sklearn.neural_network import MLPClassifier

    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(3000, 40)), rng.integers(0, 3, 3000)
    mlp = MLPClassifier((256, 256), max_iter=100_000, tol=0.0, n_iter_no_change=100_000, random_state=0)
    previous = signal.signal(signal.SIGALRM, handler)
    started = time.monotonic()
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        mlp.fit(x, y)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    return time.monotonic() - started


def test_a_signal_stops_a_scikit_learn_fit_that_swallows_keyboard_interrupt() -> None:
    def keyboard(signum, frame):
        raise KeyboardInterrupt

    with pytest.warns(UserWarning, match="Training interrupted by user"):
        _fit_until_alarm(keyboard)  # scikit-learn catches it, stops training and returns: the run went on
    with pytest.raises(interrupt.Interrupted):
        _fit_until_alarm(interrupt._raise)


def test_the_cli_ends_on_a_signal_in_one_line(capsys: pytest.CaptureFixture[str], monkeypatch) -> None:
    """A signal in the middle of a command (here raised by the command itself) is one line, exit 130."""
    import argparse

    import terrain_classifier.cli as cli

    def stopped(args: argparse.Namespace) -> int:
        raise interrupt.Interrupted("SIGINT")

    original = cli.build_parser

    def stopping() -> argparse.ArgumentParser:
        p = original()
        verbs = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        verbs.choices["simulate"].set_defaults(func=stopped)
        return p

    monkeypatch.setattr(cli, "build_parser", stopping)
    assert main(["simulate", "--out", "/tmp/never-written"]) == interrupt.EXIT
    assert capsys.readouterr().err.strip().splitlines() == ["terrain simulate: interrupted"]


def test_ctrl_c_during_a_tune_trial_is_one_line_and_the_study_resumes(tmp_path) -> None:
    """SIGINT while a trial trains: optuna printed its 40-line traceback of the KeyboardInterrupt
    before `terrain tune: interrupted`; now that line alone, exit 130, and the same command resumes
    the study (the cut trial told failed, not left running)."""
    import subprocess
    import sys
    from pathlib import Path

    from terrain_classifier.data.simulate import simulate_dataset

    data = tmp_path / "data"
    simulate_dataset(data, ["grass", "sand"], [5], trials=2, steps=3, seed=6, progress=False)
    out, journal = tmp_path / "mine.yaml", tmp_path / "mine.yaml.optuna.log"
    terrain = str(Path(sys.executable).parent / "terrain")
    argv = [terrain, "tune", str(data), "--folds", "2", "--out", str(out), "--quiet", "--set", "fit.max_epochs=3"]
    proc = subprocess.Popen([*argv, "--trials", "50"], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not (journal.is_file() and b'"op_code":4' in journal.read_bytes()):  # a trial has begun
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == interrupt.EXIT and "Traceback" not in err, err[-3000:]
    assert err.strip().splitlines()[-1] == "terrain tune: interrupted", err[-3000:]  # after the load report
    done = subprocess.run([*argv, "--trials", "3"], capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0 and "complete" in done.stdout, done.stderr[-2000:]


def test_a_signal_noted_before_rclpys_handler_shuts_the_context_down() -> None:
    """A signal that arrives after ros/arguments.init's handler is in place but before rclpy's own
    (it is only noted) leaves the context shut down, as rclpy's handler would have: the node's spin
    and `terrain play`'s loop then stop instead of running on."""
    import subprocess
    import sys

    from terrain_classifier.ros.live import local_dds_env

    code = (
        "import rclpy\n"
        "from terrain_classifier.ros import arguments\n"
        "arguments._signalled.append(2)  # as _note does for a SIGINT inside rclpy.init\n"
        "assert arguments.init(['x']) is None\n"
        "print('ok' if rclpy.ok() else 'shut down')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], env=local_dds_env(), capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert done.returncode == 0 and done.stdout.strip() == "shut down", done.stderr
