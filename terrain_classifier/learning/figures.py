"""PNG figures for ``terrain evaluate --report``: confusion matrices and the PCA of the GRU state
through a step (the paper's Fig. 4), and the label-fraction curves."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..data.datasets import Examples
    from .crossval import FoldOutcome
    from .network import TerrainModel

FRACTIONS = (0.1, 0.4, 0.7, 1.0)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path) -> None:
    """A figure to a PNG file, atomically (a failing plot leaves no half-written file)."""
    from ..files import write_atomic

    try:
        write_atomic(path, lambda f: fig.savefig(f, format="png", dpi=110))
    finally:
        _pyplot().close(fig)


def confusion_png(path: Path, name: str, figures: dict[str, Any]) -> Path:
    from sklearn.metrics import ConfusionMatrixDisplay

    plt = _pyplot()
    cm = np.asarray(figures["confusion"])
    fig, ax = plt.subplots(figsize=(1.1 * len(cm) + 2, 1.1 * len(cm) + 1.5))
    ConfusionMatrixDisplay(cm, display_labels=figures["classes"]).plot(ax=ax, colorbar=False, xticks_rotation=45)
    a = figures["accuracy"]
    ax.set_title(f"{name}: {100 * a['mean']:.1f} +/- {100 * a['sd']:.1f} % (pooled over folds)")
    fig.tight_layout()
    _save(fig, path)
    return path


def hidden_states(model: TerrainModel, steps: list[np.ndarray], fractions: tuple[float, ...] = FRACTIONS) -> np.ndarray:
    """(fractions, steps, hidden): the last RNN layer's state after each fraction of every step
    (the model's channels), from the same streaming RNN the node runs."""
    from ..core.streaming import StreamingRNN

    rnn = StreamingRNN(model.runtime())
    out = np.zeros((len(fractions), len(steps), rnn.hidden))
    for j, step in enumerate(steps):
        marks = {max(1, int(round(f * len(step)))): i for i, f in enumerate(fractions)}
        rnn.reset()
        for n, x in enumerate(step, start=1):
            rnn.update(x)
            if n in marks:
                out[marks[n], j] = rnn.h[-1]
    return out


def pca_png(path: Path, name: str, model: TerrainModel, steps: list[np.ndarray], labels: list[str]) -> Path:
    from sklearn.decomposition import PCA

    plt = _pyplot()
    states = hidden_states(model, steps)
    pca = PCA(2).fit(states.reshape(-1, states.shape[-1]))
    fig, axes = plt.subplots(1, len(FRACTIONS), figsize=(4 * len(FRACTIONS), 4), sharex=True, sharey=True)
    classes = sorted(set(labels))
    colours = plt.get_cmap("tab10")
    for ax, f, s in zip(axes, FRACTIONS, states):
        z = pca.transform(s)
        for k, c in enumerate(classes):
            m = np.array([lab == c for lab in labels])
            ax.scatter(z[m, 0], z[m, 1], s=8, color=colours(k % 10), label=c)
        ax.set_title(f"{name}: {int(100 * f)} % of the step")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    return path


def write_report(
    folder: str | Path, figures: dict[str, dict[str, Any]], outcomes: dict[str, list[FoldOutcome]], ds: Examples
) -> list[Path]:
    """A confusion matrix per model; the PCA of the first RNN's state (its last fold's test steps)."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written = [confusion_png(out / f"confusion_{name}.png", name, f) for name, f in figures.items()]
    for name, folds in outcomes.items():
        last = folds[-1]
        if last.model is not None and last.test_index is not None and len(last.test_index):
            steps = ds.subset(last.test_index).columns(last.model.channels)
            written.append(pca_png(out / f"pca_{name}.png", name, last.model, steps, last.y_true))
            break
    return written


def label_fraction_png(path: str | Path, rows: list[dict[str, Any]], title: str = "") -> Path:
    """Accuracy against the labelled fraction, one curve per method with its SD band (Fig. 3)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    x = [100 * r["fraction"] for r in rows]
    for key, label in (("supervised", "supervised only"), ("fe", "FE"), ("fe_ft", "FE+FT")):
        if key not in rows[0]:
            continue
        # an arm that failed at a fraction (mean None) leaves a gap in its curve
        m = np.array([np.nan if r[key]["mean"] is None else 100 * r[key]["mean"] for r in rows])
        sd = np.array([np.nan if r[key]["sd"] is None else 100 * r[key]["sd"] for r in rows])
        ax.plot(x, m, marker="o", label=label)
        ax.fill_between(x, m - sd, m + sd, alpha=0.2)
    ax.set_xlabel("labelled data (%)")
    ax.set_ylabel("accuracy (%)")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
    return Path(path)
