"""Ctrl-C during each model of ``terrain evaluate --baselines``: for the RNN and every baseline, an
evaluation of that model alone with a task cache, SIGINT once its first fold is done (the estimate
line says so: its second fold is running), then the same command again. Measured: seconds from the
signal to the exit, the exit status (130), a traceback or not, and whether the rerun took the
finished fold from the cache. Target (issue 48): every one within 2 s, resumed from the cache.

    python benchmarks/evaluate_signals.py --data SIM [--json evaluate_signals.json]
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from verdicts import write_verdicts  # beside this script

from terrain_classifier.learning.zoo import BASELINES

TERRAIN = str(Path(sys.executable).parent / "terrain")


def one(data: str, model: str, cache: Path) -> dict:
    argv = [TERRAIN, "evaluate", data, "--models", model, "--cache", str(cache)]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stderr is not None and p.stdout is not None
    lines: list[str] = []
    first = threading.Event()

    def read() -> None:
        buf = ""
        assert p.stderr is not None
        while chunk := p.stderr.read(1):  # tqdm redraws with \r: read by character
            buf += chunk
            if chunk in "\r\n":
                lines.append(buf)
                if " fold 1 took" in buf:  # the RNN's tasks are named by its cell and size (gru48)
                    first.set()
                buf = ""
        lines.append(buf)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    if not first.wait(600):
        p.kill()
        return {"error": "no first fold in 600 s", "stderr": "".join(lines)[-500:]}
    t = time.perf_counter()
    p.send_signal(signal.SIGINT)
    p.wait(60)
    stop_s = time.perf_counter() - t
    reader.join(5)
    err = "".join(lines)
    again = subprocess.run(argv, capture_output=True, text=True, check=False)  # the same command
    return {
        "stop_s": round(stop_s, 3),
        "exit": p.returncode,
        "traceback": "Traceback" in err,
        "last_line": err.strip().splitlines()[-1][-80:] if err.strip() else "",
        "rerun_exit": again.returncode,
        "resumed_from_cache": "from the cache)" in again.stderr,
        "met": stop_s <= 2.0
        and p.returncode == 130
        and "Traceback" not in err
        and again.returncode == 0
        and "from the cache)" in again.stderr,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--models", default=",".join(("rnn", *BASELINES)), help="comma-separated (default: all)")
    ap.add_argument("--json", default="evaluate_signals.json")
    args = ap.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for model in args.models.split(","):
            results[model] = r = one(args.data, model, Path(tmp) / model)
            print(f"{model:12s} " + ", ".join(f"{k} {v}" for k, v in r.items()), flush=True)
    write_verdicts(args.json, results, "models")


if __name__ == "__main__":
    main()
