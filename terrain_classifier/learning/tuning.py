"""``terrain tune``: an experiment config chosen for the user's own robot, on the user's own
recordings only.

Optuna's TPE sampler proposes values for the few keys that move accuracy (SPACE: the front-end's
frame length and bands, the cell and its units, dropout, L2, the learning rate, the head) over a
base config (config/train.yaml or config/vulpi.yaml, as evaluate picks it). Each trial trains the RNN
on grouped inner folds of the data (whole recordings held out, as the grouped protocol does) and
scores the mean held-out accuracy; after each fold the running mean is reported, and a trial below
the median of the trials before it at that fold is stopped (MedianPruner). With ``--ray`` a trial's
folds run as Ray tasks side by side (no fold-by-fold pruning then). The study lives in an Optuna
journal file beside the output, so a run stopped half way (Ctrl-C, a budget spent) is resumed by
the same command, and only by it: the study records fingerprints of the data (every example's
samples, label and recording) and of the base config read with ``--set``, and a journal of another
run, or one that is damaged (cut mid-line, an operation Optuna does not know), is refused before
anything is appended to it. The result is a config file: ``base`` plus the chosen keys, with
comments naming the study and the figure it was chosen by.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..data.datasets import Examples
from ..interrupt import Interrupted
from .config import ConfigError, apply_overrides, read_config_file, validate

# (key, kind, choices or bounds): what the sampler varies; everything else is the base's
SPACE: tuple[tuple[str, str, tuple[Any, ...]], ...] = (
    ("net.window_s", "choice", (0.32, 0.64, 1.28)),
    ("net.bands", "choice", (8, 16, 32)),
    ("net.cell", "choice", ("gru", "lstm")),
    ("net.hidden", "int_log", (16, 128)),
    ("net.dropout", "float", (0.0, 0.5)),
    ("fit.l2", "float_log", (1e-5, 1e-2)),
    ("fit.lr", "float_log", (1e-3, 2e-2)),
    ("net.prototypes", "choice", (0, 512)),  # the head: linear on the state and pool, or with the RBF kernel
)


class TuneRefused(ValueError):
    """Data or settings a study cannot run on (one line)."""


def journal_path(out: str | Path) -> Path:
    """The Optuna journal a study of ``out`` lives in (an output of tune, guarded as --out is)."""
    out = Path(out)
    return out.with_name(out.name + ".optuna.log")


def data_fingerprint(examples: Examples) -> str:
    """A digest of what a study scores on: every example's recording, label, span and samples."""
    h = hashlib.sha256()
    for x, label, rec, span in zip(examples.x, examples.labels, examples.recordings, examples.spans):
        h.update(json.dumps([rec, label, list(span), list(x.shape)]).encode())
        h.update(np.ascontiguousarray(x).tobytes())
    return h.hexdigest()[:16]


def config_fingerprint(config: dict[str, Any]) -> str:
    """A digest of a config's content (its bases and --set applied), not of its path."""
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]


def check_journal(journal: Path) -> None:
    """Refuse a journal Optuna would choke on: a line that is not a whole JSON operation (a run cut
    mid-write), or an operation of a kind Optuna does not know (optuna's own reader stops on an
    assertion, after appending to the file)."""
    from optuna.storages.journal._storage import JournalOperation

    from ..core.documents import DocumentError, load_json

    known = {op.value for op in JournalOperation}
    with open(journal, "rb") as f:
        for n, raw in enumerate(f, start=1):
            try:
                entry = load_json(raw.decode("utf-8"))
            except (UnicodeDecodeError, DocumentError):
                entry = None
            op = entry.get("op_code") if isinstance(entry, dict) else None
            if not raw.endswith(b"\n") or type(op) is not int or op not in known:
                what = "cut short" if not raw.endswith(b"\n") else "not an Optuna journal operation"
                raise TuneRefused(f"{journal}:{n}: {what}: give another --out, or remove the journal to start anew")


@dataclass(frozen=True)
class Trial:
    number: int
    value: float | None  # mean inner-fold accuracy; None: pruned or failed
    state: str  # COMPLETE, PRUNED, FAIL
    params: dict[str, Any]
    folds: list[float]


def check_data(examples: Examples) -> None:
    """Refuse data that held-out recordings cannot score: no labels, one class, a class recorded once
    (a class in fewer recordings than folds has them cut into time blocks, as evaluate does)."""
    if not any(lab is not None for lab in examples.labels):
        raise TuneRefused("the data has no labels (labels.yaml or a label topic): a study scores held-out accuracy")
    recordings: dict[str, set[str]] = {}
    for lab, rec in zip(examples.labels, examples.recordings):
        recordings.setdefault(str(lab), set()).add(rec)
    if len(recordings) < 2:
        raise TuneRefused(f"the data has one class ({next(iter(recordings))}): a classifier needs two or more")
    once = sorted(c for c, recs in recordings.items() if len(recs) < 2)
    if once:
        raise TuneRefused(
            f"class {once[0]} is in one recording: the inner folds hold out whole recordings, so a choice scored "
            "on that class would be scored on the recording it was trained on; record it again (2 or more)"
        )


