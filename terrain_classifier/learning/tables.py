"""The paper's table layouts for the terminal: k-fold figures per model, and the label-fraction rows."""

from __future__ import annotations

from typing import Any


def format_table(figures: dict[str, dict[str, Any]]) -> str:
    """Mean %, SD %, Min %, Max % of the accuracy over the folds, plus macro-F1, one row per model."""
    lines = [f"{'model':<16} {'Mean %':>7} {'SD %':>6} {'Min %':>6} {'Max %':>6} {'macro-F1':>8}"]
    failed = []
    for name, f in figures.items():
        a = f["accuracy"]
        if a is None:
            lines.append(f"{name:<16} {'every fold failed':>38}")
        else:
            lines.append(
                f"{name:<16} {100 * a['mean']:7.2f} {100 * a['sd']:6.2f} {100 * a['min']:6.2f} "
                f"{100 * a['max']:6.2f} {f['macro_f1']:8.3f}" + (" *" if f.get("failed_folds") else "")
            )
        failed += f.get("failed_folds", [])
    if failed:
        lines.append(f"* over the folds that ran; failed: {', '.join(failed)}")
    return "\n".join(lines)


def _fraction_cell(arm: dict[str, Any]) -> str:
    """Mean +/- SD over the repeats that ran (``*``: some failed), or ``failed`` when none did."""
    if arm["mean"] is None:
        return "failed"
    return f"{100 * arm['mean']:6.2f} +/- {100 * arm['sd']:4.1f}" + ("*" if arm.get("failed") else "")


def format_fraction_row(row: dict[str, Any]) -> str:
    cells = [_fraction_cell(row[k]) for k in ("supervised", "fe", "fe_ft")]
    return f"{100 * row['fraction']:8.1f} " + " ".join(f"{c:>15}" for c in cells)


def format_fraction_table(rows: list[dict[str, Any]]) -> str:
    header = f"{'labels %':>8} {'supervised %':>15} {'FE %':>15} {'FE+FT %':>15}"
    lines = [header, *map(format_fraction_row, rows)]
    if any(row[k].get("failed") for row in rows for k in ("supervised", "fe", "fe_ft")):
        lines.append("* over the repeats that ran; the failed tasks are named above and in the JSON")
    return "\n".join(lines)
