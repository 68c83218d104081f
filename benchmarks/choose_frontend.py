"""Choose the front-end on validation splits of the training folds, never on a test fold.

For each candidate network and each outer fold of the protocol, the model is trained on the fold's
training part only; its figure is the accuracy on the validation split that ``fit`` carves from
those training groups (what early stopping already uses). With ``--inner K`` the figure is an
inner K-fold of the protocol over each outer fold's training part instead (trained on K-1 inner
folds, scored on the one left out; pooled over every inner and outer fold): on Vulpi grouped, the
validation split is about 40 windows, too few to tell candidates apart. The test folds are not
read. With ``--repeats R`` the inner folds are drawn R times (repeat r > 0 from other seeds, for the
inner split and the networks alike; repeat 0 is the single draw): two candidates within a few tenths
of a point on one draw are told apart, or not, by the spread over the draws. The grouped protocol's
splitter (scikit-learn's StratifiedGroupKFold) shuffles only to break ties between recordings of
equal size, so two draws can hold out the same recordings: the script prints how many of the
draws' inner splits are distinct, for each outer fold (on Vulpi grouped, 9 of 15 at 3 draws; the
draws then differ by their network seeds alone); ``--random-splits`` draws them instead from a
shuffled StratifiedKFold over the groups, stratified by class. Prints a table (mean
and SD over the outer folds, and over the repeats, training seconds) and writes JSON.

    python benchmarks/choose_frontend.py DATA [--config config/vulpi.yaml] [--protocol grouped|partition]
        [--folds 5] [--inner 0] [--repeats 1] [--candidates none,stft:32:16:8,...] --json FILE
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from terrain_classifier.data.datasets import Examples
from terrain_classifier.files import write_json
from terrain_classifier.learning.config import ExperimentConfig, apply_overrides, experiment_for, validate
from terrain_classifier.learning.crossval import fold_seed, load_protocol
from terrain_classifier.learning.protocols import folds_over_groups, make_folds
from terrain_classifier.learning.training import fit
from terrain_classifier.learning.zoo import BASELINES, fit_predict, rnn_choice


def candidate(exp: ExperimentConfig, text: str) -> ExperimentConfig:
    """``none`` (the per-sample GRU) or ``stft:WINDOW:HOP:BANDS``, then optional ``;section.key=value``
    overrides (``stft:16:8:4;fit.augment_gain=0.15``). A baseline's name (``psd_svm``, with
    ``--inner``) scores it on the same inner folds, for reference."""
    if text in BASELINES:
        return exp
    front, *overrides = text.split(";")
    if front == "none":
        settings = ["net.frontend=none"]
    else:
        _, window, hop, bands = front.split(":")
        settings = ["net.frontend=stft", f"net.window={window}", f"net.hop={hop}", f"net.bands={bands}"]
    return validate(apply_overrides(exp.to_dict(), settings + overrides), text)


def inner_folds(
    part: Examples, inner: int, seed: int, k: int, r: int, random_splits: bool = False
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Draw ``r`` of the inner folds of outer fold ``k``'s training part: the protocol's own splitter,
    or (``random_splits``) a shuffled StratifiedKFold over the part's groups (recordings, or time
    blocks), stratified by each group's class, whose draws differ where the protocol's may not."""
    draw_seed = seed + 100 + k + 1000 * r
    return folds_over_groups(part, inner, draw_seed) if random_splits else make_folds(part, inner, draw_seed)


