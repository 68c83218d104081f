"""The tail the pass/fail benchmarks share (hostile.py, node_signals.py, evaluate_signals.py): their
cases' figures, each with its ``met``, written as JSON with the date, and how many were met."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any


def write_verdicts(path: str | Path, results: dict[str, dict[str, Any]], key: str = "cases") -> None:
    Path(path).write_text(json.dumps({"date": time.strftime("%Y-%m-%d"), key: results}, indent=1))
    print(f"{sum(bool(r.get('met')) for r in results.values())} of {len(results)} met; wrote {path}")
