"""Any robot's CSV logs -> rosbag2, without code: a robot file says what the bags carry, a columns
file says where each channel, the time and the terrain label are in the CSV.

One bag per CSV file (found recursively under SRC). Each row gives one message per source whose
columns hold numbers (a row whose cells for a source are all empty gives none: logs that interleave
sensors at different rates leave them blank). The terrain comes from a column (it may change inside
a file: the bag carries it on the label topic, stamped at the row where it changes), from the name
of the folder the CSV is in, or from a CSV file of ``file,terrain`` rows. Every file is read and
checked before any bag is written.

The columns file (YAML)::

    time: t              # the column of the row's time
    time_unit: s         # s | ms | us | ns
    channels:            # every channel of the robot file: the CSV column it is read from
      ang_vel_x: gyro_x
    label:
      column: terrain    # or  folder: true  or  file: labels.csv
"""

from __future__ import annotations

import csv
import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from annotated_types import MinLen

from ...core.documents import DocumentError, read_yaml
from ...core.robots import Robot, field_type, load_robot
from ...core.schema import CHECKED, SchemaError, refuse_bool_as_number, validation_line
from ...files import staged_folder
from ..bags import (
    GROUND_TRUTH_TOPIC,
    BagWriter,
    build_message,
    first_label_problem,
    header,
    label_problem,
    labels_to_keep,
    refuse_taken_names,
    write_labels_file,
)
from . import ImportFormatError, separator_hint

UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
MAX_TIME_S = float(2**31 - 1)  # builtin_interfaces/Time's sec is an int32


@dataclass(frozen=True)
class LabelSource:
    __pydantic_config__ = CHECKED  # unknown keys, NaN and infinities are errors when a file is read

    column: str | None = None
    folder: bool = False
    file: str | None = None


@dataclass(frozen=True)
class ColumnsMap:
    __pydantic_config__ = CHECKED  # unknown keys, NaN and infinities are errors when a file is read

    time: Annotated[str, MinLen(1)]
    channels: dict[str, str]
    label: LabelSource
    time_unit: Literal["s", "ms", "us", "ns"] = "s"


@dataclass
class Log:
    """One CSV file's rows, read and checked."""

    path: Path
    times: np.ndarray  # s
    values: dict[str, np.ndarray]  # channel -> column (NaN where the cell is empty)
    lines: list[int]  # each row's line in the file
    labels: list[str] = field(default_factory=list)  # per row (label column), else empty


def read_columns_map(path: str | Path, robot: Robot) -> ColumnsMap:
    """The columns file, checked against the robot: one line per problem."""
    from pydantic import TypeAdapter, ValidationError

    p = Path(path)
    if not p.is_file():
        raise ImportFormatError(f"{p}: no such columns file")
    try:
        raw = read_yaml(p)
        cmap = TypeAdapter(ColumnsMap).validate_python(raw)
        refuse_bool_as_number(raw, cmap)
    except DocumentError as e:
        raise ImportFormatError(str(e)) from None
    except SchemaError as e:
        raise ImportFormatError(f"{p}: {e}") from None
    except ValidationError as e:
        raise ImportFormatError(f"{p}: {validation_line(e)} (keys: time, time_unit, channels, label)") from None
    given = [cmap.label.column is not None, cmap.label.folder, cmap.label.file is not None]
    if sum(given) != 1:
        raise ImportFormatError(f"{p}: label: give exactly one of column: NAME, folder: true, file: FILE")
    unknown = [c for c in cmap.channels if c not in robot.spec.channels]
    if unknown:
        raise ImportFormatError(f"{p}: channels.{unknown[0]}: not a channel of robot {robot.name}")
    missing = [c for c in robot.spec.channels if c not in cmap.channels]
    if missing:
        raise ImportFormatError(f"{p}: channels: robot {robot.name}'s channels {missing} have no column")
    return cmap


MAX_LINE = 1 << 20  # characters: a row of a few hundred numbers is ~10 kB


