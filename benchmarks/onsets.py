"""Benchmark of stage onset_dp against synctoolbox, on rendered human-like performances.

Material: the openings (~45 s at the marked tempo) of public-domain scores from music21's
corpus, played by `workbench.synth.performance.humanize` (rubato ±15 %, timing jitter
within ±30 ms, chord spread up to 30 ms, pedal, a different base dynamic per piece from
pp to ff) and rendered by `workbench.synth.render.render` through every sampled piano
SoundFont found (FluidR3_GM and TimGM6mb). The truth of an event is its earliest note's
attack as rendered. The score file the command reads is a MIDI file of the opening at
the score's nominal tempo (no performance timing in it).

Ours: the whole `pianocg onsets WAV SCORE.mid -o onsets.csv --report r.json`, in process
(reading, analysis, DP, writing), after one warm-up run so numba's compiled code is
loaded (its on-disk cache makes that a one-off in a fresh process, too; the command's
time in a fresh process is printed for one file).

Baseline, same files, same process: synctoolbox's MrMsDTW with quantised chroma and
DLNCO onset features (its documented audio–score pipeline: tuning estimate, chroma shift,
`sync_via_mrmsdtw`, strictly monotonic path), the score given as the note list stretched
to the recording's length; each event's onset is its score time warped by the path.

Then: one solve (W and the DP only, from prepared features) for >= 1,000 events over
>= 5 minutes of audio (the takes concatenated), the median of several runs.

Then: performances that differ from the score (omitted events, extra notes, wrong
pitches) and rolled chords (spread up to 80 ms), with `skip_below` swept on those takes;
each take is also solved without the roll detection and without the tempo check (the
pass-2 stage) as the same-run baseline.

Run: `.venv/bin/python benchmarks/onsets.py [--quick] [--only main|cases|speed]
[--pieces k545,maple_leaf] [--seconds 45]`
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

warnings.filterwarnings("ignore")

PIECES = {  # name: (corpus path, base dynamic of the performance)
    "k545": ("mozart/k545/movement1_exposition.mxl", "mf"),
    "maple_leaf": ("joplin/maple_leaf_rag.mxl", "f"),
    "clara_polonaise": ("schumann_clara/polonaise_op1n1.mxl", "ff"),
    "bach_bwv269": ("bach/bwv269.mxl", "p"),
    "chopin_mazurka": ("chopin/mazurka06-2.krn", "pp"),
    "haydn_op1n1": ("haydn/opus1no1/movement1.mxl", "mp"),
}


def opening(name: str, seconds: float, workdir: Path):
    """(Score, MIDI score file for the command, the score's tempo). The Score is the MIDI
    file read back (positions in seconds at the nominal tempo), so the performer and the
    command see exactly the same events."""
    import pretty_midi
    from music21 import corpus

    from workbench.io import read_score

    xml = workdir / f"{name}.musicxml"
    if not xml.exists():
        corpus.parse(PIECES[name][0]).write("musicxml", fp=str(xml))
    full = read_score(xml)
    bpm = full.tempo_bpm or 100.0
    pos = full.positions()
    q = (pos - pos[0]) * 60.0 / bpm
    n = max(int(np.searchsorted(q, seconds)), 2)
    score = replace(full.truncated(n), tempo_bpm=bpm)
    pm = pretty_midi.PrettyMIDI(initial_tempo=bpm)
    inst = pretty_midi.Instrument(0, name="piano")
    last = -1.0
    for e, t in zip(score.events, q[:n]):
        t = max(float(t), last + 0.02)  # grace notes: their own event, just before
        last = t
        for note in e.notes:
            inst.notes.append(pretty_midi.Note(80, note.pitch, t, t + max(note.duration * 60.0 / bpm, 0.05)))
    pm.instruments.append(inst)
    mid = workdir / f"{name}.mid"
    pm.write(str(mid))
    back = read_score(mid)
    return replace(back, tempo_bpm=60.0), mid, bpm


def render_take(score, name: str, sf: Path, workdir: Path, seed: int, bpm: float = 60.0):
    from workbench.io import write_audio
    from workbench.synth.performance import humanize
    from workbench.synth.render import render

    # positions are seconds at the nominal tempo: 60 "quarters" a minute, bars of 4 beats
    perf = humanize(score, seed=seed, tempo_bpm=60.0, bar_quarters=4 * 60.0 / bpm,
                    dynamic=PIECES[name][1])
    r = render(perf, soundfont=sf)
    wav = workdir / f"{name}_{sf.stem}.wav"
    write_audio(wav, r.recording)
    return wav, np.asarray(r.event_onsets_s), perf


def ours(wav: Path, mid: Path, workdir: Path) -> tuple[np.ndarray, float, dict]:
    import json

    from workbench.cli import main
    from workbench.io import read_onsets

    out, rep = workdir / f"{wav.stem}_onsets.csv", workdir / f"{wav.stem}_report.json"
    import contextlib
    import io

    t0 = time.perf_counter()
    with contextlib.redirect_stderr(io.StringIO()):  # the progress lines
        status = main(["onsets", str(wav), str(mid), "-o", str(out), "--report", str(rep)])
    dt = time.perf_counter() - t0
    if status != 0:
        raise RuntimeError(f"pianocg onsets failed on {wav}")
    return read_onsets(out).times_s, dt, json.loads(rep.read_text())


def synctoolbox_onsets(wav: Path, score) -> tuple[np.ndarray, float]:
    """Event onsets by synctoolbox MrMsDTW (chroma + DLNCO), score stretched to the audio."""
    import librosa
    import pandas as pd
    from synctoolbox.dtw.mrmsdtw import sync_via_mrmsdtw
    from synctoolbox.dtw.utils import compute_optimal_chroma_shift, make_path_strictly_monotonic
    from synctoolbox.feature.chroma import pitch_to_chroma, quantize_chroma, quantized_chroma_to_CENS
    from synctoolbox.feature.csv_tools import df_to_pitch_features, df_to_pitch_onset_features
    from synctoolbox.feature.dlnco import pitch_onset_features_to_DLNCO
    from synctoolbox.feature.pitch import audio_to_pitch_features
    from synctoolbox.feature.pitch_onset import audio_to_pitch_onset_features
    from synctoolbox.feature.utils import estimate_tuning, shift_chroma_vectors

    t0 = time.perf_counter()
    Fs, rate = 22050, 50
    audio, _ = librosa.load(str(wav), sr=Fs)
    dur = len(audio) / Fs
    # the score, stretched to the recording's length
    nominal = score.nominal_times()
    ends = np.array([nominal[i] + max(n.duration, 0.05) * 60.0 / (score.tempo_bpm or 60.0)
                     for i, e in enumerate(score.events) for n in e.notes])
    stretch = dur / max(float(ends.max()), 1e-3)
    rows = [{"start": nominal[i] * stretch, "duration": max(n.duration, 0.05) * 60.0 / (score.tempo_bpm or 60.0) * stretch,
             "pitch": n.pitch, "velocity": 64, "instrument": "piano"}
            for i, e in enumerate(score.events) for n in e.notes]
    df = pd.DataFrame(rows)
    tuning = estimate_tuning(audio, Fs)
    f_pitch = audio_to_pitch_features(f_audio=audio, Fs=Fs, tuning_offset=tuning, feature_rate=rate, verbose=False)
    f_chroma = quantize_chroma(pitch_to_chroma(f_pitch=f_pitch))
    f_onset = audio_to_pitch_onset_features(f_audio=audio, Fs=Fs, tuning_offset=tuning, verbose=False)
    f_dlnco = pitch_onset_features_to_DLNCO(f_peaks=f_onset, feature_rate=rate,
                                            feature_sequence_length=f_chroma.shape[1], visualize=False)
    a_pitch = df_to_pitch_features(df, feature_rate=rate)
    a_chroma = quantize_chroma(pitch_to_chroma(f_pitch=a_pitch))
    a_onset = df_to_pitch_onset_features(df)
    a_dlnco = pitch_onset_features_to_DLNCO(f_peaks=a_onset, feature_rate=rate,
                                            feature_sequence_length=a_chroma.shape[1], visualize=False)
    shift = compute_optimal_chroma_shift(quantized_chroma_to_CENS(f_chroma, 201, 50, rate)[0],
                                         quantized_chroma_to_CENS(a_chroma, 201, 50, rate)[0])
    a_chroma = shift_chroma_vectors(a_chroma, shift)
    a_dlnco = shift_chroma_vectors(a_dlnco, shift)
    wp = sync_via_mrmsdtw(f_chroma1=f_chroma, f_onset1=f_dlnco, f_chroma2=a_chroma, f_onset2=a_dlnco,
                          input_feature_rate=rate, step_weights=np.array([1.5, 1.5, 2.0]),
                          threshold_rec=10 ** 6, verbose=False)
    wp = make_path_strictly_monotonic(wp)
    t_ev = np.interp(nominal * stretch, wp[1] / rate, wp[0] / rate)
    return t_ev, time.perf_counter() - t0


def scores(est: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    err = np.abs(np.asarray(est, dtype=float) - truth)
    err = np.where(np.isfinite(err), err, np.inf)
    return float(np.mean(err <= 0.025) * 100), float(np.mean(err <= 0.050) * 100), float(np.median(err) * 1000)


# --------------------------------------------------- performances that differ from the score

CASES = ("omit", "extra", "wrong", "rolled")
NO_ROLL = {"roll_ms": 0.0}  # the baseline: refinement without the roll detection (pass 2)
SKIP_BELOW = (None, -0.3, 0.0, 0.05, 0.1, 0.15, 0.2, 0.3)  # None = no skipping


def deviate(perf, case: str, rng: np.random.Generator, count: int = 6):
    """(performance played otherwise than the score, target events). `omit`: the events'
    notes are not played; `extra`: a note not in the score sounds between event k and
    k+1 (note_id −1); `wrong`: one note of event k is a semitone or two off."""
    from workbench.synth.performance import PerformedNote

    ne = perf.n_events
    onsets = perf.event_onsets()
    pitches = perf.event_pitches()
    cand = np.arange(3, ne - 3)
    if case == "extra":  # room for a note between k and k+1
        cand = cand[np.diff(onsets)[cand] >= 0.12]
    picks: list[int] = []
    for k in rng.permutation(cand):
        if all(abs(int(k) - q) > 3 for q in picks):
            picks.append(int(k))
        if len(picks) == count:
            break
    picks.sort()
    notes = list(perf.notes)
    if case == "omit":
        notes = [nt for nt in notes if nt.event not in picks]
    elif case == "extra":
        lo_p = min(min(p) for p in pitches)
        hi_p = max(max(p) for p in pitches)
        vel = int(np.median([nt.velocity for nt in notes]))
        for k in picks:
            near = set(pitches[k]) | set(pitches[k + 1])
            choices = [q for q in range(max(lo_p - 5, 21), min(hi_p + 5, 108) + 1)
                       if all(abs(q - x) > 2 for x in near)]
            t = 0.5 * (onsets[k] + onsets[k + 1])
            notes.append(PerformedNote(-1, k, int(rng.choice(choices)), 0, float(t), float(t + 0.15), vel))
    elif case == "wrong":
        for k in picks:
            mine = [j for j, nt in enumerate(notes) if nt.event == k]
            j = max(mine, key=lambda j: notes[j].pitch)  # the top note
            taken = set(pitches[k])
            for d in rng.permutation([1, -1, 2, -2]):
                q = notes[j].pitch + int(d)
                if q not in taken and 21 <= q <= 108:
                    notes[j] = replace(notes[j], pitch=q)
                    break
    notes.sort(key=lambda nt: (nt.onset_s, nt.pitch, nt.note_id))
    return replace(perf, notes=tuple(notes)), picks


def case_take(score, name: str, case: str, sf: Path, seed: int, bpm: float):
    """(Recording, truth per event (inf: not played), targets, performance)."""
    from workbench.synth.performance import humanize
    from workbench.synth.render import render

    style = dict(tempo_bpm=60.0, bar_quarters=4 * 60.0 / bpm, dynamic=PIECES[name][1])
    if case == "rolled":  # every chord rolled up from its lowest note, up to 80 ms
        style.update(spread_ms=80.0, melody_lead=0.0)
    perf = humanize(score, seed=seed, **style)
    targets: list[int] = []
    if case != "rolled":
        perf, targets = deviate(perf, case, np.random.default_rng(seed + 101))
    r = render(perf, soundfont=sf)
    truth = np.full(perf.n_events, np.inf)
    for nt, a in zip(perf.notes, r.attack_s):
        if nt.note_id >= 0:
            truth[nt.event] = min(truth[nt.event], a)
    return r.recording, truth, targets, perf


def robustness(workdir: Path, fonts, seed: int, pieces=("k545", "maple_leaf")) -> None:
    """Omitted, extra and wrong notes, and rolled chords: what the DP does with them, and
    `skip_below` swept on these cases (never on the main files)."""
    from pianocg_plugins.onset_dp import OnsetDP
    from workbench.stages import Progress, make_params

    st = OnsetDP()
    default = make_params(st.Params, {})
    print("\nperformances that differ from the score (targets: 6 events per take; "
          "'near' = the targets' neighbours within 25 ms)")
    sweep: dict = {c: [] for c in SKIP_BELOW}
    pooled = {"roll_on": [], "roll_off": [], "near_on": 0, "near_off": 0, "near_n": 0}
    for k, name in enumerate(pieces):
        score, _, bpm = opening(name, 45.0, workdir)
        for sf in fonts:
            for case in CASES:
                rec, truth, targets, perf = case_take(score, name, case, sf, seed + 31 * k, bpm)
                prepared = st.prepare({"audio": rec, "score": score}, default, Progress())
                for sc in SKIP_BELOW if case != "rolled" else (default.skip_below,):
                    values = {"skip": False} if sc is None else {"skip_below": sc}
                    res = st.solve(prepared, make_params(st.Params, values), Progress())
                    o = res.outputs["onsets"]
                    err = np.abs(o.times_s - truth)
                    err = np.where(np.isfinite(err), err, np.inf)
                    played = np.isfinite(truth)
                    flagged = o.skipped | (o.confidence < default.low_confidence)
                    t = np.array(targets, dtype=int)
                    if case == "extra":
                        near = np.unique(np.concatenate([t, t + 1]))
                    else:
                        near = np.unique(np.concatenate([t - 1, t + 1]))
                    row = dict(case=case, sc=sc, n=len(o), a25=float(np.mean(err[played] <= 0.025) * 100),
                               a50=float(np.mean(err[played] <= 0.050) * 100),
                               near=int(np.sum(err[near] <= 0.025)), n_near=len(near),
                               t_skip=int(o.skipped[t].sum()) if len(t) else 0,
                               t_flag=int(flagged[t].sum()) if len(t) else 0,
                               t_ok=int(np.sum((err[t] <= 0.025) | flagged[t])) if len(t) else 0,
                               n_t=len(t), false_skip=int(np.sum(o.skipped & played & ~np.isin(np.arange(len(o)), t))),
                               chords=float(np.mean(err[[len(p) > 1 for p in o.pitches]] <= 0.025) * 100))
                    if case != "rolled":
                        sweep[sc].append(row)
                    if sc == default.skip_below:
                        line = (f"  {name:11s} {sf.stem:11s} {case:7s} {row['n']:4d} events | all played "
                                f"{row['a25']:5.1f}% <=25 ms {row['a50']:5.1f}% <=50 ms")
                        # the baseline on the same take: no roll detection
                        o2 = st.solve(prepared, make_params(st.Params, NO_ROLL), Progress()).outputs["onsets"]
                        e2 = np.abs(o2.times_s - truth)
                        e2 = np.where(np.isfinite(e2), e2, np.inf)
                        ch = np.array([len(q) > 1 for q in o2.pitches])
                        if case == "rolled":
                            pooled["roll_on"].extend((err[ch] <= 0.025).tolist())
                            pooled["roll_off"].extend((e2[ch] <= 0.025).tolist())
                        line += (f" | chords {row['chords']:5.1f}% <=25 ms; without roll detection: all "
                                 f"{np.mean(e2[played] <= 0.025) * 100:5.1f}%, chords {np.mean(e2[ch] <= 0.025) * 100:5.1f}%")
                        if case != "rolled":
                            # the baseline on the same take: no tempo check after the DP
                            o3 = st.solve(prepared, make_params(st.Params, {"tempo_check": False}),
                                          Progress()).outputs["onsets"]
                            e3 = np.abs(o3.times_s - truth)
                            e3 = np.where(np.isfinite(e3), e3, np.inf)
                            what = {"omit": "omitted", "extra": "extra-note gaps", "wrong": "wrong-pitch"}[case]
                            if case == "wrong":
                                pooled["near_on"] += row["near"]
                                pooled["near_off"] += int(np.sum(e3[near] <= 0.025))
                                pooled["near_n"] += row["n_near"]
                            line += (f" | near {row['near']}/{row['n_near']} (without tempo check "
                                     f"{int(np.sum(e3[near] <= 0.025))}/{row['n_near']}) | {what}: skipped {row['t_skip']}, "
                                     f"flagged {row['t_flag']}, found-or-flagged {row['t_ok']}/{row['n_t']}"
                                     f" | wrongly skipped {row['false_skip']}")
                        print(line, flush=True)
    if pooled["roll_on"]:
        print(f"  rolled chords over all rolled takes: {np.mean(pooled['roll_on']) * 100:.1f}% <=25 ms "
              f"(target >= 95); without roll detection {np.mean(pooled['roll_off']) * 100:.1f}% "
              f"({len(pooled['roll_on'])} chords)")
    if pooled["near_n"]:
        print(f"  wrong-note takes, the targets' neighbours within 25 ms: {pooled['near_on']}/{pooled['near_n']}; "
              f"without the tempo check {pooled['near_off']}/{pooled['near_n']}")
    print(f"  skip_below sweep over the omit/extra/wrong takes (default {default.skip_below}):")
    print(f"  {'skip_below':>10s} | {'all <=25':>8s} | {'near <=25':>9s} | {'omitted skipped':>15s} "
          f"{'omitted flagged':>15s} | {'wrong ok':>8s} | {'wrongly skipped':>15s}")
    for sc, rows in sweep.items():
        if not rows:
            continue
        om = [r for r in rows if r["case"] == "omit"]
        wr = [r for r in rows if r["case"] == "wrong"]
        label = "no skips" if sc is None else f"{sc:.2f}"
        print(f"  {label:>10s} | {np.mean([r['a25'] for r in rows]):7.1f}% | "
              f"{sum(r['near'] for r in rows):4d}/{sum(r['n_near'] for r in rows):<4d} | "
              f"{sum(r['t_skip'] for r in om):7d}/{sum(r['n_t'] for r in om):<7d} "
              f"{sum(r['t_flag'] for r in om):7d}/{sum(r['n_t'] for r in om):<7d} | "
              f"{sum(r['t_ok'] for r in wr):4d}/{sum(r['n_t'] for r in wr):<3d} | "
              f"{sum(r['false_skip'] for r in rows):15d}")


def concatenated(takes, min_events: int = 1000, min_seconds: float = 300.0):
    """(Recording, Score) of the takes one after another until >= 1,000 events and >= 5
    minutes; each take's score positions continue where the previous take's end."""
    from workbench.io import read_audio, read_score
    from workbench.model import Event, Recording, Score

    ys, events, t, rate, off_q, off_s = [], [], 0.0, None, 0.0, 0.0
    while t < min_seconds or len(events) < min_events:
        for wav, mid in takes:
            rec = read_audio(wav)
            rate = rec.rate
            ys.append(rec.samples)
            sc = read_score(mid)
            pos, nom = sc.positions(), sc.nominal_times()
            dq = float(np.median(np.diff(pos)[np.diff(pos) > 0])) if len(pos) > 1 else 1.0
            ds = float(np.median(np.diff(nom)[np.diff(nom) > 0])) if len(nom) > 1 else 1.0
            for e in sc.events:
                notes = tuple(replace(nt, position=nt.position - pos[0] + off_q,
                                      time_s=None if nt.time_s is None else nt.time_s - nom[0] + off_s)
                              for nt in e.notes)
                events.append(Event(len(events), notes))
            off_q += float(pos[-1] - pos[0]) + dq
            off_s += float(nom[-1] - nom[0]) + ds
            t += rec.duration_s
            if t >= min_seconds and len(events) >= min_events:
                break
    return Recording(np.concatenate(ys), rate, "concatenated"), Score(tuple(events), source="concatenated")


def solve_speed(takes, min_events: int = 1000, min_seconds: float = 300.0, repeats: int = 7) -> None:
    """One solve on >= 1,000 events over >= 5 minutes: the takes concatenated. The
    baseline is the previous DP (one event at a time, a byte of choice per cell) on the
    same prepared features and gaps, timed interleaved with ours in the same process."""
    from pianocg_plugins.onset_dp import OnsetDP
    from pianocg_plugins.onset_dp.dp import solve_dp, solve_dp_reference
    from pianocg_plugins.onset_dp.stage import event_gaps
    from workbench.stages import Progress, make_params

    rec, score = concatenated(takes, min_events, min_seconds)
    st = OnsetDP()
    p = make_params(st.Params, {})
    t0 = time.perf_counter()
    prepared = st.prepare({"audio": rec, "score": score}, p, Progress())
    prep_s = time.perf_counter() - t0
    f = prepared.features
    dp, solve, ref, ref_cpu, dp_cpu, differ, worst = [], [], [], [], [], 0, 0.0
    noises = (0.05, 0.1, 0.2, 0.4, 0.8)
    for k in range(repeats):
        noise = noises[k % len(noises)]
        params = make_params(st.Params, {"noise": noise})
        r = st.solve(prepared, params, Progress())
        dp.append(r.report["dp_s"])
        solve.append(r.report["solve_s"])
        gap = event_gaps(prepared, params)
        c0 = time.process_time()  # every thread of this process
        solve_dp(f.w, f.n, f.event_set, noise, -params.skip_below, gap)
        dp_cpu.append(time.process_time() - c0)
        c0, t0 = time.process_time(), time.perf_counter()
        frames, value = solve_dp_reference(f.w, f.n, f.event_set, noise, -params.skip_below, gap)
        ref.append(time.perf_counter() - t0)
        ref_cpu.append(time.process_time() - c0)
        worst = max(worst, abs(r.report["objective"] - value) / max(abs(value), 1e-12))
        differ += int(np.sum(np.isnan(r.outputs["onsets"].times_s) != (frames < 0)))
    n_ev = len(score)
    sc = 1000.0 / n_ev
    print(f"\nsolve speed: {n_ev} events, {rec.duration_s:.0f} s of audio, {f.frames} DP frames "
          f"({f.hop_s * 1000:.1f} ms), {len(f.sets)} distinct pitch sets; prepare {prep_s:.2f} s; "
          f"{repeats} solves, noise {noises[0]}..{noises[-1]}")
    print(f"  ours (W + DP + backtrack): median {np.median(dp) * 1000:.1f} ms, best {min(dp) * 1000:.1f} ms "
          f"-> scaled to 1,000 events: median {np.median(dp) * 1000 * sc:.1f} ms, best {min(dp) * 1000 * sc:.1f} ms "
          f"(target <= 50 ms); CPU {np.median(dp_cpu) * 1000:.1f} ms (both threads); "
          f"with refinement and confidence: median {np.median(solve) * 1000:.1f} ms")
    print(f"  previous DP, same run:     median {np.median(ref) * 1000:.1f} ms, best {min(ref) * 1000:.1f} ms "
          f"-> scaled to 1,000 events: median {np.median(ref) * 1000 * sc:.1f} ms, best {min(ref) * 1000 * sc:.1f} ms "
          f"(CPU {np.median(ref_cpu) * 1000:.1f} ms); speed-up {np.median(ref) / np.median(dp):.1f}x; "
          f"same optimum (largest relative difference {worst:.1e}); skip flags differing "
          f"(equal-valued ties broken otherwise by the two-ended split): {differ} of {n_ev * repeats}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"  (load average while measured: {load:.1f} on {os.cpu_count()} cores)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pieces", default=",".join(PIECES))
    ap.add_argument("--quick", action="store_true", help="k545 and maple_leaf only (4 files)")
    ap.add_argument("--only", choices=("main", "cases", "speed"), help="run one section")
    ap.add_argument("--seconds", type=float, default=45.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--keep", metavar="DIR", help="keep the material in DIR")
    args = ap.parse_args(argv)
    if args.quick:
        args.pieces = "k545,maple_leaf"
    from workbench.synth.render import soundfonts

    fonts = [f for f in soundfonts() if f.name in ("FluidR3_GM.sf2", "TimGM6mb.sf2")] or soundfonts()
    tmp = tempfile.TemporaryDirectory(prefix="pianocg-onsets-bench-")
    workdir = Path(args.keep) if args.keep else Path(tmp.name)
    workdir.mkdir(parents=True, exist_ok=True)
    print(f"SoundFonts: {', '.join(f.name for f in fonts)}")
    print(f"{'piece':16s} {'soundfont':11s} {'events':>6s} {'audio':>6s} | {'ours <=25':>9s} {'<=50':>6s} "
          f"{'median':>7s} {'time':>6s} | {'stb <=25':>8s} {'<=50':>6s} {'median':>7s} {'time':>6s} | ratio")
    rows, takes, warm = [], [], False
    run = {"main", "cases", "speed"} if args.only is None else {args.only}
    for k, name in enumerate(args.pieces.split(",")):
        score, mid, bpm = opening(name, args.seconds, workdir)
        for sf in fonts:
            wav, truth, perf = render_take(score, name, sf, workdir, seed=args.seed + k, bpm=bpm)
            takes.append((wav, mid))
            if "main" not in run:
                continue
            if not warm:
                ours(wav, mid, workdir)
                warm = True
            est, t_ours, rep = ours(wav, mid, workdir)
            a25, a50, med = scores(est, truth)
            line = (f"{name:16s} {sf.stem:11s} {len(truth):6d} {perf.duration_s:5.1f}s | {a25:8.1f}% {a50:5.1f}% "
                    f"{med:5.1f}ms {t_ours:5.2f}s |")
            row = {"piece": name, "sf": sf.stem, "a25": a25, "a50": a50, "med": med, "t": t_ours}
            if not args.no_baseline:
                import contextlib
                import io

                with contextlib.redirect_stdout(io.StringIO()):  # its progress dots
                    b_est, t_b = synctoolbox_onsets(wav, score)
                b25, b50, bmed = scores(b_est, truth)
                row.update(b25=b25, b50=b50, bmed=bmed, tb=t_b)
                line += f" {b25:7.1f}% {b50:5.1f}% {bmed:5.1f}ms {t_b:5.2f}s | {t_ours / t_b:5.2f}"
            print(line, flush=True)
            rows.append(row)
    if "main" in run:
        a25 = np.array([r["a25"] for r in rows])
        a50 = np.array([r["a50"] for r in rows])
        print(f"\nours: worst file {a25.min():.1f}% within 25 ms (target >= 90), {a50.min():.1f}% within 50 ms "
              f"(target >= 98); mean {a25.mean():.1f}% / {a50.mean():.1f}%; "
              f"median error over files {np.median([r['med'] for r in rows]):.1f} ms")
        print(f"files meeting both targets: {int(np.sum((a25 >= 90) & (a50 >= 98)))} of {len(rows)}")
        if not args.no_baseline:
            b25 = np.array([r["b25"] for r in rows])
            b50 = np.array([r["b50"] for r in rows])
            t_o = sum(r["t"] for r in rows)
            t_b = sum(r["tb"] for r in rows)
            print(f"synctoolbox: mean {b25.mean():.1f}% within 25 ms, {b50.mean():.1f}% within 50 ms; "
                  f"ours higher at 25 ms on {int(np.sum(a25 > b25))}/{len(rows)} files, at 50 ms on "
                  f"{int(np.sum(a50 > b50))}/{len(rows)}")
            print(f"time: ours {t_o:.1f} s, synctoolbox {t_b:.1f} s in all: ratio {t_o / t_b:.2f} (target <= 0.33)")
        # the command in a fresh process, once
        wav, mid = takes[0]
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "workbench.cli", "onsets", str(wav), str(mid), "-o",
                        str(workdir / "fresh.csv")], check=True, capture_output=True)
        print(f"the command in a fresh process (imports included) on {wav.name}: {time.perf_counter() - t0:.2f} s")
    if "cases" in run:
        robustness(workdir, fonts, args.seed)
    if "speed" in run:
        solve_speed(takes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
