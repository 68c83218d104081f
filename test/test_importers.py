"""Public-dataset importers: QCAT CSV (written from simulated trials) and Vulpi/BorealTC CSV -> bags."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from terrain_classifier.cli import main
from terrain_classifier.core.robots import robot_spec
from terrain_classifier.core.segmentation import SegmentationConfig
from terrain_classifier.data.bags import read_label_track, read_labels_file, read_messages, recorded_robot
from terrain_classifier.data.datasets import load_steps
from terrain_classifier.data.importers import ImportFormatError
from terrain_classifier.data.importers.qcat import FORCE_COLUMNS, IMU_COLUMNS, import_qcat
from terrain_classifier.data.importers.wheeled import import_wheeled
from terrain_classifier.data.simulate import DYRET_FEET, TERRAINS, Recording, simulate
from terrain_classifier.files import write_text_atomic
from terrain_classifier.learning.config import experiment_for

SHARED = Path(__file__).resolve().parents[2] / "shared"


def write_qcat_csv(folder: str | Path, terrain: str, speed: int, trials: list[Recording]) -> tuple[Path, Path]:
    """Simulated trials in the QCAT CSV layout: the importer's test input."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    t = TERRAINS.index(terrain)
    imu_path = folder / f"{t}_{speed}_legSensors_imu.csv"
    raw_path = folder / f"{t}_{speed}_legSensors_raw.csv"
    imu_rows, raw_rows = [], []
    for trial, rec in enumerate(trials):
        t0 = rec.imu_t[0]
        for ts, v in zip(rec.imu_t, rec.imu):
            imu_rows.append([1000 * (ts - t0), trial, *v[4:7], *v[7:10], *v[:4]])
        n = min(len(rec.foot_t[f]) for f in DYRET_FEET)
        for k in range(n):
            raw_rows.append(
                [1000 * (rec.foot_t["fl"][k] - t0), trial, *[x for f in DYRET_FEET for x in rec.foot[f][k]]]
            )
    for path, cols, rows in ((imu_path, IMU_COLUMNS, imu_rows), (raw_path, FORCE_COLUMNS, raw_rows)):
        lines = [", ".join(cols)]  # QCAT's headers carry spaces after the commas
        lines += [",".join(f"{x:.9g}" if i != 1 else str(int(x)) for i, x in enumerate(r)) for r in rows]
        write_text_atomic(path, "\n".join(lines) + "\n")
    return imu_path, raw_path


def test_qcat_round_trip(tmp_path: Path) -> None:
    src = tmp_path / "qcat"
    recs = {t: [simulate([t] * 3, 5, seed=10 + k) for k in range(2)] for t in ("grass", "sand")}
    for t, trials in recs.items():
        write_qcat_csv(src, t, 5, trials)
    assert (src / "1_5_legSensors_imu.csv").is_file() and (src / "5_5_legSensors_raw.csv").is_file()
    paths = import_qcat(src, tmp_path / "bags", storage="sqlite3")
    assert sorted(p.name for p in paths) == ["grass_s5_t00", "grass_s5_t01", "sand_s5_t00", "sand_s5_t01"]
    assert read_labels_file(tmp_path / "bags")["sand_s5_t01"] == "sand"
    assert recorded_robot([tmp_path / "bags"]) == "dyret"  # the robot travels with the data
    # the values in the bag are the simulator's (to CSV precision), on the DyRET topics
    rec = recs["sand"][1]
    imu = [m.msg for m in read_messages(tmp_path / "bags" / "sand_s5_t01", ["/dyret/sensor/imu"])]
    assert len(imu) == len(rec.imu_t)
    got = np.array([[m.linear_acceleration.z, m.orientation.w] for m in imu])
    assert np.allclose(got, rec.imu[:, [9, 3]], rtol=1e-6, atol=1e-6)
    fl = [m.msg.wrench.force.z for m in read_messages(tmp_path / "bags" / "sand_s5_t01", ["/dyret/sensor/contact/fl"])]
    assert np.allclose(fl, rec.foot["fl"][: len(fl), 2], rtol=1e-6, atol=1e-6)
    track = read_label_track(tmp_path / "bags" / "sand_s5_t01")
    assert track is not None and len(track) == 8 and set(track.labels) == {"sand"}
    # and the pipeline cuts the steps the simulator walked
    steps = load_steps([tmp_path / "bags"], robot_spec("dyret"), SegmentationConfig())
    assert len(steps) >= 4 * 2 and set(steps.labels) == {"grass", "sand"}


