"""Online figures measured on this machine: per-sample streaming update (GRU-350, 22 inputs) and
replay speed as a multiple of real time. Prints them and writes JSON.

    python benchmarks/online.py [--json FILE] [--model MODEL]

Not yet measured here (see the issue notes): DDS step latency and the highest sustained input rate.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from terrain_classifier.inputs import dyret_spec
from terrain_classifier.model import NetConfig, TerrainModel, TerrainRNN, load_model
from terrain_classifier.replay import replay_bag
from terrain_classifier.resources import default_model_path
from terrain_classifier.segmentation import SegmentationConfig
from terrain_classifier.simulate import TERRAINS, simulate_walk
from terrain_classifier.streaming import StreamingRNN


def streaming_update_us(n: int = 20000) -> tuple[float, float, float]:
    torch.manual_seed(0)
    spec = dyret_spec()
    net = TerrainRNN(22, 6, NetConfig(cell="gru", hidden=350, fc=100, deltas=False))
    rnn = StreamingRNN(TerrainModel(net, list(TERRAINS), spec, spec.channels, SegmentationConfig()))
    xs = np.random.default_rng(0).normal(size=(n, 22)).astype(np.float32)
    times = np.empty(n)
    for i, x in enumerate(xs):
        t0 = time.perf_counter()
        rnn.update(x)
        times[i] = time.perf_counter() - t0
    cell = torch.nn.GRUCell(22, 350)
    h = torch.zeros(1, 350)
    xt = torch.from_numpy(xs[:, None, :])
    ref = np.empty(n // 4)
    with torch.no_grad():
        for i in range(n // 4):
            t0 = time.perf_counter()
            h = cell(xt[i], h)
            ref[i] = time.perf_counter() - t0
    return 1e6 * float(np.median(times)), 1e6 * float(np.percentile(times, 99)), 1e6 * float(np.median(ref))


def replay_speed(model_path: Path) -> float:
    model = load_model(model_path)
    with tempfile.TemporaryDirectory() as d:
        bag = simulate_walk(Path(d) / "walk", list(TERRAINS), steps=3, speed=5, seed=777)
        t0 = time.perf_counter()
        report = replay_bag(model, bag)
        wall = time.perf_counter() - t0
    span = report.steps[-1]["end"] - report.steps[0]["start"]
    return span / wall


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json")
    p.add_argument("--model", default=None)
    a = p.parse_args()
    torch.set_num_threads(1)
    med, p99, ref = streaming_update_us()
    model = Path(a.model) if a.model else default_model_path()
    out = {
        "streaming_update_us_median": med,
        "streaming_update_us_p99": p99,
        "torch_grucell_us_median": ref,
        "replay_x_realtime": replay_speed(model) if model else None,
    }
    for k, v in out.items():
        print(f"{k}: {v:.1f}" if isinstance(v, float) else f"{k}: {v}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
