"""Shared fixtures: small simulated datasets written as real rosbag2 files, made once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from terrain_classifier.data.simulate import simulate_dataset

SHARED = Path(__file__).resolve().parents[2] / "shared"


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three terrains, one speed, 8 trials of 4 steps each (mcap)."""
    out = tmp_path_factory.mktemp("sim") / "data"
    simulate_dataset(out, ["concrete", "grass", "sand"], [5], trials=8, steps=4, seed=3, progress=False)
    return out
