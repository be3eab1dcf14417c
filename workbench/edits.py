"""Manual edits stored over a stage output: plain data, undoable, saved with the session.

An edit is a dict `{"op": NAME, ...}` applied to an artefact of one kind by the function
registered for `(kind, op)`. The stage output on disk is never rewritten by an edit;
loading the artefact from the session applies the edits in order. The app wraps each
edit in a `QUndoCommand`; this module knows nothing of Qt.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any, Callable

_OPS: dict[tuple[str, str], Callable[[Any, dict], Any]] = {}


def register_edit_op(kind: str, op: str):
    """Decorator: `fn(artefact, edit) -> artefact` applies one edit (may return a copy)."""
    def deco(fn):
        _OPS[(kind, op)] = fn
        return fn
    return deco


def apply_edits(kind: str, artefact: Any, edits: list[dict]) -> Any:
    if not edits:
        return artefact
    out = copy.deepcopy(artefact)
    for e in edits:
        fn = _OPS.get((kind, e.get("op", "")))
        if fn is None:
            raise ValueError(f"no edit '{e.get('op')}' is known for {kind}")
        out = fn(out, e)
    return out


@dataclass
class EditLog:
    """Edits per artefact kind with an undo/redo pointer each."""

    edits: dict[str, list[dict]] = field(default_factory=dict)
    undone: dict[str, list[dict]] = field(default_factory=dict)

    def push(self, kind: str, edit: dict) -> None:
        self.edits.setdefault(kind, []).append(dict(edit))
        self.undone[kind] = []

    def undo(self, kind: str) -> dict | None:
        if not self.edits.get(kind):
            return None
        e = self.edits[kind].pop()
        self.undone.setdefault(kind, []).append(e)
        return e

    def redo(self, kind: str) -> dict | None:
        if not self.undone.get(kind):
            return None
        e = self.undone[kind].pop()
        self.edits.setdefault(kind, []).append(e)
        return e

    def for_kind(self, kind: str) -> list[dict]:
        return list(self.edits.get(kind, []))

    def to_json(self) -> dict:
        return {k: v for k, v in self.edits.items() if v}

    @classmethod
    def from_json(cls, data: dict) -> "EditLog":
        return cls({k: [dict(e) for e in v] for k, v in data.items()})


# --- edits of the built-in kinds that the host itself understands -------------------
@register_edit_op("onsets", "move_onset")
def _move_onset(onsets, edit: dict):
    import numpy as np

    i = int(np.flatnonzero(onsets.events == int(edit["event"]))[0])
    onsets.times_s[i] = float(edit["time_s"])
    onsets.skipped[i] = False
    onsets.confidence[i] = 1.0
    return onsets


@register_edit_op("labelled", "swap_markers")
def _swap_markers(capture, edit: dict):
    """Swap two markers' points (with their filled flags and residuals) over the frames
    `start`..`end` (inclusive): the manual repair of a misrecognition."""
    a, b = capture.index(str(edit["a"])), capture.index(str(edit["b"]))
    s, e = int(edit["start"]), int(edit["end"]) + 1
    for arr in (capture.positions, capture.filled, capture.residuals):
        tmp = arr[s:e, a].copy()
        arr[s:e, a] = arr[s:e, b]
        arr[s:e, b] = tmp
    return capture


@register_edit_op("labelled", "assign_marker")
def _assign_marker(capture, edit: dict):
    """Give marker `source`'s points over frames `start`..`end` (inclusive) to marker
    `target`: the manual relabel of a point the labeller gave the wrong name. Only the
    frames where `source` holds a point move; `target`'s own points there are replaced
    and `source` is left with a gap (filled flags and residuals move with the points)."""
    import numpy as np

    a, b = capture.index(str(edit["source"])), capture.index(str(edit["target"]))
    s, e = int(edit["start"]), int(edit["end"]) + 1
    have = np.isfinite(capture.positions[s:e, a]).all(axis=1)
    rows = np.arange(s, e)[have]
    capture.positions[rows, b] = capture.positions[rows, a]
    capture.positions[rows, a] = np.nan
    capture.filled[rows, b] = capture.filled[rows, a]
    capture.filled[rows, a] = False
    capture.residuals[rows, b] = capture.residuals[rows, a]
    capture.residuals[rows, a] = np.nan
    return capture


@register_edit_op("labelled", "assign_points")
def _assign_points(capture, edit: dict):
    """Give marker `target` the measured `positions` at the labelled capture's rows
    `frames`: an unlabelled point picked by the user and followed through its frames
    (`workbench.relabel.trace_point`). The target's own points there are replaced; the
    new points count as measured (not filled)."""
    import numpy as np

    j = capture.index(str(edit["target"]))
    rows = np.asarray(edit["frames"], dtype=int)
    pos = np.asarray(edit["positions"], dtype=float).reshape(-1, 3)
    if len(rows) != len(pos):
        raise ValueError("assign_points needs one position per frame")
    ok = (rows >= 0) & (rows < capture.n_frames)
    rows, pos = rows[ok], pos[ok]
    capture.positions[rows, j] = pos
    capture.filled[rows, j] = False
    capture.residuals[rows, j] = 1.0
    return capture


# --- finger pins: the fingering edits' meaning, shared by the app and the stage -------
def parse_pins(text: str, source: str | None = None) -> dict[int, int]:
    """`"12:3, 40:-2"` → {12: 3, 40: -2} (note index → finger; the sign is the hand's)."""
    from .errors import InputError

    pins: dict[int, int] = {}
    for part in (text or "").replace(";", ",").split(","):
        part = part.strip()
        if not part:
            continue
        try:
            i, f = (int(x) for x in part.split(":"))
        except ValueError:
            raise InputError(source, f"pins: '{part}' is not NOTE:FINGER") from None
        if i < 0 or not 1 <= abs(f) <= 5:
            raise InputError(source, f"pins: '{part}' needs a note index ≥ 0 and a finger 1..5")
        pins[i] = f
    return pins


def format_pins(pins: dict[int, int]) -> str:
    """The fingering stage's `pins` parameter text: `NOTE:FINGER, …`."""
    return ", ".join(f"{i}:{f}" for i, f in sorted(pins.items()))


def pins_from_edits(edits: list[dict]) -> dict[int, int]:
    """Note index → finger that the fingering edits (in order) amount to: `set_finger`
    sets one pin (a finger of 0 or None removes it), `set_pins` replaces them all (the
    pins a user typed into the stage's parameter)."""
    pins: dict[int, int] = {}
    for e in edits:
        op = e.get("op")
        if op == "set_pins":
            pins = {int(i): int(f) for i, f in e.get("pins", [])}
        elif op == "set_finger":
            f = e.get("finger")
            if f:
                pins[int(e["note"])] = int(f)
            else:
                pins.pop(int(e["note"]), None)
    return pins
