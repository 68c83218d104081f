"""Terrain properties (core/properties.py): the estimate's belief-weighted friction and speed limit,
the conservative row while the terrain is unknown, and the table refused in one line when it
cannot be read as one."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from terrain_classifier.cli import main
from terrain_classifier.core.estimate import UNKNOWN
from terrain_classifier.core.properties import load_properties, parse_properties
from terrain_classifier.core.schema import SchemaError
from terrain_classifier.data.simulate import simulate_walk

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "config" / "terrain_properties.yaml"


def _run(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code or 0)


def test_values_are_the_rows_weighted_by_the_belief_and_unknown_is_conservative() -> None:
    table = parse_properties({"terrains": {"grass": {"mu": 0.6, "v": 1.0}, "sand": {"mu": 0.4, "v": 2.0},
                                           "unknown": {"mu": 0.2, "v": 0.5}}})  # fmt: skip
    states = ["grass", "sand", UNKNOWN]
    got = dict(table.of(states, [0.7, 0.2, 0.1], "grass"))
    assert got == pytest.approx({"mu": 0.7 * 0.6 + 0.2 * 0.4 + 0.1 * 0.2, "v": 0.7 * 1.0 + 0.2 * 2.0 + 0.1 * 0.5})
    assert dict(table.of(states, [0.4, 0.3, 0.3], UNKNOWN)) == {"mu": 0.2, "v": 0.5}  # not the weighted 0.42
    assert dict(table.of(["grass", "sand"], [0.0, 1.0], "sand")) == pytest.approx({"mu": 0.4, "v": 2.0})


def test_replay_carries_the_properties_of_the_estimate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    walk = simulate_walk(tmp_path / "walk", ["grass", "sand", "concrete"], 4, seed=12)
    out = tmp_path / "r.json"
    assert _run(["replay", str(walk), "--properties", str(TABLE), "--json", str(out)]) == 0
    assert " friction=" in capsys.readouterr().out
    steps = json.loads(out.read_text())["steps"]
    table = load_properties(TABLE)
    lo = {n: min(r[i] for r in table.rows.values()) for i, n in enumerate(table.names)}
    hi = {n: max(r[i] for r in table.rows.values()) for i, n in enumerate(table.names)}
    for s in steps:
        assert set(s["properties"]) == {"friction", "speed_limit"}
        if s["estimate"] == UNKNOWN:
            assert s["properties"] == dict(zip(table.names, table.rows[UNKNOWN]))
            continue
        row = dict(zip(table.names, table.rows[s["estimate"]]))
        for n, v in s["properties"].items():  # a weighted mean: within the rows, and near the believed terrain's
            assert lo[n] - 1e-12 <= v <= hi[n] + 1e-12
            assert abs(v - row[n]) <= (1.0 - s["estimate_probability"]) * (hi[n] - lo[n]) + 1e-12, (s, n)
    confident = [s for s in steps if s["estimate_probability"] > 0.99]
    assert confident and all(
        abs(s["properties"]["friction"] - dict(zip(table.names, table.rows[s["estimate"]]))["friction"]) < 0.01
        for s in confident
    )
    assert _run(["replay", str(walk), "--json", str(out)]) == 0  # without a table: none
    assert all(s["properties"] == {} for s in json.loads(out.read_text())["steps"])


@pytest.mark.parametrize(
    "text, why",
    [
        ("terrains:\n  grass: {friction: 0.5}\n", "terrains.unknown is missing"),
        ("terrains:\n  grass: {friction: .nan}\n  unknown: {friction: 0.3}\n", "terrains.grass.friction = nan"),
        ("terrains:\n  grass: {mu: 0.5}\n  unknown: {friction: 0.3}\n", "terrains.grass and terrains.unknown differ"),
        ("terrains:\n  grass: {friction: fast}\n  unknown: {friction: 0.3}\n", "terrains.grass.friction = 'fast'"),
        ("terrain:\n  unknown: {friction: 0.3}\n", "terrains is missing"),
        ("terrains: [\n", "not valid YAML"),
        ("terrains:\n  grass: {friction: 0.5}\n  unknown: {friction: 0.3}\n", "no row for the model's terrain"),
    ],
)
def test_a_table_that_cannot_be_used_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, why: str
) -> None:
    walk = simulate_walk(tmp_path / "walk", ["grass"], 2, seed=3)
    table = tmp_path / "table.yaml"
    table.write_text(text)
    assert _run(["replay", str(walk), "--properties", str(table)]) == 2
    err = capsys.readouterr().err
    assert why in err and len(err.strip().splitlines()) == 1, err
    with pytest.raises(SchemaError):
        load_properties(table, ["concrete", "dirt", "grass", "gravel", "mulch", "sand"])