def _csv_rows(path: Path) -> list[list[str]]:
    """A CSV file's rows, read a bounded line at a time (a file of one endless line is refused at its
    first megabyte, not read whole into memory); one line for a file that is not CSV text."""

    def lines(f: Any) -> Any:
        for n in itertools.count(1):
            line = f.readline(MAX_LINE + 1)
            if not line:
                return
            if len(line) > MAX_LINE:
                raise ImportFormatError(f"{path}:{n}: a line longer than {MAX_LINE:,} characters: not a CSV log")
            yield line

    try:
        with open(path, newline="", encoding="utf-8-sig") as f:  # -sig: a spreadsheet's byte-order mark
            reader = csv.reader(lines(f))
            return list(reader)
    except UnicodeDecodeError as e:
        raise ImportFormatError(f"{path}: not a text CSV file ({e})") from None
    except csv.Error as e:
        raise ImportFormatError(f"{path}:{reader.line_num}: not CSV ({e})") from None


def _read_log(path: Path, cmap: ColumnsMap) -> Log:
    rows = _csv_rows(path)
    if not rows:
        raise ImportFormatError(f"{path}: empty file")
    head = [h.strip() for h in rows[0]]
    wanted = {"time": cmap.time, **cmap.channels, **({"label": cmap.label.column} if cmap.label.column else {})}
    missing = sorted({col for col in wanted.values() if col not in head})
    if missing:
        raise ImportFormatError(f"{path}: missing columns {missing} (found {head}){separator_hint(head)}")
    index = {key: head.index(col) for key, col in wanted.items()}
    body = [(n, r) for n, r in enumerate(rows[1:], start=2) if any(v.strip() for v in r)]
    if not body:
        raise ImportFormatError(f"{path}: no rows")
    numbers = np.full((len(body), len(cmap.channels) + 1), np.nan)
    keys = ["time", *cmap.channels]
    for i, (line, row) in enumerate(body):
        for j, key in enumerate(keys):
            cell = _cell(row, index[key])
            if cell:
                try:
                    numbers[i, j] = float(cell)
                except ValueError:
                    raise ImportFormatError(f"{path}:{line}: column {wanted[key]}: {cell!r} is not a number") from None
    times = numbers[:, 0] * UNITS[cmap.time_unit]
    bad = np.flatnonzero(~np.isfinite(times))
    if len(bad):
        raise ImportFormatError(f"{path}:{body[bad[0]][0]}: column {cmap.time}: no time")
    # a log that starts below 0 is shifted to start at 0 (_write_bag): its span must fit too
    far = np.flatnonzero((np.abs(times) > MAX_TIME_S) | (times + max(0.0, -float(times.min())) > MAX_TIME_S))
    if len(far):
        raise ImportFormatError(
            f"{path}:{body[far[0]][0]}: column {cmap.time}: {times[far[0]]:g} s is beyond a ROS time stamp "
            f"(at most {MAX_TIME_S:g} s from 0)"
        )
    back = np.flatnonzero(np.diff(times) < 0)
    if len(back):
        raise ImportFormatError(f"{path}:{body[back[0] + 1][0]}: column {cmap.time}: time goes backwards")
    labels = [_cell(row, index["label"]) for _, row in body] if cmap.label.column else []
    if labels and not all(labels):
        line = body[labels.index("")][0]
        raise ImportFormatError(f"{path}:{line}: column {cmap.label.column}: no terrain label")
    bad = next(((k, problem) for k, label in enumerate(labels) if (problem := label_problem(label))), None)
    if bad:
        raise ImportFormatError(f"{path}:{body[bad[0]][0]}: column {cmap.label.column}: {bad[1]}")
    values = {c: numbers[:, j + 1] for j, c in enumerate(cmap.channels)}
    return Log(path, times, values, [line for line, _ in body], labels)


