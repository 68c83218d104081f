"""The tasks of an evaluation run, run one after another here or as Ray tasks (this machine or a
cluster), each result cached under a key of what determines it, so an interrupted run resumes.

A task is one model on one fold, or one arm of one label-fraction split. It seeds itself from
its arguments (the run seed, the model, the fold), never from the order tasks run in, so serial and
Ray runs give the same figures. A task that raises, or whose worker dies, is run once more; if it
fails again it is reported by name (``TaskOutcome.error``), never dropped. Ray is imported only for
``--ray`` (an install extra: requirements-ray.txt).
"""

from __future__ import annotations

import hashlib
import json
import re
import socket
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.documents import load_json
from ..files import write_json

ATTEMPTS = 2  # a failing task is retried once


@dataclass(frozen=True)
class Shared:
    """A large argument many tasks read (the examples): put in Ray's object store once."""

    value: Any


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(*args, *results of deps)``. ``key`` (JSON) says what determines the
    result: a cached task is not run again; ``None``: never cached (a pretrained predictor that
    only feeds other tasks). ``encode``/``decode`` turn the result into JSON and back."""

    name: str
    fn: Callable[..., Any]
    args: tuple[Any, ...]
    key: dict[str, Any] | None = None
    deps: tuple[str, ...] = ()
    encode: Callable[[Any], Any] = lambda v: v
    decode: Callable[[Any], Any] = lambda v: v
    torch: bool = True  # it trains: a worker sets torch's threads (False: torch is not even imported)


@dataclass
class TaskOutcome:
    name: str
    value: Any = None
    seconds: float = 0.0  # the task's own wall time (a reused one: as first measured)
    attempts: int = 0  # 0: reused from the cache
    error: str = ""

    @property
    def ok(self) -> bool:
        return not self.error

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "seconds": self.seconds, "attempts": self.attempts, "reused": self.attempts == 0}


@dataclass
class RaySettings:
    """Where tasks run: a local Ray started for the run (``address`` None) or a running cluster."""

    address: str | None = None
    cpus_per_task: float = 1.0
    gpus_per_task: float = 0.0  # a fraction of a GPU for a task that trains on CUDA


@dataclass
class RunReport:
    outcomes: dict[str, TaskOutcome] = field(default_factory=dict)
    reused: int = 0
    wall_seconds: float = 0.0

    @property
    def failed(self) -> list[str]:
        return [n for n, o in self.outcomes.items() if not o.ok]

    def to_dict(self) -> dict[str, Any]:
        return {
            "tasks": [o.to_dict() for o in self.outcomes.values() if o.ok],
            "failed": {n: self.outcomes[n].error for n in self.failed},
            "reused": self.reused,
            "wall_seconds": self.wall_seconds,
        }


def fingerprint(*parts: Any) -> str:
    """A hex digest of arrays, strings and JSON-able values (the data a run reads, a config)."""
    import numpy as np

    h = hashlib.sha256()

    def feed(p: Any) -> None:
        if isinstance(p, np.ndarray):
            h.update(str((p.dtype.str, p.shape)).encode())
            h.update(np.ascontiguousarray(p).tobytes())
        elif isinstance(p, (list, tuple)):
            h.update(b"[")
            for q in p:
                feed(q)
            h.update(b"]")
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())

    feed(list(parts))
    return h.hexdigest()


def code_fingerprint() -> str:
    """A digest of this package's source and the versions of the libraries that compute results:
    part of every cache key, so results cached by other code (an upgrade, a local edit) are run
    again, never reused."""
    from importlib.metadata import PackageNotFoundError, version

    package = Path(__file__).resolve().parent.parent
    sources = [(str(f.relative_to(package)), f.read_bytes()) for f in sorted(package.rglob("*.py"))]
    libraries = []
    for name in ("torch", "numpy", "scikit-learn", "scipy"):
        try:
            libraries.append((name, version(name)))
        except PackageNotFoundError:
            libraries.append((name, None))
    h = hashlib.sha256()
    for rel, data in sources:
        h.update(rel.encode() + b"\0" + hashlib.sha256(data).digest())
    return fingerprint(h.hexdigest(), libraries)


class TaskCache:
    """One JSON file per finished task under a folder, named by the digest of its key and of the
    code that computed it (:func:`code_fingerprint`), written atomically (arrays in the result go
    to a .npz beside it, written first, read without pickle): a run killed at any moment leaves
    whole results or none."""

    def __init__(self, folder: str | Path, code: str | None = None) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.unreadable = 0
        self.code = code_fingerprint() if code is None else code

    def _path(self, key: dict[str, Any]) -> Path:
        return self.folder / f"{fingerprint(key, self.code)[:40]}.json"

    def get(self, key: dict[str, Any]) -> dict[str, Any] | None:
        import numpy as np

        path = self._path(key)
        if not path.exists():
            return None
        try:
            entry = load_json(path.read_text())  # bounded: a damaged entry is one more unreadable
            if not isinstance(entry, dict) or entry.get("key") != json.loads(json.dumps(key)):
                return None
            if entry.get("arrays"):
                with np.load(path.with_suffix(".npz"), allow_pickle=False) as z:
                    arrays = {k: z[k] for k in z.files}
                entry["value"] = _restore(entry["value"], arrays)
        except (OSError, ValueError, KeyError):
            self.unreadable += 1  # run again, and overwritten then
            return None
        return entry

    def put(self, key: dict[str, Any], name: str, value: Any, seconds: float) -> None:
        import numpy as np

        from ..files import write_atomic

        arrays: dict[str, Any] = {}
        value = _extract(value, arrays)
        if arrays:
            write_atomic(self._path(key).with_suffix(".npz"), lambda f: np.savez(f, **arrays))
        entry = {"key": key, "name": name, "seconds": seconds, "arrays": bool(arrays), "value": value}
        write_json(self._path(key), entry)


def _extract(value: Any, arrays: dict[str, Any]) -> Any:
    """``value`` with each numpy array replaced by a reference into ``arrays``."""
    import numpy as np

    if isinstance(value, np.ndarray):
        ref = f"a{len(arrays)}"
        arrays[ref] = value
        return {"__array__": ref}
    if isinstance(value, dict):
        return {k: _extract(v, arrays) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_extract(v, arrays) for v in value]
    return value


def _restore(value: Any, arrays: dict[str, Any]) -> Any:
    if isinstance(value, dict):
        if set(value) == {"__array__"}:
            return arrays[value["__array__"]]
        return {k: _restore(v, arrays) for k, v in value.items()}
    if isinstance(value, list):
        return [_restore(v, arrays) for v in value]
    return value


def duration(seconds: float) -> str:
    """Seconds as a person plans with them: 45 s, 3.2 min, 1.4 h."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.1f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


