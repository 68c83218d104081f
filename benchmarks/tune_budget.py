"""Does ``terrain tune --budget`` hold? One study on DATA under a budget: the wall time of the whole
command (start-up and loading included), the trial time tune itself estimates from its first fold,
and the trials' states. Target (issue 48): with a budget of 60 s on a set where one trial takes about
30 s, the command ends within 90 s (a running trial is cut before its next fold).

    python benchmarks/tune_budget.py --data SIM [--budget 60] [--json tune_budget.json] [--set K=V ...]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TERRAIN = str(Path(sys.executable).parent / "terrain")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--budget", type=float, default=60.0)
    ap.add_argument("--set", action="append", default=[], help="config overrides passed on to tune")
    ap.add_argument("--json", default="tune_budget.json")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        argv = [TERRAIN, "tune", args.data, "--budget", f"{args.budget:g}s", "--out", str(Path(tmp) / "mine.yaml")]
        for s in args.set:
            argv += ["--set", s]
        t = time.perf_counter()
        p = subprocess.run(argv, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t
    fold = re.search(r"a fold took ([\d.]+) (s|min)", p.stderr)
    fold_s = float(fold.group(1)) * (60 if fold.group(2) == "min" else 1) if fold else None
    study = re.search(r"(\d+) trials \((\d+) complete, (\d+) pruned, (\d+) failed\)", p.stdout)
    trial = re.search(r"a trial of \d+ folds about ([\d.]+) (s|min)", p.stderr)
    trial_s = float(trial.group(1)) * (60 if trial.group(2) == "min" else 1) if trial else None
    result = {
        "date": time.strftime("%Y-%m-%d"),
        "budget_s": args.budget,
        "wall_s": round(wall, 1),
        "exit": p.returncode,
        "first_fold_s": fold_s,
        "trial_s_estimated": trial_s,
        "trials": dict(zip(("all", "complete", "pruned", "failed"), map(int, study.groups()))) if study else None,
        "overrun_s": round(wall - args.budget, 1),
    }
    result["met"] = p.returncode == 0 and wall <= args.budget * 1.5
    print(f"budget {args.budget:g} s: ended after {wall:.1f} s (exit {p.returncode}), "
          f"overrun {wall - args.budget:+.1f} s; "
          f"first fold {fold_s} s, a trial about {trial_s} s; trials {result['trials']}; "
          f"{'met' if result['met'] else 'NOT MET'} (at most {1.5 * args.budget:g} s)")  # fmt: skip
    if p.returncode != 0:
        print(p.stderr[-2000:])
    Path(args.json).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
