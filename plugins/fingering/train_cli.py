"""File handling of `pianocg fingering-train PIG... -o TABLE.toml`: read every fingered
PIG file (all are checked before anything is written), count its finger pairs, fit the
learned model and refine it on the densely fingered files (`training.py`), and write it as a table `pianocg fingering --cost-table`
loads (`learned.write_table`)."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from workbench.errors import InputError
from workbench.io import read_score

from .learned import N_BINS, LearnedWeights, builtin_model, write_table
from .training import REFINE_MIN_SHARE, count_pairs, examples_of, fingered_share, train_from

CREDIT = ("Trained with pianocg fingering-train on {n} fingered PIG file(s); credit the "
          "fingerings' editors and typesetters, and keep their licence terms.")


def default_weights() -> LearnedWeights:
    """The built-in model's mixing weights (what the shipped table was trained with)."""
    try:
        return builtin_model().weights
    except InputError:  # no shipped table (a fresh checkout before training): the code's defaults
        return LearnedWeights()


def run_train(args) -> int:
    import numpy as np

    t0 = time.perf_counter()
    out = Path(args.output)
    if out.suffix.lower() != ".toml":
        raise InputError(out, "the learned table must be written as .toml")
    paths = [Path(p) for p in args.pigs]
    for p in paths:
        if not p.is_file():
            raise InputError(p, "no such PIG file")
        if p.suffix.lower() not in {".txt", ".pig"}:
            raise InputError(p, "training reads PIG fingering text (.txt)")
        if out.exists() and out.resolve() == p.resolve():
            raise InputError(out, "output would overwrite an input")
    counts = np.zeros((5, 5, N_BINS, 4))
    examples = []
    for p in paths:  # read and counted before anything is written
        score = read_score(p)
        counts += count_pairs(score)
        if fingered_share(score) >= REFINE_MIN_SHARE:
            examples += examples_of(score)
    if counts.sum() == 0:
        raise InputError(paths[0] if len(paths) == 1 else None,
                         "no two consecutive fingered single notes in one hand: nothing to learn")
    w = default_weights()
    if args.prior_strength is not None:
        if not args.prior_strength >= 0:
            raise InputError(None, f"--prior-strength {args.prior_strength}: must be ≥ 0")
        w = replace(w, prior_strength=float(args.prior_strength))
    if args.ergonomic is not None:
        if not args.ergonomic >= 0:
            raise InputError(None, f"--ergonomic {args.ergonomic}: must be ≥ 0")
        w = replace(w, ergonomic=float(args.ergonomic))
    if getattr(args, "epochs", None) is not None:
        if not args.epochs >= 0:
            raise InputError(None, f"--epochs {args.epochs}: must be ≥ 0")
        w = replace(w, refine_epochs=float(args.epochs))
    model = train_from(counts, examples, w, source=str(out))
    out.parent.mkdir(parents=True, exist_ok=True)
    write_table(out, model, [CREDIT.format(n=len(paths)), *(getattr(args, "credit", None) or [])])
    if getattr(args, "report", None):
        from workbench.commands.common import write_report

        write_report(args.report, {"files": len(paths), "pairs": int(counts.sum()),
                                   "refined_on": len(examples),
                                   "output": str(out), "command_s": time.perf_counter() - t0})
    return 0