class Estimate:
    """The time a serial run has left, from its own tasks: each model's (a task name without its
    fold or random split) first finished task times the tasks of it still to run. A line when a model is timed
    for the first time; models not timed yet are named, not guessed (a baseline's fold takes seconds
    where the RNN's takes minutes)."""

    def __init__(self, todo: list[Task]) -> None:
        self.left = Counter(_model(t.name) for t in todo)  # each model's tasks still to run
        self.seconds: dict[str, float] = {}

    def done(self, outcome: TaskOutcome) -> str | None:
        model = _model(outcome.name)
        self.left[model] -= 1
        if model in self.seconds or not outcome.ok:
            return None
        self.seconds[model] = outcome.seconds
        known = sum(self.left[m] * s for m, s in self.seconds.items())
        untimed = [m for m, n in self.left.items() if n and m not in self.seconds]
        rest = f"; not timed yet: {', '.join(untimed)}" if untimed else ""
        took = f"{outcome.name} took {duration(outcome.seconds)}"
        return f"{took}: about {duration(known)} more for the models timed{rest}"


def _model(task_name: str) -> str:
    """A task's model: its name without the fold (``rnn fold 3``) or the random split (``fe 0.05 #2``)."""
    return re.sub(r" (fold \d+|#\d+)$", "", task_name)


