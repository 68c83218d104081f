"""Scale-out: k-fold and label-fraction tasks on a local Ray give the serial run's figures; the task
cache resumes a run; a failing task is retried once then reported by name; a killed worker is
replaced and its task rerun."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from terrain_classifier.cli import main
from terrain_classifier.learning.tasks import RaySettings, Task, TaskCache, run_tasks

ray = pytest.importorskip("ray")  # requirements-ray.txt: make test installs it

SMALL = ["--hidden", "8", "--fc", "0", "--epochs", "2", "--set", "fit.threads=1", "--quiet"]


def _evaluate(data: Path, out: Path, *extra: str) -> dict:
    args = ["evaluate", str(data), "--folds", "2", "--models", "rnn,stats_svm", *SMALL, "--json", str(out), *extra]
    assert main(args) == 0
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for the module (2 CPUs, as this machine has), shut down after."""
    import sys

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this file
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield
    ray.shutdown()


def test_ray_equals_serial_and_the_cache_resumes(small_dataset: Path, tmp_path: Path, local_ray: None, capsys) -> None:
    serial = _evaluate(small_dataset, tmp_path / "serial.json")
    on_ray = _evaluate(small_dataset, tmp_path / "ray.json", "--ray", "--cache", str(tmp_path / "cache"))
    for name, m in serial["models"].items():
        r = on_ray["models"][name]
        assert r["accuracy"]["folds"] == pytest.approx(m["accuracy"]["folds"], abs=1e-6)
        assert r["confusion"] == m["confusion"] and r["failed_folds"] == []
    assert len(on_ray["run"]["tasks"]) == 4 and on_ray["run"]["reused"] == 0 and on_ray["run"]["failed"] == {}
    assert all(t["seconds"] > 0 for t in on_ray["run"]["tasks"])
    assert len(list((tmp_path / "cache").glob("*.json"))) == 4 + 24  # the folds, and each bag's steps
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 24
    # a rerun (serial this time) finds every task in the cache and gives the same figures
    capsys.readouterr()
    again = _evaluate(small_dataset, tmp_path / "again.json", "--cache", str(tmp_path / "cache"))
    assert "reused 4 of 4 tasks from the cache" in capsys.readouterr().out
    assert again["run"]["reused"] == 4
    assert again["models"]["stats_svm"]["accuracy"] == on_ray["models"]["stats_svm"]["accuracy"]
    # another seed is another task: nothing reused
    other = _evaluate(small_dataset, tmp_path / "other.json", "--cache", str(tmp_path / "cache"), "--seed", "5")
    assert other["run"]["reused"] == 0


def test_label_fractions_on_ray_equal_serial(small_dataset: Path, tmp_path: Path, local_ray: None) -> None:
    base = ["evaluate", str(small_dataset), "--label-fractions", "0.3", "--repeats", "1", *SMALL]
    assert main([*base, "--json", str(tmp_path / "s.json")]) == 0
    assert main([*base, "--json", str(tmp_path / "r.json"), "--ray"]) == 0
    s, r = (json.loads((tmp_path / f).read_text()) for f in ("s.json", "r.json"))
    for arm in ("supervised", "fe", "fe_ft"):
        assert r["label_fractions"][0][arm]["runs"] == pytest.approx(s["label_fractions"][0][arm]["runs"], abs=1e-6)
    names = {t["name"] for t in r["run"]["tasks"]}
    assert names == {"pretrain 0.3 #1", "supervised 0.3 #1", "fe 0.3 #1", "fe_ft 0.3 #1"}


_calls: dict[str, int] = {}


def _flaky(name: str, fail_times: int, marker: str) -> str:
    """Fails its first ``fail_times`` calls (counted in a file: Ray runs it in other processes)."""
    path = Path(marker)
    n = int(path.read_text()) if path.exists() else 0
    path.write_text(str(n + 1))
    if n < fail_times:
        raise RuntimeError(f"{name}: injected failure {n + 1}")
    return name


@pytest.mark.parametrize("on_ray", [False, True], ids=["serial", "ray"])
def test_a_failing_task_is_retried_once_then_reported(tmp_path: Path, on_ray: bool, local_ray: None) -> None:
    tasks = [
        Task("once", _flaky, ("once", 1, str(tmp_path / "once")), {"t": "once"}),
        Task("always", _flaky, ("always", 5, str(tmp_path / "always")), {"t": "always"}),
        Task("after always", _flaky, ("after", 0, str(tmp_path / "after")), {"t": "after"}, deps=("always",)),
    ]
    cache = TaskCache(tmp_path / "cache")
    run = run_tasks(tasks, RaySettings() if on_ray else None, cache, progress=False)
    assert run.outcomes["once"].ok and run.outcomes["once"].value == "once"
    assert (tmp_path / "once").read_text() == "2" and (tmp_path / "always").read_text() == "2"  # one retry each
    assert run.failed == ["always", "after always"]
    assert "injected failure 2" in run.outcomes["always"].error
    assert run.to_dict()["failed"].keys() == {"always", "after always"}
    rerun = run_tasks(tasks[:1], None, cache, progress=False)  # the one that finished is cached
    assert rerun.reused == 1


