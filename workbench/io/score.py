"""Score input: MusicXML/MXL (music21), MIDI (pretty_midi) or PIG text, into a `Score`.

The hand of a note comes from its staff (upper staff = right hand, every lower staff =
left hand) in MusicXML, from the track in MIDI (the highest-sounding of several tracks is
the right hand), from the channel in PIG. A single staff or track is split at middle C.

MIDI rules: a quantized file (a score: its onsets on a tick grid, `MidiGrid`) has one event
per distinct onset tick, so a grace note a tick before its chord is an event of its own; a
performance (onsets off the grid) joins notes within `MIDI_CHORD_S` of a chord's first
note. `Score.grouping` says which rule was used ("tick" or "tolerance").

MusicXML rules (DESIGN §6): an event is the set of pitches that start together; a tied
continuation is not a new note (its written length is added to the note it continues);
a grace note, or a grace chord, is an event of its own just before the notes it
ornaments; repeats are not expanded (events follow the written order). Note ids follow
`iter_musicxml_attacks`: document order per staff, pitches of a chord ascending, tied
continuations skipped — writers that put fingers back into the MusicXML use the same
iteration. Velocity: a note's own MusicXML `dynamics` attribute, else the last
dynamics mark at or before it on any staff of the score, else None. Given fingerings
(`<fingering>`, the first one that is not a substitution or alternate) land in
`Note.finger` when each pitch of the chord carries one (music21 keeps chord fingerings
only in pitch order, so a chord with fingerings on some of its notes is ambiguous and
gets none).
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import InputError
from ..model.score import LEFT, RIGHT, Event, Note, Score, group_events
from .pig import read_pig

MUSICXML_SUFFIXES = {".musicxml", ".mxl", ".xml"}
MIDI_SUFFIXES = {".mid", ".midi"}
PIG_SUFFIXES = {".txt", ".pig"}
SPLIT_PITCH = 60  # single-staff scores: middle C and above to the right hand
MIDI_CHORD_S = 0.030  # performance MIDI: notes starting within this of a chord's first note join it

# Dynamics marks to MIDI velocity (the common mapping of notation programs).
DYNAMIC_VELOCITY = {"pppp": 10, "ppp": 23, "pp": 36, "p": 49, "mp": 64, "mf": 80,
                    "f": 96, "ff": 112, "fff": 122, "ffff": 127, "sf": 100, "sfz": 105, "fp": 96}


def read_score(path: str | Path) -> Score:
    """Read MusicXML/MXL, MIDI or PIG text (by suffix) into events in score order."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    if path.stat().st_size == 0:
        raise InputError(path, "file is empty")
    suffix = path.suffix.lower()
    if suffix in MUSICXML_SUFFIXES:
        score = _read_musicxml(path)
    elif suffix in MIDI_SUFFIXES:
        score = _read_midi(path)
    elif suffix in PIG_SUFFIXES:
        score = score_from_pig(path)
    else:
        raise InputError(path, f"unknown score format '{suffix}' (MusicXML, MXL, MIDI or PIG text)")
    if not score.events:
        raise InputError(path, "score holds no notes")
    return score


def score_from_pig(path: str | Path) -> Score:
    """A score from PIG text: one note per line, hand from the channel, times in seconds."""
    fing = read_pig(path)
    notes = [Note(pitch=n.pitch, hand=n.channel, staff=n.channel + 1, position=n.onset_s,
                  duration=n.offset_s - n.onset_s, velocity=n.onset_velocity, time_s=n.onset_s,
                  duration_s=n.offset_s - n.onset_s, finger=None if n.finger is None else abs(n.finger),
                  id=i, spelled=n.spelled)
             for i, n in enumerate(fing.notes)]
    return Score(group_events(notes, tol=1e-4), title=Path(path).stem, source=str(path))


# ---------------------------------------------------------------------- MusicXML
def _is_continuation(n) -> bool:
    return n.tie is not None and n.tie.type in ("stop", "continue")


def iter_musicxml_attacks(part) -> Iterator[tuple[object, list]]:
    """(element, [its struck music21 notes, ascending pitch]) for every note or chord of
    a music21 part in document order; tied continuations are left out, and elements
    with nothing struck are skipped. This order numbers `Note.id`."""
    for el in part.recurse().notes:
        if not el.pitches:
            continue
        subs = list(el.notes) if el.isChord else [el]
        struck = sorted((n for n in subs if not _is_continuation(n)), key=lambda n: n.pitch.ps)
        if struck:
            yield el, struck


def _given_fingers(el, n_struck: int, n_all: int) -> list[int | None]:
    from music21 import articulations

    fs = []
    for a in el.articulations:
        if isinstance(a, articulations.Fingering) and not a.substitution and not a.alternate:
            text = str(a.fingerNumber).strip()
            digits = text[:1]
            fs.append(int(digits) if digits.isdigit() and 1 <= int(digits) <= 5 else None)
    if len(fs) == n_all == n_struck:
        return fs
    return [None] * n_struck


