"""`pianocg synth SCORE -o SESSION`: a synthesized session with its ground truth.

The audio part: the score (copied, or cut to whole measures covering about the first N
seconds of the performance and written as MusicXML by music21), a human-like performance
of it (`performance.humanize`), its studio audio (`render.render`, FluidSynth with a
sampled piano), and the truth of the audio.

The capture part (`add_capture`): a separate take, as a studio records it — slower
(pianists play slower with markers on: tempo × 0.8–0.9) and with its own timing (its
own seed), so audio and motion never line up. The take's note times and velocities go
into the score; the fingering stage fingers it; the bone solver plays it (Motion +
virtual markers, `KEY_<midi>` markers sinking with their keys); the optical capture
simulator (`workbench.synth.capture`, 120 Hz, `SimParams` defaults) turns the markers
into what a real system exports. C3D files are written in the c3d.org integer form
(int16 at 0.05 mm by default, far below the 0.1–0.5 mm noise) to keep sessions small.

```
SESSION/score.musicxml | score.mxl | score.mid …   the score as played
SESSION/audio.wav                                  44.1 kHz, 16-bit, mono
SESSION/capture_raw.c3d       raw capture: unlabelled slots *0, *1, … per frame
SESSION/capture_system.c3d    the optical system's own labelling (gaps, swaps, strays)
SESSION/model.toml            marker-set model (links, clusters, reference pose, limits)
SESSION/truth/onsets.csv        event,time_s,pitches — where each event's first note sounds
SESSION/truth/performance.csv   per note: note_id,event,pitch,hand,onset_s,offset_s,velocity,attack_s
SESSION/truth/pedal.csv         time_s,down
SESSION/truth/performance.mid   the performance as MIDI at its own times
SESSION/truth/keystrokes.csv    event,time_s,pitches,midi — capture clock: the instant the
                                event's first key starts down (empty time: no key went down)
SESSION/truth/fingering.txt     PIG: the fingering the take was played with (take's times)
SESSION/truth/labelled.c3d      true marker positions for every raw frame
SESSION/truth/raw_map.npz       raw_map (frames × slots: true marker index, -1 none; the
                                smallest signed integer type that holds the index),
                                raw_source (0 empty, 1 marker, 2 ghost, 3 stray), names
SESSION/truth/capture_faults.json  the simulator's fault log, summary, parameters, rig
SESSION/truth/capture_take.csv  per note of the take: note_id,event,pitch,hand,finger,
                                time_s (capture clock),velocity,pressed
SESSION/truth/capture_take.json the take: seed, tempo, bone-solver figures, unreachable keystrokes
SESSION/session.toml            [inputs] score, audio, raw_capture, system_capture,
                                markerset; [truth]; [synth] and [synth.capture] how it was made
```
Events are numbered as `workbench.io.read_score` numbers the written score.
"""

from __future__ import annotations

import csv
import io
import shutil
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, StageUnavailable
from ..io.atomic import atomic_write, atomic_write_text
from ..io.score import MIDI_SUFFIXES, MUSICXML_SUFFIXES, PIG_SUFFIXES, read_score
from ..model.score import Score
from .performance import Performance, humanize

CAPTURE_RATE_HZ = 120.0
TAKE_TEMPO_RANGE = (0.8, 0.9)     # the capture take's tempo as a share of the audio take's
TAKE_LEAD_IN_S = 0.6              # hands at rest before the take starts (calibration frames)
# Marker sets the capture can carry (the bone solver makes them all): "full" — the common
# convention (per finger NAIL, DIP, PIP, MCP; thumb NAIL, IP, MCP, CMC; wrist, dorsum, arm)
# plus the key markers; "compact" — without the fingers' DIP markers (a common reduced
# piano set: the distal joint follows the PIP closely), about a sixth fewer points.
MARKER_SETS = {"full": (), "compact": ("_DIP",)}
KEY_DOWN_MM = 0.05                # a key deeper than this is going down