def overrides_of(params: dict[str, Any]) -> list[str]:
    return [f"{k}={v}" for k, v in params.items()]


def trial_config(base: dict[str, Any], params: dict[str, Any], source: str) -> Any:
    """The experiment of a trial: the base's sections with ``params`` over them, validated."""
    return validate(apply_overrides(base, overrides_of(params)), source)


def suggest(trial: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, kind, spec in SPACE:
        if kind == "choice":
            out[key] = trial.suggest_categorical(key, list(spec))
        elif kind == "int_log":
            out[key] = trial.suggest_int(key, spec[0], spec[1], log=True)
        elif kind == "float_log":
            out[key] = trial.suggest_float(key, spec[0], spec[1], log=True)
        else:
            out[key] = trial.suggest_float(key, spec[0], spec[1])
    return out


def fold_accuracy(exp: Any, examples: Examples, train: np.ndarray, test: np.ndarray, seed: int) -> float:
    from .crossval import run_fold
    from .zoo import rnn_choice

    return run_fold(rnn_choice(exp), examples, train, test, exp.channels, seed).accuracy


def tune(
    examples: Examples,
    base_path: Path,
    out: Path,
    budget_s: float | None,
    trials: int | None,
    folds: int = 3,
    seed: int = 0,
    ray: Any = None,
    overrides: list[str] | None = None,
    progress: bool = True,
) -> tuple[list[Trial], Path]:
    """Run (or resume) the study of ``out`` and write the best trial's config to ``out``; returns
    every trial of the study and the journal file."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from .protocols import make_folds

    check_data(examples)
    base = apply_overrides(read_config_file(base_path), overrides or [])
    base_exp = validate(base, str(base_path))
    inner = make_folds(examples, folds, seed)
    journal = journal_path(out)
    name = f"terrain-tune:{out.name}"
    setting = {
        "base": str(base_path.resolve()),
        "fixed": sorted(overrides or []),
        "folds": folds,
        "seed": seed,
        "config": config_fingerprint(base),
        "data": data_fingerprint(examples),
    }
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    held = _stored_study(journal, name)  # checked before anything is written to the journal
    if held is not None and held.user_attrs.get("setting") != setting:
        stored = held.user_attrs.get("setting") or {}
        differs = next((k for k in setting if stored.get(k) != setting[k]), "setting")
        was = "other data (recordings or their labels changed)" if differs == "data" else f"another {differs}"
        if differs == "config":
            was = "another config (the base or a file it reads was edited since)"
        raise TuneRefused(
            f"{journal} holds a study with {was} ({stored.get(differs)!r}, not {setting.get(differs)!r}): "
            "run it with the same data, base, --set, --robot, --folds and --seed, or give another --out"
        )
    journal.parent.mkdir(parents=True, exist_ok=True)
    storage = JournalStorage(JournalFileBackend(str(journal)))
    study = optuna.create_study(
        study_name=name,
        storage=storage,
        direction="maximize",
        # a resumed study draws anew: the sampler's seed moves on by the trials it holds
        sampler=optuna.samplers.TPESampler(seed=seed + (len(held.trials) if held is not None else 0)),
        pruner=optuna.pruners.MedianPruner(n_startup_trials=4, n_warmup_steps=0),
        load_if_exists=True,
    )
    if held is None:
        study.set_user_attr("setting", setting)
    done_before = len(study.trials)
    started = time.monotonic()
    wanted = None if trials is None else max(0, trials - done_before)
    timed: list[float] = []  # the first fold's seconds: what the estimate is made of

    def estimate(seconds: float) -> None:
        from tqdm import tqdm

        from .tasks import duration

        trial = seconds * len(inner)
        line = f"a fold took {duration(seconds)}: a trial of {len(inner)} folds about {duration(trial)}"
        if budget_s is not None:
            line += f"; the budget of {duration(budget_s)} holds about {max(1, round(budget_s / trial))} trials"
        if wanted is not None:
            line += f"; {wanted} trials at most about {duration(wanted * trial)} (pruning ends some sooner)"
        tqdm.write(line, file=sys.stderr)

    def objective(trial: Any) -> float:
        params = suggest(trial)
        try:
            exp = trial_config(base, params, f"trial {trial.number}")
        except ConfigError as e:  # a combination the config refuses (bands above a frame's bins)
            trial.set_user_attr("refused", str(e))
            raise optuna.TrialPruned(str(e)) from None
        scores: list[float] = []
        if ray is None:
            for i, (train, test) in enumerate(inner):
                if budget_s is not None and time.monotonic() - started > budget_s:  # a running trial is cut too
                    trial.set_user_attr("cut", f"the budget ({budget_s:.0f} s) was spent after {i} of its folds")
                    raise optuna.TrialPruned("budget spent")
                t0 = time.monotonic()
                scores.append(fold_accuracy(exp, examples, train, test, base_exp.fit.seed))
                if progress and not timed:
                    timed.append(time.monotonic() - t0)
                    estimate(timed[0])
                trial.set_user_attr("folds", scores)
                trial.report(float(np.mean(scores)), i)
                if trial.should_prune():
                    raise optuna.TrialPruned()
        else:
            scores = _ray_folds(exp, examples, inner, base_exp.fit.seed, ray, trial.number)
            trial.set_user_attr("folds", scores)
            for i in range(len(scores)):
                trial.report(float(np.mean(scores[: i + 1])), i)
        return float(np.mean(scores))

    if wanted != 0:
        try:
            study.optimize(
                objective, n_trials=wanted, timeout=budget_s, show_progress_bar=progress,
                catch=(RuntimeError, ValueError),
            )  # fmt: skip
        except Interrupted:  # Ctrl-C: the trial it cut is told failed, so the journal resumes cleanly
            for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
                if t.number >= done_before:
                    study.tell(t.number, state=optuna.trial.TrialState.FAIL)
            raise
    every = [_trial(t) for t in study.trials]
    complete = [t for t in every if t.state == "COMPLETE"]
    if not complete:
        spent = time.monotonic() - started
        raise TuneRefused(f"no trial finished within the budget ({spent:.0f} s): give more --budget or --trials")
    best = max(complete, key=lambda t: t.value or -math.inf)
    write_config(out, base_path, best, len(every), folds, journal, base_exp, overrides or [])
    return every, journal


def _stored_study(journal: Path, name: str) -> Any:
    """The study of ``name`` in ``journal``, or None (no journal, or no such study in it)."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    if not journal.exists():
        return None
    check_journal(journal)
    try:
        storage = JournalStorage(JournalFileBackend(str(journal)))
        if name not in optuna.get_all_study_names(storage):
            return None
        return optuna.load_study(study_name=name, storage=storage)
    except Exception as e:  # optuna's replay of well-formed lines that make no study: anything it raises
        why = " ".join(str(e).split())[:200] or type(e).__name__
        raise TuneRefused(f"{journal}: not an Optuna journal ({why}): give another --out, or remove it") from None


def _ray_folds(exp: Any, examples: Examples, inner: list, seed: int, ray: Any, number: int) -> list[float]:
    from .tasks import Shared, Task, run_tasks

    shared = Shared(examples)
    tasks = [
        Task(f"trial{number}-fold{i}", fold_accuracy, (exp, shared, tr, te, seed)) for i, (tr, te) in enumerate(inner)
    ]
    report = run_tasks(tasks, ray=ray, progress=False)
    if report.failed:
        raise RuntimeError(f"folds failed: {', '.join(report.failed)}")
    return [float(report.outcomes[t.name].value) for t in tasks]


def _trial(t: Any) -> Trial:
    value = None if t.value is None else float(t.value)
    return Trial(t.number, value, t.state.name, dict(t.params), list(t.user_attrs.get("folds", [])))


def _yaml_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def write_config(
    out: Path, base_path: Path, best: Trial, n_trials: int, folds: int, journal: Path, base_exp: Any, fixed: list[str]
) -> None:
    """``out``: ``base`` (relative to out's folder when it can be), the keys given with --set and
    --robot (``fixed``), and the best trial's keys, each section in turn, with comments that name the
    study and the figure."""
    import os

    from ..files import write_text_atomic

    try:
        base = os.path.relpath(base_path.resolve(), out.resolve().parent)
    except ValueError:  # another drive
        base = str(base_path.resolve())
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    spread = f", folds {', '.join(f'{100 * f:.2f}' for f in best.folds)} %" if best.folds else ""
    lines = [
        f"# Chosen by terrain tune ({when}): trial {best.number} of {n_trials} in the study {journal.name}",
        f"# (Optuna's TPE over {len(SPACE)} keys: {', '.join(k.split('.')[1] for k, _, _ in SPACE)}),",
        f"# scored on {folds} grouped inner folds of the training data only (whole recordings held out):",
        f"# mean held-out accuracy {100 * (best.value or 0):.2f} %{spread}.",
        "# A difference from the base inside the folds' spread is a tie. Its figure to report comes from recordings",
        f"# the study never read: terrain evaluate DATA --config {out.name} --test TEST (or terrain tune --test TEST).",
        f"# Robot: {base_exp.data.robot}.",
        f"base: {base}",
    ]
    keys: dict[str, Any] = {}
    for item in fixed:
        key, _, value = item.partition("=")
        if key == "data.robot" and Path(value).suffix in (".yaml", ".yml"):  # a robot file: from out's folder
            value = os.path.relpath(Path(value).resolve(), out.resolve().parent)
        keys[key] = value
    keys.update(best.params)
    sections: dict[str, list[str]] = {}
    for key, value in keys.items():
        section, name = key.split(".", 1)
        sections.setdefault(section, []).append(f"  {name}: {_yaml_value(value)}")
    for section, entries in sections.items():
        lines += [f"{section}:", *entries]
    write_text_atomic(out, "\n".join(lines) + "\n")


def best_trials(trials: list[Trial], n: int = 5) -> list[Trial]:
    complete = [t for t in trials if t.state == "COMPLETE"]
    return sorted(complete, key=lambda t: -(t.value or 0.0))[:n]


def states(trials: list[Trial]) -> Counter[str]:
    return Counter(t.state for t in trials)
