"""The `fingering` stage: the easiest fingering of a score by exact dynamic programming
(SPEC §4, paper §3.1), with a cost model that depends on tempo and loudness."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

from workbench.edits import parse_pins, register_edit_op
from workbench.errors import InputError
from workbench.model import Score
from workbench.stages import Param, Progress, Stage, StageResult

from .check import violations
from .costs import CostModel
from .learned import builtin_model, is_learned_table, table_from_toml
from .measured import load_table
from .problem import is_pig_source
from .solver import COSTLY_DEFAULT, FingeringSolver

DYNAMICS = ("score", "pp", "p", "mp", "mf", "f", "ff")
MODELS = ("learned", "ergonomic")


@dataclass
class FingeringParams:
    tempo_bpm: Annotated[float, Param("tempo (quarter notes per minute); 0 = the score's",
                                      unit="bpm", min=0.0, max=400.0, step=1.0, main=True)] = 0.0
    dynamic: Annotated[str, Param("loudness for the cost model; 'score' = the score's dynamics",
                                  choices=DYNAMICS, main=True)] = "score"
    keep_given: Annotated[bool, Param("treat fingers of a PIG input as constraints "
                                      "(MusicXML fingering marks always are)", main=True)] = False
    use_marks: Annotated[bool, Param("treat MusicXML fingering marks as constraints")] = True
    model: Annotated[str, Param("cost model: 'learned' (from fingered editions, with the "
                                "ergonomic model as prior) or 'ergonomic' (the hand-set rules)",
                                choices=MODELS)] = "learned"
    cost_table: Annotated[str, Param("learned table (TOML from fingering-train), measured cost "
                                     "table (CSV or TOML [[cost]]), or a TOML [weights] file for "
                                     "the ergonomic model; empty = the built-in model")] = ""
    costly_threshold: Annotated[float, Param("report transitions costing more than this",
                                             unit="points", min=0.0, max=1000.0)] = COSTLY_DEFAULT
    pins: Annotated[str, Param("fingers set by hand, as constraints: NOTE:FINGER, … (note index "
                               "in the output's order; the app writes this from your finger edits)", main=True)] = ""


@register_edit_op("fingering", "set_finger")
def _set_finger(fingering, edit: dict):
    """A finger the user set on note `note` (index in the fingering's note list). The
    stage re-solves the rest with it as a constraint (the app passes the edits as the
    `pins` parameter); on load the edit puts the finger on the note, so the fingering
    shows it even before that re-solve."""
    i, f = int(edit["note"]), edit.get("finger")
    if not 0 <= i < len(fingering.notes):
        raise InputError(fingering.source or None, f"finger edit: no note {i}")
    if f:
        n = fingering.notes[i]
        f = abs(int(f)) * (-1 if n.channel == 1 else 1)
        fingering.notes[i] = n.with_finger(f)
    return fingering


@register_edit_op("fingering", "set_pins")
def _set_pins(fingering, edit: dict):
    """The pins a user typed into the `pins` parameter, as one edit (so finger edits
    made after it add to them): on load each pinned note shows its finger."""
    for i, f in edit.get("pins", []):
        _set_finger(fingering, {"note": i, "finger": f})
    return fingering


def solver_for(score: Score, params: FingeringParams) -> FingeringSolver:
    """The solver the stage uses, for the app to re-solve with pins and ask for breakdowns."""
    if not isinstance(score, Score) or not score.events:
        raise InputError(getattr(score, "source", None) or None, "score holds no notes")
    if params.model not in MODELS:
        raise InputError(None, f"model {params.model!r}: must be one of {', '.join(MODELS)}")
    model, table, learned = CostModel(), None, None
    if params.cost_table:
        path = params.cost_table
        if path.lower().endswith(".toml"):
            import tomllib
            from pathlib import Path

            try:
                data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
                raise InputError(path, f"not a readable TOML file ({exc})") from None
            if is_learned_table(data):
                learned = table_from_toml(path, data)
            else:
                if "weights" in data:
                    model = CostModel.from_toml(path)
                if "cost" in data or "weights" not in data:
                    table = load_table(path)
        else:
            table = load_table(path)
    elif params.model == "learned":
        learned = builtin_model()
    use_given = params.keep_given if is_pig_source(score) else params.use_marks
    return FingeringSolver(score, model, params.tempo_bpm, params.dynamic, use_given, table,
                           params.costly_threshold, learned)


class Fingering(Stage):
    # the app builds the solver itself to re-solve with pins and to explain a transition
    make_solver = staticmethod(solver_for)
    parse_pins = staticmethod(parse_pins)

    """Choose the easiest fingering for every note of the score.

    A transition from key p with finger q to key p' with finger q' costs c(p, p'; q, q');
    the fingering minimising the summed cost is found by exact dynamic programming over
    per-event states (a finger per note; for a chord distinct fingers in pitch order), for
    each hand. The default costs follow Parncutt et al. (1997) on real key distances
    (Jacobs 2001), with Parncutt's three-note rules (position changes, 3-4-5) as a
    second-order term, and grow with tempo and loudness, as the paper's EMG measurements did:
    the same passage can get a different fingering fast and loud than slow and soft.
    Given fingers are constraints. A chord wider than a hand is rolled and reported.
    """

    name = "fingering"
    title = "Fingering by dynamic programming"
    version = "2"  # 2: three-note rules (second-order DP), outputs keep the input's times
    inputs = ("score",)
    outputs = ("fingering",)
    Params = FingeringParams

    def run(self, inputs: dict[str, Any], params: FingeringParams, progress: Progress) -> StageResult:
        score = inputs.get("score")
        progress(0.0, "preparing")
        solver = solver_for(score, params)
        pins = parse_pins(params.pins, getattr(score, "source", None))
        if pins and max(pins) >= len(score.notes):
            raise InputError(getattr(score, "source", None) or None,
                             f"pins: note {max(pins)} is beyond the score's {len(score.notes)} notes")
        progress(0.2, "solving")
        res = solver.solve(pins or None)
        bad = violations(res.fingering, solver.model)
        progress(1.0, "done")
        report = {
            "pieces": [{"file": score.source, "notes": len(res.fingering), "solve_s": res.solve_s}],
            "tempo_bpm": res.fingering.meta.get("tempo_bpm"),
            "dynamic": params.dynamic,
            "cost": res.cost,
            "cost_table": params.cost_table or (f"built-in {params.model} model"),
            "hard_rule_violations": len(bad),
            "costly_transitions": sum(p.kind == "costly_transition" for p in res.problems),
            "impossible": sum(p.kind == "impossible" for p in res.problems),
        }
        return StageResult(outputs={"fingering": res.fingering}, report=report,
                           problems=res.problems)
