"""The fingering of a whole score: both hands solved, fingers put back on the notes in
input order, costly and impossible transitions reported.

`FingeringSolver` is also what the app calls: `solve(pins)` re-solves with edited fingers
as constraints (pins: note index → finger), `breakdown(note_index)` gives the cost of the
transition into that note, split by rule.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from workbench.model import LEFT, RIGHT, Score
from workbench.model.fingering import FingeredNote
from workbench.model.fingering import Fingering as FingeringModel
from workbench.model.keyboard import note_name
from workbench.stages import Problem

from .costs import BIG, CostModel
from .dp import HandSolution, solve_hand, transition_breakdown
from .learned import LearnedModel
from .measured import MeasuredTable
from .problem import Prepared, prepare_problem

COSTLY_DEFAULT = 12.0


@dataclass
class SolveResult:
    fingering: FingeringModel
    problems: list[Problem]
    solve_s: float
    cost: float
    hands: dict[int, HandSolution | None] = field(default_factory=dict)


class FingeringSolver:
    """Prepared once per score and parameter set; `solve` is cheap and may be repeated."""

    def __init__(self, score: Score, model: CostModel | None = None, tempo_bpm: float = 0.0,
                 dynamic: str = "score", use_given: bool = True,
                 table: MeasuredTable | None = None, costly_threshold: float = COSTLY_DEFAULT,
                 learned: LearnedModel | None = None):
        self.score = score
        self.model = model or CostModel()
        self.tempo_bpm = tempo_bpm
        self.dynamic = dynamic
        self.use_given = use_given
        self.table = table
        self.costly_threshold = costly_threshold
        self.learned = learned  # None: the ergonomic (or measured) model alone
        self.last: SolveResult | None = None
        self._prepared: Prepared | None = None
        self._pins: dict[int, int] = {}

    # ------------------------------------------------------------------ solving
    def prepare(self, pins: dict[int, int] | None = None) -> Prepared:
        pins_ids = {}
        if pins:
            notes = sorted(self.score.notes, key=lambda n: n.id)
            pins_ids = {notes[int(i)].id: int(f) for i, f in pins.items()}
        return prepare_problem(self.score, self.model, self.tempo_bpm, self.dynamic,
                               self.use_given, pins_ids)

    def solve(self, pins: dict[int, int] | None = None) -> SolveResult:
        """Fingering of every note; `pins` (note index in input order → finger) are
        constraints, e.g. fingers the user edited."""
        t0 = time.perf_counter()
        prep = self.prepare(pins)
        self._prepared, self._pins = prep, dict(pins or {})
        fingers = np.zeros(len(prep.notes), dtype=int)
        problems = list(prep.problems)
        hands: dict[int, HandSolution | None] = {}
        total = 0.0
        for hand in (RIGHT, LEFT):
            hp = prep.hands[hand]
            sol = solve_hand(hp, self.model, self.table, prep.tempo_bpm, self.learned)
            hands[hand] = sol
            if sol is None:
                continue
            total += sol.cost
            sign = 1 if hand == RIGHT else -1
            for ev, st, s in zip(hp.events, sol.states, sol.choice):
                for ids, f in zip(ev.keys, st[s]):
                    fingers[ids] = sign * int(f)
            for i in range(len(hp.events) - 1):
                c = float(sol.trans[i][sol.choice[i], sol.choice[i + 1]])
                g = sol.tri[i] if sol.tri else None  # three-note rules into event i+1
                if g is not None:
                    c += float(g[sol.choice[i - 1], sol.choice[i], sol.choice[i + 1]])
                if sol.ergonomic is not None and c < BIG:  # learned: judged on the strain
                    c = float(sol.ergonomic[i])
                b = hp.events[i + 1]
                side = "left" if hand == LEFT else "right"
                if c >= BIG:
                    problems.append(Problem(
                        stage="fingering", kind="impossible", event=b.event, time_s=b.time_s,
                        severity="error",
                        message=f"event {b.event}, {side} hand: no possible transition "
                                f"(given fingers force an impossible span or crossing)"))
                elif c > self.costly_threshold:
                    bd = transition_breakdown(hp, sol, i, self.model, self.learned)
                    worst = max((k for k in bd if k not in ("total", "impossible")),
                                key=lambda k: bd[k])
                    problems.append(Problem(
                        stage="fingering", kind="costly_transition", event=b.event,
                        time_s=b.time_s, severity="info",
                        message=f"event {b.event}, {side} hand: transition cost {c:.1f} "
                                f"(mostly {worst})"))
            for ev, st, s, u in zip(hp.events, sol.states, sol.choice, sol.unary):
                if u[s] >= BIG:
                    problems.append(Problem(
                        stage="fingering", kind="impossible", event=ev.event, time_s=ev.time_s,
                        severity="error",
                        message=f"event {ev.event}: given fingers make a chord the hand cannot hold"))
        fing = self._fingering(prep, fingers)
        res = SolveResult(fing, problems, time.perf_counter() - t0, total, hands)
        self.last = res
        return res

    def _fingering(self, prep: Prepared, fingers: np.ndarray) -> FingeringModel:
        ev_of = {n.id: e.index for e in self.score.events for n in e.notes}
        out = []
        for i, n in enumerate(prep.notes):
            f = int(fingers[i])
            out.append(FingeredNote(
                id=i, onset_s=float(prep.onset_s[i]), offset_s=float(prep.offset_s[i]),
                pitch=n.pitch, spelled=n.spelled or note_name(n.pitch),
                onset_velocity=int(prep.velocity[i]), offset_velocity=64, channel=n.hand,
                finger=f or None, finger_text=str(f) if f else "", event=ev_of.get(n.id, -1)))
        meta = {"tempo_bpm": prep.tempo_bpm, "dynamic": self.dynamic}
        if prep.play_onset_s is not None and np.any(prep.play_onset_s != prep.onset_s):
            # a rolled chord or a grace note: when each note is played (check.py groups
            # chords by it); the notes themselves keep the input's times
            meta["play_onset_s"] = [float(t) for t in prep.play_onset_s]
        return FingeringModel(out, source=self.score.source, meta=meta)

    # ------------------------------------------------------------------ for the app
    def breakdown(self, note_index: int) -> dict:
        """Cost of the transition into the event holding note `note_index` (input
        order), split by rule, for the last solve. Empty for a hand's first event."""
        if self.last is None:
            self.solve()
        prep = self._prepared
        hand = prep.notes[note_index].hand
        hp = prep.hands[hand]
        sol = self.last.hands[hand]
        for j, ev in enumerate(hp.events):
            if any(note_index in ids for ids in ev.keys):
                if j == 0:
                    return {}
                return transition_breakdown(hp, sol, j - 1, self.model, self.learned)
        raise IndexError(note_index)


def solve_score(score: Score, **kw) -> SolveResult:
    return FingeringSolver(score, **kw).solve()