def distinct_inner_splits(
    examples: Examples,
    folds: list[tuple[np.ndarray, np.ndarray]],
    inner: int,
    repeats: int,
    seed: int,
    random_splits: bool = False,
) -> list[int]:
    """For each outer fold, how many of the ``repeats`` draws of its inner folds are different splits
    (a split: the set of held-out group sets)."""
    out = []
    for k, (train, _test) in enumerate(folds):
        part = examples.subset(train)
        groups = np.asarray(part.groups)
        splits = {
            frozenset(
                frozenset(groups[ival].tolist()) for _, ival in inner_folds(part, inner, seed, k, r, random_splits)
            )
            for r in range(repeats)
        }
        out.append(len(splits))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", nargs="+")
    p.add_argument("--config")
    p.add_argument("--protocol", default="grouped", choices=["grouped", "partition"])
    p.add_argument("--folds", type=int, default=5)
    p.add_argument(
        "--inner", type=int, default=0, help="inner folds over each training part (0: fit's validation split)"
    )
    p.add_argument("--repeats", type=int, default=1, help="with --inner: draws of the inner folds (and network seeds)")
    p.add_argument(
        "--random-splits",
        action="store_true",
        help="with --inner: inner folds from a shuffled StratifiedKFold over the groups (every draw its own split)",
    )
    p.add_argument(
        "--candidates", default="none,stft:16:8:4,stft:32:8:8,stft:32:16:8,stft:64:16:16", help="comma-separated"
    )
    p.add_argument("--set", action="append", default=[], help="config overrides for every candidate")
    p.add_argument("--json", required=True)
    a = p.parse_args()
    if not a.inner and set(a.candidates.split(",")) & set(BASELINES):
        p.error("a baseline among --candidates is scored with --inner only")
    if a.random_splits and not a.inner:
        p.error("--random-splits draws inner folds: it needs --inner")
    if a.repeats < 1 or (a.repeats > 1 and not a.inner):
        p.error(f"--repeats must be 1 or more, and above 1 only with --inner, not {a.repeats}")
    exp = experiment_for(a.data, a.config, a.set)
    examples = load_protocol(a.data, exp, a.protocol, a.folds)
    folds = make_folds(examples, a.folds, fold_seed(a.protocol, None, exp))
    distinct = (
        distinct_inner_splits(examples, folds, a.inner, a.repeats, exp.fit.seed, a.random_splits)
        if a.repeats > 1
        else None
    )
    if distinct:
        print(f"distinct inner splits over {a.repeats} draws, per outer fold: {distinct} "
              f"({sum(distinct)} of {a.repeats * len(folds)})", flush=True)  # fmt: skip
    rows = {}
    for text in a.candidates.split(","):
        cand = candidate(exp, text)
        draws, secs = [], []
        for r in range(a.repeats):
            val = []
            for k, (train, _test) in enumerate(folds):  # the test part of each fold is never read
                started = time.perf_counter()
                seeded = replace(cand, fit=replace(cand.fit, seed=exp.fit.seed + k + 1000 * r))
                part = examples.subset(train)
                if a.inner:
                    right = total = 0
                    model = BASELINES[text] if text in BASELINES else rnn_choice(seeded)
                    for itrain, ival in inner_folds(part, a.inner, exp.fit.seed, k, r, a.random_splits):
                        held = part.subset(ival)
                        guess, _ = fit_predict(
                            model, part.subset(itrain), held, cand.channels, examples.classes, seeded.fit.seed
                        )
                        right += sum(g == t for g, t in zip(guess, held.labels))
                        total += len(held)
                    val.append(right / total)
                else:
                    val.append(fit(part, seeded, progress=False).val_accuracy)
                secs.append(time.perf_counter() - started)
            draws.append(val)
        means = [float(np.mean(v)) for v in draws]
        val = draws[0]
        rows[text] = {"val_accuracy": val, "mean": float(np.mean(means)), "sd": float(np.std(val, ddof=1)),
                      "seconds_per_fold": float(np.median(secs))}  # fmt: skip
        spread = ""
        if a.repeats > 1:
            rows[text] |= {"draws": draws, "draw_means": means, "draw_sd": float(np.std(means, ddof=1))}
            spread = f"; {a.repeats} draws: " + " ".join(f"{100 * m:.2f}" for m in means)
        print(f"{text:<16} validation {100 * np.mean(means):6.2f} +/- {100 * np.std(val, ddof=1):5.2f} %  "
              f"({np.median(secs):.0f} s a fold{spread})", flush=True)  # fmt: skip
    best = max((t for t in rows if t not in BASELINES), key=lambda t: rows[t]["mean"], default=None)
    print(f"best front-end on validation: {best}")
    write_json(
        a.json,
        {
            "protocol": a.protocol,
            "folds": a.folds,
            "inner": a.inner,
            "data": a.data,
            "candidates": rows,
            "best": best,
            "distinct_inner_splits": distinct,
            "random_splits": a.random_splits,
        },
    )


if __name__ == "__main__":
    main()
