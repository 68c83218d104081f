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


def test_replay_plot_writes_the_format_its_name_asks_for(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """SVG and PDF by the name's ending, as PNG; another ending refused before the replay."""
    walk = simulate_walk(tmp_path / "walk", ["grass", "sand"], 2, seed=6)
    svg, pdf = tmp_path / "walk.svg", tmp_path / "walk.pdf"
    assert _run(["replay", str(walk), "--plot", str(svg)]) == 0
    assert svg.read_text().lstrip().startswith("<?xml") and "<svg" in svg.read_text()[:2000]
    assert _run(["replay", str(walk), "--plot", str(pdf)]) == 0
    assert pdf.read_bytes()[:5] == b"%PDF-"
    capsys.readouterr()
    assert _run(["replay", str(walk), "--plot", str(tmp_path / "walk.jpg")]) == 2
    err = capsys.readouterr()
    assert "a figure is written as .png, .svg, .pdf" in err.err and "accuracy" not in err.out
    assert not (tmp_path / "walk.jpg").exists()


def test_replay_steps_only_cuts_a_robots_steps_without_a_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], small_dataset: Path
) -> None:
    """--steps-only prints each step the robot file cuts (no model read: a new robot has none yet),
    with the robot recorded in labels.yaml or named; options that need a model are refused."""
    bag = next(p for p in sorted(small_dataset.iterdir()) if p.is_dir())
    assert _run(["replay", str(small_dataset), "--steps-only"]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = [line for line in out if " samples  " in line]
    assert len(rows) >= 24 and out[-1].startswith(f"{len(rows)} steps of ")
    assert "cut by robot dyret's segmentation (contact)" in out[-1]
    assert _run(["replay", str(bag), "--steps-only", "--robot", "husky"]) == 0
    captured = capsys.readouterr()
    assert "missing topic /imu/data" in captured.err and "no step cut by robot husky" in captured.out
    assert _run(["replay", str(bag), "--steps-only", "--json", str(tmp_path / "r.json")]) == 2
    assert "--steps-only runs no model: --json needs one" in capsys.readouterr().err
    assert _run(["replay", str(bag), "--robot", "husky"]) == 2
    assert "--robot picks the robot file of --steps-only" in capsys.readouterr().err
    globbed = [str(p) for p in sorted(small_dataset.iterdir())]  # TEST/*: the bags and labels.yaml
    assert str(small_dataset / "labels.yaml") in globbed
    assert _run(["replay", *globbed, "--steps-only"]) == 0
    captured = capsys.readouterr()
    assert "labels.yaml is not a bag; the labels beside each bag are read with it" in captured.err
    assert captured.out.splitlines()[-1] == out[-1]  # the same steps, with their terrains
    assert "  -" not in captured.out


def test_replay_plot_draws_a_time_range(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--plot-range START:END draws only those seconds (a long recording whole is one dense band);
    refused without --plot, backwards, or outside the recording."""
    walk = simulate_walk(tmp_path / "walk", ["grass", "sand"], 3, seed=7)
    whole, part = tmp_path / "whole.svg", tmp_path / "part.svg"
    assert _run(["replay", str(walk), "--plot", str(whole)]) == 0
    assert _run(["replay", str(walk), "--plot", str(part), "--plot-range", "2:6"]) == 0
    assert 0 < len(part.read_text()) < 0.8 * len(whole.read_text())  # fewer samples and steps drawn
    capsys.readouterr()
    assert _run(["replay", str(walk), "--plot-range", "2:6"]) == 2
    assert "--plot-range goes with --plot" in capsys.readouterr().err
    assert _run(["replay", str(walk), "--plot", str(tmp_path / "x.png"), "--plot-range", "6:2"]) == 2
    assert "START < END" in capsys.readouterr().err
    assert _run(["replay", str(walk), "--plot", str(tmp_path / "y.png"), "--plot-range", "5000:6000"]) == 2
    assert "holds no sample" in capsys.readouterr().err and not (tmp_path / "y.png").exists()