@dataclass
class CaptureTake:
    """What `add_capture` made: the take, its keystroke truth and the simulator's result."""

    performance: Performance
    score: Score                 # the session's score with the take's times and velocities
    tempo_factor: float
    keystrokes_s: np.ndarray     # per event, capture clock (NaN: no key went down)
    first_keys: list[int]        # per event, the key that went down first (-1: none)
    unreachable: list[dict]
    sim: object                  # workbench.synth.capture.SimResult
    files: dict[str, Path]
    bone_report: dict
    marker_set: str = "full"
    c3d_scale_mm: float = 0.05


@dataclass
class SynthResult:
    root: Path
    score_path: Path
    score: Score
    performance: Performance
    truth_onsets_s: np.ndarray
    soundfont: str
    preset: str
    lead_ms: dict
    residual_ms: float
    capture: CaptureTake | None = None


# ------------------------------------------------------------------------ the score

def resolve_score(spec: str | Path) -> tuple[Path, str]:
    """A score file, or a music21 corpus path (e.g. `mozart/k545/movement1_exposition.mxl`).
    Returns the file and the name to record (the corpus path, or the file name)."""
    p = Path(spec)
    if p.is_file():
        return p, p.name
    try:
        from music21 import corpus

        found = corpus.getWork(str(spec))
    except Exception:
        found = None
    if isinstance(found, list):
        found = found[0] if found else None
    if not found or not Path(found).is_file():
        raise InputError(spec, "no such file, nor a score in music21's corpus")
    return Path(found), str(spec)


def _parse_music21(path: Path):
    try:
        from music21 import converter

        parsed = converter.parse(str(path))
    except Exception as exc:
        raise InputError(path, f"not a score music21 can read ({str(exc).splitlines()[0][:160]})") from None
    if not hasattr(parsed, "parts") or not len(parsed.parts):
        raise InputError(path, "score holds no parts")
    return parsed


def _bar_structure(parsed) -> tuple[float, float, list]:
    """(bar length in quarters, position of the first full bar line, measures of part 0)."""
    measures = list(parsed.parts[0].getElementsByClass("Measure"))
    if not measures:
        return 4.0, 0.0, []
    bar = None
    for m in measures:
        try:
            bar = float(m.barDuration.quarterLength)
            break
        except Exception:
            continue
    bar = bar or 4.0
    first = measures[0]
    offset = 0.0
    if len(measures) > 1 and float(first.duration.quarterLength) < bar - 1e-6:
        offset = float(measures[1].offset)  # a pickup measure
    return bar, offset, measures


def _write_musicxml(parsed, path: Path) -> Path:
    """Write MusicXML with music21, deterministically: instruments without an id get
    `I1, I2, …` (music21 would draw random ones) and the optional `<encoding-date>` is
    left out, so the same score and seed give the same bytes on any day."""
    import re

    from music21 import instrument

    seen: dict[int, str] = {}
    for inst in parsed.recurse().getElementsByClass(instrument.Instrument):
        if inst.instrumentId is None or id(inst) in seen:
            inst.instrumentId = seen.setdefault(id(inst), f"I{len(seen) + 1}")

    def write(tmp: Path) -> None:
        parsed.write("musicxml", fp=str(tmp))
        text = tmp.read_text(encoding="utf-8")
        tmp.write_text(re.sub(r"\s*<encoding-date>[^<]*</encoding-date>", "", text), encoding="utf-8")

    return atomic_write(path, write)


def _cut_by_seconds_events(score: Score, perf: Performance, seconds: float) -> int:
    """How many leading events start within `seconds` of performance time (at least 1)."""
    on = perf.event_onsets()
    return max(int(np.searchsorted(on, seconds + perf.style.lead_in_s, side="right")), 1)


