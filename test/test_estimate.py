"""The terrain estimate: the filter holds through one noisy step, follows a real change within a
step, and the change figures count delays and false changes as docs/estimate.md defines them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from terrain_classifier.core.estimate import UNKNOWN, TerrainFilter, change_figures, pooled_change_figures
from terrain_classifier.files import write_json

CLASSES = ["grass", "sand", "gravel"]


def _p(label: str, confidence: float) -> np.ndarray:
    p = np.full(3, (1 - confidence) / 2)
    p[CLASSES.index(label)] = confidence
    return p


def test_one_noisy_step_does_not_flip_the_estimate_but_a_real_change_does() -> None:
    f = TerrainFilter(CLASSES, switch_probability=0.05)
    seq = ["grass"] * 5 + ["sand"] + ["grass"] * 3 + ["sand"] * 4  # one wrong step, then a real change
    out = [f.update(_p(lab, 0.8)) for lab in seq]
    labels = [e.label for e in out]
    assert labels[:9] == ["grass"] * 9  # the single noisy "sand" step is outvoted by the prior
    assert labels[9] == "grass" and labels[10:] == ["sand"] * 3  # 0.8-confident evidence: one step of delay
    assert out[10].changed_from == "grass" and out[10].steps_since_change == 0
    assert out[12].steps_since_change == 2 and not out[12].changed_from
    assert abs(f.belief.sum() - 1) < 1e-12 and 0.5 < out[-1].probability <= 1


def test_no_prior_follows_every_step_and_bad_evidence_is_ignored() -> None:
    f = TerrainFilter(CLASSES, switch_probability=2 / 3)  # uniform transitions: the step alone decides
    assert [f.update(_p(lab, 0.6)).label for lab in ["sand", "grass", "gravel"]] == ["sand", "grass", "gravel"]
    g = TerrainFilter(CLASSES, switch_probability=0.1)
    g.update(_p("sand", 0.9))
    before = g.belief.copy()
    e = g.update(np.array([np.nan, np.nan, np.nan]))
    assert e.label == "sand" and np.isfinite(g.belief).all() and np.allclose(g.belief.sum(), 1)
    assert np.allclose(g.belief, before * 0.9 + (1 - before) * 0.05)  # no evidence: the prediction stands
    with pytest.raises(ValueError, match="switch_probability"):
        TerrainFilter(CLASSES, 1.0)
    with pytest.raises(ValueError, match="two classes"):
        TerrainFilter(["grass"])


def test_flagged_steps_move_the_estimate_to_unknown_and_one_flag_does_not() -> None:
    """With a novelty check (false-flag rate 0.01, detection 0.9): one flagged step among known ones
    leaves the estimate where it was; a run of flagged steps (the robot on a terrain it never saw,
    each step still confidently named by the network) turns it to unknown within a few steps; the
    next confident unflagged steps bring the known terrain back."""
    f = TerrainFilter(CLASSES, 0.02, false_flag_rate=0.01, detection=0.9)
    assert f.states == [*CLASSES, UNKNOWN]
    walk = [("grass", False)] * 4 + [("grass", True)] + [("grass", False)] * 3 + [("sand", True)] * 5
    walk += [("sand", False)] * 2
    out = [f.update(_p(lab, 0.95), flag).label for lab, flag in walk]
    assert out[:8] == ["grass"] * 8  # the lone flag: no change
    first_unknown = out.index(UNKNOWN)
    assert 8 <= first_unknown <= 10 and out[first_unknown:13] == [UNKNOWN] * (13 - first_unknown)
    assert out[-1] == "sand"  # the evidence for unknown that five flags built takes two unflagged steps
    before = TerrainFilter(CLASSES, 0.02)  # without the unknown state: the flags' probabilities win
    assert [before.update(_p(lab, 0.95)).label for lab, _ in walk][9:13] == ["sand"] * 4


def test_no_check_no_evidence_and_bad_rates() -> None:
    """A step without a novelty check (flag None: a fallback's) is read from its probabilities alone;
    no evidence at all (None: no model could classify the step) is the prediction alone; before any
    evidence the estimate is unknown, not the first class of a tie."""
    f = TerrainFilter(CLASSES, 0.1, false_flag_rate=0.05, detection=0.5)
    first = f.update(None)
    assert first.label == UNKNOWN and np.allclose(f.belief, 0.25)
    e = f.update(_p("gravel", 0.9), None)
    expected = np.array([0.05, 0.05, 0.9, 1 / 3]) * 0.25
    assert e.label == "gravel" and e.changed_from == UNKNOWN and np.allclose(f.belief, expected / expected.sum())
    before = f.belief.copy()
    f.update(None)
    assert np.allclose(f.belief, before * (1 - 0.1 - 0.1 / 3) + 0.1 / 3)
    for kwargs, message in (
        ({"false_flag_rate": 0.0}, "false_flag_rate must lie in"),
        ({"false_flag_rate": 0.01, "detection": 1.0}, "detection must lie in"),
    ):
        with pytest.raises(ValueError, match=message):
            TerrainFilter(CLASSES, **kwargs)
    with pytest.raises(ValueError, match="may not be called 'unknown'"):
        TerrainFilter(["grass", UNKNOWN])


def test_change_figures() -> None:
    truth = ["a"] * 4 + ["b"] * 4 + ["c"] * 4
    est = ["a"] * 5 + ["b"] * 3 + ["b", "c", "a", "c"]  # b one step late, c one late, then a false flip and back
    f = change_figures(truth, est)
    assert f["true_changes"] == 2 and f["delays"] == [1, 1] and f["missed_changes"] == 0
    assert f["false_changes"] == 2  # c -> a and a -> c
    assert f["accuracy"] == pytest.approx(9 / 12)
    missed = change_figures(["a", "a", "b", "b"], ["a", "a", "a", "a"])
    assert missed["missed_changes"] == 1 and missed["delays"] == [] and missed["false_changes"] == 0
    with pytest.raises(ValueError):
        change_figures(["a"], [])


def test_a_walk_without_changes_has_no_delay_and_says_so(tmp_path: Path) -> None:
    """A walk on one terrain: no change to time, so no delay (NaN in the figures), which the CLI
    prints as words, not as ``nan``, and the JSON files hold as null (strict JSON has no NaN)."""
    from terrain_classifier.cli.common import delays as _delays

    f = pooled_change_figures([change_figures(["grass"] * 6, ["grass"] * 6)])
    assert f["true_changes"] == 0 and np.isnan(f["delay_median"])
    assert _delays(f) == "no change detected to time its delay"
    assert _delays({"delay_median": 1.0, "delay_p90": 2.5}) == "delay median 1 / p90 2.5 steps"

    def strict(text: str) -> float:
        raise ValueError(f"{text} is not JSON")

    write_json(tmp_path / "f.json", {"estimate": f, "rows": [(1.5, float("inf"))]})
    back = json.loads((tmp_path / "f.json").read_text(), parse_constant=strict)
    assert back["estimate"]["delay_median"] is None and back["estimate"]["accuracy"] == 1.0
    assert back["rows"] == [[1.5, None]] and _delays(back["estimate"]) == "no change detected to time its delay"


def test_the_estimate_benchmark_runs_on_the_shipped_model(tmp_path: Path) -> None:
    """benchmarks/estimate.py, at its smallest (one validation and one reported walk): it chooses a
    setting from its grid and writes its figures (it had broken unnoticed once: nothing ran it)."""
    import subprocess
    import sys

    out, cache = tmp_path / "e.json", tmp_path / "cache.json"
    small = ["--speeds", "5", "--steps", "2", "--val-seeds", "1", "--seeds", "2", "--cache", str(cache)]
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "estimate.py"
    run = subprocess.run([sys.executable, str(script), *small, "--json", str(out)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    d = json.loads(out.read_text())
    assert 0 < d["switch_probability"] < 1 and "filter cost per step" in run.stdout
    known = d["reported"]["switch 0.02, detection off"]["known"]
    assert known["steps"] == 12 and known["true_changes"] == 5 and 0 <= known["filtered_accuracy"] <= 1
    again = subprocess.run([sys.executable, str(script), *small, "--json", str(out)], capture_output=True, text=True)
    assert again.returncode == 0 and json.loads(out.read_text())["reported"] == d["reported"]  # from the cache


def test_an_unknown_estimate_and_its_change_are_stamped_messages() -> None:
    """terrain/estimate carries the estimate (unknown included) stamped with the step's end and the
    robot's name; the change into unknown is a terrain/change message like any other, none without."""
    from terrain_classifier.core.estimate import Estimate
    from terrain_classifier.core.streaming import StepResult
    from terrain_classifier.ros.messages import estimate_messages, estimate_values

    def result(e: Estimate) -> StepResult:
        return StepResult(1.0, 2.5, 150, "unknown", 0.9, {"grass": 0.9, "sand": 0.1}, estimate=e)

    estimate, change = estimate_messages(result(Estimate(UNKNOWN, 0.8, 0, changed_from="grass")), "dyret")
    assert (estimate.header.stamp.sec, estimate.header.stamp.nanosec, estimate.header.frame_id) == (
        2,
        500_000_000,
        "dyret",
    )
    assert change is not None and (change.previous, change.terrain) == ("grass", UNKNOWN)
    assert change.header == estimate.header and (change.start.sec, change.start.nanosec) == (1, 0)
    assert estimate_values(estimate) == ((1.0, 2.5), {"estimate": UNKNOWN, "estimate_probability": 0.8,
                                                      "steps_since_change": 0, "properties": {}})  # fmt: skip
    known, none = estimate_messages(result(Estimate("grass", 0.95, 3)), "dyret")
    assert known.terrain == "grass" and known.steps_since_change == 3 and none is None


def test_the_filter_is_the_hmm_forward_pass() -> None:
    """The plain-float update equals the textbook forward pass (numpy: transition matrix times the
    belief, times the likelihood, normalised) with the unknown state and its flag likelihoods, on
    random steps, flagged, unflagged and unchecked; a step without evidence is the prediction alone."""
    rng = np.random.default_rng(3)
    k, s, q, d = 3, 0.2, 0.02, 0.6
    f = TerrainFilter(CLASSES, s, false_flag_rate=q, detection=d)
    n = k + 1
    transition = np.full((n, n), s / (n - 1)) + np.eye(n) * (1 - s - s / (n - 1))
    belief = np.full(n, 1 / n)
    for _ in range(300):
        p = rng.dirichlet(np.ones(k) * 0.5)
        flag = [None, True, False][rng.integers(3)]
        evidence = rng.random() > 0.05
        f.update(p if evidence else None, flag)
        belief = transition @ belief
        if evidence:
            known, novel = {None: (1.0, 1.0), True: (q, d), False: (1 - q, 1 - d)}[flag]
            belief = belief * np.append(np.maximum(p, 1e-6) * known, novel / k)
            belief /= belief.sum()
        assert np.allclose(f.belief, belief, rtol=1e-10, atol=1e-12)


def test_each_model_carries_its_estimate_settings_and_the_node_takes_them(tmp_path: Path) -> None:
    """The experiment config's estimate section, kept in the model file, is the filter the node and
    replay build (config/vulpi.yaml: the Husky's prior 0.02 and no unknown state; the simulated
    DyRET walks' 0.3 made 8.4 false changes per 100 windows on Vulpi's held-out runs); a model
    without one (the shipped model) gets the defaults; a prior given to the node or replay wins;
    settings that cannot be a filter are refused when the file is read."""
    from dataclasses import replace

    from terrain_classifier.core.estimate import DEFAULT_SWITCH_PROBABILITY, EstimateSettings
    from terrain_classifier.core.modelfile import ModelFileError, load_model_file, read_tagged, write_tagged
    from terrain_classifier.core.streaming import StepClassifier
    from terrain_classifier.learning.config import load_experiment
    from terrain_classifier.resources import default_model_path

    shipped = load_model_file(default_model_path())
    assert shipped.novelty is not None
    experiment = {k: v for k, v in shipped.info["experiment"].items() if k != "estimate"}  # a file before the section
    default = StepClassifier(replace(shipped, info={**shipped.info, "experiment": experiment})).filter
    assert default.switch == DEFAULT_SWITCH_PROBABILITY and default.states[-1] == UNKNOWN
    husky = load_experiment(Path(__file__).resolve().parents[1] / "config" / "vulpi.yaml").estimate
    assert husky == EstimateSettings(0.02, False)
    model = replace(shipped, info={**shipped.info, "experiment": {**shipped.info["experiment"], "estimate": {
        "switch_probability": 0.02, "unknown_state": False, "detection": 0.5}}})  # fmt: skip
    own = StepClassifier(model).filter
    assert own.switch == 0.02 and UNKNOWN not in own.states and own.false_flag_rate is None
    assert StepClassifier(model, switch_probability=0.4).filter.switch == 0.4
    meta, tensors, _ = read_tagged(default_model_path(), "model", "terrain_classifier.model")
    for bad, message in (({"switch_probability": 1.0}, r"switch_probability must lie in \[0, 1\), not 1.0"),
                         ({"detection": 0}, r"detection must lie in \(0, 1\), not 0"),
                         ({"prior": 0.1}, "not a mapping of")):  # fmt: skip
        write_tagged(
            tmp_path / "m.safetensors", {**meta, "experiment": {**meta["experiment"], "estimate": bad}}, tensors
        )
        with pytest.raises(ModelFileError, match=f"the estimate settings are invalid .*{message}"):
            load_model_file(tmp_path / "m.safetensors")
