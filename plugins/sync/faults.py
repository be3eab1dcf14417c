"""Labelling faults injected straight into the key markers, to measure how well keystroke
detection stands up to a labeller's mistakes independently of any one labeller.

Three kinds, each placed over a keystroke's onset (where a fault costs the most):

* `swap` — the key marker's label and the pressing finger's nail label exchange points
  for a few frames (the labeller's commonest mistake near the keys);
* `ghost` — the key marker's label jumps to a stray point 3–30 mm away for a few frames;
* `dropout` — the key marker is missing for a few frames.

Used by `benchmarks/sync.py` and the tests; never by the stage.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.model import Capture

FINGERS = ("THUMB", "INDEX", "MIDDLE", "RING", "LITTLE")


@dataclass(frozen=True)
class Press:
    """A true keystroke: key, onset (capture s) and the finger that pressed it
    (PIG convention: 1..5 right hand, -1..-5 left hand)."""

    midi: int
    time_s: float
    finger: int


def nail_of(finger: int) -> str:
    return f"{'L' if finger < 0 else 'R'}_{FINGERS[abs(finger) - 1]}_NAIL"


def inject_key_faults(capture: Capture, presses: list[Press], share: float = 0.08,
                      seed: int = 0) -> tuple[Capture, list[dict]]:
    """A copy of `capture` with `share` of the presses hit by each fault kind (disjoint
    presses), and the list of faults made ({kind, midi, time_s, first, last})."""
    rng = np.random.default_rng(seed)
    pos = capture.positions.copy()
    filled = capture.filled.copy()
    names = capture.names
    F = capture.n_frames
    cand = [p for p in presses if f"KEY_{p.midi}" in names]
    order = rng.permutation(len(cand))
    n = int(round(share * len(cand)))
    faults = []
    for kind_i, kind in enumerate(("swap", "ghost", "dropout")):
        for idx in order[kind_i * n:(kind_i + 1) * n]:
            p = cand[idx]
            j = names.index(f"KEY_{p.midi}")
            f0 = int(round(p.time_s * capture.rate)) - capture.first_frame
            a = int(rng.integers(1, 4))
            b = int(rng.integers(2, 9)) if kind != "dropout" else int(rng.integers(3, 13))
            s, e = max(0, f0 - a), min(F, f0 + b + 1)
            if kind == "swap":
                nail = nail_of(p.finger)
                if nail not in names:
                    continue
                k = names.index(nail)
                pos[s:e, [j, k]] = pos[s:e, [k, j]]
                filled[s:e, [j, k]] = filled[s:e, [k, j]]
            elif kind == "ghost":
                d = rng.normal(size=3)
                d *= rng.uniform(3.0, 30.0) / np.linalg.norm(d)
                jitter = rng.normal(0, 0.3, (e - s, 3))
                pos[s:e, j] = pos[s:e, j] + d + jitter
                filled[s:e, j] = False
            else:
                pos[s:e, j] = np.nan
                filled[s:e, j] = False
            faults.append({"kind": kind, "midi": p.midi, "time_s": p.time_s,
                           "first": s, "last": e - 1})
    out = Capture(pos, list(names), capture.rate, filled=filled, first_frame=capture.first_frame,
                  source=capture.source, meta=dict(capture.meta))
    return out, faults
