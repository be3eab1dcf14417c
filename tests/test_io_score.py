"""Score input: music21's corpus parses into the right events per hand (counted
independently from the MusicXML with ElementTree), grace notes / ties / chords /
backup / forward / fingerings / dynamics follow DESIGN §6, MIDI hands and chords, and
broken scores give a clean InputError."""

from __future__ import annotations

import zipfile
import xml.etree.ElementTree as ET
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from workbench.errors import InputError
from workbench.io import read_score
from workbench.model import LEFT, RIGHT

K545 = "mozart/k545/movement1_exposition.mxl"
MAPLE = "joplin/maple_leaf_rag.mxl"
_STEP = {"C": 0, "D": 2, "E": 4, "F": 5, "G": 7, "A": 9, "B": 11}


def _corpus(name: str) -> Path:
    from music21 import corpus

    return Path(corpus.getWork(name))


# ---------------------------------------------------- an independent MusicXML count
def _xml_root(path: Path) -> ET.Element:
    if path.suffix == ".mxl":
        with zipfile.ZipFile(path) as z:
            container = ET.fromstring(z.read("META-INF/container.xml"))
            full = next(e.get("full-path") for e in container.iter() if e.tag.endswith("rootfile"))
            return ET.fromstring(z.read(full))
    return ET.parse(path).getroot()


def expected_events(path: Path) -> dict:
    """Distinct onset positions from the raw MusicXML: a cursor per measure moved by
    durations, <backup> and <forward>; <chord/> notes share the previous onset; grace
    notes (a grace chord together) are events of their own; tied continuations are not
    attacks. Returns {(position, grace_index): {staff: set(midi)}}."""
    root = _xml_root(path)
    events: dict = {}
    for part_i, part in enumerate(root.findall("part")):
        divisions = 1
        measure_start = Fraction(0)
        grace_i = 0
        for m in part.findall("measure"):
            t = measure_start
            longest = Fraction(0)
            last_onset = t
            for el in m:
                if el.tag == "attributes" and el.find("divisions") is not None:
                    divisions = int(el.find("divisions").text)
                elif el.tag in ("backup", "forward"):
                    d = Fraction(int(el.find("duration").text), divisions)
                    t = t - d if el.tag == "backup" else t + d
                elif el.tag == "note":
                    chord = el.find("chord") is not None
                    grace = el.find("grace") is not None
                    d = el.find("duration")
                    dur = Fraction(int(d.text), divisions) if d is not None and not grace else Fraction(0)
                    onset = last_onset if chord else t
                    if not chord:
                        last_onset = t
                        if grace:
                            grace_i += 1
                        else:
                            t += dur
                    p = el.find("pitch")
                    tied = any(x.get("type") == "stop" for x in el.findall("tie"))
                    if p is not None and not tied:
                        alter = p.find("alter")
                        midi = (12 * (int(p.find("octave").text) + 1) + _STEP[p.find("step").text]
                                + (int(float(alter.text)) if alter is not None else 0))
                        staff = el.find("staff")
                        st = (part_i, int(staff.text) if staff is not None else 1)
                        key = (onset, grace_i if grace else 0)
                        events.setdefault(key, {}).setdefault(st, set()).add(midi)
                longest = max(longest, t - measure_start)
            measure_start += longest
    return events


def _per_staff_counts(events: dict) -> dict:
    counts: dict = {}
    for staves in events.values():
        for st in staves:
            counts[st] = counts.get(st, 0) + 1
    return counts


@pytest.fixture(scope="module")
def k545():
    return read_score(_corpus(K545))


@pytest.fixture(scope="module")
def maple():
    return read_score(_corpus(MAPLE))


@pytest.mark.parametrize("name", [K545, MAPLE])
def test_corpus_event_counts_per_hand_match_the_raw_musicxml(name, k545, maple):
    score = k545 if name == K545 else maple
    exp = expected_events(_corpus(name))
    per = _per_staff_counts(exp)
    assert sorted(per) == [(0, 1), (0, 2)]  # one piano part, two staves
    assert len(score) == len(exp)
    assert len(score.hand_events(RIGHT)) == per[(0, 1)]
    assert len(score.hand_events(LEFT)) == per[(0, 2)]
    # every event holds exactly the pitches the XML starts there, staff by staff
    for ev, (key, staves) in zip(score.events, sorted(exp.items())):
        assert ev.position == pytest.approx(float(key[0]))
        assert {n.pitch for n in ev.hand_notes(RIGHT)} == staves.get((0, 1), set())
        assert {n.pitch for n in ev.hand_notes(LEFT)} == staves.get((0, 2), set())
    assert [e.index for e in score.events] == list(range(len(score)))


