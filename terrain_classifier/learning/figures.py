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


FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}  # a figure's file name ending -> matplotlib's format


def figure_format(path: str | Path) -> str:
    """The format a figure's file name asks for, or ValueError naming the ones there are."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{path}: a figure is written as {', '.join(FORMATS)} (the name's ending), not {suffix!r}")
    return FORMATS[suffix]


def _save(fig: Any, path: str | Path) -> None:
    """A figure to a file of the format its name ends in (PNG elsewhere), atomically (a failing plot
    leaves no half-written file)."""
    from ..files import write_atomic

    kind = FORMATS.get(Path(path).suffix.lower(), "png")
    try:
        write_atomic(path, lambda f: fig.savefig(f, format=kind, dpi=110))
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


def replay_png(
    path: str | Path,
    bag: str,
    stamps: np.ndarray,
    samples: np.ndarray,
    channels: tuple[str, ...],
    steps: list[dict[str, Any]],
    classes: list[str],
    span: tuple[float, float] | None = None,
) -> Path:
    """``terrain replay --plot``: one recording on one time axis (header-stamp seconds from its first
    sample): its fused signals (each channel standardised, offset in turn), the truth and each step's
    class as coloured spans, and the step's probability beside the filtered estimate's; with ``span``
    (seconds from the first sample) only that part, its signals and the steps that overlap it."""
    plt = _pyplot()
    t0 = float(stamps[0]) if len(stamps) else 0.0
    if span is not None:
        keep = (stamps - t0 >= span[0]) & (stamps - t0 <= span[1])
        if not keep.any():
            raise ValueError(f"--plot-range {span[0]:g}:{span[1]:g} holds no sample of {bag} "
                             f"({float(stamps[-1] - t0) if len(stamps) else 0.0:.1f} s long)")  # fmt: skip
        stamps, samples = stamps[keep], samples[keep]
        steps = [s for s in steps if s["end"] - t0 > span[0] and s["start"] - t0 < span[1]]
    fig, (sig, cls, prob) = plt.subplots(3, 1, figsize=(11, 7), sharex=True, height_ratios=(3, 1.4, 1.2))
    z = (samples - np.nanmean(samples, 0)) / np.where(np.nanstd(samples, 0) > 0, np.nanstd(samples, 0), 1.0)
    for k, name in enumerate(channels):  # in greys: the colours are the classes'
        sig.plot(stamps - t0, z[:, k] + 4 * k, lw=0.5, color=("0.1", "0.45")[k % 2])
        sig.text(0, 4 * k, name, fontsize=6, va="center", ha="right")
    sig.set_yticks([])
    sig.set_title(f"{bag}: signals (standardised)")
    names = [*classes, *sorted({s["truth"] for s in steps if s["truth"]} - set(classes)), "unknown"]
    colour = {c: plt.cm.tab10(i % 10) for i, c in enumerate(names)}
    for row, key in ((1, "truth"), (0, "label"), (-1, "estimate")):
        for s in steps:
            value = s[key]
            if value:
                cls.barh(row, s["end"] - s["start"], left=s["start"] - t0, color=colour[value], height=0.8)
    cls.set_yticks([1, 0, -1], ["truth", "step", "estimate"])
    cls.legend(handles=[plt.Rectangle((0, 0), 1, 1, color=colour[c]) for c in names], labels=names,
               fontsize=7, ncol=len(names), loc="upper center", bbox_to_anchor=(0.5, 1.35))  # fmt: skip
    ends = [s["end"] - t0 for s in steps]
    prob.step(ends, [s["probability"] for s in steps], where="pre", label="step's class")
    prob.step(ends, [s["estimate_probability"] for s in steps], where="pre", label="estimate")
    prob.set_ylim(0, 1.05)
    prob.set_ylabel("probability")
    prob.set_xlabel("s from the first sample")
    if span is not None:
        prob.set_xlim(*span)
    prob.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    _save(fig, path)
    return Path(path)