def test_qcat_wrong_columns_say_what_differs(tmp_path: Path) -> None:
    src = tmp_path / "qcat"
    write_qcat_csv(src, "grass", 5, [simulate(["grass"] * 2, 5, seed=1)])  # good
    write_qcat_csv(src, "sand", 5, [simulate(["sand"] * 2, 5, seed=2)])  # bad, read after the good one
    raw = src / "5_5_legSensors_raw.csv"
    lines = raw.read_text().splitlines()
    raw.write_text("\n".join([lines[0].replace("BL_z (N)", "BL_fz")] + lines[1:]) + "\n")
    with pytest.raises(ImportFormatError) as e:
        import_qcat(src, tmp_path / "bags")
    assert "BL_z (N)" in str(e.value) and "BL_fz" in str(e.value) and "expected" in str(e.value)
    assert not (tmp_path / "bags").exists()  # nothing written before the bad file was found
    assert main(["import", "qcat", str(src), "--out", str(tmp_path / "b2")]) == 2


def _write_wheeled(
    src: Path, cls: str, run: int | str, seconds: float, seed: int, imu_hz: float = 50.0, wheel_hz: float = 15.0
) -> None:
    """A run in Vulpi's layout and rates; at other rates (BorealTC's 100 and 6.5 Hz), its wheel
    file's columns in BorealTC's order."""
    rng = np.random.default_rng(seed)
    d = src / cls
    d.mkdir(parents=True, exist_ok=True)
    t = np.arange(0, seconds, 1 / imu_hz)
    imu = np.column_stack([t, rng.normal(size=(len(t), 3)), rng.normal(size=(len(t), 3)) + [0, 0, 9.8]])
    np.savetxt(d / f"imu_{run}.csv", imu, delimiter=",", header="time,wx,wy,wz,ax,ay,az", comments="")
    tw = np.arange(0, seconds, 1 / wheel_hz)
    vel, cur = np.full((len(tw), 2), 0.5), rng.uniform(2, 8, (len(tw), 2))
    if wheel_hz == 15.0:
        pro, header = np.column_stack([tw, vel, cur]), "time,velL,velR,curL,curR"
    else:
        pro, header = np.column_stack([tw, cur, vel]), "time,curL,curR,velL,velR"
    np.savetxt(d / f"pro_{run}.csv", pro, delimiter=",", header=header, comments="")