def test_k545_opening_by_hand(k545):
    # Allegro, C major: RH C5 half note over the LH Alberti bass C4 G4 E4 G4, then RH E5
    assert len(k545) == 144 and len(k545.hand_events(RIGHT)) == 117 and len(k545.hand_events(LEFT)) == 64
    firsts = [(tuple(n.pitch for n in e.hand_notes(RIGHT)), tuple(n.pitch for n in e.hand_notes(LEFT)))
              for e in k545.events[:5]]
    assert firsts == [((72,), (60,)), ((), (67,)), ((), (64,)), ((), (67,)), ((76,), (60,))]
    assert [e.position for e in k545.events[:5]] == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert k545.tempo_bpm == 132.0
    assert k545.events[0].hand_notes(RIGHT)[0].spelled == "C5"
    assert k545.events[0].hand_notes(RIGHT)[0].duration == 2.0


def test_maple_leaf_opening_by_hand(maple):
    # A-flat major, pickup: LH E-flat octave (E♭2 E♭3), A-flat octave, then RH A♭4 …
    assert len(maple) == 579 and len(maple.hand_events(RIGHT)) == 438 and len(maple.hand_events(LEFT)) == 334
    ev = maple.events
    assert ev[0].pitches == (39, 51) and not ev[0].hand_notes(RIGHT)
    assert ev[1].pitches == (44, 56)
    assert ev[2].pitches == (68,) and ev[2].notes[0].hand == RIGHT
    assert [n.pitch for n in ev[3].hand_notes(RIGHT)] == [63, 75]
    assert [n.pitch for n in ev[3].hand_notes(LEFT)] == [51, 56, 60]
    assert [n.spelled for n in ev[0].notes] == ["Eb2", "Eb3"]
    assert maple.tempo_bpm == 100.0
    # velocity: the RH follows the `f` mark (96); the LH notes carry their own MusicXML
    # dynamics="94.44" (94.44 % of 90 = 85)
    assert {n.velocity for n in ev[2].notes} == {96}
    assert {n.velocity for n in ev[0].notes} == {85}
    # tied notes: 1489 attacks of 1581 pitched notes, 184 <tie> elements
    assert len(maple.notes) == 1489


# ------------------------------------------------------- a MusicXML built here
def _note(step, octave, dur, staff=1, alter=None, chord=False, grace=False, tie=(), finger=None,
          voice=1, typ="quarter", dyn=None):
    s = f'<note dynamics="{dyn}">' if dyn else "<note>"
    s += "<grace/>" if grace else ""
    s += "<chord/>" if chord else ""
    s += f"<pitch><step>{step}</step>" + (f"<alter>{alter}</alter>" if alter is not None else "")
    s += f"<octave>{octave}</octave></pitch>"
    s += "" if grace else f"<duration>{dur}</duration>"
    s += "".join(f'<tie type="{t}"/>' for t in tie)
    s += f"<voice>{voice}</voice><type>{typ}</type><staff>{staff}</staff>"
    nots = "".join(f'<tied type="{t}"/>' for t in tie)
    if finger is not None:
        nots += f"<technical><fingering>{finger}</fingering></technical>"
    return s + (f"<notations>{nots}</notations>" if nots else "") + "</note>"


def _musicxml(body: str, staves: int = 2) -> str:
    clefs = '<clef number="1"><sign>G</sign><line>2</line></clef><clef number="2"><sign>F</sign><line>4</line></clef>'
    attrs = (f'<attributes><divisions>4</divisions><time><beats>4</beats><beat-type>4</beat-type></time>'
             f'<staves>{staves}</staves>{clefs if staves == 2 else ""}</attributes>')
    return ('<?xml version="1.0" encoding="UTF-8"?><score-partwise version="3.1"><part-list>'
            '<score-part id="P1"><part-name>Piano</part-name></score-part></part-list><part id="P1">'
            + body.replace("<measure number=\"1\">", "<measure number=\"1\">" + attrs, 1)
            + "</part></score-partwise>")