def _check_cells(log: Log, robot: Robot, columns: dict[str, str]) -> None:
    """Every cell fits the message field it becomes (a whole number for an integer field, within the
    field type's range), checked before the first bag is written."""
    for s in robot.spec.sources:
        for f, c in zip(s.fields, s.channels):
            kind = field_type(s.msg_type, f)
            values = log.values[c]
            given = np.isfinite(values)
            if kind in ("float32", "float64"):
                fits = np.abs(values) <= np.finfo(kind).max
            else:
                info = np.iinfo(np.int64 if kind == "bool" else kind)
                low, high = (0, 1) if kind == "bool" else (info.min, info.max)
                fits = (values >= low) & (values <= high) & (values == np.round(values))
            bad = np.flatnonzero(given & ~fits)
            if len(bad):
                k = bad[0]
                raise ImportFormatError(
                    f"{log.path}:{log.lines[k]}: column {columns[c]}: {float(values[k])!r} does not fit {s.msg_type} "
                    f"field {f} ({kind})"
                )


def _check_sources(log: Log, robot: Robot, columns: dict[str, str]) -> None:
    """A row must give all of a source's channels or none; each cell fits its field (:func:`_check_cells`)."""
    _check_cells(log, robot, columns)
    for s in robot.spec.sources:
        present = np.stack([np.isfinite(log.values[c]) for c in s.channels])
        partial = np.flatnonzero(present.any(axis=0) & ~present.all(axis=0))
        if len(partial):
            k = partial[0]
            filled = [columns[c] for c, ok in zip(s.channels, present[:, k]) if ok]
            empty = [columns[c] for c, ok in zip(s.channels, present[:, k]) if not ok]
            raise ImportFormatError(
                f"{log.path}:{log.lines[k]}: source {s.name} has cells {filled} filled and {empty} empty "
                "(or nan, inf): a row gives all of a source's cells, or none"
            )


def _cell(row: list[str], i: int) -> str:
    """A row's cell ``i``, empty where a short row (a file cut mid-row) has none."""
    return row[i].strip() if i < len(row) else ""


def _file_labels(src: Path, name: str) -> dict[str, str]:
    p = src / name
    if not p.is_file():
        raise ImportFormatError(f"{p}: no such labels file")
    rows = [r for r in _csv_rows(p) if r and any(v.strip() for v in r)]
    bad = [r for r in rows if len(r) != 2 or not r[1].strip()]
    if bad:
        raise ImportFormatError(f"{p}: expected file,terrain rows; found {bad[0]}")
    return {r[0].strip(): r[1].strip() for r in rows}


def timing(log: Log, robot: Robot) -> str:
    """A log's clock as measured: the clock source's rate (median interval), and its gaps, intervals
    longer than the robot file's staleness limit (the fusion drops the samples there)."""
    clock = next(s for s in robot.spec.sources if s.name == robot.spec.clock)
    ticks = log.times[np.isfinite(log.values[clock.channels[0]])]
    steps = np.diff(ticks)
    if not len(steps):
        return f"{len(ticks)} row(s) of the clock source {clock.name}"
    rate = 1.0 / float(np.median(steps)) if np.median(steps) > 0 else float("inf")
    limit = max(robot.spec.staleness_s, 3.0 / robot.spec.sample_rate_hz)
    gaps = steps[steps > limit]
    span = ticks[-1] - ticks[0]
    text = f"{clock.name} at {rate:.4g} Hz measured (robot file: {robot.spec.sample_rate_hz:g} Hz), {span:.1f} s"
    if len(gaps):
        return (
            text + f"; {len(gaps)} gap(s) over {limit:g} s, the longest {gaps.max():.3g} s (their samples are dropped)"
        )
    return text + "; no gap"