def prepare_score(src: Path, out: Path, seconds: float | None, seed: int,
                  tempo_bpm: float | None, style: dict) -> tuple[Path, dict]:
    """Place the score in the session (cut when `seconds` is given) and return its path and
    the bar structure for the performance."""
    suffix = src.suffix.lower()
    bars: dict = {}
    if suffix in MIDI_SUFFIXES or suffix in PIG_SUFFIXES:
        dst = out / f"score{suffix}"
        if seconds is None:
            atomic_write(dst, lambda p: shutil.copyfile(src, p))
            return dst, bars
        full = read_score(src)
        perf = humanize(full, seed=seed, tempo_bpm=tempo_bpm, **style)
        keep = _cut_by_seconds_events(full, perf, seconds)
        ids = {n.id for e in full.events[:keep] for n in e.notes}
        if suffix in MIDI_SUFFIXES:
            _write_midi_subset(src, dst, full, ids)
        else:
            from ..io.pig import read_pig, write_pig

            fing = read_pig(src)
            fing.notes = [n for i, n in enumerate(fing.notes) if i in ids]
            write_pig(dst, fing)
        return dst, bars

    parsed = _parse_music21(src)
    bar, bar_offset, measures = _bar_structure(parsed)
    bars = {"bar_quarters": bar, "bar_offset": bar_offset}
    dst = out / ("score" + (suffix if suffix in MUSICXML_SUFFIXES else ".musicxml"))
    if seconds is None or not measures:
        if suffix in MUSICXML_SUFFIXES:
            atomic_write(dst, lambda p: shutil.copyfile(src, p))
        else:
            _write_musicxml(parsed, dst)
        return dst, bars
    with tempfile.TemporaryDirectory(prefix="pianocg-synth-") as tmp:
        full_path = src
        if suffix not in MUSICXML_SUFFIXES:
            full_path = _write_musicxml(parsed, Path(tmp) / "full.musicxml")
        full = read_score(full_path)
    perf = humanize(full, seed=seed, tempo_bpm=tempo_bpm, **{**bars, **style})
    keep = 1
    for i, m in enumerate(measures):
        end = float(m.offset) + float(m.duration.quarterLength)
        if perf.time_at(end) - perf.style.lead_in_s <= seconds + 1e-9:
            keep = i + 1
        else:
            break
    dst = out / "score.musicxml"
    if keep >= len(measures):
        if suffix in MUSICXML_SUFFIXES:
            dst = out / f"score{suffix}"
            atomic_write(dst, lambda p: shutil.copyfile(src, p))
        else:
            _write_musicxml(parsed, dst)
        return dst, bars
    cut = parsed.measures(0, keep, indicesNotNumbers=True)
    if parsed.metadata is not None:
        cut.metadata = parsed.metadata
    _write_musicxml(cut, dst)
    return dst, bars


def _write_midi_subset(src: Path, dst: Path, full: Score, ids: set[int]) -> None:
    """Keep the MIDI notes whose ids (read_score's order: by start, then pitch) are kept."""
    import pretty_midi

    pm = pretty_midi.PrettyMIDI(str(src))
    insts = [i for i in pm.instruments if not i.is_drum and i.notes]
    raw = sorted(((n.start, n.pitch, id(n)) for inst in insts for n in inst.notes))
    keep_objs = {obj for k, (_, _, obj) in enumerate(raw) if k in ids}
    for inst in insts:
        inst.notes = [n for n in inst.notes if id(n) in keep_objs]
    atomic_write(dst, lambda p: pm.write(str(p)))


# --------------------------------------------------------------------------- truth