SYNTH = _musicxml(
    '<measure number="1">'
    '<direction><direction-type><metronome><beat-unit>quarter</beat-unit><per-minute>84</per-minute>'
    '</metronome></direction-type><sound tempo="84"/></direction>'
    '<direction><direction-type><dynamics><p/></dynamics></direction-type><staff>2</staff></direction>'
    + _note("E", 4, 4, finger=3) + _note("C", 4, 4, chord=True, finger=1) + _note("G", 4, 4, chord=True, finger=5)
    + _note("D", 5, 0, grace=True) + _note("F", 5, 0, grace=True, chord=True)
    + _note("A", 5, 0, grace=True)
    + _note("E", 5, 4, tie=("start",), finger=2) + _note("E", 5, 4, tie=("stop",))
    + _note("F", 5, 4, alter=1)
    + "<backup><duration>16</duration></backup>"
    + _note("C", 3, 8, staff=2, voice=2, typ="half", finger=5)
    + "<forward><duration>4</duration></forward>"
    + _note("G", 2, 4, staff=2, voice=2)
    + "</measure>"
    '<measure number="2">'
    '<direction><direction-type><dynamics><ff/></dynamics></direction-type><staff>1</staff></direction>'
    + _note("B", 4, 16, tie=("start",), typ="whole") + _note("D", 5, 16, chord=True, typ="whole")
    + "<backup><duration>16</duration></backup>"
    + _note("G", 2, 16, staff=2, voice=2, typ="whole", dyn="50")
    + "</measure>"
    '<measure number="3">'
    + _note("B", 4, 4, tie=("stop",)) + _note("G", 5, 4, chord=True)
    + _note("C", 5, 12, typ="half")
    + "<backup><duration>16</duration></backup>"
    + "<forward><duration>16</duration></forward>"
    + "</measure>")


def test_musicxml_rules(tmp_path):
    path = tmp_path / "s.musicxml"
    path.write_text(SYNTH)
    s = read_score(path)
    got = [(e.position, tuple((n.pitch, n.hand) for n in sorted(e.notes, key=lambda n: n.pitch)),
            e.notes[0].grace) for e in s.events]
    assert got == [
        (0.0, ((48, LEFT), (60, RIGHT), (64, RIGHT), (67, RIGHT)), False),  # chord + the LH half note
        (1.0, ((74, RIGHT), (77, RIGHT)), True),                           # a grace chord: one event
        (1.0, ((81, RIGHT),), True),                                       # then a single grace note
        (1.0, ((76, RIGHT),), False),                                      # the note they ornament
        (3.0, ((43, LEFT), (78, RIGHT)), False),                           # after <forward>, F#5
        (4.0, ((43, LEFT), (71, RIGHT), (74, RIGHT)), False),              # measure 2
        (8.0, ((79, RIGHT),), False),                                      # tied B4 is not struck again
        (9.0, ((72, RIGHT),), False),
    ]
    notes = {(n.position, n.pitch): n for n in s.notes}
    assert notes[(1.0, 76)].duration == 2.0           # E5 tied over two quarters
    assert notes[(4.0, 71)].duration == 5.0           # B4 tied from a whole note into a quarter
    assert notes[(4.0, 74)].duration == 4.0
    assert [notes[(0.0, p)].finger for p in (60, 64, 67)] == [1, 3, 5]
    assert notes[(1.0, 76)].finger == 2 and notes[(0.0, 48)].finger == 5
    assert notes[(3.0, 78)].finger is None and notes[(3.0, 78)].spelled == "F#5"
    # velocity: the `p` under staff 2 holds for both hands until `ff`; a note's own
    # dynamics="50" (50 % of 90 = 45) wins over the mark
    assert notes[(0.0, 64)].velocity == 49 and notes[(3.0, 43)].velocity == 49
    assert notes[(4.0, 71)].velocity == 112 and notes[(4.0, 43)].velocity == 45
    assert s.tempo_bpm == 84.0
    assert sorted(n.id for n in s.notes) == list(range(len(s.notes)))


def test_partly_fingered_chord_gets_no_guess(tmp_path):
    body = ('<measure number="1">' + _note("E", 4, 16, finger=3, typ="whole")
            + _note("C", 4, 16, chord=True, finger=1, typ="whole") + _note("G", 4, 16, chord=True, typ="whole")
            + "</measure>")
    (tmp_path / "p.musicxml").write_text(_musicxml(body))
    s = read_score(tmp_path / "p.musicxml")
    assert [n.finger for n in s.events[0].notes] == [None, None, None]