def split_at_gaps(log: Log, bound_s: float) -> list[Log]:
    """A log cut where its time column jumps by more than ``bound_s`` (the logger stopped, the robot
    was carried to another surface): the pieces, each a log of its own; the log itself without such
    a gap."""
    cuts = (np.flatnonzero(np.diff(log.times) > bound_s) + 1).tolist()
    if not cuts:
        return [log]
    bounds = list(zip([0, *cuts], [*cuts, len(log.times)]))
    return [
        Log(log.path, log.times[a:b], {c: v[a:b] for c, v in log.values.items()}, log.lines[a:b], log.labels[a:b])
        for a, b in bounds
    ]


def import_csv(
    src: str | Path,
    robot_file: str | Path,
    columns: str | Path,
    out: str | Path,
    storage: str = "mcap",
    label_topic: str = GROUND_TRUTH_TOPIC,
    report: list[str] | None = None,
    split_gaps_s: float | None = None,
) -> list[Path]:
    """Every CSV under ``src`` -> a bag under ``out``; labels.yaml names the robot and each bag's
    terrain where it is one for the whole file. Returns the bags written; ``report`` gets a line per
    bag: its clock's measured rate and gaps (:func:`timing`). With ``split_gaps_s``, a log is cut
    at every jump of its time column longer than that, into bags NAME_part01, NAME_part02, ...
    (:func:`split_at_gaps`)."""
    src, out = Path(src), Path(out)
    robot = load_robot(robot_file)
    cmap = read_columns_map(columns, robot)
    label_file = cmap.label.file
    files = sorted(p for p in src.rglob("*.csv") if p.is_file() and not (label_file and p == src / label_file))
    if not files:
        raise ImportFormatError(f"{src}: no .csv files inside")
    by_file = _file_labels(src, label_file) if label_file else {}
    logs = []
    for path in files:
        log = _read_log(path, cmap)
        _check_sources(log, robot, cmap.channels)
        rel = str(path.relative_to(src))
        if cmap.label.folder:
            log.labels = [path.parent.name] * len(log.times)
        elif label_file:
            if rel not in by_file:
                raise ImportFormatError(f"{src / label_file}: no terrain for {rel}")
            log.labels = [by_file[rel]] * len(log.times)
        bad = first_label_problem(log.labels)
        if bad:  # a folder or labels-file terrain (the label column's are checked per line)
            raise ImportFormatError(f"{path}: {bad}")
        logs.append(log)
    names = [str(p.relative_to(src).with_suffix("")).replace("/", "_") for p in files]
    if split_gaps_s is not None:
        pieces = [split_at_gaps(log, split_gaps_s) for log in logs]
        names = [n if len(p) == 1 else f"{n}_part{k:02d}" for n, p in zip(names, pieces) for k in range(1, len(p) + 1)]
        logs = [piece for p in pieces for piece in p]
    refuse_taken_names(out, names, "import into another --out")
    labels = labels_to_keep(out, robot.name)
    with staged_folder(out) as stage:
        for name, log in zip(names, logs):
            _write_bag(stage / name, log, robot, storage, label_topic)
            if report is not None:
                report.append(f"{name}: {timing(log, robot)}")
            if len(set(log.labels)) == 1:
                labels[name] = log.labels[0]
        write_labels_file(stage, labels, robot.name)
    return [out / name for name in names]


def _write_bag(path: Path, log: Log, robot: Robot, storage: str, label_topic: str) -> None:
    t0 = max(0.0, -float(log.times.min()))  # log times must not be negative: shift a log that starts below 0
    with BagWriter(path, storage) as bag:
        for s in robot.spec.sources:
            cols = np.stack([log.values[c] for c in s.channels], axis=1)
            for t, row in zip(log.times, cols):
                if np.isfinite(row).all():
                    fields: dict[str, Any] = dict(zip(s.fields, row.tolist()))
                    bag.add(s.topic, t0 + float(t), build_message(s.msg_type, t0 + float(t), fields))
        last = None
        for t, label in zip(log.times, log.labels):
            if label != last:  # the label topic carries each change, stamped at its row
                bag.add(label_topic, t0 + float(t), header(t0 + float(t), label))
                last = label