def test_borealtc_imports_at_its_own_rates_without_its_mixed_runs(tmp_path: Path, capsys) -> None:
    """BorealTC's Husky records the IMU at 100 Hz and the wheels at 6.5 Hz (Vulpi's: 50 and 15 Hz),
    its wheel files' columns in another order, and a MIXED folder of runs across several terrains.
    The import wrote them as robot husky, whose 50 Hz every later command then called `another rate`
    on every bag, and MIXED as a terrain: now robot husky_borealtc (its rates), MIXED skipped and
    said so, and the rates checked, so the wrong dataset name writes nothing."""
    src = tmp_path / "borealtc"
    for cls, run in (("ASPHALT", "00"), ("SNOW", "02"), ("MIXED", "00")):
        _write_wheeled(src, cls, run, 6.0, 0, imu_hz=100.0, wheel_hz=6.5)
    assert main(["import", "vulpi", str(src), "--out", str(tmp_path / "v")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "imu_00.csv: the IMU at 100 Hz and the wheels (pro_00.csv) at 6.5 Hz, not robot husky's 50 and 15" in err
    assert err.endswith("borealtc's rates; import it with `terrain import borealtc` (or `terrain import csv` with "
                        "a robot file of these rates)")  # fmt: skip
    assert not (tmp_path / "v").exists()
    out = tmp_path / "bags"
    assert main(["import", "borealtc", str(src), "--out", str(out)]) == 0
    assert "MIXED: 1 run across several terrains (no one label to train on), not imported" in capsys.readouterr().err
    assert read_labels_file(out) == {"asphalt_00": "asphalt", "snow_02": "snow"}
    assert recorded_robot([out]) == "husky_borealtc"
    wheels = [m.msg for m in read_messages(out / "snow_02") if m.topic == "/wheels"]
    assert len(wheels) == 39 and list(wheels[3].velocity) == [0.5, 0.5]  # velocity read by name, not position
    exp = experiment_for([out], None, [])  # labels.yaml's robot picks config/borealtc.yaml (base: vulpi.yaml)
    assert (exp.data.robot, exp.net.window, exp.net.hop, exp.net.bands, exp.net.cell) == (
        "husky_borealtc",
        64,
        32,
        32,
        "lstm",
    )
    data = load_steps([out], exp.spec, exp.segmentation)
    assert data.report.off_rate_bags == {} and data.report.skipped_bags == {}
    assert data.labels.count("snow") == 3 and all(168 <= len(x) <= 172 for x in data.x)  # 1.7 s at 100 Hz


def test_wheeled_import_and_fixed_windows(tmp_path: Path) -> None:
    src = tmp_path / "vulpi"
    _write_wheeled(src, "CONCRETE", 1, 12.0, 0)
    _write_wheeled(src, "DIRT_ROAD", 1, 8.0, 1)
    paths = import_wheeled(src, tmp_path / "bags")
    assert sorted(p.name for p in paths) == ["concrete_1", "dirt_road_1"]
    msgs = list(read_messages(tmp_path / "bags" / "concrete_1"))
    imu = [m.msg for m in msgs if m.topic == "/imu/data"]
    wheels = [m.msg for m in msgs if m.topic == "/wheels"]
    assert len(imu) == 600 and len(wheels) == 180
    assert imu[0].orientation_covariance[0] == -1.0  # no orientation
    assert list(wheels[3].velocity) == [0.5, 0.5] and len(wheels[3].effort) == 2
    seg = SegmentationConfig(mode="fixed", period_s=1.7, min_duration_s=1.0, max_duration_s=2.0, max_gap_s=0.2)
    steps = load_steps([tmp_path / "bags"], robot_spec("husky"), seg)
    assert set(steps.labels) == {"concrete", "dirt_road"}
    assert all(80 <= len(x) <= 86 for x in steps.x)  # 1.7 s at 50 Hz
    assert steps.labels.count("concrete") == 7  # floor(12 / 1.7); the open tail is no step


def test_an_import_into_a_folder_holding_one_of_its_bags_writes_nothing(tmp_path: Path, capsys) -> None:
    """A bag name taken in --out is refused before any bag is written (the import wrote the runs
    before it, then stopped without labels.yaml: 17 of Vulpi's 18 bags, unlabelled)."""
    src = tmp_path / "vulpi"
    for run in (1, 2, 3):
        _write_wheeled(src, "CONCRETE", run, 3.0, run)
    out = tmp_path / "bags"
    import_wheeled(src, out)
    for name in ("concrete_1", "concrete_2", "labels.yaml"):
        path = out / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    assert main(["import", "vulpi", str(src), "--out", str(out)]) == 2
    assert sorted(p.name for p in out.iterdir()) == ["concrete_3"]
    err = capsys.readouterr().err.strip()
    assert err.endswith("concrete_3 exists; refusing to overwrite bags (import into another --out)")


def test_wheeled_missing_pair_and_bad_layout(tmp_path: Path) -> None:
    src = tmp_path / "vulpi"
    _write_wheeled(src, "CONCRETE", 1, 3.0, 0)
    (src / "CONCRETE" / "pro_1.csv").unlink()
    with pytest.raises(ImportFormatError, match="pro_1.csv"):
        import_wheeled(src, tmp_path / "bags")
    with pytest.raises(ImportFormatError, match="no CLASS/imu_N.csv"):
        import_wheeled(tmp_path / "vulpi" / "CONCRETE", tmp_path / "bags")
    # a row cut short (a log truncated mid-write) and a cell that is no number: file, line, what
    _write_wheeled(src, "CONCRETE", 1, 3.0, 0)
    imu = src / "CONCRETE" / "imu_1.csv"
    lines = imu.read_text().splitlines()
    imu.write_text("\n".join([*lines[:5], "0.1,1,2,3", *lines[6:]]) + "\n")
    with pytest.raises(ImportFormatError, match=r"imu_1.csv:6: 4 cells where the header has 7 columns"):
        import_wheeled(src, tmp_path / "bags")
    imu.write_text("\n".join([*lines[:5], "0.1,1,2,3,4,5,x", *lines[6:]]) + "\n")
    with pytest.raises(ImportFormatError, match=r"imu_1.csv:6: cannot read a number"):
        import_wheeled(src, tmp_path / "bags")
    # a run with one row, or whose clock stands still, has no rate to check against the robot file's
    imu.write_text("\n".join(lines[:2]) + "\n")
    with pytest.raises(ImportFormatError, match=r"imu_1.csv: 1 row: no rate can be read from fewer than two"):
        import_wheeled(src, tmp_path / "bags")
    imu.write_text("\n".join([lines[0], *(lines[1] for _ in range(5))]) + "\n")
    with pytest.raises(ImportFormatError, match=r"imu_1.csv: its time column does not increase"):
        import_wheeled(src, tmp_path / "bags")
    assert not (tmp_path / "bags").exists()  # nothing written


@pytest.mark.skipif(not (SHARED / "datasets" / "vulpi").is_dir(), reason="needs ../shared/datasets/vulpi")
def test_vulpi_real_data_imports(tmp_path: Path) -> None:
    paths = import_wheeled(SHARED / "datasets" / "vulpi", tmp_path / "bags")
    labels = read_labels_file(tmp_path / "bags")
    assert recorded_robot([tmp_path / "bags"]) == "husky"
    assert len(paths) == 18 and sorted(set(labels.values())) == ["concrete", "dirt_road", "ploughed", "unploughed"]
