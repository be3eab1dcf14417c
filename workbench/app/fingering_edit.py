"""Finger edits and cost breakdowns for the score view (no Qt).

A finger the user sets is stored as an edit `("fingering", "set_finger")` with the note's
index in the fingering's note list (the score's notes in id order, which is the order the
fingering stage writes them) and the finger; pins typed into the stage's `pins` parameter
become one `set_pins` edit, so later finger edits add to them. The fingering stage takes
the edits as its `pins` parameter (constraints of its dynamic programme), so a re-run
re-solves the rest of the score around them.

The breakdown of a transition comes from the stage's own solver (`make_solver` on the
stage class, `FingeringSolver.solve(pins)` and `.breakdown(note_index)`), prepared once
per score and parameters and kept while they stay the same.
"""

from __future__ import annotations

import threading
from typing import Any

from ..edits import format_pins, parse_pins, pins_from_edits  # noqa: F401 (the app's pin helpers)
from ..model import Score
from ..model.keyboard import note_name
from ..stages import params_dict

NoteKey = tuple[int, int, int]  # event, pitch, hand


def note_indices(score: Score) -> dict[NoteKey, int]:
    """(event, pitch, hand) → the note's index in the fingering's note list."""
    order = sorted(score.notes, key=lambda n: n.id)
    pos = {n.id: i for i, n in enumerate(order)}
    out: dict[NoteKey, int] = {}
    for e in score.events:
        for n in e.notes:
            out.setdefault((e.index, n.pitch, n.hand), pos[n.id])
    return out


def pinned_keys(score: Score | None, edits: list[dict]) -> set[NoteKey]:
    if score is None:
        return set()
    pins = pins_from_edits(edits)
    return {k for k, i in note_indices(score).items() if i in pins}


def supports_pins(stage: type | None) -> bool:
    """Whether a fingering stage takes finger edits (a `pins` parameter)."""
    if stage is None:
        return False
    import dataclasses

    return dataclasses.is_dataclass(stage.Params) and any(
        f.name == "pins" for f in dataclasses.fields(stage.Params))


RULE_TITLES = {"stretch": "stretch", "small_span": "small span", "large_span": "large span",
               "crossing": "crossing", "black_keys": "black keys", "three_four": "3-4",
               "same_finger": "same finger", "repeat": "repeated note", "jump": "jump",
               "position_count": "position change", "position_size": "position size",
               "three_four_five": "3-4-5", "chord_span": "chord span", "note": "note (weak finger, "
               "black key)"}


def breakdown_text(bd: dict, head: str = "") -> str:
    """`head: total 14.2 = stretch 6.1 + weak finger 3.0 + …` (rules ≥ 0.05, largest first)."""
    if not bd:
        return f"{head}: the hand's first event (no transition into it)" if head else ""
    parts = sorted(((k, v) for k, v in bd.items() if k not in ("total", "impossible")
                    and isinstance(v, (int, float)) and abs(v) >= 0.05), key=lambda kv: -abs(kv[1]))
    terms = " + ".join(f"{RULE_TITLES.get(k, k.replace('_', ' '))} {v:.1f}" for k, v in parts)
    total = bd.get("total")
    impossible = bd.get("impossible")
    text = f"total {total:.1f}" if isinstance(total, (int, float)) else "cost"
    if terms:
        text += f" = {terms}"
    if impossible:
        text += "  (impossible)"
    return f"{head}: {text}" if head else text


class Explainer:
    """The fingering stage's solver for one score and parameter set, re-solved when the
    pins change; thread-safe (it runs in a worker)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._key: tuple | None = None
        self._solver: Any = None
        self._pins: dict[int, int] | None = None
        self.prepares = 0

    def solver(self, stage: type, score: Score, params: Any, pins: dict[int, int]):
        key = (id(score), stage.name, stage.version,
               repr({k: v for k, v in params_dict(params).items() if k != "pins"}))
        with self._lock:
            if key != self._key:
                self._solver = stage.make_solver(score, params)
                self._key, self._pins = key, None
                self.prepares += 1
            if self._pins != pins:
                self._solver.solve(dict(pins) or None)
                self._pins = dict(pins)
            return self._solver

    def explain(self, stage: type, score: Score, params: Any, pins: dict[int, int],
                keys: list[NoteKey]) -> str:
        """One line per note: its transition's cost by rule."""
        idx = note_indices(score)
        solver = self.solver(stage, score, params, pins)
        lines = []
        with self._lock:
            for key in keys:
                if key not in idx:
                    continue
                ev, pitch, hand = key
                bd = solver.breakdown(idx[key])
                side = "left" if hand == 1 else "right"
                lines.append(breakdown_text(bd, f"event {ev} {note_name(pitch)} ({side} hand) "
                                                f"transition into it"))
        return "   |   ".join(lines)


def event_keys(score: Score, event: int) -> list[NoteKey]:
    """The lowest note of each hand in an event: what a transition into the event is
    explained by."""
    if not 0 <= event < len(score.events):
        return []
    out = []
    for hand in (0, 1):
        hn = sorted((n for n in score.events[event].notes if n.hand == hand), key=lambda n: n.pitch)
        if hn:
            out.append((event, hn[0].pitch, hand))
    return out