def _spelled(p) -> str:
    return p.nameWithOctave.replace("-", "b")


def _read_musicxml(path: Path) -> Score:
    try:
        from music21 import converter, dynamics, tempo

        parsed = converter.parse(str(path), forceSource=True)
    except Exception as exc:  # music21 raises many kinds (XML errors, zip errors, …)
        raise InputError(path, f"not a readable MusicXML file ({_first_line(exc)})") from None
    parts = list(getattr(parsed, "parts", []) or [])
    if not parts:
        raise InputError(path, "MusicXML file holds no parts")
    n_staves = len(parts)
    # dynamics marks of every staff apply to both hands (piano marks sit between staves)
    marks = sorted((float(fl_off), str(d.value))
                   for part in parts
                   for d, fl_off in _flat_offsets(part, dynamics.Dynamic))
    mark_pos = np.array([m[0] for m in marks])
    notes: list[Note] = []
    grace_key: dict[int, int] = {}  # Note.id -> index of its grace chord
    nid = 0
    n_grace = 0
    for staff_idx, part in enumerate(parts):
        offsets = {id(el): off for el, off in _flat_offsets(part, None)}
        for el, struck in iter_musicxml_attacks(part):
            off = offsets.get(id(el))
            if off is None:
                off = float(el.getOffsetInHierarchy(part))
            grace = bool(el.duration.isGrace)
            vel = _note_velocity(el)
            if vel is None and len(mark_pos):
                k = int(np.searchsorted(mark_pos, off + 1e-9)) - 1
                if k >= 0:
                    vel = DYNAMIC_VELOCITY.get(marks[k][1])
            fingers = _given_fingers(el, len(struck), len(el.pitches))
            if grace:
                n_grace += 1
            for n, finger in zip(struck, fingers):
                p = int(n.pitch.midi)
                if n_staves >= 2:
                    hand = RIGHT if staff_idx == 0 else LEFT
                else:
                    hand = RIGHT if p >= SPLIT_PITCH else LEFT
                notes.append(Note(pitch=p, hand=hand, staff=staff_idx + 1, position=float(off),
                                  duration=float(el.duration.quarterLength), velocity=vel,
                                  finger=finger, grace=grace, id=nid, spelled=_spelled(n.pitch)))
                if grace:
                    grace_key[nid] = n_grace
                nid += 1
    # tied lengths: re-run the tie chains over the attacks just made
    notes = _tie_lengths(parts, notes)
    tempo_bpm = None
    for part in parts[:1]:
        mm = list(part.recurse().getElementsByClass(tempo.MetronomeMark))
        if mm:
            try:
                tempo_bpm = float(mm[0].getQuarterBPM())
            except Exception:
                tempo_bpm = None
    title = ""
    if parsed.metadata is not None:
        title = parsed.metadata.title or parsed.metadata.movementName or ""
        if title in (path.name, path.stem):
            title = ""
    return Score(_group_with_grace_chords(notes, grace_key), title=title or path.stem,
                 source=str(path), tempo_bpm=tempo_bpm)


def _flat_offsets(part, cls):
    """(element, offset in quarter notes from the part's start) of one class (None: notes)."""
    fl = part.flatten()
    elems = fl.notes if cls is None else fl.getElementsByClass(cls)
    return [(el, float(fl.elementOffset(el))) for el in elems]


def _note_velocity(el) -> int | None:
    """Velocity from the note's own MusicXML `dynamics` attribute (music21 keeps it as
    a velocity scalar), None when the note has none."""
    vol = getattr(el, "volume", None)
    if vol is None or getattr(vol, "_velocityScalar", None) is None:
        if el.isChord:
            for n in el.notes:
                v = getattr(n, "volume", None)
                if v is not None and getattr(v, "_velocityScalar", None) is not None:
                    return int(np.clip(round(v.velocity), 1, 127))
        return None
    return int(np.clip(round(vol.velocity), 1, 127))


def _tie_lengths(parts, notes: list[Note]) -> list[Note]:
    """Add the written length of tied continuations to the notes they continue."""
    by_id = {n.id: i for i, n in enumerate(notes)}
    nid = 0
    out = list(notes)
    for part in parts:
        held: dict[int, int] = {}  # midi -> index in out
        for el in part.recurse().notes:
            if not el.pitches:
                continue
            subs = list(el.notes) if el.isChord else [el]
            dur = float(el.duration.quarterLength)
            struck = sorted((n for n in subs if not _is_continuation(n)), key=lambda n: n.pitch.ps)
            for n in subs:
                if _is_continuation(n):
                    k = held.get(int(n.pitch.midi))
                    if k is not None:
                        out[k] = _replace(out[k], duration=out[k].duration + dur)
                        if n.tie.type == "stop":
                            held.pop(int(n.pitch.midi), None)
            for n in struck:
                k = by_id.get(nid)
                if n.tie is not None and n.tie.type == "start" and k is not None:
                    held[int(n.pitch.midi)] = k
                else:
                    held.pop(int(n.pitch.midi), None)
                nid += 1
    return out


