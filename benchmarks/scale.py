"""Scale-out: a 2-model x 4-fold grid serially and through a local Ray, a Ray run killed half way
and resumed from its cache, and the paper's grid projected onto N workers; prints and writes JSON.

    python benchmarks/scale.py [--data DIR] [--epochs 40] [--repeats 3] [--grid-steps 24] --json FILE

Serial and Ray runs alternate ``--repeats`` times; the figure is the median of their ratios, and
the resume is against the median Ray run. Each measured run is `terrain evaluate`'s code
(learning/crossval.cross_validate) in a fresh process, so Ray's start-up counts: the serial run as
a user runs it (torch's default threads), the Ray run with one CPU (one torch thread) per task.
The models: the configured RNN (config/train.yaml, the shipped front-end GRU) and the same at
twice the units. The resume: a Ray run with --cache is killed (SIGKILL, its whole process group:
driver and local Ray) once half the folds are in the cache, then run again. The projection: one
training epoch of every row of the paper's grid (per-sample GRU/LSTM 50/100/350, L2, FC), timed on
--grid-steps steps, scaled by samples, times max_epochs (an upper bound: early stopping ends
sooner), x 4 sensor subsets x 10 folds, on a data set of --paper-steps steps (default 1728, the
shipped model's); the wall time on N workers is the longest-first schedule of those tasks.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from terrain_classifier.files import write_json

HERE = Path(__file__).resolve()
FOLDS = 4


def _choices(exp):
    from terrain_classifier.learning.zoo import rnn_choice

    wide = replace(exp, net=replace(exp.net, hidden=2 * exp.net.hidden))
    return [rnn_choice(exp), rnn_choice(wide)]


def _setup(data: Path, epochs: int, ray=None, cache=None):
    from terrain_classifier.learning.config import experiment_for
    from terrain_classifier.learning.crossval import load_protocol
    from terrain_classifier.learning.protocols import make_folds

    exp = experiment_for([data], None, [f"fit.max_epochs={epochs}"])
    examples = load_protocol([data], exp, "grouped", FOLDS, ray, cache)
    return exp, examples, make_folds(examples, FOLDS, exp.fit.seed)


def child(mode: str, data: Path, epochs: int, cache: str, out: str) -> None:
    """One measured run in this (fresh) process, as terrain evaluate [--ray] [--cache] runs it."""
    from terrain_classifier.learning.crossval import cross_validate
    from terrain_classifier.learning.tasks import RaySettings, TaskCache, ray_session

    started = time.perf_counter()
    ray = RaySettings() if mode == "ray" else None
    store = TaskCache(cache) if cache else None
    with ray_session(ray):  # the bags load as tasks too
        exp, examples, folds = _setup(data, epochs, ray, store)
        loaded = time.perf_counter() - started
        figures, _, run = cross_validate(
            _choices(exp), examples, folds, exp.channels, exp.fit.seed, False, ray=ray, cache=store
        )
    accs = {m: f["accuracy"]["folds"] for m, f in figures.items()}
    wall = time.perf_counter() - started
    write_json(out, {"wall_seconds": wall, "load_seconds": loaded, "folds": accs, "run": run.to_dict()})


def _folds_cached(cache: str) -> int:
    """Fold results in the cache (the bags' steps are cached there too)."""
    n = 0
    for path in Path(cache).glob("*.json"):
        with contextlib.suppress(OSError, ValueError, KeyError):  # one being written
            n += json.loads(path.read_text())["key"]["task"] == "fold"
    return n


def measured(mode: str, data: Path, epochs: int, cache: str = "", kill_at: int = 0) -> dict:
    """Run ``child`` in a new process (group); with ``kill_at``, SIGKILL it once that many results are cached."""
    out = tempfile.mktemp(suffix=".json")
    cmd = [sys.executable, str(HERE), "--child", mode, "--data", str(data), "--epochs", str(epochs), "--out", out]
    cmd += ["--cache", cache] if cache else []
    started = time.perf_counter()
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while proc.poll() is None:
        if kill_at and _folds_cached(cache) >= kill_at:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return {"killed_after_seconds": time.perf_counter() - started, "folds_cached": _folds_cached(cache)}
        time.sleep(0.2)
    if proc.returncode != 0:
        raise RuntimeError(f"{mode} run failed ({proc.returncode}): {' '.join(cmd)}")
    result = json.loads(Path(out).read_text())
    Path(out).unlink()
    result["process_seconds"] = time.perf_counter() - started
    return result


def paper_grid_projection(data: Path, steps: int, paper_steps: int, workers: list[int]) -> dict:
    """Per-row epoch time on ``steps`` steps, scaled to the data, and the grid's wall time on N workers."""
    import torch

    from terrain_classifier.data.datasets import load_steps
    from terrain_classifier.learning.config import experiment_for
    from terrain_classifier.learning.training import fit
    from terrain_classifier.learning.zoo import paper_grid

    torch.set_num_threads(1)  # one worker = one CPU
    exp = experiment_for([data], None, ["fit.max_epochs=1", "fit.val_fraction=0.25"])
    examples = load_steps([data], exp.spec, exp.segmentation, exp.data.label_topic)
    rng = np.random.default_rng(0)
    pick = np.sort(rng.choice(len(examples), size=min(steps, len(examples)), replace=False))
    sub = examples.subset(pick)
    samples_sub = sum(len(x) for x in sub.x)
    # a training fold of a data set of paper_steps steps as long as these
    samples_fold = np.mean([len(x) for x in examples.x]) * paper_steps * (FOLDS_PAPER - 1) / FOLDS_PAPER
    epochs = experiment_for([data], None, []).fit.max_epochs
    rows = {}
    fit(sub, paper_grid(exp)[0].exp, progress=False)  # warm-up: torch's first calls are slow
    for choice in paper_grid(exp):
        t0 = time.perf_counter()
        fit(sub, choice.exp, progress=False)
        epoch_s = time.perf_counter() - t0
        rows[choice.name] = {
            "epoch_seconds_measured": epoch_s,
            "task_seconds": epoch_s * samples_fold / samples_sub * epochs,
        }
        print(f"  {choice.name}: {epoch_s:.1f} s for one epoch of {len(sub)} steps", flush=True)
    tasks = sorted([r["task_seconds"] for r in rows.values()] * (SUBSETS * FOLDS_PAPER), reverse=True)
    walls = {}
    for n in workers:
        load = [0.0] * n
        for t in tasks:  # longest first, each to the least loaded worker
            load[int(np.argmin(load))] += t
        walls[str(n)] = max(load)
    return {
        "steps_timed": len(sub),
        "steps_projected": paper_steps,
        "epochs": epochs,
        "tasks": len(tasks),
        "rows": rows,
        "wall_seconds_on_workers": walls,
    }


FOLDS_PAPER, SUBSETS = 10, 4


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, help="DyRET bags (default: simulated here, seed 0)")
    p.add_argument(
        "--epochs", type=int, default=40, help="max_epochs of the measured grid (default 40: config/train.yaml's)"
    )
    p.add_argument("--grid-steps", type=int, default=24, help="steps the paper-grid rows are timed on (0: skip)")
    p.add_argument(
        "--paper-steps", type=int, default=1728, help="steps of the data the grid is projected to (the shipped model's)"
    )
    p.add_argument("--repeats", type=int, default=3, help="serial/Ray pairs, alternating (default 3; the median ratio)")
    p.add_argument("--json", required=False)
    p.add_argument("--child", choices=["serial", "ray"], help=argparse.SUPPRESS)
    p.add_argument("--cache", default="", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child:
        child(a.child, a.data, a.epochs, a.cache, a.out)
        return
    if not a.json:
        p.error("--json FILE is required")
    with tempfile.TemporaryDirectory() as tmp:
        data = a.data
        if data is None:
            from terrain_classifier.data.simulate import TERRAINS, simulate_dataset

            data = Path(tmp) / "data"
            simulate_dataset(data, list(TERRAINS), [5], trials=16, steps=4, seed=0, progress=False)
        pairs = []
        for r in range(a.repeats):  # serial and Ray alternate: the machine's load shifts under both alike
            serial = measured("serial", data, a.epochs)
            on_ray = measured("ray", data, a.epochs)
            pairs.append((serial, on_ray))
            print(f"repeat {r + 1}: serial {serial['wall_seconds']:.1f} s, ray {on_ray['wall_seconds']:.1f} s "
                  f"({on_ray['wall_seconds'] / serial['wall_seconds']:.2f})", flush=True)  # fmt: skip
        ratios = [r["wall_seconds"] / s["wall_seconds"] for s, r in pairs]
        serial, on_ray = pairs[int(np.argsort(ratios)[len(ratios) // 2])]  # the median pair
        diff = max(abs(x - y) for s, r in pairs for m in s["folds"] for x, y in zip(s["folds"][m], r["folds"][m]))
        cache = str(Path(tmp) / "cache")
        n_tasks = len(on_ray["run"]["tasks"])
        killed = measured("ray", data, a.epochs, cache, kill_at=n_tasks // 2)
        resumed = measured("ray", data, a.epochs, cache)
        done = killed["folds_cached"]
        print(f"resume: killed after {killed['killed_after_seconds']:.1f} s, {done} folds cached; rerun "
              f"{resumed['wall_seconds']:.1f} s, reused {resumed['run']['reused']}", flush=True)  # fmt: skip
        out = {
            "grid": {"models": list(serial["folds"]), "folds": FOLDS, "epochs": a.epochs, "tasks": n_tasks},
            "repeats": [{"serial": s, "ray": r} for s, r in pairs],
            "ray_over_serial_each": ratios,
            "ray_over_serial": float(np.median(ratios)),
            "max_fold_accuracy_difference": diff,
            "killed": killed,
            "resumed": resumed,
            "resumed_over_full_ray": resumed["wall_seconds"] / float(np.median([r["wall_seconds"] for _, r in pairs])),
            "cpus": os.cpu_count(),
        }
        ratio, resume = out["ray_over_serial"], out["resumed_over_full_ray"]
        print(f"ray / serial {ratio:.2f} (target <= 0.6); resumed / full {resume:.2f} (target <= 0.6); "
              f"largest fold-accuracy difference serial vs ray {diff:.2g}", flush=True)  # fmt: skip
        if a.grid_steps:
            print("paper grid, one epoch per row:", flush=True)
            out["paper_grid"] = g = paper_grid_projection(data, a.grid_steps, a.paper_steps, [1, 2, 8, 32, 560])
            print(
                "paper grid on N workers (h): "
                + ", ".join(f"{n}: {s / 3600:.1f}" for n, s in g["wall_seconds_on_workers"].items())
            )
        write_json(a.json, out)


if __name__ == "__main__":
    main()
