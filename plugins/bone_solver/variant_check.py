"""The same bone solve under other BLAS kernels: does the motion depend on rounding?

OpenBLAS picks its compute kernels by CPU (`OPENBLAS_CORETYPE` overrides the choice); the
kernels round differently (FMA or not, other summation orders). A solver whose decisions
flip on the last bit of a comparison gives another motion on another CPU. This module
runs one short solve in a subprocess per kernel choice and compares the motion's figures:
the largest fingertip error, the summed load, the penetration events and the unreachable
keystrokes (`compare`, with the tolerances of VARIANT_TOL).

    python -m pianocg_plugins.bone_solver.variant_check [--events N] [--piece NAME]

prints the figures of one solve as JSON (run it with `OPENBLAS_CORETYPE` set);
`run_variants(("Haswell", "Sandybridge"))` runs it under each and returns the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from dataclasses import dataclass


@dataclass(frozen=True)
class VariantTolerance:
    """How far two kernels' solves of the same music may differ (issue 16)."""
    tip_error_mm: float = 0.1      # largest fingertip error, absolute
    load_rel: float = 0.02         # summed load, relative
    # penetration events and unreachable keystrokes: equal


VARIANT_TOL = VariantTolerance()
PIECES = ("exercise", "k545", "maple_leaf")
CORPUS = {"k545": "mozart/k545/movement1_exposition", "maple_leaf": "joplin/maple_leaf_rag"}


def figures(anim) -> dict:
    """The compared figures of one animation."""
    from .evaluate import load_and_jerk, penetration, keystrokes

    rows = [r for r in keystrokes(anim) if not r.get("unreachable")]
    return {"tip_error_max_mm": max((r["error_mm"] for r in rows), default=0.0),
            "load": float(load_and_jerk(anim)["load"]),
            "penetration_events": int(penetration(anim)["events"]),
            "unreachable": len(anim.unreachable),
            "keystrokes": len(anim.strikes)}


def score_for(piece: str, events: int):
    """The score and fingering of `piece` (PIECES), its first `events` events (0: all)."""
    from workbench.model import Fingering

    if piece == "exercise":
        from .exercises import scale_arpeggio_exercise
        score, fing = scale_arpeggio_exercise()
    elif piece in CORPUS:
        from music21 import corpus

        from workbench.io import read_score

        from .simple_fingering import simple_fingering
        score = read_score(corpus.getWork(CORPUS[piece]))
        fing = None
    else:
        raise ValueError(f"piece {piece!r}: one of {', '.join(PIECES)}")
    if events:
        score = score.truncated(events)
        if fing is not None:
            fing = Fingering([n for n in fing.notes if n.event < events], source=fing.source)
    if fing is None:
        fing = _fingering(score) or simple_fingering(score)
    return score, fing


def _fingering(score):
    """The registered fingering stage's fingering, or None where it is not installed."""
    from workbench.errors import StageUnavailable
    from workbench.stages import Progress, make_params, registry

    try:
        cls = registry().get("fingering")
    except StageUnavailable:
        return None
    return cls().run({"score": score}, make_params(cls.Params), Progress()).outputs["fingering"]


def solve_figures(piece: str = "exercise", events: int = 0) -> dict:
    """Solve `piece` here (the hands one after the other) and return its `figures`."""
    from .pipeline import animate

    score, fing = score_for(piece, events)
    out = figures(animate(score, fing, workers=1, compile_first=False))
    out["blas"] = blas_kernels()
    return out


def blas_kernels() -> list[str]:
    """The kernel families the loaded OpenBLAS libraries chose (numpy's and scipy's), e.g.
    ["Haswell", "Haswell"]; [] where the BLAS is not OpenBLAS."""
    import numpy  # noqa: F401  (their BLAS loaded)
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_info

    return sorted(str(i.get("architecture")) for i in threadpool_info()
                  if i.get("internal_api") == "openblas")


def run_variants(coretypes, piece: str = "exercise", events: int = 0,
                 timeout_s: float = 900.0) -> dict[str, dict]:
    """`solve_figures` in one subprocess per OpenBLAS kernel choice: {coretype: figures}."""
    out = {}
    for ct in coretypes:
        env = dict(os.environ, OPENBLAS_CORETYPE=ct)
        r = subprocess.run([sys.executable, "-m", __name__, "--piece", piece,
                            "--events", str(events)], env=env, capture_output=True, text=True,
                           timeout=timeout_s)
        if r.returncode != 0:
            raise RuntimeError(f"the solve under OPENBLAS_CORETYPE={ct} failed: "
                               f"{r.stderr.strip().splitlines()[-1:]}")
        out[ct] = json.loads(r.stdout.strip().splitlines()[-1])
    return out


def compare(a: dict, b: dict, tol: VariantTolerance = VARIANT_TOL) -> list[str]:
    """How the figures `a` and `b` differ beyond `tol` (empty: the same motion)."""
    bad = []
    if abs(a["tip_error_max_mm"] - b["tip_error_max_mm"]) > tol.tip_error_mm:
        bad.append(f"tip error max {a['tip_error_max_mm']:.3f} vs {b['tip_error_max_mm']:.3f} mm")
    if abs(a["load"] - b["load"]) > tol.load_rel * max(abs(a["load"]), abs(b["load"])):
        bad.append(f"summed load {a['load']:.2f} vs {b['load']:.2f}")
    for k in ("penetration_events", "unreachable", "keystrokes"):
        if a[k] != b[k]:
            bad.append(f"{k.replace('_', ' ')} {a[k]} vs {b[k]}")
    return bad


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="variant_check", description=__doc__.split("\n")[0])
    p.add_argument("--piece", default="exercise", choices=PIECES)
    p.add_argument("--events", type=int, default=0, help="only the first N events (0: all)")
    a = p.parse_args(argv)
    print(json.dumps(solve_figures(a.piece, a.events)))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