def _replace(note: Note, **kw) -> Note:
    from dataclasses import replace

    return replace(note, **kw)


def _group_with_grace_chords(notes: list[Note], grace_key: dict[int, int]) -> tuple[Event, ...]:
    """Events by equal start position; each grace note or grace chord an event of its own,
    in source order, just before the notes at its position."""
    ordered = sorted(notes, key=lambda n: (n.position, 0 if n.grace else 1,
                                           grace_key.get(n.id, 0), n.pitch))
    groups: list[list[Note]] = []
    for n in ordered:
        head = groups[-1][0] if groups else None
        same = head is not None and abs(head.position - n.position) <= 1e-6
        if same and not n.grace and not head.grace:
            groups[-1].append(n)
        elif same and n.grace and head.grace and grace_key.get(n.id) == grace_key.get(head.id):
            groups[-1].append(n)
        else:
            groups.append([n])
    return tuple(Event(i, tuple(ns)) for i, ns in enumerate(groups))


# -------------------------------------------------------------------------- MIDI
def _read_midi(path: Path) -> Score:
    try:
        import pretty_midi

        pm = pretty_midi.PrettyMIDI(str(path))
    except Exception as exc:
        raise InputError(path, f"not a readable MIDI file ({_first_line(exc)})") from None
    insts = [i for i in pm.instruments if not i.is_drum and i.notes]
    raw: list[tuple[float, float, int, int, int, int]] = []  # start, end, pitch, vel, track, tick
    for ti, inst in enumerate(insts):
        for n in inst.notes:
            raw.append((float(n.start), float(n.end), int(n.pitch), int(n.velocity), ti,
                        int(pm.time_to_tick(n.start))))
    if not raw:
        return Score((), title=path.stem, source=str(path))
    means = [np.mean([n.pitch for n in i.notes]) for i in insts]
    right_track = int(np.argmax(means)) if len(insts) >= 2 else None
    raw.sort(key=lambda r: (r[0], r[2]))
    notes = []
    for i, (s, e, p, v, ti, _) in enumerate(raw):
        if right_track is None:
            hand = RIGHT if p >= SPLIT_PITCH else LEFT
        else:
            hand = RIGHT if ti == right_track else LEFT
        notes.append(Note(pitch=p, hand=hand, staff=1 if hand == RIGHT else 2, position=s,
                          duration=e - s, velocity=v, time_s=s, duration_s=e - s, id=i))
    tempo = None
    _, tempi = pm.get_tempo_changes()
    if len(tempi):
        tempo = float(tempi[0])
    grid = MidiGrid.of(pm.resolution, [r[5] for r in raw])
    if grid.quantized:  # a score: an event is one tick (ornaments a tick apart stay apart)
        events = _group_by_tick(notes, [r[5] for r in raw])
        grouping = "tick"
    else:  # a performance: a chord is rarely struck at once, notes within MIDI_CHORD_S join it
        events = group_events(notes, tol=MIDI_CHORD_S)
        grouping = "tolerance"
    return Score(events, title=path.stem, source=str(path), tempo_bpm=tempo, grouping=grouping)


class MidiGrid:
    """Whether a MIDI file is quantized: its note onsets lie on a grid of `STEPS` steps a
    quarter note (64ths and 32nd triplets; fewer where the file's resolution does not
    divide by it). A score written out of a notation program or a sequencer has nearly
    all its onsets on the grid (ornaments a few ticks off are the exception); a recorded
    performance at a fine resolution has about 1 in `step` there by chance. Files whose
    ticks are so coarse that every tick is on the grid (`step` 1) count as quantized only
    when a tick is no finer than `COARSE_TICK_QN` of a quarter note."""

    STEPS = 48
    ON_GRID_SHARE = 0.9
    COARSE_TICK_QN = 1.0 / 24

    def __init__(self, resolution: int, step: int, on_grid: float) -> None:
        self.resolution, self.step, self.on_grid = resolution, step, on_grid

    @classmethod
    def of(cls, resolution: int, ticks: list[int]) -> "MidiGrid":
        from math import gcd

        res = max(int(resolution), 1)
        step = res // gcd(res, cls.STEPS)
        starts = np.unique(np.asarray(ticks, dtype=np.int64))
        on = float(np.mean(starts % step == 0)) if len(starts) else 0.0
        return cls(res, step, on)

    @property
    def quantized(self) -> bool:
        if self.step == 1:
            return 1.0 / self.resolution >= self.COARSE_TICK_QN
        return self.on_grid >= self.ON_GRID_SHARE


def _group_by_tick(notes: list[Note], ticks: list[int]) -> tuple[Event, ...]:
    """Events of a quantized file: the notes that start on one tick, in tick order."""
    by_tick: dict[int, list[Note]] = {}
    for n, t in zip(notes, ticks):
        by_tick.setdefault(int(t), []).append(n)
    return tuple(Event(i, tuple(sorted(by_tick[t], key=lambda n: n.pitch)))
                 for i, t in enumerate(sorted(by_tick)))


def _first_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:200] if text else type(exc).__name__