def _csv(rows: list[list], header: list[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def write_truth(root: Path, perf: Performance, event_onsets_s: np.ndarray,
                attack_s: np.ndarray) -> dict[str, str]:
    """truth/onsets.csv, truth/performance.csv, truth/pedal.csv, truth/performance.mid."""
    from .render import write_performance_midi

    t = root / "truth"
    pitches = perf.event_pitches()
    atomic_write_text(t / "onsets.csv", _csv(
        [[i, f"{event_onsets_s[i]:.6f}", " ".join(map(str, pitches[i]))] for i in range(perf.n_events)],
        ["event", "time_s", "pitches"]))
    atomic_write_text(t / "performance.csv", _csv(
        [[n.note_id, n.event, n.pitch, n.hand, f"{n.onset_s:.6f}", f"{n.offset_s:.6f}", n.velocity,
          f"{a:.6f}"] for n, a in zip(perf.notes, attack_s)],
        ["note_id", "event", "pitch", "hand", "onset_s", "offset_s", "velocity", "attack_s"]))
    atomic_write_text(t / "pedal.csv", _csv(
        [[f"{p.time_s:.6f}", int(p.down)] for p in perf.pedal], ["time_s", "down"]))
    write_performance_midi(perf, t / "performance.mid")
    return {"onsets.csv": "truth/onsets.csv", "performance.csv": "truth/performance.csv",
            "pedal.csv": "truth/pedal.csv", "performance.mid": "truth/performance.mid"}


# ------------------------------------------------------------------------- session

def make_session(score: str | Path, out: str | Path, seconds: float | None = None, seed: int = 0,
                 with_capture: bool = True, soundfont: str | Path | None = None,
                 tempo_bpm: float | None = None, name: str = "", piece: str = "",
                 rate: int = 44100, capture_tempo_factor: float | None = None,
                 marker_set: str = "full", c3d_scale_mm: float | None = None,
                 sim_params: dict | None = None, progress=None, **style) -> SynthResult:
    """Make a synthesized session folder at `out` (see the module docstring).

    `with_capture=False` makes score, audio and their truth only. `capture_tempo_factor`
    (default: drawn from the seed in 0.8–0.9) sets the capture take's tempo relative to
    the audio take's; `marker_set` is a name of `MARKER_SETS`; `c3d_scale_mm` the integer
    C3D resolution (default 0.05 mm); `sim_params` overrides `SimParams` fields of the
    capture simulator."""
    from ..io.audio import write_audio
    from ..session import create_session
    from .render import render

    say = progress or (lambda msg: None)
    if seconds is not None and not seconds > 0:
        raise InputError(None, "--seconds must be positive")
    if tempo_bpm is not None and not tempo_bpm > 0:
        raise InputError(None, "--tempo must be positive")
    if capture_tempo_factor is not None and not 0.2 <= capture_tempo_factor <= 2.0:
        raise InputError(None, "the capture take's tempo factor must lie in 0.2–2")
    if c3d_scale_mm is not None and not 0.001 <= c3d_scale_mm <= 1.0:
        raise InputError(None, "the C3D scale must lie in 0.001–1 mm")
    if marker_set not in MARKER_SETS:
        raise InputError(None, f"marker set '{marker_set}' is not one of {', '.join(MARKER_SETS)}")
    src, recorded_name = resolve_score(score)
    from .render import _resolve_soundfont

    soundfont = _resolve_soundfont(soundfont)  # a bad SoundFont stops before anything is written
    root = Path(out)
    if root.exists() and not root.is_dir():
        raise InputError(root, "output exists and is not a folder")
    root.mkdir(parents=True, exist_ok=True)
    for old in root.glob("score.*"):
        if old.resolve() == src.resolve():
            raise InputError(old, "output would overwrite the input score")
    for old in root.glob("score.*"):
        old.unlink()

    say("score")
    score_path, bars = prepare_score(src, root, seconds, seed, tempo_bpm, style)
    model = read_score(score_path)
    if not model.events:
        raise InputError(score_path, "score holds no notes")
    perf = humanize(model, seed=seed, tempo_bpm=tempo_bpm, **{**bars, **style})
    say("audio")
    rendering = render(perf, soundfont, rate)
    write_audio(root / "audio.wav", rendering.recording)
    truth = write_truth(root, perf, rendering.event_onsets_s, rendering.attack_s)

    synth_info = {
        "score_source": recorded_name, "seed": int(seed), "tempo_bpm": float(perf.tempo_bpm),
        "seconds_asked": float(seconds) if seconds is not None else -1.0,
        "duration_s": float(rendering.recording.duration_s), "events": int(perf.n_events),
        "notes": len(perf.notes), "soundfont": rendering.soundfont.name, "preset": rendering.preset,
        "rate": int(rate), "attack_db": -40.0,
        "lead_ms": {k: round(v, 3) for k, v in rendering.lead_ms.items()},
        "block_residual_ms": round(rendering.residual_ms, 3),
        "style": {k: v for k, v in asdict(perf.style).items() if v is not None},
    }
    inputs = {"score": score_path.name, "audio": "audio.wav"}
    take = None
    stale = ["capture_raw.c3d", "capture_system.c3d", "model.toml", *(
        f"truth/{n}" for n in ("keystrokes.csv", "fingering.txt", "labelled.c3d", "raw_map.npz",
                               "capture_faults.json", "capture_take.csv", "capture_take.json"))]
    for rel in stale:  # a re-made session must not keep an earlier take's files
        if (root / rel).is_file():
            (root / rel).unlink()
    if with_capture:
        take = add_capture(root, model, perf, seed, bars=bars, style=style,
                           tempo_factor=capture_tempo_factor, marker_set=marker_set,
                           c3d_scale_mm=c3d_scale_mm, sim_params=sim_params, say=say)
        inputs.update(raw_capture="capture_raw.c3d", system_capture="capture_system.c3d",
                      markerset="model.toml")
        truth.update({v.name: v.relative_to(root).as_posix() for v in take.files.values()
                      if v.parent.name == "truth"})
        synth_info["capture"] = _capture_info(take)
    create_session(root, inputs, name=name or root.name,
                   piece=piece or _piece_name(model, recorded_name), truth=truth,
                   extra={"synth": synth_info})
    return SynthResult(root, score_path, model, perf, rendering.event_onsets_s,
                       rendering.soundfont.name, rendering.preset, rendering.lead_ms,
                       rendering.residual_ms, take)


def _piece_name(model: Score, recorded: str) -> str:
    title = model.title or ""
    if not title or Path(title).suffix.lower() in (MUSICXML_SUFFIXES | MIDI_SUFFIXES | PIG_SUFFIXES) \
            or title == Path(model.source).stem:
        return recorded
    return title


# ------------------------------------------------------------------------ capture

def take_score(score: Score, perf: Performance) -> Score:
    """The score with every note's `time_s`, `duration_s` and `velocity` from `perf`
    (notes matched by their id), as the bone solver plays it."""
    from dataclasses import replace

    from ..model.score import Event

    played = {n.note_id: n for n in perf.notes}
    events = []
    for e in score.events:
        notes = []
        for n in e.notes:
            p = played.get(n.id)
            if p is None or p.pitch != n.pitch:
                raise InputError(score.source or None, f"note {n.id} (MIDI {n.pitch}) has no "
                                                       "performed note (duplicate note ids?)")
            notes.append(replace(n, time_s=float(p.onset_s),
                                 duration_s=float(max(p.offset_s - p.onset_s, 0.02)),
                                 velocity=int(p.velocity)))
        events.append(Event(e.index, tuple(notes)))
    return replace(score, events=tuple(events))


def take_seeds(seed: int) -> dict[str, int]:
    """The capture take's own seeds (performance, bone solver, simulator) from the session
    seed, independent of the audio take's streams."""
    ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 0x6361_7074])  # "capt"
    vals = ss.generate_state(4)
    return {"tempo": int(vals[0]), "performance": int(vals[1]), "bone_solver": int(vals[2] >> 1),
            "capture": int(vals[3])}


