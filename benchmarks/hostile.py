"""What a hostile file costs: each kind of input that once hung, grew past a gigabyte or ended in a
traceback, handed to the command that reads it; the wall time, the peak memory (the child's maximum
resident set, from wait4) and the one line it printed. Target (issue 49): every one exit 2, within
5 s and 1 GB.

    python benchmarks/hostile.py [--json hostile.json]
"""

from __future__ import annotations

import argparse
import json
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml
from verdicts import write_verdicts  # beside this script

from terrain_classifier.core.modelfile import read_tagged
from terrain_classifier.data.simulate import simulate_dataset
from terrain_classifier.resources import default_model_path

REPO = Path(__file__).resolve().parents[1]
TERRAIN = str(Path(sys.executable).parent / "terrain")
BOMB = "\n".join(
    ["a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    + [f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi")]
)


def _peak_kb(pid: int) -> int:
    """The process's peak resident set so far (VmHWM), 0 once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
    except (OSError, StopIteration, ValueError):
        return 0


def measure(argv: list[str]) -> dict:
    """One run: exit status, wall seconds, peak resident MB (VmHWM read every 5 ms: a fork's rusage
    counts the parent's pages too), the last line of stderr."""
    t = time.perf_counter()
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    peak = [0]

    def watch() -> None:
        while p.poll() is None:
            peak[0] = max(peak[0], _peak_kb(p.pid))
            time.sleep(0.005)

    watcher = threading.Thread(target=watch)
    watcher.start()
    _, err = p.communicate()
    wall = time.perf_counter() - t
    watcher.join()
    lines = err.strip().splitlines()
    return {"exit": p.returncode, "wall_s": round(wall, 2), "peak_mb": round(peak[0] / 1024, 1),
            "lines": len(lines), "line": (lines[-1] if lines else "")[:160]}  # fmt: skip


def cases(root: Path) -> dict[str, list[str]]:
    data = root / "data"
    simulate_dataset(data, ["grass", "sand"], [5], trials=2, steps=3, seed=4, progress=False)
    bag = str(data / "grass_s5_t00")
    files = {
        "alias bomb": BOMB,
        "100,000 '['": "[" * 100_000,
        "an alias inside its anchor": "a: &x [1, *x]\n",
        "a table of 300,000 rows (13 MB)": "terrains:\n"
        + "".join(f"  t{i:06d}: {{friction: 0.5, speed_limit: 0.4}}\n" for i in range(300_000)),
    }
    out: dict[str, list[str]] = {}
    for kind, text in files.items():
        p = root / f"{len(out)}.yaml"
        p.write_text(text)
        out[f"{kind}: replay --properties"] = [TERRAIN, "replay", bag, "--properties", str(p)]
        out[f"{kind}: info (robot file or config)"] = [TERRAIN, "info", str(p)]
    model = default_model_path()
    if model is not None:
        meta, tensors, _ = read_tagged(model, "model", "terrain_classifier.model")
        from safetensors.numpy import save_file

        text = json.dumps(meta)[:-1] + ', "deep": ' + "[" * 5000 + "]" * 5000 + "}"
        deep = root / "deep.safetensors"
        save_file(tensors, str(deep), metadata={"format": meta["format"], "format_version": "2", "metadata": text})
        out["model metadata 5,000 deep: info"] = [TERRAIN, "info", str(deep)]
        raw = model.read_bytes()
        n = struct.unpack("<Q", raw[:8])[0]
        head = raw[8 : 8 + n].decode().rstrip()
        name = next(k for k in json.loads(head) if k != "__metadata__")
        twice = head[:-1] + f',"{name}":' + json.dumps(json.loads(head)[name]) + "}"
        dup = root / "twice.safetensors"
        dup.write_bytes(struct.pack("<Q", len(twice)) + twice.encode() + raw[8 + n :])
        out["a tensor given twice in the header: info"] = [TERRAIN, "info", str(dup)]
    robot = yaml.safe_load((REPO / "config" / "robots" / "dyret.yaml").read_text())
    (root / "logs" / "grass").mkdir(parents=True)
    (root / "logs" / "grass" / "a.csv").write_text("t,x\n" + "1" * (64 << 20))  # one line of 64 MB
    (root / "robot.yaml").write_text(yaml.safe_dump(robot))
    channels = [c for source in robot["sources"] for c in source["channels"]]
    cols = {"time": "t", "channels": dict.fromkeys(channels, "x"), "label": {"folder": True}}
    (root / "columns.yaml").write_text(yaml.safe_dump(cols))
    out["a CSV of one 64 MB line: import csv"] = [
        TERRAIN, "import", "csv", str(root / "logs"), "--robot", str(root / "robot.yaml"),
        "--columns", str(root / "columns.yaml"), "--out", str(root / "imported"),
    ]  # fmt: skip
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", default="hostile.json")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        results = {}
        for kind, argv in cases(Path(tmp)).items():
            results[kind] = r = measure(argv)
            met = r["exit"] == 2 and r["lines"] == 1 and r["wall_s"] <= 5 and r["peak_mb"] <= 1024
            r["met"] = met
            print(f"{kind:55s} exit {r['exit']}  {r['wall_s']:5.2f} s  {r['peak_mb']:7.1f} MB  "
                  f"{'met' if met else 'NOT MET'}  {r['line'][:90]}")  # fmt: skip
    write_verdicts(args.json, results)


if __name__ == "__main__":
    main()
