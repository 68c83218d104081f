"""``terrain tune``: an experiment config chosen on grouped inner folds of the user's own data."""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Any

from .common import add_config_options, at_least_2, learning_parser, overrides, positive, runs

_DURATION = re.compile(r"(\d+(?:\.\d+)?)\s*([smh]?)")


def duration(text: str) -> float:
    """``90``, ``90s``, ``30m``, ``2h``: seconds."""
    m = _DURATION.fullmatch(text.strip())
    if m is None or float(m[1]) <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a duration: a number of seconds, or 30m, 2h")
    return float(m[1]) * {"": 1, "s": 1, "m": 60, "h": 3600}[m[2]]


def add(sub: Any) -> None:
    t = learning_parser(
        sub,
        "tune",
        "choose an experiment config for your robot on grouped inner folds of your data (Optuna)",
        "config (YAML)",
        description="Optuna's TPE over the front-end's frame length and bands, the cell and its units, dropout, "
        "L2, the learning rate and the head, each trial scored on grouped inner folds of DATA (whole recordings "
        "held out) and stopped early when it falls behind; the study is kept in OUT.optuna.log beside the output, "
        "so the same command resumes it. Writes OUT: base plus the chosen keys, with comments naming the study.",
    )
    add_config_options(t)
    t.add_argument("--budget", type=duration, default=None, help="stop starting trials after this long (90s, 30m, 2h)")
    t.add_argument("--trials", type=positive, default=None, help="trials in the study in all (with a resumed one)")
    t.add_argument("--folds", type=at_least_2, default=3, help="grouped inner folds per trial (default 3)")
    t.add_argument("--seed", type=int, default=0, help="the sampler's and the folds' seed")
    t.add_argument(
        "--ray", nargs="?", const="local", metavar="ADDRESS", help="run each trial's folds as Ray tasks, side by side"
    )
    t.add_argument(
        "--test",
        nargs="+",
        metavar="TEST",
        help="recordings the study never reads: after it, the chosen config and its base are trained on DATA and "
        "scored on these (the figure to report for the tuned config); a recording in DATA too is refused",
    )
    runs(t, run, quiet=True)


def _base_path(args: argparse.Namespace) -> Path:
    """The config the study starts from: --config, else the one evaluate reads the data with (the
    shipped config of the robot given or recorded, as load_experiment picks it)."""
    from ..data.bags import recorded_robot
    from ..learning.config import ConfigError, default_config_path

    path = Path(args.config) if args.config else default_config_path(args.robot or recorded_robot(args.data) or "dyret")
    if path is None:
        raise ConfigError("no --config given and no shipped config is installed: pass --config FILE")
    return path


def run(args: argparse.Namespace) -> int:
    from ..learning.crossval import load_protocol
    from ..learning.tasks import RaySettings, ray_session
    from ..learning.tuning import best_trials, states, tune
    from .common import experiment, report_load

    if args.budget is None and args.trials is None:
        raise ValueError("give --budget (30m) or --trials (N), or both: a study needs an end")
    if Path(args.config or "").suffix not in ("", ".yaml", ".yml"):
        raise ValueError("--config: terrain tune starts from a YAML config (the output names it as its base)")
    exp = experiment(args)  # the base config with --robot and --set, checked before a bag is read
    base = _base_path(args)
    if args.test:
        from ..learning.crossval import check_apart

        check_apart(args.data, args.test)
    fixed = overrides(args) + ([f"data.robot={args.robot}"] if args.robot else [])
    examples = load_protocol(args.data, exp, "grouped", args.folds)
    report_load(examples)
    if not args.quiet and not args.ray:  # a line before the study: a trial's time, at most
        from ..learning.pace import probe
        from ..learning.protocols import make_folds

        if (pace := probe(exp, examples, *make_folds(examples, args.folds, args.seed)[0])) is not None:
            trials = max(1, int(args.budget // max(args.folds * pace.fold_s, 1e-9))) if args.budget else 0
            budget = f"; the budget holds at least {trials} trials" if args.budget else ""
            print(pace.line(args.folds, "a trial") + budget, file=sys.stderr, flush=True)
    ray = RaySettings(None if args.ray == "local" else args.ray) if args.ray else None

    with ray_session(ray):
        trials, journal = tune(examples, base, Path(args.out), args.budget, args.trials, args.folds, args.seed, ray,
                               fixed, progress=not args.quiet)  # fmt: skip
    counts = states(trials)
    print(f"study {journal}: {len(trials)} trials ({counts['COMPLETE']} complete, {counts['PRUNED']} pruned, "
          f"{counts['FAIL']} failed)")  # fmt: skip
    print("best trials (mean held-out accuracy over the inner folds):")
    for t in best_trials(trials):
        keys = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in t.params.items())
        print(f"  {100 * (t.value or 0):6.2f} %  trial {t.number}: {keys}")
    print(f"wrote {args.out}")
    if args.test:
        _report_on_test(args, exp, base, fixed)
    return 0


def _report_on_test(args: argparse.Namespace, exp: Any, base: Path, fixed: list[str]) -> None:
    """The tuned config and its base, each trained on DATA and scored on TEST's recordings, which
    the study never read: the tuned config's figure to report, beside the one it would replace."""
    from ..learning.compare import against_reference, format_paired
    from ..learning.config import experiment_for
    from ..learning.crossval import cross_validate, held_out
    from ..learning.tables import format_table
    from ..learning.zoo import rnn_choice

    tuned = experiment_for(args.data, args.out, fixed)
    examples, split = held_out(args.data, args.test, exp)
    choices = [rnn_choice(tuned, "tuned"), rnn_choice(exp, f"base ({base.name})")]
    print(f"on TEST ({len(split[0][1])} steps of recordings the study never read), trained on DATA:")
    figures, outcomes, _ = cross_validate(choices, examples, split, exp.channels, exp.fit.seed, progress=False)
    print(format_table(figures))
    print(format_paired(against_reference(outcomes, "tuned", split, examples.groups, exp.fit.seed)))