def keystroke_truth(score: Score, time_offset_s: float, keys_down: np.ndarray, rate: float,
                    window_s: float = 0.08) -> tuple[np.ndarray, list[int], list[bool]]:
    """Per event: the instant its first key starts to go down (capture clock), that key,
    and per note (score order) whether its key really went down.

    A note's key starts down at its strike (the note's `time_s` + `time_offset_s`: the
    bone solver's finger meets the key top there and presses through the dip); a strike
    the solver could not play does not move its key, so each note is checked against the
    solved key motion `keys_down` (frames × 88, mm): its key must sink below
    `KEY_DOWN_MM` within `window_s` after the strike."""
    n_f = keys_down.shape[0]
    times = np.full(len(score.events), np.nan)
    first = [-1] * len(score.events)
    pressed: list[bool] = []
    for e in score.events:
        for n in sorted(e.notes, key=lambda n: (n.pitch, n.hand)):
            t = float(n.time_s) + time_offset_s
            ok = False
            if 21 <= n.pitch <= 108:
                a = int(np.floor(t * rate))
                b = min(int(np.ceil((t + window_s) * rate)) + 1, n_f)
                seg = keys_down[max(a, 0):b, n.pitch - 21]
                ok = bool(seg.size and seg.max() > KEY_DOWN_MM)
            pressed.append(ok)
            if ok and (np.isnan(times[e.index]) or t < times[e.index]):
                times[e.index] = t
                first[e.index] = n.pitch
    return times, first, pressed


