"""``terrain replay --plot``: one recording's signals, truth, step classes and estimate on one time
axis, as a PNG; more than one bag, or a figure path inside the bag, refused before the replay."""

from __future__ import annotations

from pathlib import Path

import pytest

from terrain_classifier.cli import main
from terrain_classifier.data.simulate import simulate_walk


def _run(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code or 0)


def test_replay_plots_one_walk(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    walk = simulate_walk(tmp_path / "walk", ["grass", "sand"], 3, seed=4)
    png = tmp_path / "walk.png"
    assert _run(["replay", str(walk), "--plot", str(png)]) == 0
    assert f"figure: {png}" in capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    other = simulate_walk(tmp_path / "other", ["grass"], 2, seed=5)
    assert _run(["replay", str(walk), str(other), "--plot", str(tmp_path / "two.png")]) == 2
    assert "--plot draws one bag; 2 were given" in capsys.readouterr().err
    assert _run(["replay", str(walk), "--plot", str(walk / "inside.png")]) == 2
    assert "lies inside the input" in capsys.readouterr().err
    assert not (tmp_path / "two.png").exists() and not (walk / "inside.png").exists()
