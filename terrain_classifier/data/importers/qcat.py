"""QCAT (the paper's DyRET dataset, CSIRO DAP) CSV -> one DyRET bag per trial.

Per terrain t (0 concrete, 1 grass, 2 gravel, 3 mulch, 4 dirt, 5 sand) and speed s (1..6):
``{t}_{s}_legSensors_imu.csv`` (``time (ms)``, ``eval_id``, ``ang_vel_x/y/z``, ``lin_acc_x/y/z``,
``ori_x/y/z/w``) and ``{t}_{s}_legSensors_raw.csv`` (``time (ms)``, ``eval_id``, ``FL_x (N)`` ...
``BL_z (N)``). ``eval_id`` is the trial. Each trial becomes a bag on the DyRET topics (the IMU on
/dyret/sensor/imu, each foot on /dyret/sensor/contact/<foot>), with the dataset's cut into 8 equal
steps on the ground-truth topic, and labels.yaml names each bag's terrain.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from ...core.robots import robot_spec
from ...files import staged_folder
from ..bags import (
    GROUND_TRUTH_TOPIC,
    BagWriter,
    header,
    imu_msg,
    labels_to_keep,
    refuse_taken_names,
    wrench_msg,
    write_labels_file,
)
from ..simulate import DYRET_FEET, TERRAINS
from . import ImportFormatError, read_columns

IMU_COLUMNS = [
    "time (ms)",
    "eval_id",
    "ang_vel_x",
    "ang_vel_y",
    "ang_vel_z",
    "lin_acc_x",
    "lin_acc_y",
    "lin_acc_z",
    "ori_x",
    "ori_y",
    "ori_z",
    "ori_w",
]
FORCE_COLUMNS = ["time (ms)", "eval_id"] + [f"{f.upper()}_{a} (N)" for f in DYRET_FEET for a in "xyz"]
STEPS_PER_TRIAL = 8
T0 = 1000.0
_NAME = re.compile(r"^(\d+)_(\d+)_legSensors_imu\.csv$")


def find_pairs(src: Path) -> list[tuple[int, int, Path, Path]]:
    pairs = []
    for p in sorted(src.glob("*_legSensors_imu.csv")):
        m = _NAME.match(p.name)
        if not m:
            continue
        t, s = int(m.group(1)), int(m.group(2))
        if not 0 <= t < len(TERRAINS):
            raise ImportFormatError(f"{p}: terrain index {t} is not 0..{len(TERRAINS) - 1}")
        raw = p.with_name(f"{t}_{s}_legSensors_raw.csv")
        if not raw.is_file():
            raise ImportFormatError(f"{p}: no matching force file {raw.name}")
        pairs.append((t, s, p, raw))
    if not pairs:
        raise ImportFormatError(f"{src}: no {{t}}_{{s}}_legSensors_imu.csv files (the QCAT layout)")
    return pairs


def import_qcat(src: str | Path, out: str | Path, storage: str = "mcap") -> list[Path]:
    src, out = Path(src), Path(out)
    if not src.is_dir():
        raise FileNotFoundError(f"{src}: no such folder")
    # read every file before writing anything: a bad file stops the import with nothing half-done
    tables = [(t, s, raw_csv, imu_csv, read_columns(imu_csv, IMU_COLUMNS), read_columns(raw_csv, FORCE_COLUMNS))
              for t, s, imu_csv, raw_csv in find_pairs(src)]  # fmt: skip
    names = []  # every bag's name, and every trial's force rows, checked before the first bag is written
    for t, s, raw_csv, imu_csv, imu, force in tables:
        for trial in np.unique(imu["eval_id"]).astype(int):
            if not (force["eval_id"] == trial).any():
                raise ImportFormatError(f"{raw_csv}: no rows for eval_id {trial}, which {imu_csv.name} has")
            names.append(f"{TERRAINS[t]}_s{s}_t{trial:02d}")
    refuse_taken_names(out, names, "import into another --out")
    keep = labels_to_keep(out, "dyret")
    with staged_folder(out) as stage:
        labels = _write_bags(tables, stage, storage)
        write_labels_file(stage, {**keep, **labels}, robot="dyret")
    return [out / name for name in labels]


def _write_bags(tables: list[tuple[Any, ...]], out: Path, storage: str) -> dict[str, str]:
    """A bag per trial under ``out``; each bag's terrain."""
    labels: dict[str, str] = {}
    for t, s, raw_csv, imu_csv, imu, force in tables:
        terrain = TERRAINS[t]
        for trial in np.unique(imu["eval_id"]).astype(int):
            mi, mf = imu["eval_id"] == trial, force["eval_id"] == trial
            if not mf.any():
                raise ImportFormatError(f"{raw_csv}: no rows for eval_id {trial}, which {imu_csv.name} has")
            start = min(imu["time (ms)"][mi].min(), force["time (ms)"][mf].min())
            ti = T0 + (imu["time (ms)"][mi] - start) / 1000.0
            tf = T0 + (force["time (ms)"][mf] - start) / 1000.0
            name = f"{terrain}_s{s}_t{trial:02d}"
            dyret = robot_spec("dyret")  # the topics
            with BagWriter(out / name, storage) as bag:
                gyro = np.stack([imu[f"ang_vel_{a}"][mi] for a in "xyz"], 1)
                acc = np.stack([imu[f"lin_acc_{a}"][mi] for a in "xyz"], 1)
                ori = np.stack([imu[f"ori_{a}"][mi] for a in "xyzw"], 1)
                for k, tt in enumerate(ti):
                    bag.add(dyret.source("imu").topic, tt, imu_msg(float(tt), ori[k], gyro[k], acc[k]))
                for foot in DYRET_FEET:
                    xyz = np.stack([force[f"{foot.upper()}_{a} (N)"][mf] for a in "xyz"], 1)
                    for k, tt in enumerate(tf):
                        bag.add(dyret.source(foot).topic, tt, wrench_msg(float(tt), xyz[k], f"{foot}_foot"))
                t_end = max(ti.max(), tf.max())
                for b in np.linspace(T0, t_end, STEPS_PER_TRIAL + 1)[:-1]:
                    bag.add(GROUND_TRUTH_TOPIC, float(b), header(float(b), terrain))
            labels[name] = terrain
    return labels
