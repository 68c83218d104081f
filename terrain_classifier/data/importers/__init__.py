"""Public datasets to rosbag2: one bag per run plus labels.yaml, so everything downstream reads bags.

- ``qcat``: the paper's DyRET dataset (CSV per terrain and speed), to the DyRET topics;
- ``vulpi`` and ``borealtc``: Husky UGV runs (IMU and wheel service CSV per run), to /imu/data
  (sensor_msgs/Imu, no orientation) and /wheels (sensor_msgs/JointState velocity and effort), as
  robot ``husky`` or ``husky_borealtc`` (the two datasets' rates).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


class ImportFormatError(ValueError):
    """A source file that does not have the expected layout, with what was expected and found."""


def _key(name: str) -> str:
    return "".join(name.split())  # column names match with all spaces removed


def separator_hint(head: list[str]) -> str:
    """A hint for a header read as one column: a file separated by ';' or tabs, not commas."""
    seps = [sep for sep in (";", "\t", "|") if len(head) == 1 and sep in head[0]]
    return f" (the header is one column holding {seps[0]!r}: columns must be separated by ',')" if seps else ""


def read_columns(path: Path, expected: list[str]) -> dict[str, np.ndarray]:
    """The named columns of a CSV file as float arrays (names matched with spaces removed)."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:  # -sig: a spreadsheet's byte-order mark
            reader = csv.reader(f)
            head = next(reader, None)
            if head is None:
                raise ImportFormatError(f"{path}: empty file; expected columns {expected}")
            names = [h.strip() for h in head]
            keys = [_key(h) for h in head]
            missing = [c for c in expected if _key(c) not in keys]
            if missing:
                raise ImportFormatError(
                    f"{path}: missing columns {missing}; expected {expected}, found {names}{separator_hint(names)}"
                )
            idx = [keys.index(_key(c)) for c in expected]
            rows = []
            for line_no, row in enumerate(reader, start=2):
                if not row or all(not v.strip() for v in row):
                    continue
                if len(row) <= max(idx):  # a truncated row (a log cut off mid-write)
                    raise ImportFormatError(
                        f"{path}:{line_no}: {len(row)} cells where the header has {len(head)} columns"
                    )
                try:
                    rows.append([float(row[i]) for i in idx])
                except ValueError as e:
                    raise ImportFormatError(f"{path}:{line_no}: cannot read a number ({e})") from e
    except UnicodeDecodeError as e:
        raise ImportFormatError(f"{path}: not a text CSV file ({e})") from e
    data = np.array(rows, dtype=np.float64).reshape(-1, len(expected))
    return {c: data[:, k] for k, c in enumerate(expected)}
