"""``make demo``: a simulated walk across the six terrains, played over DDS to classifier_node.

Prints each step as the node publishes it and ends with ``accuracy X.XXX over N steps``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from ..data.bags import read_label_track
from ..data.simulate import TERRAINS, simulate_walk
from ..resources import default_model_path
from .live import run_live


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="terrain-demo", description=__doc__)
    p.add_argument("--out", default="out/demo", help="work folder (the walk bag is written here)")
    p.add_argument("--model", help="model file (default: the shipped model)")
    p.add_argument("--steps", type=int, default=8, help="steps per terrain (48 in all: a figure within a few points)")
    p.add_argument("--rate", type=float, default=8.0, help="playback speed factor")
    p.add_argument("--seed", type=int, default=2026, help="simulation seed (not used to train the shipped model)")
    args = p.parse_args(argv)
    model = args.model or default_model_path()
    if model is None:
        print("demo: no shipped model found in models/", file=sys.stderr)
        return 2
    out = Path(args.out)
    bag = out / "walk"
    shutil.rmtree(bag, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    simulate_walk(bag, list(TERRAINS), args.steps, speed=5, seed=args.seed)
    track = read_label_track(bag)
    assert track is not None
    print(
        f"simulated {bag}: {len(TERRAINS)} terrains x {args.steps} steps; node model {model}; playing at {args.rate}x"
    )
    print(f"{'start':>10} {'end':>10} {'truth':>9} {'published':>10} {'p':>6}")

    def show(r: dict) -> None:
        truth = track.for_step(r["start"], r["end"])
        mark = "" if truth == r["label"] else "  <- wrong"
        print(
            f"{r['start']:10.3f} {r['end']:10.3f} {truth:>9} {r['label']:>10} {r['probability']:6.3f}{mark}", flush=True
        )

    results, log = run_live(bag, model, rate=args.rate, on_result=show)
    if not results:
        print("demo: the node published nothing; its log:\n" + "\n".join(log), file=sys.stderr)
        return 1
    correct = sum(track.for_step(r["start"], r["end"]) == r["label"] for r in results)
    print(f"({time.monotonic() - t0:.0f} s)")
    print(f"accuracy {correct / len(results):.3f} over {len(results)} steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
