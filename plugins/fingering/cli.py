"""File handling of `pianocg fingering SCORE... -o OUT [--tempo BPM] [--dynamic pp..ff]
[--keep-given] [--cost-table T] [--report R.json]`.

One input: OUT is a file, PIG text if it ends in `.txt`, MusicXML with `<fingering>`
marks if `.musicxml`/`.xml`/`.mxl`. Several inputs: OUT is a folder with one output per
input under the same file name (a MIDI input gets `NAME.txt`, PIG). Every input is read
and checked before anything is written; start-up (imports, caches) is paid once.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from workbench.errors import InputError
from workbench.io import read_pig, read_score, write_pig
from workbench.io.score import MIDI_SUFFIXES, MUSICXML_SUFFIXES, PIG_SUFFIXES
from workbench.model.fingering import Fingering as FingeringModel

from .check import violations
from .musicxml_out import write_musicxml
from .stage import FingeringParams, solver_for

XML_OUT = {".musicxml", ".xml", ".mxl"}


def _out_name(src: Path) -> str:
    s = src.suffix.lower()
    if s in MUSICXML_SUFFIXES or s in PIG_SUFFIXES:
        return src.name
    return src.stem + ".txt"


def _targets(scores: list[Path], out: Path) -> list[Path]:
    folder = len(scores) > 1 or (out.exists() and out.is_dir()) or str(out).endswith(("/", "\\"))
    if folder:
        if out.exists() and not out.is_dir():
            raise InputError(out, "several scores need a folder for OUT, and this is a file")
        targets = [out / _out_name(s) for s in scores]
        names = [t.name for t in targets]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise InputError(out, f"two inputs would write the same output {sorted(dup)[0]}")
    else:
        if out.suffix.lower() not in XML_OUT | {".txt"}:
            raise InputError(out, "output must end in .txt (PIG) or .musicxml/.xml/.mxl")
        targets = [out]
    for s, t in zip(scores, targets):
        for s2 in scores:
            if t.exists() and t.resolve() == s2.resolve():
                raise InputError(t, "output would overwrite an input")
    return targets


def _pig_lines(src: Path, fing: FingeringModel) -> FingeringModel:
    """The input PIG's own lines, in order and with their own times (DESIGN §6), with the
    fingers filled in."""
    orig = read_pig(src)
    notes = [replace(o, finger=n.finger, finger_text=str(n.finger) if n.finger else "")
             for o, n in zip(orig.notes, fing.notes)]
    meta = dict(fing.meta)
    meta["header"] = orig.meta.get("header", [])
    return FingeringModel(notes, source=str(src), meta=meta)


def run_cli(args) -> int:
    t_start = time.perf_counter()
    scores = [Path(s) for s in args.scores]
    out = Path(args.output)
    targets = _targets(scores, out)
    params = FingeringParams(
        tempo_bpm=float(args.tempo or 0.0),
        dynamic=args.dynamic or "score",
        keep_given=bool(getattr(args, "keep_given", False)),
        model=getattr(args, "model", None) or "learned",
        cost_table=getattr(args, "cost_table", None) or "")
    if params.tempo_bpm < 0:
        raise InputError(None, f"--tempo {args.tempo}: must be positive")
    loaded = [read_score(s) for s in scores]  # every input checked before writing
    pieces, problems = [], []
    for src, target, score in zip(scores, targets, loaded):
        solver = solver_for(score, params)
        res = solver.solve()
        fing = res.fingering
        if src.suffix.lower() in PIG_SUFFIXES:
            fing = _pig_lines(src, fing)
        target.parent.mkdir(parents=True, exist_ok=True)
        if target.suffix.lower() in XML_OUT:
            write_musicxml(target, fing, src, fing.meta.get("tempo_bpm") or 100.0)
        else:
            write_pig(target, fing)
        bad = violations(fing, solver.model)
        pieces.append({"file": str(src), "output": str(target), "notes": len(fing),
                       "solve_s": res.solve_s, "cost": res.cost,
                       "hard_rule_violations": len(bad),
                       "problems": [p.to_dict() for p in res.problems]})
        problems.extend(res.problems)
    report = {"pieces": pieces, "tempo_bpm": params.tempo_bpm, "dynamic": params.dynamic,
              "command_s": time.perf_counter() - t_start}
    if getattr(args, "report", None):
        from workbench.commands.common import write_report

        write_report(args.report, report)
    return 0
