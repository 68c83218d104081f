"""Disk size of the robot's install (requirements-runtime.txt) against the full one (requirements.txt),
each in a fresh venv made by this script in one run; prints the figures and writes JSON.

    python benchmarks/install_size.py [--json FILE] [--keep DIR]

Both venvs get the package itself (``pip install --no-deps .``). The runtime venv then replays a
simulated walk with the shipped model and imports the node, to show that what it holds is enough.
Sizes are allocated disk blocks (``du``), pip's cache excluded.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from terrain_classifier.files import write_json

ROOT = Path(__file__).resolve().parents[1]
REPLAY = """
import json, sys, tempfile
from pathlib import Path
from terrain_classifier.cli import main
import terrain_classifier.ros.node  # the node's modules import
d = Path(tempfile.mkdtemp())
assert main(["simulate", "--walk", "--out", str(d / "walk"), "--steps", "2", "--speeds", "5", "--seed", "3"]) == 0
assert main(["replay", str(d / "walk"), "--json", str(d / "r.json")]) == 0
print("ACCURACY", json.loads((d / "r.json").read_text())["accuracy"], "torch" in sys.modules)
"""


def disk_bytes(path: Path) -> int:
    total = 0
    for folder, _, files in os.walk(path):
        for f in files:
            st = os.lstat(os.path.join(folder, f))
            total += st.st_blocks * 512
    return total


def make_venv(path: Path, requirements: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
    pip = [str(path / "bin" / "python"), "-m", "pip", "install", "--quiet", "--no-cache-dir"]
    subprocess.run([*pip, "-r", str(ROOT / requirements)], check=True)
    subprocess.run([*pip, "--no-deps", str(ROOT)], check=True, cwd=ROOT)
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json")
    p.add_argument("--keep", help="make the venvs here and keep them (default: a temporary folder)")
    a = p.parse_args()
    base = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="install_size_"))
    out: dict[str, object] = {}
    for name, req in (("runtime", "requirements-runtime.txt"), ("full", "requirements.txt")):
        venv = base / name
        out[f"{name}_install_s"] = make_venv(venv, req)
        out[f"{name}_mb"] = disk_bytes(venv) / 2**20
    run = subprocess.run(
        [str(base / "runtime" / "bin" / "python"), "-c", REPLAY], capture_output=True, text=True, cwd=base, check=False
    )
    line = [x for x in run.stdout.splitlines() if x.startswith("ACCURACY")]
    if run.returncode != 0 or not line:
        raise SystemExit(f"the runtime venv could not replay: {run.stderr[-2000:]}")
    _, accuracy, torch_loaded = line[-1].split()
    out["runtime_replay_accuracy"] = float(accuracy)
    out["runtime_replay_imported_torch"] = torch_loaded == "True"
    out["full_to_runtime_ratio"] = float(out["full_mb"]) / float(out["runtime_mb"])  # type: ignore[arg-type]
    for k, v in out.items():
        print(f"{k}: {v:.2f}" if isinstance(v, float) else f"{k}: {v}")
    if a.json:
        write_json(a.json, out)
    if not a.keep:
        subprocess.run(["rm", "-rf", str(base)], check=False)


if __name__ == "__main__":
    main()
