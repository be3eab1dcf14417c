"""Stage onset_dp: the DP against brute force, skips, the live re-solve, audio made in
code (additive piano-like tones with inharmonic partials, decay and hammer noise), bad
input, and the `pianocg onsets` command."""

from __future__ import annotations

import csv
import itertools
import json

import numpy as np
import pytest
import soundfile as sf

from pianocg_plugins.onset_dp import OnsetDP
from pianocg_plugins.onset_dp.dp import path_value, solve_dp, solve_dp_reference
from workbench.errors import InputError
from workbench.model import Note, Recording, Score, group_events
from workbench.stages import Progress, make_params, registry

# ------------------------------------------------------------------------ helpers


def brute_force(w, n, event_set, noise, skip, gap):
    """Best objective over every assignment: every event (placed or skipped) has a frame,
    each at least its gap after the previous; a skipped event scores −skip, so each event
    scores max(W, −skip)."""
    ne, T = len(event_set), w.shape[1]
    gaps = np.broadcast_to(gap, (ne,))
    best = -np.inf
    for combo in itertools.product(range(T), repeat=ne):
        if any(combo[i] - combo[i - 1] < gaps[i] for i in range(1, ne)):
            continue
        v = 0.0
        for i, t in enumerate(combo):
            x = float(w[event_set[i], t]) - noise * float(n[event_set[i], t])
            v += x if skip is None else max(x, -skip)
        best = max(best, v)
    return best


def piano_tone(pitch: int, dur: float, sr: int, amp: float, rng) -> np.ndarray:
    f0 = 440.0 * 2 ** ((pitch - 69) / 12)
    t = np.arange(int(dur * sr)) / sr
    x = np.zeros_like(t)
    B = 2e-4
    tau = 1.2 * (60.0 / max(pitch, 30))
    for k in range(1, 13):
        fk = k * f0 * np.sqrt(1 + B * k * k)
        if fk > sr / 2 - 200:
            break
        x += (1.0 / k ** 1.1) * np.sin(2 * np.pi * fk * t + rng.uniform(0, 6.28)) * np.exp(-t * k ** 0.5 / tau)
    env = np.minimum(t / 0.003, 1.0)
    hammer = rng.normal(0, 0.3, len(t)) * np.exp(-t / 0.004)
    return amp * (x * env + hammer)


