"""Handlers of `pianocg model-from` and `pianocg label` (parsers in workbench/commands)."""

from __future__ import annotations

from pathlib import Path

from workbench.errors import InputError
from workbench.io import read_capture, read_markerset, write_c3d, write_markerset


def _check_output(out: str | Path, *inputs: str | Path) -> Path:
    o = Path(out)
    for i in inputs:
        if i is not None and Path(i).exists() and o.exists() and o.resolve() == Path(i).resolve():
            raise InputError(o, "output would overwrite an input")
    return o


def _frames(text: str | None, path: str) -> tuple[int, int] | None:
    if not text:
        return None
    a, sep, b = text.partition(":")
    try:
        return int(a), int(b)
    except ValueError:
        raise InputError(path, f"--frames {text!r}: expected A:B (first frame, end frame)") from None


def run_model_from(args) -> int:
    from .learn import learn_model

    out = _check_output(args.output, args.capture)
    cap = read_capture(args.capture)
    learned: dict = {}
    ms = learn_model(cap, _frames(args.frames, args.capture), name=Path(args.capture).stem, report=learned)
    write_markerset(out, ms)
    print(f"{out}: {len(ms.markers)} markers, {len(ms.links)} links, {len(ms.clusters)} rigid clusters")
    late = learned.get("late_markers", {})
    if late:
        a, b = learned["frames"]
        spans = ", ".join(f"{n} {s}:{e}" for n, (s, e) in sorted(late.items(), key=lambda kv: kv[1]))
        print(f"  not seen in frames {a}:{b}, learned from their first frames: {spans}")
    return 0


def run_label(args) -> int:
    from workbench.commands.common import run_stage_on, write_report

    out = _check_output(args.output, args.capture, args.model)
    report = getattr(args, "report", None)
    if report:
        _check_output(report, args.capture, args.model)
    ms = read_markerset(args.model)
    cap = read_capture(args.capture)
    kind = "raw_capture" if cap.is_raw else "system_capture"
    try:
        result = run_stage_on("labeller", {"markerset": ms, kind: cap})
    except InputError as exc:
        if exc.path is None:
            raise InputError(args.capture, exc.problem) from None
        raise
    write_c3d(out, result.outputs["labelled"])
    write_report(report, result.report)
    r = result.report
    print(f"{out}: {r['frames']} frames, {r['markers']} markers, labelled {r['labelled_share'] * 100:.1f}%, "
          f"{len(r['filled'])} fills, {len(r['swaps_fixed'])} swaps fixed, {r['solve_s']:.2f} s"
          + (f" (method: {r['method']})" if "method" in r else ""))
    return 0
