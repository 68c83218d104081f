"""Vulpi and BorealTC (Husky UGV): CLASS/imu_N.csv + CLASS/pro_N.csv per run -> one bag per run.

IMU (time, wx, wy, wz, ax, ay, az) -> sensor_msgs/Imu on /imu/data with no orientation
(orientation_covariance[0] = -1); wheel service (time, velL, velR, curL, curR, in any column order)
-> sensor_msgs/JointState on /wheels (name [left, right], velocity, effort = motor current).
Times are seconds from the start of the run; stamps are written from ``t0`` (rosbag2 log times
must be positive). Labels: the class folder name in lower case; a MIXED folder (BorealTC's runs
across several terrains, which its own protocol leaves out) has no one label and is skipped.

The two datasets' Huskies record at other rates (Vulpi: IMU 50 Hz, wheels 15 Hz, robot ``husky``;
BorealTC: 100 Hz and 6.5 Hz, robot ``husky_borealtc``), so every run's rates are measured and must
be its robot file's (within core/fusion.py's 20 %), else nothing is written: the rates are what a model's features
assume.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ...core.fusion import RATE_TOLERANCE  # as the loaders' and the node's `another rate` check
from ...core.inputs import InputSpec
from ...core.robots import robot_spec
from ...files import staged_folder
from ..bags import BagWriter, imu_msg, joint_state_msg, labels_to_keep, refuse_taken_names, write_labels_file
from . import ImportFormatError, read_columns

IMU_COLUMNS = ["time", "wx", "wy", "wz", "ax", "ay", "az"]
WHEEL_COLUMNS = ["time", "velL", "velR", "curL", "curR"]
T0 = 1000.0
DATASET_ROBOTS = {"vulpi": "husky", "borealtc": "husky_borealtc"}  # the robot file of each dataset's Husky
MIXED = "MIXED"  # a folder of runs across several terrains: no one label


def find_runs(src: Path, skipped: list[str] | None = None) -> list[tuple[str, str, Path, Path]]:
    """(class, run id, imu csv, wheel csv) for every run under ``src``; a MIXED folder's runs are
    left out, said in ``skipped``."""
    runs = []
    for cls in sorted(p for p in src.iterdir() if p.is_dir()):
        if cls.name.upper() == MIXED:
            if skipped is not None:
                n = len(list(cls.glob("imu_*.csv")))
                skipped.append(
                    f"{cls}: {n} run{'s' * (n != 1)} across several terrains (no one label to train on), not imported"
                )
            continue
        for imu in sorted(cls.glob("imu_*.csv"), key=lambda p: int(re.sub(r"\D", "", p.stem) or 0)):
            run = imu.stem[len("imu_") :]
            pro = cls / f"pro_{run}.csv"
            if not pro.is_file():
                raise ImportFormatError(f"{imu}: no matching wheel file {pro.name}")
            runs.append((cls.name, run, imu, pro))
    if not runs:
        raise ImportFormatError(f"{src}: no CLASS/imu_N.csv files found (expected the Vulpi/BorealTC layout)")
    return runs


def measured_rate(path: Path, times: np.ndarray) -> float:
    """A CSV's rate in Hz from the median interval of its time column."""
    steps = np.diff(times)
    if len(steps) == 0:
        raise ImportFormatError(
            f"{path}: {len(times)} row{'s' * (len(times) != 1)}: no rate can be read from fewer than two"
        )
    if not np.median(steps) > 0:
        raise ImportFormatError(f"{path}: its time column does not increase (no rate can be read from it)")
    return float(1.0 / np.median(steps))


def robot_rates(robot: str) -> tuple[float, float]:
    """A wheeled robot file's IMU (clock) and wheel rates in Hz."""
    spec = robot_spec(robot)
    return spec.sample_rate_hz, spec.source("wheels").rate_hz or spec.sample_rate_hz


def check_rates(imu_csv: Path, pro_csv: Path, imu_hz: float, wheel_hz: float, robot: str) -> None:
    """Refuse a run whose IMU or wheel rate is not its robot file's, naming the dataset it fits."""
    want = robot_rates(robot)

    def fits(rates: tuple[float, float]) -> bool:
        return all(abs(got / w - 1.0) <= RATE_TOLERANCE for got, w in zip((imu_hz, wheel_hz), rates))

    if fits(want):
        return
    dataset = next((d for d, r in DATASET_ROBOTS.items() if r != robot and fits(robot_rates(r))), None)
    hint = f": {dataset}'s rates; import it with `terrain import {dataset}`" if dataset else ""
    raise ImportFormatError(
        f"{imu_csv}: the IMU at {imu_hz:.3g} Hz and the wheels ({pro_csv.name}) at {wheel_hz:.3g} Hz, "
        f"not robot {robot}'s {want[0]:g} and {want[1]:g} Hz{hint} "
        "(or `terrain import csv` with a robot file of these rates)"
    )


def import_wheeled(
    src: str | Path, out: str | Path, storage: str = "mcap", robot: str = "husky", skipped: list[str] | None = None
) -> list[Path]:
    """Every run under ``src`` as a bag of ``robot`` (its topics; its rates checked); runs not imported
    are said in ``skipped``."""
    src, out = Path(src), Path(out)
    if not src.is_dir():
        raise FileNotFoundError(f"{src}: no such folder")
    # read every file before writing anything: a bad file stops the import with nothing half-done
    runs = []
    for cls, run, imu_csv, pro_csv in find_runs(src, skipped):
        imu, pro = read_columns(imu_csv, IMU_COLUMNS), read_columns(pro_csv, WHEEL_COLUMNS)
        rates = measured_rate(imu_csv, imu["time"]), measured_rate(pro_csv, pro["time"])
        check_rates(imu_csv, pro_csv, *rates, robot)
        runs.append((cls, run, imu, pro))
    refuse_taken_names(out, [f"{cls.lower()}_{run}" for cls, run, _, _ in runs], "import into another --out")
    labels: dict[str, str] = {}
    husky = robot_spec(robot)  # the topics
    keep = labels_to_keep(out, robot)
    with staged_folder(out) as stage:
        for cls, run, imu, pro in runs:
            name = f"{cls.lower()}_{run}"
            _write_run(stage / name, imu, pro, husky, storage)
            labels[name] = cls.lower()
        write_labels_file(stage, {**keep, **labels}, robot=robot)
    return [out / name for name in labels]


def _write_run(
    path: Path, imu: dict[str, np.ndarray], pro: dict[str, np.ndarray], husky: InputSpec, storage: str
) -> None:
    with BagWriter(path, storage) as bag:
        gyro = np.stack([imu["wx"], imu["wy"], imu["wz"]], 1)
        acc = np.stack([imu["ax"], imu["ay"], imu["az"]], 1)
        for t, g, a in zip(imu["time"], gyro, acc):
            bag.add(husky.source("imu").topic, T0 + t, imu_msg(T0 + float(t), None, g, a))
        for t, vl, vr, cl, cr in zip(pro["time"], pro["velL"], pro["velR"], pro["curL"], pro["curR"]):
            msg = joint_state_msg(T0 + float(t), ["left", "right"], np.array([vl, vr]), np.array([cl, cr]))
            bag.add(husky.source("wheels").topic, T0 + t, msg)