def add_capture(root: str | Path, score: Score, perf: Performance, seed: int, *,
                bars: dict | None = None, style: dict | None = None,
                tempo_factor: float | None = None, marker_set: str = "full",
                c3d_scale_mm: float | None = None, sim_params: dict | None = None,
                say=None) -> CaptureTake:
    """The capture part (see the module docstring): a slower take of `score` with its
    own timing, fingered by the fingering stage, played by the bone solver, degraded by
    the optical capture simulator; writes its files into `root` and returns them."""
    from ..io import write_pig
    from ..stages import Progress, registry
    from .capture import SimParams, build_markerset, simulate_from_motion

    say = say or (lambda msg: None)
    root = Path(root)
    (root / "truth").mkdir(parents=True, exist_ok=True)
    seeds = take_seeds(seed)
    if tempo_factor is None:
        tempo_factor = float(np.random.default_rng(seeds["tempo"]).uniform(*TAKE_TEMPO_RANGE))
    st = {**(style or {}), **(bars or {}), "lead_in_s": TAKE_LEAD_IN_S}
    take = humanize(score, seed=seeds["performance"], tempo_bpm=perf.tempo_bpm * tempo_factor, **st)
    timed = take_score(score, take)

    try:
        fing_cls = registry().get("fingering")
        bone_cls = registry().get("bone_solver")
    except StageUnavailable as exc:
        raise StageUnavailable(f"the capture take needs the fingering and bone_solver stages: {exc}")
    say("fingering")
    # the take's own note times drive the cost model's tempo (a tempo override would rescale them)
    fres = fing_cls().run({"score": timed}, fing_cls.Params(), Progress())
    fingering = fres.outputs["fingering"]
    say("bone solver")
    bparams = bone_cls.Params(frame_rate=CAPTURE_RATE_HZ, seed=seeds["bone_solver"])
    bres = bone_cls().run({"score": timed, "fingering": fingering}, bparams, Progress())
    motion, markers = bres.outputs["animation"], bres.outputs["markers"]
    drop = MARKER_SETS[marker_set]
    if drop:
        markers = markers.select([n for n in markers.names if not any(n.endswith(d) for d in drop)])
    rep = bres.report
    offset = float(rep.get("time_offset_s", motion.meta.get("time_offset_s", 0.0)))
    keys_down = motion.keys_down if motion.keys_down is not None else np.zeros((motion.n_frames, 88))
    ks, first, pressed = keystroke_truth(timed, offset, keys_down, motion.rate)

    say("capture simulation")
    p = SimParams(**{"seed": seeds["capture"], **(sim_params or {})})
    sim = simulate_from_motion(motion, markers, p)
    files = write_take_files(root, sim, build_markerset(sim.truth, seed=seeds["capture"]),
                             c3d_scale_mm)

    atomic_write_text(root / "truth" / "keystrokes.csv", _csv(
        [[i, "" if np.isnan(ks[i]) else f"{ks[i]:.6f}", " ".join(map(str, e.pitches)),
          first[i]] for i, e in enumerate(timed.events)],
        ["event", "time_s", "pitches", "midi"]))
    files["truth_keystrokes"] = root / "truth" / "keystrokes.csv"
    fingering.source = "truth/fingering.txt"
    write_pig(root / "truth" / "fingering.txt", fingering)
    files["truth_fingering"] = root / "truth" / "fingering.txt"

    order = [(e.index, n) for e in timed.events for n in sorted(e.notes, key=lambda n: (n.pitch, n.hand))]
    fing_of = _fingers_in_score_order(timed, fingering)
    atomic_write_text(root / "truth" / "capture_take.csv", _csv(
        [[n.id, ev, n.pitch, n.hand, f, f"{n.time_s + offset:.6f}", n.velocity, int(pr)]
         for (ev, n), f, pr in zip(order, fing_of, pressed)],
        ["note_id", "event", "pitch", "hand", "finger", "time_s", "velocity", "pressed"]))
    files["truth_take"] = root / "truth" / "capture_take.csv"
    unreachable = [{**u, "time_s": float(u["time_s"]) + offset} for u in rep.get("unreachable", [])]
    summary = {k: rep.get(k) for k in ("error_max_mm", "error_median_mm", "speed_within_15pct",
                                       "joint_limit_violations", "penetration", "solve_s",
                                       "frames", "frame_rate", "hand_size")}
    fing_report = dict(fres.report)
    fing_report["pieces"] = [{**pc, "file": Path(str(pc.get("file", ""))).name}
                             for pc in fing_report.get("pieces", [])]  # no machine paths
    doc = {"clock": "capture (frame 0 at 0 s)", "seeds": seeds,
           "tempo_factor": tempo_factor, "tempo_bpm": float(take.tempo_bpm),
           "audio_tempo_bpm": float(perf.tempo_bpm), "time_offset_s": offset,
           "bone_solver": summary, "fingering": fing_report,
           "unreachable": unreachable, "events_without_keystroke":
               [int(i) for i in np.flatnonzero(np.isnan(ks))]}
    import json

    from ..session import _jsonable

    atomic_write_text(root / "truth" / "capture_take.json", json.dumps(_jsonable(doc), indent=1))
    files["truth_take_json"] = root / "truth" / "capture_take.json"
    return CaptureTake(take, timed, tempo_factor, ks, first, unreachable, sim, files, rep,
                       marker_set, c3d_scale(sim, c3d_scale_mm))