def run_tasks(
    tasks: list[Task],
    ray: RaySettings | None = None,
    cache: TaskCache | None = None,
    progress: bool = True,
    on_done: Callable[[TaskOutcome], None] | None = None,
) -> RunReport:
    """Every task (a task's deps come before it in the list), serially or on Ray; results cached."""
    from tqdm import tqdm

    if len({t.name for t in tasks}) != len(tasks):
        raise ValueError("the tasks of a run need names of their own")
    started = time.perf_counter()
    report = RunReport()
    todo: list[Task] = []
    for task in tasks:
        entry = cache.get(task.key) if cache is not None and task.key is not None else None
        if entry is not None:
            report.outcomes[task.name] = TaskOutcome(task.name, task.decode(entry["value"]), entry["seconds"], 0)
            report.reused += 1
        else:
            todo.append(task)
    if on_done is not None:
        for outcome in list(report.outcomes.values()):
            on_done(outcome)
    needed = {t.name for t in todo} | {d for t in todo for d in t.deps}
    todo = [t for t in tasks if t.name in needed]  # a reused task's deps need not run
    bar = tqdm(total=len(tasks), desc="tasks", unit="task", disable=not progress, leave=False)
    bar.update(report.reused)
    estimate = Estimate(todo) if ray is None and progress and len(todo) > 1 else None
    if progress and todo:
        reused = f" ({report.reused} from the cache)" if report.reused else ""
        bar.write(f"{len(todo)} tasks to run{reused}; the time left follows each model's first", file=sys.stderr)
    runner = _ray_outcomes(todo, ray, report) if ray is not None else _serial_outcomes(todo, report)
    for task, outcome, running in runner:
        report.outcomes[task.name] = outcome
        if outcome.ok and cache is not None and task.key is not None:
            cache.put(task.key, task.name, task.encode(outcome.value), outcome.seconds)
        bar.update(1)
        if estimate is not None and (line := estimate.done(outcome)):
            bar.write(line, file=sys.stderr)
        bar.set_postfix(done=sum(o.ok for o in report.outcomes.values()), running=running, failed=len(report.failed))
        if on_done is not None:
            on_done(outcome)
    bar.close()
    report.outcomes = {t.name: report.outcomes[t.name] for t in tasks}  # in the order given
    report.wall_seconds = time.perf_counter() - started
    return report


def _timed(fn: Callable[..., Any], threads: int, *args: Any) -> tuple[Any, float]:
    """Run one task in a worker: torch on ``threads`` threads (0: as it is), and its wall time."""
    if threads:
        import torch

        torch.set_num_threads(threads)
    t0 = time.perf_counter()
    value = fn(*args)
    return value, time.perf_counter() - t0


def _dep_error(task: Task, report: RunReport) -> str:
    bad = [d for d in task.deps if d in report.outcomes and not report.outcomes[d].ok]
    return f"its input {bad[0]} failed" if bad else ""


def _serial_outcomes(todo: list[Task], report: RunReport) -> Iterator[tuple[Task, TaskOutcome, int]]:
    for task in todo:
        outcome = TaskOutcome(task.name, error=_dep_error(task, report))
        args = tuple(a.value if isinstance(a, Shared) else a for a in task.args)
        deps = tuple(report.outcomes[d].value for d in task.deps)
        while not _dep_error(task, report) and outcome.attempts < ATTEMPTS:
            outcome.attempts += 1
            try:
                outcome.value, outcome.seconds = _timed(task.fn, 0, *args, *deps)
                outcome.error = ""
                break
            except Exception as e:  # noqa: BLE001 - a task's failure is reported by name, the run goes on
                outcome.error = f"{type(e).__name__}: {e}"
        yield task, outcome, 0


def _ray_module() -> Any:
    try:
        import ray
    except ImportError:
        raise ValueError("--ray needs Ray: pip install -r requirements-ray.txt (or pip install -e .[ray])") from None
    return ray