def test_single_staff_splits_at_middle_c(tmp_path):
    body = ('<measure number="1">' + _note("B", 3, 4, staff=1) + _note("C", 4, 4, staff=1, chord=True)
            + _note("A", 2, 12, staff=1, typ="half") + "</measure>")
    (tmp_path / "one.musicxml").write_text(_musicxml(body, staves=1))
    s = read_score(tmp_path / "one.musicxml")
    assert [(n.pitch, n.hand) for n in s.events[0].notes] == [(59, LEFT), (60, RIGHT)]
    assert s.events[1].notes[0].hand == LEFT


def test_mxl_container_reads_like_its_xml(tmp_path):
    with zipfile.ZipFile(tmp_path / "s.mxl", "w") as z:
        z.writestr("META-INF/container.xml",
                   '<?xml version="1.0"?><container><rootfiles><rootfile full-path="score.xml"/>'
                   "</rootfiles></container>")
        z.writestr("score.xml", SYNTH)
    (tmp_path / "s.musicxml").write_text(SYNTH)
    a, b = read_score(tmp_path / "s.mxl"), read_score(tmp_path / "s.musicxml")
    assert [e.pitches for e in a.events] == [e.pitches for e in b.events]


@pytest.mark.parametrize("name,text,match", [
    ("empty.musicxml", _musicxml('<measure number="1"><note><rest/><duration>16</duration>'
                                 "<voice>1</voice><staff>1</staff></note></measure>"), "no notes"),
    ("noparts.musicxml", '<?xml version="1.0"?><score-partwise version="3.1"><part-list/></score-partwise>', None),
    ("malformed.musicxml", SYNTH[: len(SYNTH) // 2], "MusicXML"),
    ("html.xml", "<html><body>not a score</body></html>", None),
    ("zero.musicxml", "", "empty"),
    ("bad.mxl", "PK\x03\x04 this is not really a zip", "MusicXML"),
    ("score.abc", "X:1\nK:C\nCDEF|", "unknown score format"),
])
def test_broken_musicxml_is_an_input_error(tmp_path, name, text, match):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(InputError, match=match) as err:
        read_score(p)
    assert str(p) in str(err.value) and "\n" not in str(err.value)


# ------------------------------------------------------------------------- MIDI
def _midi(path: Path, tracks: list[list[tuple[float, float, int, int]]]) -> Path:
    import pretty_midi

    pm = pretty_midi.PrettyMIDI(initial_tempo=90.0)
    for notes in tracks:
        inst = pretty_midi.Instrument(program=0)
        for s, e, p, v in notes:
            inst.notes.append(pretty_midi.Note(velocity=v, pitch=p, start=s, end=e))
        pm.instruments.append(inst)
    pm.write(str(path))
    return path


def test_midi_two_tracks_chords_and_hands(tmp_path):
    rh = [(0.0, 0.5, 72, 80), (0.0, 0.5, 76, 82), (0.012, 0.5, 79, 70),  # a chord, top note 12 ms late
          (0.5, 0.75, 74, 60), (0.75, 1.0, 72, 60)]
    lh = [(0.0, 1.0, 48, 50), (0.5, 1.0, 55, 50), (0.5, 1.0, 52, 50)]
    s = read_score(_midi(tmp_path / "two.mid", [lh, rh]))  # the LH track first: hands by register
    assert [e.pitches for e in s.events] == [(48, 72, 76, 79), (52, 55, 74), (72,)]
    assert [n.hand for n in s.events[0].notes if n.pitch == 48] == [LEFT]
    assert {n.hand for n in s.events[0].notes if n.pitch >= 72} == {RIGHT}
    assert {n.hand for n in s.events[1].notes if n.pitch in (52, 55)} == {LEFT}
    ev0 = {n.pitch: n for n in s.events[0].notes}
    assert ev0[76].velocity == 82 and ev0[79].time_s == pytest.approx(0.012, abs=1e-3)
    assert ev0[48].duration_s == pytest.approx(1.0, abs=1e-3)
    np.testing.assert_allclose(s.nominal_times(), [0.0, 0.5, 0.75], atol=4e-3)  # MIDI ticks
    assert s.tempo_bpm == pytest.approx(90.0, abs=0.01)  # microseconds per beat


def test_midi_one_track_splits_at_middle_c(tmp_path):
    s = read_score(_midi(tmp_path / "one.mid", [[(0.0, 1.0, 59, 64), (0.0, 1.0, 60, 64), (1.0, 2.0, 40, 64)]]))
    assert [(n.pitch, n.hand) for n in s.events[0].notes] == [(59, LEFT), (60, RIGHT)]
    assert s.events[1].notes[0].hand == LEFT


def test_broken_midi(tmp_path):
    (tmp_path / "r.mid").write_bytes(np.random.default_rng(1).integers(0, 256, 800, dtype=np.uint8).tobytes())
    with pytest.raises(InputError, match="MIDI"):
        read_score(tmp_path / "r.mid")
    with pytest.raises(InputError, match="no notes"):
        read_score(_midi(tmp_path / "silent.mid", [[]]))


def test_pig_as_score(tmp_path):
    p = tmp_path / "f.txt"
    p.write_text("//Version: PianoFingering_v170101\n"
                 "0\t0.0\t0.5\tC4\t64\t80\t0\t1\n1\t0.0\t0.5\tE4\t64\t80\t0\t3\n"
                 "2\t0.0\t1.0\tC3\t64\t80\t1\t-5\n3\t0.5\t1.0\tD4\t64\t80\t0\t2\n")
    s = read_score(p)
    assert [e.pitches for e in s.events] == [(48, 60, 64), (62,)]
    assert [n.finger for n in s.events[0].notes if n.hand == LEFT] == [5]
    assert s.events[1].time_s == 0.5


def _midi_ticks(path: Path, notes: list[tuple[int, int, int]], resolution: int = 480) -> Path:
    """A MIDI file of (start tick, length in ticks, pitch) notes at 120 bpm, one track."""
    import pretty_midi

    pm = pretty_midi.PrettyMIDI(resolution=resolution, initial_tempo=120.0)
    inst = pretty_midi.Instrument(program=0)
    for t, d, p in notes:
        inst.notes.append(pretty_midi.Note(velocity=64, pitch=p, start=pm.tick_to_time(t),
                                           end=pm.tick_to_time(t + d)))
    pm.instruments.append(inst)
    pm.write(str(path))
    return path


def test_quantized_midi_grace_notes_a_tick_apart_keep_their_events(tmp_path):
    # a score: chords on a 16th grid, two grace notes 1 tick before their chords, and a
    # grace pair 1 tick apart (an ornament of two notes, then the chord a tick later)
    notes = [(0, 480, 60), (0, 480, 64), (0, 480, 67),
             (479, 1, 72), (480, 240, 60), (480, 240, 65),
             (720, 240, 62), (720, 240, 67),
             (958, 1, 74), (959, 1, 76), (960, 480, 64), (960, 480, 72)]
    notes += [(1440 + 120 * k, 120, 60 + k % 5) for k in range(24)]  # plain 16ths after
    s = read_score(_midi_ticks(tmp_path / "q.mid", notes))
    assert s.grouping == "tick"
    ticks = sorted({t for t, _, _ in notes})
    assert len(s.events) == len(ticks)  # one event per distinct onset tick
    assert [e.pitches for e in s.events[:7]] == [(60, 64, 67), (72,), (60, 65), (62, 67), (74,), (76,), (64, 72)]
    # order and nominal times follow the ticks
    np.testing.assert_allclose(s.nominal_times()[:7], np.array(ticks[:7]) / 960.0, atol=1e-3)


def test_performance_midi_keeps_the_chord_tolerance(tmp_path):
    # a performance at a fine resolution: onsets off any grid, chords spread by a few ms
    rng = np.random.default_rng(3)
    notes, t = [], 0.0
    for k in range(40):
        t += 0.2 + rng.uniform(0.0, 0.1)
        for j, p in enumerate((60, 64, 67)):
            notes.append((int(round((t + j * 0.008) * 960)), 100, p + k % 3))
    s = read_score(_midi_ticks(tmp_path / "perf.mid", notes))
    assert s.grouping == "tolerance"
    assert len(s.events) == 40 and all(len(e.pitches) == 3 for e in s.events)