def test_results_cached_by_other_code_are_run_again(tmp_path: Path) -> None:
    """The cache key holds the code's fingerprint (the package's source, the libraries' versions):
    after an upgrade or an edit, a cached result is computed again, not reused."""
    from terrain_classifier.learning.tasks import code_fingerprint

    assert code_fingerprint() == code_fingerprint() and len(code_fingerprint()) == 64
    tasks = [Task("once", _flaky, ("once", 0, str(tmp_path / "once")), {"t": "once"})]
    assert run_tasks(tasks, None, TaskCache(tmp_path / "cache"), progress=False).reused == 0
    assert run_tasks(tasks, None, TaskCache(tmp_path / "cache"), progress=False).reused == 1  # same code
    other = TaskCache(tmp_path / "cache", code="0" * 64)  # as if the package had changed
    assert run_tasks(tasks, None, other, progress=False).reused == 0
    assert (tmp_path / "once").read_text() == "2"  # run twice: the first time and under the other code


def _train_slowly(pid_file: str, seconds: float) -> int:
    """Writes its pid, then works; killed on its first attempt by the test."""
    path = Path(pid_file)
    first = not path.exists()
    path.write_text(str(os.getpid()))
    if first:
        time.sleep(seconds)
    return 7


def test_a_killed_worker_is_replaced_and_its_task_rerun(tmp_path: Path, local_ray: None) -> None:
    import threading

    pid_file = tmp_path / "pid"
    killed: list[int] = []

    def kill_when_started() -> None:
        deadline = time.monotonic() + 60
        while not pid_file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        killed.append(int(pid_file.read_text()))
        os.kill(killed[0], signal.SIGKILL)  # the worker dies mid-task

    killer = threading.Thread(target=kill_when_started)
    killer.start()
    tasks = [Task("slow", _train_slowly, (str(pid_file), 30.0), {"t": "slow"})]
    tasks += [Task(f"quick {i}", _flaky, (f"quick {i}", 0, str(tmp_path / f"q{i}")), {"q": i}) for i in range(3)]
    started = time.monotonic()
    run = run_tasks(tasks, RaySettings(), None, progress=False)
    killer.join()
    assert run.failed == [] and run.outcomes["slow"].value == 7
    assert int(pid_file.read_text()) != killed[0]  # its second attempt ran in another worker
    assert time.monotonic() - started < 30  # and did not sit out the first attempt's work
    assert [run.outcomes[f"quick {i}"].value for i in range(3)] == ["quick 0", "quick 1", "quick 2"]


def test_a_cluster_address_nothing_answers_at_is_refused_at_once() -> None:
    """`--ray HOST:PORT` with no head there: a one-line error naming the address, not ray.init's
    minutes of retries; a malformed address is refused naming what is allowed."""
    import socket

    from terrain_classifier.learning.tasks import check_reachable

    with socket.socket() as listening:  # a head's port: answers
        listening.bind(("127.0.0.1", 0))
        listening.listen()
        check_reachable(f"127.0.0.1:{listening.getsockname()[1]}")
    with socket.socket() as s:  # a port nobody listens on any more
        s.bind(("127.0.0.1", 0))
        closed = s.getsockname()[1]
    with pytest.raises(ValueError, match=rf"--ray 127.0.0.1:{closed}: nothing answers there"):
        check_reachable(f"127.0.0.1:{closed}")
    for bad in ("head", "head:", ":6379", "head:port", "head:70000"):
        with pytest.raises(ValueError, match="expected HOST:PORT"):
            check_reachable(bad)
    check_reachable("auto")  # Ray's own lookup
    check_reachable("ray://head:10001")  # Ray Client: Ray's own error


def test_the_time_left_groups_a_models_folds_and_random_splits() -> None:
    """The estimate times a model by its first task, whether its tasks are folds (``rnn fold 2``) or
    random splits (``fe 0.05 #2``), and names the models not timed yet."""
    from terrain_classifier.learning.tasks import Estimate, TaskOutcome

    names = [f"rnn fold {k}" for k in (1, 2, 3)] + [f"fe 0.05 #{r}" for r in (1, 2)] + ["fe 0.1 #1"]
    estimate = Estimate([Task(n, print, ()) for n in names])
    line = estimate.done(TaskOutcome("rnn fold 1", seconds=10.0))
    assert line == "rnn fold 1 took 10 s: about 20 s more for the models timed; not timed yet: fe 0.05, fe 0.1"
    assert estimate.done(TaskOutcome("rnn fold 2", seconds=99.0)) is None  # timed already
    line = estimate.done(TaskOutcome("fe 0.05 #1", seconds=4.0))
    assert line == "fe 0.05 #1 took 4 s: about 14 s more for the models timed; not timed yet: fe 0.1"