def check_reachable(address: str, timeout_s: float = 3.0) -> None:
    """A cluster address (host:port of ``ray start --head``) that nothing answers at is refused at
    once: ray.init would otherwise keep retrying (still at it after 75 s here). ``auto`` and ``ray://``
    are Ray's own."""
    if address == "auto" or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--ray {address!r}: expected HOST:PORT (of `ray start --head`), auto, or nothing")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise ValueError(
            f"--ray {address}: nothing answers there ({e.strerror or e}); start the head with "
            "`ray start --head`, or give no ADDRESS for a Ray on this machine"
        ) from None


def _import_driver_modules() -> None:
    import sklearn.metrics  # noqa: F401
    import sklearn.model_selection  # noqa: F401


@contextmanager
def ray_session(settings: RaySettings | None) -> Iterator[None]:
    """One Ray for a whole run (loading the bags and training): started here, unless one is
    running already, and shut down at the end; nothing without settings."""
    if settings is None:
        yield
        return
    ray = _ray_module()
    started_here = not ray.is_initialized()
    if started_here and settings.address is not None:
        check_reachable(settings.address)
    if started_here:
        # the driver's own imports (scikit-learn for the folds and the scores, 0.7-1.4 s here) while it
        # waits for Ray's processes to start, not after the bags are loaded
        threading.Thread(target=_import_driver_modules, daemon=True).start()
        try:
            ray.init(address=settings.address, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
        except (ConnectionError, RuntimeError) as e:  # no cluster there: say so in one line
            where = settings.address or "this machine"
            raise ValueError(f"--ray: cannot start or reach Ray at {where}: {str(e).splitlines()[0]}") from None
    try:
        yield
    finally:
        if started_here:
            ray.shutdown()


def ray_slots(settings: RaySettings) -> int:
    """How many tasks of ``settings.cpus_per_task`` CPUs the running Ray holds at once (1 before
    Ray is started)."""
    ray = _ray_module()
    cpus = ray.cluster_resources().get("CPU", 1) if ray.is_initialized() else 1
    return max(1, int(cpus // max(settings.cpus_per_task, 1e-9)))


def _ray_outcomes(
    todo: list[Task], settings: RaySettings, report: RunReport
) -> Iterator[tuple[Task, TaskOutcome, int]]:
    ray = _ray_module()
    with ray_session(settings):
        remote = ray.remote(_timed)
        shared: dict[int, Any] = {}
        refs: dict[str, Any] = {}
        pending: dict[Any, tuple[Task, Any]] = {}
        for task in todo:
            args = []
            for a in task.args:
                if isinstance(a, Shared):
                    if id(a) not in shared:
                        shared[id(a)] = ray.put(a.value)
                    a = shared[id(a)]
                args.append(a)
            threads = max(1, int(settings.cpus_per_task)) if task.torch else 0
            ref, seconds = remote.options(
                num_returns=2,  # the value (what dependent tasks read) and the wall time
                num_cpus=settings.cpus_per_task,
                num_gpus=settings.gpus_per_task,
                max_retries=ATTEMPTS - 1,  # a worker that dies
                retry_exceptions=True,  # a task that raises
                name=task.name,
            ).remote(task.fn, threads, *args, *[refs[d] for d in task.deps])
            refs[task.name] = ref
            pending[ref] = (task, seconds)
        slots = ray_slots(settings)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            task, seconds = pending.pop(done[0])
            outcome = TaskOutcome(task.name, attempts=1)
            try:
                outcome.value, outcome.seconds = ray.get([done[0], seconds])
            except Exception as e:  # noqa: BLE001 - RayTaskError, WorkerCrashedError: by name in the report
                cause = getattr(e, "cause", None) or e  # RayTaskError wraps what the task raised
                lines = [line for line in str(cause).splitlines() if line.strip()] or [""]
                outcome.error = _dep_error(task, report) or f"{type(cause).__name__}: {lines[0]}"
                outcome.attempts = ATTEMPTS
            yield task, outcome, min(len(pending), slots)
