"""Two models on the same folds, example by example: is the gap between them more than which
recordings happened to be tested?

A k-fold table gives each model's mean; on Vulpi's 474 held-out windows a gap of 0.6 points is three
windows. Here the gap comes with what it rests on: the test examples one model got right and the
other wrong (McNemar's exact test on those), and a 95 % interval from resampling the test *groups*
(recordings, time blocks or partitions: the examples of one group are not independent, so
resampling examples would make the interval too narrow). scipy does the test and the bootstrap.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .crossval import FoldOutcome

DRAWS = 4000  # bootstrap resamples: the interval's ends move by under 0.1 point from seed to seed on Vulpi


def correct_by_group(
    outcomes: list[FoldOutcome], folds: list[tuple[np.ndarray, np.ndarray]], groups: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """Per test example of every fold, in fold order: right (bool) and its group."""
    right = [np.asarray(o.y_pred) == np.asarray(o.y_true) for o in outcomes]
    group = [np.asarray(groups, dtype=object)[test] for _, test in folds]
    return np.concatenate(right), np.concatenate(group)


def paired(
    a: list[FoldOutcome],
    b: list[FoldOutcome],
    folds: list[tuple[np.ndarray, np.ndarray]],
    groups: list[str],
    seed: int = 0,
) -> dict[str, Any] | None:
    """Model ``b`` against model ``a`` on the same test examples: the pooled accuracy difference b - a
    (fractions of 1), its 95 % interval by a percentile bootstrap over the test groups, the counts of
    examples only one got right, and McNemar's exact p on them. None when a fold failed for either
    (the examples would not line up)."""
    from scipy import stats

    if not (len(a) == len(b) == len(folds)) or any(len(x.y_true) != len(y.y_true) for x, y in zip(a, b)):
        return None
    right_a, group = correct_by_group(a, folds, groups)
    right_b, _ = correct_by_group(b, folds, groups)
    diff, count = _group_sums(right_b.astype(float) - right_a.astype(float), group)
    only_a, only_b = int(np.sum(right_a & ~right_b)), int(np.sum(right_b & ~right_a))
    return {
        "difference": float(diff.sum() / count.sum()),
        "ci95": _ratio_interval(diff, count, seed),
        "only_a_right": only_a,
        "only_b_right": only_b,
        "mcnemar_p": float(stats.binomtest(min(only_a, only_b), only_a + only_b).pvalue) if only_a + only_b else 1.0,
        "examples": int(count.sum()),
        "groups": len(count),
    }


def accuracy_interval(
    outcomes: list[FoldOutcome], folds: list[tuple[np.ndarray, np.ndarray]], groups: list[str], seed: int = 0
) -> dict[str, Any] | None:
    """One model's pooled accuracy over the folds' test examples with its 95 % interval, by the same
    bootstrap over the test groups: how far a target such as 97 % is from what the folds can tell.
    None when a fold failed."""
    if len(outcomes) != len(folds):
        return None
    hits, count = _group_sums(*correct_by_group(outcomes, folds, groups))
    ci = _ratio_interval(hits, count, seed)
    return {"accuracy": float(hits.sum() / count.sum()), "ci95": ci, "groups": len(count)}


def against_reference(
    outcomes: dict[str, list[FoldOutcome]],
    reference: str,
    folds: list[tuple[np.ndarray, np.ndarray]],
    groups: list[str],
    seed: int = 0,
) -> dict[str, Any]:
    """Each model's pooled accuracy with its interval, and every other model against ``reference``
    (:func:`paired`, the reference as ``a``): what ``terrain evaluate`` writes as ``paired``."""
    ref = outcomes[reference]
    return {
        "reference": reference,
        "accuracy": {name: accuracy_interval(o, folds, groups, seed) for name, o in outcomes.items()},
        "models": {name: paired(ref, o, folds, groups, seed) for name, o in outcomes.items() if name != reference},
    }


def format_paired(comparison: dict[str, Any]) -> str:
    """The lines under the paper's table: each model's pooled accuracy and interval, and each model
    minus the reference in points, with what it rests on."""
    ref = comparison["reference"]
    lines = ["pooled over the test examples, 95 % intervals by resampling the test groups:"]
    for name, acc in comparison["accuracy"].items():
        if acc is None:
            lines.append(f"  {name:<12} a fold failed: no pooled figure")
            continue
        line = f"  {name:<12} {100 * acc['accuracy']:6.2f} % {_interval(acc['ci95'])}"
        r = comparison["models"].get(name)
        if r is not None:
            line += (
                f"; minus {ref} {100 * r['difference']:+.2f} points {_interval(r['ci95'], signed=True)}, right where "
                f"{ref} was wrong {r['only_b_right']}, the reverse {r['only_a_right']}, McNemar p {_p(r['mcnemar_p'])}"
            )
        lines.append(line)
    first = next((a for a in comparison["accuracy"].values() if a is not None), None)
    if first is not None:
        lines.append(f"  ({first['groups']} test groups)")
    return "\n".join(lines)


def _interval(ci: list[float] | None, signed: bool = False) -> str:
    if not ci:
        return "[no interval]"
    return f"[{100 * ci[0]:+.2f}, {100 * ci[1]:+.2f}]" if signed else f"[{100 * ci[0]:.2f}, {100 * ci[1]:.2f}]"


def _group_sums(values: np.ndarray, group: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per test group: the sum of ``values`` over its examples, and how many examples it has."""
    _, index = np.unique(group, return_inverse=True)
    return np.bincount(index, values.astype(float)), np.bincount(index).astype(float)


def _ratio_interval(per_group: np.ndarray, count: np.ndarray, seed: int) -> list[float] | None:
    """95 % percentile interval of sum(per_group) / sum(count), the groups resampled (scipy); None
    for one group (nothing to resample); the figure itself when every group has the same ratio
    (every resample gives it: a model right everywhere, two models right on the same examples)."""
    from scipy import stats

    if len(count) < 2:
        return None
    ratio = per_group / count
    if np.ptp(ratio) == 0:
        return [float(ratio[0]), float(ratio[0])]
    ci = stats.bootstrap(
        (per_group, count),
        lambda x, n: x.sum() / n.sum(),
        paired=True,
        vectorized=False,
        n_resamples=DRAWS,
        method="percentile",
        rng=np.random.default_rng(seed),
    ).confidence_interval
    return [float(ci.low), float(ci.high)]


def _p(p: float) -> str:
    return f"{p:.3f}" if p >= 0.001 else "< 0.001"
