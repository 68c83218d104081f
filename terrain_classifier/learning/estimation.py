"""Evaluation of what the node publishes beyond each step's class: the filtered estimate on walks
across terrains, and novelty with one terrain held out of training in turn."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core.estimate import UNKNOWN
from ..data.datasets import Examples
from ..replay import replay
from .config import ExperimentConfig
from .network import TerrainModel
from .training import fit


def walk_figures(
    model: TerrainModel, walks: list[str | Path], switch_probability: float | None = None
) -> dict[str, Any]:
    """Per-step accuracy and the filtered estimate's figures on walks, through the node's pipeline
    (``switch_probability`` None: the model's estimate settings, as the node takes them)."""
    runtime = model.runtime()
    report = replay(runtime, walks, switch_probability=switch_probability)
    if not report.scored:
        raise ValueError("the walks have no steps with ground truth (a label topic or labels.yaml)")
    used = runtime.estimate.switch_probability if switch_probability is None else switch_probability
    return {"per_step_accuracy": report.accuracy, "switch_probability": used, **report.estimate_figures()}


def held_out_terrain_figures(
    examples: Examples,
    exp: ExperimentConfig,
    test: list[str | Path],
    progress: bool = False,
    on_terrain: Callable[[str, dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """For each terrain: a model trained without it, the test bags replayed; the share of that
    terrain's steps published ``unknown`` and the share of the known terrains' steps."""
    rows: dict[str, dict[str, Any]] = {}
    for held in examples.classes:
        train = examples.subset([i for i, lab in enumerate(examples.labels) if lab != held])
        model = fit(train, exp, progress=progress).model
        steps = replay(model.runtime(), test).scored
        novel = [s for s in steps if s["truth"] == held]
        known = [s for s in steps if s["truth"] != held]
        if not novel or not known:
            raise ValueError(f"the test bags need steps of {held} and of other terrains")
        rows[held] = {
            "held_out_flagged": float(np.mean([s["label"] == UNKNOWN for s in novel])),
            "known_flagged": float(np.mean([s["label"] == UNKNOWN for s in known])),
            # the filtered estimate (core/estimate.py: its unknown state reads the flags), each bag from its start
            "held_out_estimated_unknown": float(np.mean([s["estimate"] == UNKNOWN for s in novel])),
            "known_estimated_unknown": float(np.mean([s["estimate"] == UNKNOWN for s in known])),
            "known_accuracy": float(np.mean([s["label"] == s["truth"] for s in known])),
            "threshold": model.novelty.threshold if model.novelty else float("nan"),
            "held_out_steps": len(novel),
            "known_steps": len(known),
        }
        if on_terrain is not None:
            on_terrain(held, rows[held])
    keys = ("held_out_flagged", "known_flagged", "held_out_estimated_unknown", "known_estimated_unknown")
    mean = {k: float(np.mean([r[k] for r in rows.values()])) for k in keys}
    return {"terrains": rows, "mean": mean, "quantile": exp.fit.novelty_quantile}
