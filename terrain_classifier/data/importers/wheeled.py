"""Vulpi and BorealTC (Husky UGV): CLASS/imu_N.csv + CLASS/pro_N.csv per run -> one bag per run.

IMU (time, wx, wy, wz, ax, ay, az; 50 Hz) -> sensor_msgs/Imu on /imu/data with no orientation
(orientation_covariance[0] = -1); wheel service (time, velL, velR, curL, curR; 15 Hz) ->
sensor_msgs/JointState on /wheels (name [left, right], velocity, effort = motor current).
Times are seconds from the start of the run; stamps are written from ``t0`` (rosbag2 log times
must be positive). Labels: the class folder name in lower case.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ...core.robots import robot_spec
from ..bags import BagWriter, imu_msg, joint_state_msg, refuse_taken_names, write_labels_file
from . import ImportFormatError, read_columns

IMU_COLUMNS = ["time", "wx", "wy", "wz", "ax", "ay", "az"]
WHEEL_COLUMNS = ["time", "velL", "velR", "curL", "curR"]
T0 = 1000.0


def find_runs(src: Path) -> list[tuple[str, str, Path, Path]]:
    """(class, run id, imu csv, wheel csv) for every run under ``src``."""
    runs = []
    for cls in sorted(p for p in src.iterdir() if p.is_dir()):
        for imu in sorted(cls.glob("imu_*.csv"), key=lambda p: int(re.sub(r"\D", "", p.stem) or 0)):
            run = imu.stem[len("imu_") :]
            pro = cls / f"pro_{run}.csv"
            if not pro.is_file():
                raise ImportFormatError(f"{imu}: no matching wheel file {pro.name}")
            runs.append((cls.name, run, imu, pro))
    if not runs:
        raise ImportFormatError(f"{src}: no CLASS/imu_N.csv files found (expected the Vulpi/BorealTC layout)")
    return runs


def import_wheeled(src: str | Path, out: str | Path, storage: str = "mcap") -> list[Path]:
    src, out = Path(src), Path(out)
    if not src.is_dir():
        raise FileNotFoundError(f"{src}: no such folder")
    # read every file before writing anything: a bad file stops the import with nothing half-done
    runs = [
        (cls, run, read_columns(i, IMU_COLUMNS), read_columns(p, WHEEL_COLUMNS)) for cls, run, i, p in find_runs(src)
    ]
    refuse_taken_names(out, [f"{cls.lower()}_{run}" for cls, run, _, _ in runs], "import into another --out")
    labels: dict[str, str] = {}
    paths = []
    husky = robot_spec("husky")  # the topics
    for cls, run, imu, pro in runs:
        name = f"{cls.lower()}_{run}"
        with BagWriter(out / name, storage) as bag:
            gyro = np.stack([imu["wx"], imu["wy"], imu["wz"]], 1)
            acc = np.stack([imu["ax"], imu["ay"], imu["az"]], 1)
            for t, g, a in zip(imu["time"], gyro, acc):
                bag.add(husky.source("imu").topic, T0 + t, imu_msg(T0 + float(t), None, g, a))
            for t, vl, vr, cl, cr in zip(pro["time"], pro["velL"], pro["velR"], pro["curL"], pro["curR"]):
                msg = joint_state_msg(T0 + float(t), ["left", "right"], np.array([vl, vr]), np.array([cl, cr]))
                bag.add(husky.source("wheels").topic, T0 + t, msg)
        labels[name] = cls.lower()
        paths.append(out / name)
    write_labels_file(out, labels, robot="husky")
    return paths
