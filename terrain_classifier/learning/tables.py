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


def format_fraction_row(row: dict[str, Any]) -> str:
    cells = [f"{100 * row[k]['mean']:6.2f} +/- {100 * row[k]['sd']:4.1f}" for k in ("supervised", "fe", "fe_ft")]
    return f"{100 * row['fraction']:8.1f} " + " ".join(f"{c:>14}" for c in cells)


def format_fraction_table(rows: list[dict[str, Any]]) -> str:
    header = f"{'labels %':>8} {'supervised %':>14} {'FE %':>14} {'FE+FT %':>14}"
    return "\n".join([header, *map(format_fraction_row, rows)])