def _fingers_in_score_order(score: Score, fingering) -> list:
    """The fingering's finger of every note in score order (events, then pitch), as the
    bone solver pairs them."""
    fn = list(fingering.notes)
    if fn and all(n.event >= 0 for n in fn):
        order = sorted(range(len(fn)), key=lambda i: (fn[i].event, fn[i].pitch, i))
    else:
        order = sorted(range(len(fn)), key=lambda i: (round(fn[i].onset_s, 4), fn[i].pitch, i))
    return [fn[i].finger_text or fn[i].finger for i in order]


def c3d_scale(sim, scale_mm: float | None = None) -> float:
    """POINT:SCALE (mm) of a take's three C3D files: `scale_mm`, or 0.05 mm, or coarser
    when a coordinate would not fit int16 at it."""
    from ..io.c3d import residual_unit

    return max([residual_unit(c) for c in (sim.raw, sim.system, sim.truth)] + [scale_mm or 0.0])


def write_take_files(root: Path, sim, markerset, scale_mm: float | None = None) -> dict[str, Path]:
    """The capture files of a session: the raw and system-labelled exports, the model,
    and the truth (`labelled.c3d`, `raw_map.npz`, `capture_faults.json`). C3D in the
    c3d.org integer form at `scale_mm` (default `workbench.io.c3d.residual_unit`, 0.05 mm),
    at least what the coordinates need to fit int16."""
    import json

    from ..io import write_c3d, write_markerset

    files = {"raw_capture": root / "capture_raw.c3d", "system_capture": root / "capture_system.c3d",
             "markerset": root / "model.toml", "truth_labelled": root / "truth" / "labelled.c3d",
             "truth_raw_map": root / "truth" / "raw_map.npz",
             "truth_faults": root / "truth" / "capture_faults.json"}
    scale = c3d_scale(sim, scale_mm)
    write_c3d(files["raw_capture"], sim.raw, integer=True, scale_mm=scale)
    write_c3d(files["system_capture"], sim.system, integer=True, scale_mm=scale)
    write_c3d(files["truth_labelled"], sim.truth, integer=True, scale_mm=scale)
    write_markerset(files["markerset"], markerset)
    arrays = sim.raw_map_arrays()
    n_names = len(arrays["names"])  # the smallest integer type that holds a marker index
    arrays["raw_map"] = arrays["raw_map"].astype(np.int8 if n_names < 128 else
                                                 np.int16 if n_names < 32768 else np.int32)

    def save_npz(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    atomic_write(files["truth_raw_map"], save_npz)
    doc = {"summary": sim.summary(), "params": asdict(sim.params), "rig": sim.rig.as_dict(),
           "faults": sim.faults}
    from ..session import _jsonable

    atomic_write_text(files["truth_faults"], json.dumps(_jsonable(doc), indent=1))
    return files


def _capture_info(take: CaptureTake) -> dict:
    s = take.sim.summary()
    return {"tempo_factor": round(take.tempo_factor, 4),
            "tempo_bpm": round(float(take.performance.tempo_bpm), 3),
            "rate_hz": float(take.sim.truth.rate), "frames": int(s["frames"]),
            "duration_s": round(s["frames"] / take.sim.truth.rate, 3),
            "markers": int(s["markers"]), "raw_slots": int(s["raw_slots"]),
            "key_markers": sum(n.startswith("KEY_") for n in take.sim.truth.names),
            "marker_set": take.marker_set,
            "storage": f"c3d integer, POINT:SCALE {take.c3d_scale_mm:g} mm",
            "unreachable_keystrokes": len(take.unreachable),
            "events_without_keystroke": int(np.isnan(take.keystrokes_s).sum()),
            "measured_share": s["measured_share"], "dropout_bursts": s["dropout_bursts"],
            "ghosts": s["ghosts"], "swaps": s["swaps"], "falloffs": len(s["falloffs"])}


def run_cli(args) -> int:
    """`pianocg synth SCORE -o SESSION [--seconds N] [--seed S] [--tempo BPM]
    [--soundfont SF2] [--no-capture]`."""
    with_capture = not getattr(args, "no_capture", False)
    quiet = getattr(args, "quiet", False)

    def say(msg: str) -> None:
        if not quiet:
            print(f"  {msg} …", file=sys.stderr, flush=True)

    res = make_session(args.score, args.output, seconds=args.seconds, seed=args.seed,
                       with_capture=with_capture, soundfont=getattr(args, "soundfont", None),
                       tempo_bpm=getattr(args, "tempo", None),
                       marker_set=getattr(args, "markers", None) or "full",
                       c3d_scale_mm=getattr(args, "c3d_scale", None), progress=say)
    print(f"wrote {res.root}: {res.score_path.name} ({len(res.score)} events), audio.wav "
          f"({res.performance.duration_s:.1f} s at {res.performance.tempo_bpm:g} bpm, "
          f"{res.soundfont} '{res.preset}'), truth/")
    if res.capture is not None:
        c = res.capture
        s = c.sim.summary()
        print(f"  capture take at {c.performance.tempo_bpm:.1f} bpm (× {c.tempo_factor:.3f}): "
              f"{s['frames']} frames at {c.sim.truth.rate:g} Hz, {s['markers']} markers, "
              f"{s['raw_slots']} raw slots; measured {100 * s['measured_share']:.1f} %, "
              f"{s['dropout_bursts']} dropout bursts, {s['ghosts']} ghosts, {s['swaps']} swaps, "
              f"{len(s['falloffs'])} fall-off")
        for u in c.unreachable:
            print(f"  unreachable keystroke at {u['time_s']:.3f} s (capture clock): MIDI "
                  f"{u['midi']} {u['hand']} finger {u['finger']}: {u['why']}")
    return 0


__all__ = ["make_session", "run_cli", "resolve_score", "prepare_score", "write_truth",
           "add_capture", "take_score", "take_seeds", "keystroke_truth", "write_take_files",
           "SynthResult", "CaptureTake"]