def make_performance(seed=0, n_events=24, sr=22050, tail=1.0, missing=(), extra=(), wrong=None,
                     roll=0.0, steady=False, pause=None):
    """(Score, Recording, true onset per event). Chords, repeated notes, a melody over a
    bass, soft notes after loud ones. Played otherwise than the score: events in `missing`
    are not played; `extra` (event, pitch) pairs sound a note not in the score halfway
    between that event and the next; `wrong` {event: pitches} plays those pitches
    instead; `roll` > 0 rolls every chord up from its lowest note over `roll` seconds
    (the truth stays the earliest note); `steady` keeps the gaps within ±20 ms of 240 ms
    (a player's slowly varying tempo) instead of drawing each from 160–320 ms; `pause`
    (event, seconds) holds that long before the event (a fermata the score does not show)."""
    rng = np.random.default_rng(seed)
    notes, truth = [], []
    t = 0.4
    pos = 0.0
    mel = [72, 74, 76, 77, 79, 77, 76, 74]
    for i in range(n_events):
        if i % 4 == 0:
            ps = [48 + (i // 4) % 5, 55 + (i // 4) % 5, mel[i % 8]]
        else:
            ps = [mel[i % 8] + (12 if i % 7 == 3 else 0)]
        for p in ps:
            notes.append(Note(pitch=p, position=pos, duration=0.5, id=len(notes)))
        truth.append(t)
        pos += 0.5
        t += 0.24 + rng.uniform(-0.02, 0.02) if steady else rng.uniform(0.16, 0.32)
        if pause is not None and i + 1 == pause[0]:
            t += pause[1]
    score = Score(group_events(notes), title="made in code", source="made-in-code", tempo_bpm=120)
    y = np.zeros(int((t + tail) * sr))
    wrong = wrong or {}
    for e, t0 in zip(score.events, truth):
        amp = rng.uniform(0.05, 0.3)
        ps = wrong.get(e.index, e.pitches)
        for k, p in enumerate(ps):
            if roll > 0:  # lowest first, the others spread evenly over `roll`
                t1 = t0 + roll * k / max(len(ps) - 1, 1)
            else:
                t1 = t0 + (rng.uniform(0, 0.012) if k else 0.0)
            s = int(round(t1 * sr))
            tone = piano_tone(p, 1.5, sr, amp, rng)
            if e.index not in missing:
                y[s:s + len(tone)] += tone[:len(y) - s]
    for k, p in extra:
        s = int(round(0.5 * (truth[k] + truth[k + 1]) * sr))
        tone = piano_tone(p, 1.0, sr, 0.2, rng)
        y[s:s + len(tone)] += tone[:len(y) - s]
    y += rng.normal(0, 1e-4, len(y))
    y = (0.9 * y / np.max(np.abs(y))).astype(np.float32)
    # the truth is the earliest note of each event (the first pitch starts at t0)
    return score, Recording(y, sr, source="made-in-code.wav"), np.array(truth)


@pytest.fixture(scope="module")
def perf():
    return make_performance()


def run(rec, score, **values):
    st = OnsetDP()
    return st.run({"audio": rec, "score": score}, make_params(st.Params, values), Progress())


# ----------------------------------------------------------------------------- DP


@pytest.mark.parametrize("seed", range(60))
def test_dp_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    ne = int(rng.integers(1, 5))
    T = int(rng.integers(ne, 9))
    n_sets = int(rng.integers(1, ne + 1))
    w = rng.normal(0, 1, (n_sets, T)).astype(np.float32)
    n = rng.uniform(0, 2, (n_sets, T)).astype(np.float32)
    event_set = rng.integers(0, n_sets, ne)
    noise = float(rng.uniform(0, 1))
    gap = rng.integers(1, 4, ne) if seed % 2 else int(rng.integers(1, 3))
    skip = None if seed % 3 == 0 else float(rng.uniform(0, 1.5))
    if np.sum(np.broadcast_to(gap, (ne,))[1:]) >= T:
        gap = 1
    ref = brute_force(w, n, event_set, noise, skip, gap)
    for split in (False, True):
        frames, value = solve_dp(w, n, event_set, noise, skip, gap, split=split)
        assert value == pytest.approx(ref, abs=1e-5)
        # the backtracked path is feasible and achieves the optimum
        idx = np.flatnonzero(frames >= 0)
        assert np.all(np.diff(frames[idx]) >= np.broadcast_to(gap, (ne,))[idx[1:]])
        if skip is None:
            assert np.all(frames >= 0)
        assert path_value(w, n, event_set, noise, skip, frames) == pytest.approx(value, abs=1e-5)


@pytest.mark.parametrize("seed", range(40))
def test_fast_kernel_equals_reference(seed):
    """The 4-events-at-once, 1-bit-per-cell kernel gives bit-for-bit the frames and value
    of the one-event-at-a-time reference; the two-ended split the same frames when no two
    paths tie (continuous random weights, one pitch set per event)."""
    rng = np.random.default_rng(1000 + seed)
    ne = int(rng.integers(1, 70))
    T = int(rng.integers(ne + 1, 400))
    ties = seed % 2 == 0
    n_sets = int(rng.integers(1, ne + 1)) if ties else ne
    w = rng.normal(0, 1, (n_sets, T)).astype(np.float32)
    if ties:  # plateaus and shared sets: many equal-valued alternatives
        w = np.round(np.maximum(w, 0) * 2).astype(np.float32) / 2
    n = rng.uniform(0, 2, (n_sets, T)).astype(np.float32)
    event_set = rng.integers(0, n_sets, ne) if ties else rng.permutation(ne)
    gap = rng.integers(1, 6, ne)
    if gap[1:].sum() >= T:
        gap = 1
    skip = [None, 0.3, 0.8, 1.5][seed % 4]
    f_ref, v_ref = solve_dp_reference(w, n, event_set, 0.3, skip, gap)
    f_fast, v_fast = solve_dp(w, n, event_set, 0.3, skip, gap, split=False)
    np.testing.assert_array_equal(f_fast, f_ref)
    assert v_fast == v_ref
    f_split, v_split = solve_dp(w, n, event_set, 0.3, skip, gap, split=True)
    assert v_split == pytest.approx(v_ref, rel=1e-12, abs=1e-9)
    assert path_value(w, n, event_set, 0.3, skip, f_split) == pytest.approx(v_ref, rel=1e-9, abs=1e-9)
    if not ties:
        np.testing.assert_array_equal(f_split, f_ref)


def test_large_problem_splits_and_matches_reference():
    """A problem big enough for the default two-ended split (≥ SPLIT_MIN_CELLS cells)."""
    from pianocg_plugins.onset_dp import dp

    rng = np.random.default_rng(5)
    ne, T = 500, 7000
    w = rng.normal(0, 1, (ne, T)).astype(np.float32)
    n = rng.uniform(0, 2, (ne, T)).astype(np.float32)
    gap = rng.integers(1, 8, ne)
    assert np.sum(T - gap[1:].sum()) * ne >= dp.SPLIT_MIN_CELLS
    frames, value = solve_dp(w, n, np.arange(ne), 0.2, 0.5, gap)
    f_ref, v_ref = solve_dp_reference(w, n, np.arange(ne), 0.2, 0.5, gap)
    np.testing.assert_array_equal(frames, f_ref)
    assert value == pytest.approx(v_ref, rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_banded_dp_equals_full_dp_under_tempo_drift(seed):
    """The band around the score's time map never cuts off the true path: a performance
    that drifts (hurries by a third, then slows down) far from the linear map, with noise
    rises everywhere and a wrong-time decoy per event, gives the full DP's frames and
    value; a band too narrow for the drift falls back to the full DP (same result)."""
    from pianocg_plugins.onset_dp import dp

    rng = np.random.default_rng(seed)
    ne, T = 300, 9000
    nominal = np.arange(ne) * 20.0 + 100.0  # the score's time map (frames)
    u = np.arange(ne) / ne
    true = 100.0 + np.cumsum(np.r_[0.0, 20.0 * (1.0 - 0.35 * np.sin(2 * np.pi * u[1:]))])
    true = np.round(true).astype(int)
    assert np.abs(true - nominal).max() > 300  # far off the linear map
    w = rng.normal(0, 0.3, (ne, T)).astype(np.float32)
    w[np.arange(ne), true] += 2.0
    decoy = np.clip(true + rng.integers(-40, 40, ne), 0, T - 1)
    w[np.arange(ne), decoy] += 1.5
    n = rng.uniform(0, 1, (ne, T)).astype(np.float32)
    gap = np.full(ne, 10)
    for skip in (None, 0.15):
        f_full, v_full = solve_dp(w, n, np.arange(ne), 0.3, skip, gap)
        gaps, lo, hi = dp._windows(ne, T, gap)
        for half in (1000, 800, 300, 50):  # 300, 50: the drift leaves the band
            f_band, v_band = solve_dp(w, n, np.arange(ne), 0.3, skip, gap, band=(nominal, half))
            np.testing.assert_array_equal(f_band, f_full)
            assert v_band == pytest.approx(v_full, rel=1e-12)
            b_lo, b_hi = dp.band_windows(lo, hi, gaps, nominal, half)
            f_cut, v_cut = dp._solve_windows(w, n, np.arange(ne), 0.3, skip, gaps, b_lo, b_hi, False, None)
            if half >= 800:  # the band holds the true path: the banded DP alone is exact
                np.testing.assert_array_equal(f_cut, f_full)
            else:  # the band alone would cut it off: the edge check is what restored it
                assert v_cut < v_full - 1.0
    # the band's windows keep the shape the kernel reads within
    gaps, lo, hi = dp._windows(ne, T, gap)
    b_lo, b_hi = dp.band_windows(lo, hi, gaps, nominal, 600)
    assert np.all(b_lo >= lo) and np.all(b_hi <= hi) and np.all(b_lo <= b_hi)
    assert np.all(np.diff(b_lo) >= gaps[1:]) and np.all(np.diff(b_hi) >= 0)
    assert np.sum(b_hi - b_lo) < 0.9 * np.sum(hi - lo)  # the band did cut cells


def test_dp_skips_an_event_with_no_evidence():
    T = 30
    w = np.zeros((3, T), dtype=np.float32)
    n = np.ones((3, T), dtype=np.float32)
    w[0, 5] = w[2, 20] = 2.0  # events 0 and 2 rise clearly; event 1 never does
    n[1] = 5.0  # and something else always sounds over event 1's bands
    frames, _ = solve_dp(w, n, np.array([0, 1, 2]), 0.2, 0.5, 1)
    assert frames.tolist() == [5, -1, 20]
    # without skipping, event 1 must still be placed between its neighbours
    frames, _ = solve_dp(w, n, np.array([0, 1, 2]), 0.2, None, 1)
    assert frames[0] == 5 and frames[2] == 20 and 5 < frames[1] < 20


def test_dp_respects_min_gap():
    w = np.zeros((1, 20), dtype=np.float32)
    w[0, [4, 5, 6]] = 1.0
    frames, value = solve_dp(w, np.zeros_like(w), np.zeros(3, dtype=int), 0.0, None, 3)
    assert np.all(np.diff(frames) >= 3)
    assert value == pytest.approx(brute_force(w, np.zeros_like(w), np.zeros(3, dtype=int), 0.0, None, 3))


# --------------------------------------------------------------------- the stage


def test_registered_through_entry_point():
    cls = registry().get("onset_dp")
    assert cls.inputs == ("audio", "score") and cls.outputs == ("onsets",)
    assert "noise" in cls.live_params() and cls.supports_resolve()


def test_finds_onsets_in_made_audio(perf):
    score, rec, truth = perf
    res = run(rec, score)
    o = res.outputs["onsets"]
    err = np.abs(o.times_s - truth)
    assert len(o) == len(score)
    assert np.mean(err < 0.025) >= 0.95, err
    assert np.median(err) < 0.010
    assert not o.skipped.any()
    assert {"events", "analysis_s", "dp_s", "noise"} <= set(res.report)
    assert "weight" in o.extra and len(o.extra["weight"]) == len(o)
    assert np.all(np.diff(o.times_s) > 0)


def test_resolve_equals_full_run(perf):
    score, rec, _ = perf
    st = OnsetDP()
    p1 = make_params(st.Params, {"noise": 0.02})
    p2 = make_params(st.Params, {"noise": 0.6})
    prepared = st.prepare({"audio": rec, "score": score}, p1, Progress())
    st.solve(prepared, p1, Progress())
    fast = st.solve(prepared, p2, Progress()).outputs["onsets"]
    full = st.run({"audio": rec, "score": score}, p2, Progress()).outputs["onsets"]
    np.testing.assert_array_equal(fast.times_s, full.times_s)
    np.testing.assert_array_equal(fast.confidence, full.confidence)
    np.testing.assert_array_equal(fast.skipped, full.skipped)


def test_weight_curve(perf):
    score, rec, truth = perf
    st = OnsetDP()
    p = make_params(st.Params, {})
    prepared = st.prepare({"audio": rec, "score": score}, p, Progress())
    t, v = prepared.weight_curve(3, 0.1)
    assert t.shape == v.shape and len(t) == prepared.features.frames
    # the curve peaks near the event's onset
    assert abs(t[np.argmax(v)] - truth[3]) < 0.1  # the long window leads a little
    t2, v2 = prepared.weight_curve(3, 1.0)
    assert np.all(v2 <= v + 1e-9)


def _flagged(res) -> set[int]:
    return {p.event for p in res.problems if p.kind in ("skipped", "low_confidence")}


def _near_ok(o, truth, targets, after_only=False) -> np.ndarray:
    t = np.array(targets)
    near = np.unique(np.concatenate([t, t + 1] if after_only else [t - 1, t + 1]))
    return np.abs(o.times_s[near] - truth[near]) <= 0.025


def test_missing_notes_are_skipped_and_neighbours_hold():
    missing = (6, 9, 14, 19)
    score, rec, truth = make_performance(seed=3, missing=missing)
    res = run(rec, score, skip_below=0.0)  # skips free: the DP leaves most of them out
    o = res.outputs["onsets"]
    assert set(missing) <= _flagged(res)
    assert o.skipped[list(missing)].sum() >= 2
    res_d = run(rec, score)  # the default (a skip costs): flagged all the same, neighbours hold
    assert set(missing) <= _flagged(res_d)
    assert _near_ok(res_d.outputs["onsets"], truth, missing).all()
    assert _near_ok(o, truth, missing).all()
    ok = np.setdiff1d(np.arange(len(o)), missing)
    assert not o.skipped[ok].any()
    assert np.mean(np.abs(o.times_s[ok] - truth[ok]) < 0.025) >= 0.95
    # without skipping they are still flagged (low confidence) and the neighbours hold
    res = run(rec, score, skip=False)
    assert not res.outputs["onsets"].skipped.any()
    assert set(missing) <= _flagged(res)
    assert _near_ok(res.outputs["onsets"], truth, missing).all()


def test_extra_notes_do_not_derail():
    score, rec, truth = make_performance(seed=4, extra=((5, 64), (10, 83), (17, 59)))
    res = run(rec, score)
    o = res.outputs["onsets"]
    assert _near_ok(o, truth, (5, 10, 17), after_only=True).all()
    assert not o.skipped.any()
    assert np.mean(np.abs(o.times_s - truth) < 0.025) >= 0.95


def test_wrong_pitch_is_flagged_or_found_and_neighbours_hold():
    wrong = {7: (80,), 13: (66,), 18: (70,)}  # far from the written pitches
    score, rec, truth = make_performance(seed=5, wrong=wrong)
    res = run(rec, score)
    o = res.outputs["onsets"]
    assert _near_ok(o, truth, list(wrong)).all()
    flagged = _flagged(res)
    for k in wrong:
        assert k in flagged or abs(o.times_s[k] - truth[k]) <= 0.025
    ok = np.setdiff1d(np.arange(len(o)), list(wrong))
    assert np.mean(np.abs(o.times_s[ok] - truth[ok]) < 0.025) >= 0.95


def test_rolled_chords_take_the_earliest_note():
    """Chords rolled over 80 ms: the onset is the earliest note (the synthesizer's truth,
    and the keystroke the motion must meet). Without the roll detection the refinement
    lands on a roll's later note; with it (the default) on the first."""
    score, rec, truth = make_performance(seed=6, roll=0.08)
    chords = np.array([len(e.pitches) > 1 for e in score.events])
    assert chords.sum() >= 5
    plain = run(rec, score, roll_ms=0.0).outputs["onsets"]
    assert np.any(np.abs(plain.times_s - truth)[chords] > 0.05)  # a roll's last note
    o = run(rec, score).outputs["onsets"]
    err = np.abs(o.times_s - truth)
    assert np.all(err[chords] <= 0.025), err[chords]
    assert np.mean(err <= 0.025) >= 0.95


def test_roll_detection_leaves_unrolled_chords_alone(perf):
    """On a take whose chords are played together (spread ≤ 12 ms) the roll detection
    changes no onset by more than a fine frame."""
    score, rec, truth = perf
    st = OnsetDP()
    prepared = st.prepare({"audio": rec, "score": score}, make_params(st.Params, {}), Progress())
    on = st.solve(prepared, make_params(st.Params, {}), Progress()).outputs["onsets"]
    off = st.solve(prepared, make_params(st.Params, {"roll_ms": 0.0}), Progress()).outputs["onsets"]
    assert np.max(np.abs(on.times_s - off.times_s)) <= 0.006


def test_wrong_pitch_equal_to_the_next_event_does_not_pull_it():
    """A wrong note with the next event's pitch: that event's pitch rises twice (at the
    wrong note and at its own onset). The tempo check re-solves the run with a band
    prior from the neighbours' local tempo, so the next event stays on its own onset."""
    from pianocg_plugins.onset_dp.tempo import expected_times

    wrong = {5: (76,), 13: (76,), 21: (76,)}  # events 6, 14, 22 play 76
    score, rec, truth = make_performance(seed=8, n_events=28, wrong=wrong, steady=True)
    assert all(score.events[k + 1].pitches == (76,) for k in wrong)
    nxt = np.array([k + 1 for k in wrong])
    # with free skips and a loose score gap the DP alone is pulled; the tempo check holds it
    loose = {"score_gap_share": 0.35, "skip_below": 0.0}
    plain = run(rec, score, tempo_check=False, **loose).outputs["onsets"]
    assert np.any(np.abs(plain.times_s[nxt] - truth[nxt]) > 0.1)
    res = run(rec, score, **loose)
    o = res.outputs["onsets"]
    assert res.report["tempo_moved"] >= 1
    assert np.all(np.abs(o.times_s[nxt] - truth[nxt]) <= 0.025), o.times_s[nxt] - truth[nxt]
    ok = np.setdiff1d(np.arange(len(o)), list(wrong))
    assert np.mean(np.abs(o.times_s[ok] - truth[ok]) < 0.025) >= 0.95
    o = run(rec, score).outputs["onsets"]  # the defaults (a skip costs, a wider score gap)
    assert np.all(np.abs(o.times_s[nxt] - truth[nxt]) <= 0.025), o.times_s[nxt] - truth[nxt]
    # the local time map is robust: an event moved by a whole gap is still expected where
    # its neighbours' tempo puts it
    t = truth.copy()
    t[6] = truth[5]
    nominal = np.array([e.position for e in score.events]) * (truth[-1] - truth[0]) / (
        score.events[-1].position - score.events[0].position)
    exp, slope = expected_times(t, nominal)
    assert abs(exp[6] - truth[6]) < abs(t[6] - truth[6]) / 2


def test_expected_times_cache_matches_a_full_run():
    """The cache kept between solves recomputes only events near a changed time; every
    call gives what a run without it gives (moved events, newly skipped and placed ones,
    every side), and a different score map is not mixed up with the cached one."""
    from pianocg_plugins.onset_dp.tempo import expected_times

    rng = np.random.default_rng(3)
    ne = 400
    nominal = np.cumsum(rng.uniform(0.05, 0.4, ne))
    t = nominal * 1.2 + rng.normal(0, 0.01, ne)
    cache: dict = {}
    for step in range(6):
        t = t.copy()
        k = rng.integers(0, ne, 5)
        t[k] += rng.normal(0, 0.2, 5)
        t[rng.integers(0, ne, 2)] = np.nan
        t[rng.integers(0, ne, 2)] = nominal[0]
        nom = nominal if step != 4 else nominal * 1.01
        for side in ("both", "left", "right"):
            full = expected_times(t, nom, side=side)
            cached = expected_times(t, nom, side=side, cache=cache, key="x")
            for a, b in zip(full, cached):
                np.testing.assert_array_equal(a, b)


def test_tempo_check_leaves_a_pause_alone():
    """A pause the score does not show (0.6 s before one event) breaks the time map on one
    side only: the events beside it are explained by the other side and stay put."""
    score, rec, truth = make_performance(seed=9, n_events=28, steady=True, pause=(14, 0.6))
    on = run(rec, score).outputs["onsets"]
    off = run(rec, score, tempo_check=False).outputs["onsets"]
    np.testing.assert_array_equal(on.times_s, off.times_s)
    assert np.all(np.abs(on.times_s[12:17] - truth[12:17]) <= 0.025)


def test_pitches_that_never_sound_are_low_confidence(perf):
    score, rec, _ = perf
    # a score event whose pitches are nowhere in the audio
    ev = list(score.events)
    odd = Score(group_events([*score.notes[:6],
                              Note(pitch=100, position=ev[2].position + 0.1, id=999),
                              *score.notes[6:]]), source="odd")
    res = run(rec, odd)
    o = res.outputs["onsets"]
    i = next(k for k, p in enumerate(o.pitches) if p == (100,))
    assert o.skipped[i] or o.confidence[i] < 0.3
    assert any(p.event == i for p in res.problems)


@pytest.mark.parametrize("rate,channels", [(96000, 1), (8000, 1), (44100, 2)])
def test_other_rates_and_stereo(perf, rate, channels, tmp_path):
    import librosa

    score, rec, truth = perf
    y = librosa.resample(rec.samples, orig_sr=rec.rate, target_sr=rate)
    data = np.stack([y, 0.7 * y], axis=1) if channels == 2 else y
    path = tmp_path / "take.wav"
    sf.write(str(path), data, rate, subtype="PCM_24")
    from workbench.io import read_audio

    res = run(read_audio(path), score)
    err = np.abs(res.outputs["onsets"].times_s - truth)
    assert np.mean(err < 0.025) >= (0.8 if rate == 8000 else 0.95)


def test_bad_input(perf):
    score, rec, _ = perf
    with pytest.raises(InputError, match="silent"):
        run(Recording(np.zeros(22050 * 5, dtype=np.float32), 22050, "silent.wav"), score)
    with pytest.raises(InputError, match="long"):
        run(Recording(rec.samples[:2000], rec.rate, "short.wav"), score)
    with pytest.raises(InputError, match="no events"):
        run(rec, Score((), source="empty.mid"))


# ------------------------------------------------------------------------ command


def test_command(perf, tmp_path):
    import pretty_midi

    from workbench.cli import main

    score, rec, truth = perf
    wav = tmp_path / "take.wav"
    sf.write(str(wav), rec.samples, rec.rate)
    pm = pretty_midi.PrettyMIDI()
    inst = pretty_midi.Instrument(0)
    for e in score.events:
        for p in e.pitches:
            inst.notes.append(pretty_midi.Note(80, p, e.position, e.position + 0.4))
    pm.instruments.append(inst)
    mid = tmp_path / "score.mid"
    pm.write(str(mid))
    out, rep = tmp_path / "onsets.csv", tmp_path / "r.json"
    assert main(["onsets", str(wav), str(mid), "-o", str(out), "--noise", "0.1",
                 "--report", str(rep)]) == 0
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[:3] == ["event", "time_s", "pitches"]
    t = np.array([float(r["time_s"]) for r in rows])
    assert len(t) == len(truth) and np.mean(np.abs(t - truth) < 0.025) >= 0.95
    report = json.loads(rep.read_text())
    assert report["events"] == len(truth) and report["noise"] == 0.1
    assert {"analysis_s", "dp_s"} <= set(report)
    # bad input: one line, status 2, nothing written over an input
    silent = tmp_path / "silent.wav"
    sf.write(str(silent), np.zeros(44100 * 8, dtype=np.float32), 44100)
    assert main(["onsets", str(silent), str(mid), "-o", str(tmp_path / "x.csv")]) == 2
    before = wav.read_bytes()
    assert main(["onsets", str(wav), str(mid), "-o", str(wav)]) == 2
    assert wav.read_bytes() == before


def make_repeated_chords(seed: int, n_events: int = 28, drop_event: int | None = None,
                         drop_note: tuple[int, int] | None = None, sr: int = 22050):
    """(Score, Recording, truth): a passage of one chord struck again and again (an
    accompaniment pattern: C3 G3 E4, every fourth strike with a melody note above), the
    tempo easing slowly, the dynamics uneven, with the pedal down (each tone rings on).
    `drop_event` is not played at all; `drop_note` (event, pitch) leaves one pitch out."""
    rng = np.random.default_rng(seed)
    chord = (48, 55, 64)
    notes, truth, t = [], [], 0.4
    for i in range(n_events):
        ps = chord + ((72 + 2 * (i // 4) % 5,) if i % 4 == 0 else ())
        for p in ps:
            notes.append(Note(pitch=p, position=0.5 * i, duration=0.5, id=len(notes)))
        truth.append(t)
        t += 0.22 + 0.002 * i + rng.uniform(-0.015, 0.015)
    score = Score(group_events(notes), title="repeated chords", source="made-in-code", tempo_bpm=120)
    y = np.zeros(int((t + 1.5) * sr))
    for e, t0 in zip(score.events, truth):
        if e.index == drop_event:
            continue
        amp = rng.uniform(0.08, 0.3)
        for k, p in enumerate(e.pitches):
            if drop_note == (e.index, p):
                continue
            s = int(round((t0 + (rng.uniform(0, 0.01) if k else 0.0)) * sr))
            tone = piano_tone(p, 2.0, sr, amp, rng)
            y[s:s + len(tone)] += tone[:len(y) - s]
    y += rng.normal(0, 1e-4, len(y))
    y = (0.9 * y / np.max(np.abs(y))).astype(np.float32)
    return score, Recording(y, sr, source="repeated-chords.wav"), np.array(truth)


def _longest_run(off: np.ndarray) -> int:
    best = run_ = 0
    for o in off:
        run_ = run_ + 1 if o else 0
        best = max(best, run_)
    return best


@pytest.mark.parametrize("seed", [0, 1])
def test_repeated_chords_with_a_missing_note_do_not_slip(seed):
    # one chord of the passage is not played: the DP must not shift the chords after it
    # onto their predecessors' strikes (a slip of one event); the missing one is skipped
    # or sits between its neighbours, everyone else holds
    gone = 11 + seed
    score, rec, truth = make_repeated_chords(seed, drop_event=gone)
    o = run(rec, score).outputs["onsets"]
    ok = np.setdiff1d(np.arange(len(o)), [gone])
    err = np.abs(np.where(o.skipped, np.inf, o.times_s) - truth)
    assert np.mean(err[ok] <= 0.050) >= 0.95
    assert _longest_run(err[ok] > 0.100) == 0  # no slip at all
    assert o.skipped[gone] or truth[gone - 1] < o.times_s[gone] < truth[gone + 1]
    # one pitch left out of a chord: that event is still found, nothing slips
    score, rec, truth = make_repeated_chords(seed, drop_note=(gone, 55))
    o = run(rec, score).outputs["onsets"]
    err = np.abs(np.where(o.skipped, np.inf, o.times_s) - truth)
    assert np.mean(err <= 0.050) >= 0.95 and _longest_run(err > 0.100) == 0


@pytest.mark.parametrize("split", [False, True])
def test_time_prior_is_the_penalised_weight(split):
    # the DP with a tempo prior is the DP on each event's W minus its penalty, on both
    # the one-thread and the two-ended (split) path
    from pianocg_plugins.onset_dp.dp import TimePrior

    rng = np.random.default_rng(5)
    ne, T, ns = 13, 120, 4
    w = rng.random((ns, T)).astype(np.float32)
    n = rng.random((ns, T)).astype(np.float32)
    es = rng.integers(0, ns, ne)
    center = np.sort(rng.uniform(0, T, ne))
    inv = rng.uniform(0.05, 0.3, ne)
    inv[3] = 0.0  # an event without a prior
    prior = TimePrior(center, inv, 0.7, 4.0)
    t = np.arange(T)
    d = (t[None, :] - center[:, None]) * inv[:, None]
    wp = (w[es].astype(np.float64) - 0.3 * n[es] - 0.7 * np.minimum(d * d, 4.0)).astype(np.float32)
    frames, value = solve_dp(w, n, es, 0.3, 0.1, 3, split=split, prior=prior)
    ref, ref_value = solve_dp_reference(wp, np.zeros_like(wp), np.arange(ne), 0.0, 0.1, 3)
    assert value == pytest.approx(ref_value, abs=1e-4)
    assert path_value(wp, np.zeros_like(wp), np.arange(ne), 0.0, 0.1, frames) == pytest.approx(ref_value, abs=1e-4)
    plain, _ = solve_dp(w, n, es, 0.3, 0.1, 3, split=split)
    assert not np.array_equal(plain, frames)  # the prior moved something


def test_confidence_grades_the_rise_against_the_typical_event():
    """With a clear margin and a selective rise, an event whose rise is clearly weaker than
    the recording's typical one (here ≤ 0.6 of it) stays below 0.9 (on real pianos those are
    the soft notes under louder ones that land off), a strong one reaches it, and the credit
    never falls as the rise grows."""
    from pianocg_plugins.onset_dp.stage import _confidence

    rise = np.array([0.05, 0.3, 0.6, 1.0, 1.0, 1.0, 2.0, 4.0])  # typical (median) = 1.0
    n = len(rise)
    conf = _confidence(np.full(n, 2.0), np.zeros(n), rise, np.full(n, 5.0))
    assert np.all(np.diff(conf) >= 0)
    assert conf[0] < 0.3  # hardly a rise at all
    assert np.all(conf[:3] < 0.9)
    assert np.all(conf[6:] >= 0.9)


def make_soft_run(seed: int, n_bars: int = 7, quiet_bar: int = 3, sr: int = 22050):
    """(Score, Recording, truth, quiet events): a figure of four events a bar at a steady
    tempo — a chord (bass, its third, B3, B4), then E5, C4 and B3 alone (B3 is also in the
    next chord). In `quiet_bar` the three single notes and the two after the next chord do
    not sound (keys pressed too softly to strike), and a broadband thump (a pedal's noise)
    sits halfway between the second and the third of them: what a real take's soft
    passage looks like to the DP (only rises elsewhere, one of them the next chord's B3)."""
    rng = np.random.default_rng(seed)
    notes, truth, quiet, t = [], [], [], 0.4
    for bar in range(n_bars):
        bass = 47 + bar % 3
        for k, ps in enumerate([(bass, bass + 4, 59, 71), (76,), (60,), (59,)]):
            i = len(truth)
            for p in ps:
                notes.append(Note(pitch=p, position=0.5 * i, duration=0.5, id=len(notes)))
            if (bar == quiet_bar and k > 0) or (bar == quiet_bar + 1 and k in (1, 2)):
                quiet.append(i)
            truth.append(t)
            t += 0.33 + rng.uniform(-0.01, 0.01)
    score = Score(group_events(notes), title="soft run", source="made-in-code", tempo_bpm=120)
    y = np.zeros(int((t + 1.5) * sr))
    for e, t0 in zip(score.events, truth):
        if e.index in quiet:
            continue
        amp = rng.uniform(0.08, 0.2)
        for k, p in enumerate(e.pitches):
            s = int(round((t0 + (rng.uniform(0, 0.006) if k else 0.0)) * sr))
            tone = piano_tone(p, 2.0, sr, amp, rng)
            y[s:s + len(tone)] += tone[:len(y) - s]
    k = 4 * quiet_bar + 2
    s = int(round(0.5 * (truth[k] + truth[k + 1]) * sr))
    m = int(0.03 * sr)
    y[s:s + m] += rng.normal(0, 0.15, m) * np.exp(-np.arange(m) / (0.008 * sr))
    y += rng.normal(0, 1e-4, len(y))
    y = (0.9 * y / np.max(np.abs(y))).astype(np.float32)
    return score, Recording(y, sr, source="soft-run.wav"), np.array(truth), np.array(quiet)


@pytest.mark.parametrize("seed", [0, 2, 3])
def test_a_soft_passage_that_does_not_sound_does_not_slip(seed):
    # the silent notes must not walk, one after the other, onto the thump and onto the
    # next chord's B3 (pushing that chord off its own onset): every note that sounds is
    # found, and no run of events lands a whole event off (the silent ones sit between
    # their neighbours, where the tempo puts them)
    score, rec, truth, quiet = make_soft_run(seed)
    o = run(rec, score).outputs["onsets"]
    err = np.abs(np.where(o.skipped, np.inf, o.times_s) - truth)
    assert np.all(np.delete(err, quiet) <= 0.050)
    assert _longest_run(err > 0.100) <= 3


def test_slip_runs_finds_a_displaced_run_and_leaves_a_pause_alone():
    from pianocg_plugins.onset_dp.slips import slip_runs

    nominal = 0.3 * np.arange(30)
    slope = np.ones(30)
    w_at = np.full(30, 0.8)
    steady = nominal + 1.0
    assert slip_runs(steady, nominal, slope, w_at) == []
    # events 11..14 each one event late, 15 a third of one (the gap before them too long,
    # squeezed after): the run is 11..15, bounded by 10 and 16
    slipped = steady.copy()
    slipped[11:15] += 0.3
    slipped[15] += 0.1
    w_at_weak = w_at.copy()
    w_at_weak[11] = 0.0  # the one with no rise of its own
    assert slip_runs(slipped, nominal, slope, w_at_weak) == [(10, 16)]
    assert slip_runs(slipped, nominal, slope, w_at) == []  # every event on a clear rise
    # a pause: the gap before event 11 held long, the same tempo after it (no give-back)
    paused = steady.copy()
    paused[11:] += 0.4
    assert slip_runs(paused, nominal, slope, w_at_weak) == []
