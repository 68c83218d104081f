"""Degraded mode on simulated walks the model never saw: each foot, and the IMU, silent from 10 s
into the walk to its end; then messages lost in short bursts (best-effort transport on a loaded
machine); prints the figures and writes JSON.

    python benchmarks/degraded.py [--model MODEL] [--seeds 11,12,13,14,15,16] [--json FILE]

Each walk (``terrain simulate --walk --steps 4 --speeds 5 --seed S``: six terrains, 24 steps) is
replayed through the node's pipeline (``terrain replay``'s code) as recorded and with one source's
messages removed. Figures per silent source: steps walked (the walk's ground-truth steps), steps
published, accuracy, and steps and accuracy per model that classified them (primary, a fallback
of the model file, or none). ``bursts_imu`` loses bursts of 5-45 consecutive IMU messages (0.05-0.45 s,
under the fusion's 0.5 s wait, so no fallback clock stands in), about one burst per 4 s (one DyRET
step); ``bursts_all`` does the same to every source independently; ``stall_all`` loses every source at
once for 0.5-1.0 s (beyond the hold), about once per 8 s: a reader stalled past its queue.
Seeded: the same bursts each run.
"""

from __future__ import annotations

import argparse
import random
import tempfile
import time
from pathlib import Path
from typing import Any

from terrain_classifier.core.modelfile import load_model_file
from terrain_classifier.data.bags import copy_bag, read_label_track
from terrain_classifier.data.simulate import TERRAINS, simulate_walk
from terrain_classifier.files import write_json
from terrain_classifier.replay import replay
from terrain_classifier.resources import default_model_path

SOURCES = {
    "none": None,
    "fl": "/dyret/sensor/contact/fl",
    "fr": "/dyret/sensor/contact/fr",
    "br": "/dyret/sensor/contact/br",
    "bl": "/dyret/sensor/contact/bl",
    "imu": "/dyret/sensor/imu",
}
SILENT_FROM_S = 10.0  # of the walk's log time
BURSTS = {"bursts_imu": ("/dyret/sensor/imu",), "bursts_all": tuple(t for t in SOURCES.values() if t)}
BURST_START_P = 1 / 400  # per message: about one burst per 4 s at 100 Hz
BURST_LEN = (5, 45)  # messages
STALL_EVERY_S, STALL_S = 8.0, (0.5, 1.0)  # stall_all: every source at once, beyond the 0.5 s hold


def stall_filter(seed: int):
    """A ``copy_bag`` filter that loses every source's messages at once for 0.5-1.0 s, about once per
    8 s (a reader stalled past its queue: what the soak saw on a loaded machine), seeded."""
    rng = random.Random(f"stall:{seed}")
    until = [-1.0]
    next_at = [None]

    def keep(_topic: str, ts: float) -> bool:
        if next_at[0] is None:
            next_at[0] = ts + rng.expovariate(1 / STALL_EVERY_S)
        if ts >= next_at[0]:
            until[0] = ts + rng.uniform(*STALL_S)
            next_at[0] = until[0] + rng.expovariate(1 / STALL_EVERY_S)
        return ts >= until[0]

    return keep


def burst_filter(topics: tuple[str, ...], seed: int):
    """A ``copy_bag`` filter that loses bursts of consecutive messages on ``topics``, each topic on
    its own seeded stream."""
    rngs = {t: random.Random(f"{seed}:{t}") for t in topics}
    left = dict.fromkeys(topics, 0)

    def keep(topic: str, _ts: float) -> bool:
        if topic not in rngs:
            return True
        if left[topic] == 0 and rngs[topic].random() < BURST_START_P:
            left[topic] = rngs[topic].randint(*BURST_LEN)
        if left[topic]:
            left[topic] -= 1
            return False
        return True

    return keep


def lossy(walks: list[Path], folder: Path, name: str, make_filter: Any) -> list[Path]:
    """Copies of the walks with the messages ``make_filter(walk seed)`` loses left out."""
    bags = []
    for w in walks:
        cut = folder / f"{w.name}_{name}"
        copy_bag(w, cut, make_filter(int(w.name[1:])))
        bags.append(cut)
    return bags


def figures(model: Any, bags: list[Path], walked: int) -> dict[str, Any]:
    report = replay(model, bags)
    return {
        "steps_walked": walked,
        "steps_published": len(report.steps),
        "accuracy": report.accuracy,
        "by_model": report.by_model(),
        "skipped": report.skipped,
        "dropped": report.dropped,
        "held": report.held,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=None)
    p.add_argument("--seeds", default="11,12,13,14,15,16")
    p.add_argument("--json")
    a = p.parse_args()
    path = a.model or default_model_path()
    model = load_model_file(path)
    started = time.monotonic()
    out: dict[str, Any] = {"model": str(path), "fallbacks": [f.name for f in model.fallbacks]}
    with tempfile.TemporaryDirectory() as d:
        walks = [simulate_walk(Path(d) / f"w{s}", list(TERRAINS), 4, speed=5, seed=int(s)) for s in a.seeds.split(",")]
        walked = 0
        for w in walks:
            track = read_label_track(w)
            assert track is not None
            walked += len(track)
        for name, topic in SOURCES.items():
            bags = []
            for w in walks:
                if topic is None:
                    bags.append(w)
                    continue
                cut = Path(d) / f"{w.name}_{name}"
                first = [0.0]

                def keep(t: str, ts: float, topic: str = topic, first: list[float] = first) -> bool:
                    first[0] = first[0] or ts
                    return not (t == topic and ts - first[0] >= SILENT_FROM_S)

                copy_bag(w, cut, keep)
                bags.append(cut)
            out[f"silent_{name}"] = figures(model, bags, walked)
        for name, topics in BURSTS.items():
            bags = lossy(walks, Path(d), name, lambda seed, t=topics: burst_filter(t, seed))
            out[name] = figures(model, bags, walked)
        out["stall_all"] = figures(model, lossy(walks, Path(d), "stall", stall_filter), walked)
    out["seconds"] = time.monotonic() - started
    for key, value in out.items():
        print(f"{key}: {value}")
    if a.json:
        write_json(a.json, out)


if __name__ == "__main__":
    main()
