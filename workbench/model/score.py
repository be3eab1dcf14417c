"""The score as the stages need it: notes grouped into events in playing order.

An *event* is the set of pitches that start together (grace notes are events of their
own). Events are numbered from 0 in score order. Durations are kept when known but the
onset DP only needs the order.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

RIGHT = 0  # hand codes follow PIG channels: 0 = right hand, 1 = left hand
LEFT = 1


@dataclass(frozen=True)
class Note:
    """One note of the score.

    `position` is the score position in quarter notes (or seconds for a PIG/MIDI input
    with no metre); `time_s` the nominal time when the source gives one (MIDI, PIG).
    `finger` is a given fingering (1..5, None if not given). `id` is the note's index
    in the source's own order (PIG line order, MusicXML document order).
    """

    pitch: int
    hand: int = RIGHT
    staff: int = 1
    position: float = 0.0
    duration: float = 0.0
    velocity: int | None = None
    time_s: float | None = None
    duration_s: float | None = None
    finger: int | None = None
    grace: bool = False
    id: int = 0
    spelled: str = ""  # spelled pitch like 'F#4' / 'Bb2' when the source knows it


@dataclass(frozen=True)
class Event:
    """Notes that start together, in score order."""

    index: int
    notes: tuple[Note, ...]

    @property
    def pitches(self) -> tuple[int, ...]:
        return tuple(sorted({n.pitch for n in self.notes}))

    @property
    def position(self) -> float:
        return self.notes[0].position

    @property
    def time_s(self) -> float | None:
        return self.notes[0].time_s

    def hand_notes(self, hand: int) -> tuple[Note, ...]:
        return tuple(sorted((n for n in self.notes if n.hand == hand), key=lambda n: n.pitch))


@dataclass(frozen=True)
class Score:
    """Events in score order, with where they came from."""

    events: tuple[Event, ...]
    title: str = ""
    source: str = ""
    tempo_bpm: float | None = None  # the score's marked tempo (quarter notes per minute)
    grouping: str = ""  # how a MIDI file's notes were grouped into events ("tick" / "tolerance")

    def __len__(self) -> int:
        return len(self.events)

    @property
    def notes(self) -> list[Note]:
        return [n for e in self.events for n in e.notes]

    def hand_events(self, hand: int) -> list[Event]:
        """Events restricted to one hand's notes (events with none of its notes dropped)."""
        out = []
        for e in self.events:
            ns = e.hand_notes(hand)
            if ns:
                out.append(Event(e.index, ns))
        return out

    def positions(self) -> np.ndarray:
        return np.array([e.position for e in self.events], dtype=float)

    def nominal_times(self, bpm: float | None = None) -> np.ndarray:
        """Nominal onset time of every event: the source's times when it has them,
        else positions at `bpm` (default: the score's tempo, else 100)."""
        if all(e.time_s is not None for e in self.events) and bpm is None:
            return np.array([e.time_s for e in self.events], dtype=float)
        q = bpm or self.tempo_bpm or 100.0
        pos = self.positions()
        return (pos - (pos[0] if len(pos) else 0.0)) * 60.0 / q

    def truncated(self, n_events: int) -> "Score":
        return replace(self, events=self.events[:n_events])


def group_events(notes: list[Note], tol: float = 1e-6) -> tuple[Event, ...]:
    """Group notes into events by equal start position. Grace notes get events of their
    own, placed (in source order) just before the notes they ornament."""
    ordered = sorted(notes, key=lambda n: (n.position, 0 if n.grace else 1,
                                           n.id if n.grace else 0, n.pitch))
    groups: list[list[Note]] = []
    for n in ordered:
        head = groups[-1][0] if groups else None
        if (head is not None and not n.grace and not head.grace
                and abs(head.position - n.position) <= tol):
            groups[-1].append(n)
        else:
            groups.append([n])
    return tuple(Event(i, tuple(ns)) for i, ns in enumerate(groups))


def renumber(events: list[Event]) -> tuple[Event, ...]:
    return tuple(Event(i, e.notes) for i, e in enumerate(events))


__all__ = ["Note", "Event", "Score", "group_events", "renumber", "RIGHT", "LEFT"]
