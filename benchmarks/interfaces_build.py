"""How long terrain_classifier_msgs takes to build: ``colcon build`` of the messages package alone
into a fresh workspace (rosidl generation, the C and C++ type supports, the Python module), from the
Jazzy wheels in this venv, ``--repeats`` times; and ``tools/build_msgs.py`` (what ``make`` runs) once.

    python benchmarks/interfaces_build.py [--repeats 3] [--json FILE]

The target (the ROS-integration issue): the interfaces build in at most 60 s on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def colcon_seconds(ws: Path) -> float:
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent))
    if colcon is None:
        raise SystemExit("interfaces_build: colcon is not installed (requirements.txt)")
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix, CMAKE_PREFIX_PATH=sys.prefix)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    cmd = [colcon, "build", "--base-paths", str(ROOT / "terrain_classifier_msgs"), "--build-base", str(ws / "build"),
           "--install-base", str(ws / "install"), "--cmake-args", "-DBUILD_TESTING=OFF",
           f"-DPython3_EXECUTABLE={sys.executable}"]  # fmt: skip
    t0 = time.monotonic()
    done = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True)
    took = time.monotonic() - t0
    if done.returncode != 0:
        raise SystemExit(f"interfaces_build: colcon build failed:\n{done.stdout[-3000:]}{done.stderr[-3000:]}")
    return took


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    runs = []
    for i in range(args.repeats):
        with tempfile.TemporaryDirectory(prefix="msgs-ws-") as tmp:
            runs.append(colcon_seconds(Path(tmp)))
        print(f"colcon build terrain_classifier_msgs, run {i + 1}: {runs[-1]:.1f} s", flush=True)
    t0 = time.monotonic()
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "build_msgs.py")], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"interfaces_build: tools/build_msgs.py failed:\n{done.stderr[-3000:]}")
    make_s = time.monotonic() - t0
    result = {"colcon_s": runs, "colcon_median_s": statistics.median(runs), "build_msgs_s": make_s,
              "cores": os.cpu_count(), "target_s": 60.0}  # fmt: skip
    print(f"median {result['colcon_median_s']:.1f} s (colcon, {args.repeats} runs); tools/build_msgs.py {make_s:.1f} s;"
          f" target <= 60 s on {os.cpu_count()} cores")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
