"""`pianocg animate SCORE [--fingering PIG.txt] -o ANIM.bvh [--markers M.c3d] [--report R.json]`

Without `--fingering` the registered `fingering` stage chooses the fingering first (if it
is not installed, a plain fallback fingering is used and the run says so)."""

from __future__ import annotations

import sys
from pathlib import Path

from workbench.commands.common import check_output, run_stage_on, write_report
from workbench.errors import InputError, StageUnavailable
from workbench.io import read_pig, read_score, write_c3d
from workbench.io.bvh import write_bvh
from workbench.stages import registry


def _fingering_for(score, score_path: str, fingering_path: str | None):
    if fingering_path:
        return read_pig(fingering_path), "given"
    try:
        registry().get("fingering")
    except StageUnavailable:
        from .simple_fingering import simple_fingering

        print("animate: the fingering stage is not installed; using the plain fallback "
              "fingering", file=sys.stderr)
        return simple_fingering(score), "fallback"
    res = run_stage_on("fingering", {"score": score})
    return res.outputs["fingering"], "fingering stage"


def run_cli(args) -> int:
    score_path = args.score
    score = read_score(score_path)
    outs = [args.output, args.markers, args.report]
    for o in outs:
        if o:
            check_output(o, score_path, args.fingering)
    if not str(args.output).lower().endswith(".bvh"):
        raise InputError(args.output, "the animation output must be a .bvh file")
    if args.markers and not str(args.markers).lower().endswith(".c3d"):
        raise InputError(args.markers, "the markers output must be a .c3d file")
    fingering, how = _fingering_for(score, score_path, args.fingering)
    res = run_stage_on("bone_solver", {"score": score, "fingering": fingering})
    write_bvh(args.output, res.outputs["animation"])
    if args.markers:
        write_c3d(args.markers, res.outputs["markers"])
    rep = dict(res.report)
    rep["fingering"] = how
    rep["problems"] = [p.to_dict() for p in res.problems]
    write_report(args.report, rep)
    for p in res.problems:
        print(f"animate: {p.kind}: {p.message}", file=sys.stderr)
    n = len(rep["keystrokes"])
    print(f"{Path(args.output)}: {n} keystrokes, {rep['frames']} frames at "
          f"{rep['frame_rate']:g} Hz, max error {rep['error_max_mm'] or 0:.2f} mm, "
          f"solve {rep['solve_s']:.1f} s for {rep['music_s']:.1f} s of music "
          f"(kernels ready in {rep.get('compile_s', 0.0):.1f} s before)"
          + {"process": " (hands in 2 processes)", "thread": " (hands in 2 threads)"}.get(
              rep.get("parallel"), ""))
    return 0
