"""Stage sync: keystroke detection, event matching and time-warping, on captures built
in code with key markers that sink the 10 mm dip at known times."""

from __future__ import annotations

import numpy as np
import pytest

from pianocg_plugins.sync.align import align
from pianocg_plugins.sync.keystrokes import detect_keystrokes
from pianocg_plugins.sync.stage import Sync, SyncParams
from pianocg_plugins.sync.warp import monotone_anchors
from workbench.errors import InputError
from workbench.model import Capture, Event, Note, Onsets, Score, standard_keyboard
from workbench.stages import Progress

RATE = 240.0


def make_take(events, times, rate=RATE, seed=0, noise=0.2, descent_s=0.012, hold_s=0.12,
              extra=()):
    """A capture whose KEY_<midi> markers sink at `times` (s) for the pitches of each
    event, plus a moving wrist marker; returns the capture and the true keystroke times."""
    rng = np.random.default_rng(seed)
    kb = standard_keyboard()
    pitches = sorted({p for e in events for p in e} | {p for p, _ in extra})
    dur = max(times) + 1.0
    F = int(dur * rate)
    t = np.arange(F) / rate
    names = [f"KEY_{p}" for p in pitches] + ["R_WRIST_RAD"]
    pos = np.zeros((F, len(names), 3))
    for j, p in enumerate(pitches):
        k = kb[p]
        pos[:, j] = [k.centre_x, k.y0 + 10.0, k.top_z]
    presses = [(p, tt + 0.004 * r) for ev, tt in zip(events, times) for r, p in enumerate(ev)]
    presses += list(extra)
    for p, t0 in presses:
        j = pitches.index(p)
        d = np.clip((t - t0) / descent_s, 0, 1) * 10.0
        d *= (t < t0 + hold_s)  # release
        pos[:, j, 2] -= np.maximum(d, 0)
    pos[:, -1] = np.stack([600 + 80 * np.sin(t), 60 + 10 * np.cos(2 * t), 80 + 5 * np.sin(3 * t)], 1)
    pos += rng.normal(0, noise, pos.shape)
    return Capture(pos, names, rate)


def score_of(events):
    return Score(tuple(Event(i, tuple(Note(p, id=10 * i + r) for r, p in enumerate(ev)))
                       for i, ev in enumerate(events)))


@pytest.fixture
def take():
    rng = np.random.default_rng(3)
    events = [(60,), (64,), (67,), (60, 64, 67), (62,), (62,), (65, 69), (71,), (72,), (60, 72)]
    gaps = rng.uniform(0.18, 0.45, len(events))
    times = 0.5 + np.cumsum(gaps)
    return events, times


def test_detects_every_keystroke_within_a_fraction_of_a_frame(take):
    events, times = take
    cap = make_take(events, times)
    strokes = detect_keystrokes(cap)
    assert len(strokes) == sum(len(e) for e in events)
    firsts = sorted(s.time_s for s in strokes)
    truth = sorted(t + 0.004 * r for e, t in zip(events, times) for r in range(len(e)))
    assert np.max(np.abs(np.array(firsts) - truth)) < 0.5 / RATE


def test_repeated_notes_are_separate_keystrokes(take):
    events, times = take
    strokes = [s for s in detect_keystrokes(make_take(events, times)) if s.midi == 62]
    assert len(strokes) == 2


def test_align_handles_missed_and_extra_keystrokes(take):
    events, times = take
    cap = make_take(events, times, extra=[(70, times[4] + 0.09)])  # a wrong key
    # remove one event's key presses from the capture: a missed keystroke
    strokes = [s for s in detect_keystrokes(cap) if not (s.midi == 71)]
    matches, extras = align(score_of(events), strokes)
    assert np.isnan(matches[7].time_s) and matches[7].missing == (71,)
    assert [strokes[k].midi for k in extras] == [70]
    ok = [m for i, m in enumerate(matches) if i != 7]
    assert np.allclose([m.time_s for m in ok], np.delete(times, 7), atol=1 / RATE)


def test_monotone_anchors_drop_a_crossing_pair():
    c = np.array([1.0, 2.0, 3.0, 4.0])
    a = np.array([1.5, 2.5, 2.4, 4.5])
    cc, aa = monotone_anchors(c, a)
    assert len(cc) == 3 and np.all(np.diff(aa) > 0)


@pytest.mark.parametrize("method", ["smooth", "paper", "linear"])
def test_sync_puts_every_keystroke_within_a_frame_of_its_onset(take, method):
    events, times = take
    cap = make_take(events, times)
    # the studio take: faster, with its own rubato, starting later
    rng = np.random.default_rng(7)
    onset = 1.2 + np.cumsum(np.r_[0, np.diff(times) * rng.uniform(0.7, 0.95, len(times) - 1)])
    ons = Onsets(np.arange(len(events)), onset, [tuple(e) for e in events])
    res = Sync().run({"labelled": cap, "onsets": ons, "score": score_of(events)},
                     SyncParams(method=method), Progress())
    synced = res.outputs["synced"]
    assert synced.rate == cap.rate and synced.names == cap.names
    re = detect_keystrokes(synced)
    got = np.array([min(s.time_s for s in re if s.midi in ev and abs(s.time_s - o) < 0.1)
                    for ev, o in zip(events, onset)])
    assert np.max(np.abs(got - onset)) <= 1.0 / RATE
    rows = res.report["keystrokes"]
    assert len(rows) == len(events)
    assert max(abs(r["synced_time_s"] - r["onset_s"]) for r in rows) <= 1.0 / RATE
    # no speed spike beyond what the tempo change explains
    rep = res.report
    assert rep["max_speed_after_mm_s"] <= rep["max_speed_before_mm_s"] * rep["warp_rate_max"] * 1.1


def test_smooth_warp_has_continuous_speed(take):
    events, times = take
    cap = make_take(events, times, noise=0.0)
    onset = 1.0 + np.cumsum(np.r_[0, np.diff(times) * np.array([0.6, 1.4] * 5)[: len(times) - 1]])
    ons = Onsets(np.arange(len(events)), onset, [tuple(e) for e in events])
    wrist = []
    for method in ("smooth", "linear"):
        res = Sync().run({"labelled": cap, "onsets": ons, "score": score_of(events)},
                         SyncParams(method=method), Progress())
        w = res.outputs["synced"].marker("R_WRIST_RAD")
        v = np.linalg.norm(np.diff(w, axis=0), axis=1) * RATE
        wrist.append(np.nanmax(np.abs(np.diff(v))))
    assert wrist[0] < wrist[1]  # smooth: no jump in speed at the keystrokes


def test_fingertip_fallback_without_key_markers():
    kb = standard_keyboard()
    F = int(3 * RATE)
    t = np.arange(F) / RATE
    k = kb[64]
    nail = np.tile([k.centre_x, 30.0, 30.0], (F, 1))
    press = [0.8, 1.7]
    z = np.full(F, 30.0)
    for p in press:
        # approach from 30 mm to contact (8 mm above the top) in 0.1 s, press the 10 mm
        # dip in 12 ms, hold, lift back in 0.1 s
        approach = (t >= p - 0.1) & (t < p)
        z[approach] = 30.0 - 22.0 * (t[approach] - (p - 0.1)) / 0.1
        down = (t >= p) & (t < p + 0.12)
        z[down] = 8.0 - 10.0 * np.clip((t[down] - p) / 0.012, 0, 1)
        lift = (t >= p + 0.12) & (t < p + 0.22)
        z[lift] = -2.0 + 32.0 * (t[lift] - (p + 0.12)) / 0.1
    nail[:, 2] = np.clip(z, -2, 30)
    cap = Capture(nail[:, None, :], ["R_INDEX_NAIL"], RATE)
    strokes = detect_keystrokes(cap, fallback_midis=[64])
    assert [s.midi for s in strokes] == [64, 64]
    assert np.allclose([s.time_s for s in strokes], press, atol=1 / RATE)


def test_bad_inputs(take):
    events, times = take
    cap = make_take(events, times)
    sc = score_of(events)
    ons = Onsets(np.arange(len(events)), times, [tuple(e) for e in events])
    no_keys = cap.select(["R_WRIST_RAD"])
    with pytest.raises(InputError, match="no key markers"):
        Sync().run({"labelled": no_keys, "onsets": ons, "score": sc}, SyncParams(), Progress())
    short = Onsets(np.arange(3), times[:3], [tuple(e) for e in events[:3]])
    with pytest.raises(InputError, match="events"):
        Sync().run({"labelled": cap, "onsets": short, "score": sc}, SyncParams(), Progress())
    nan = Capture(np.full((100, 2, 3), np.nan), ["KEY_60", "KEY_64"], RATE)
    with pytest.raises(InputError, match="all NaN"):
        Sync().run({"labelled": nan, "onsets": ons, "score": sc}, SyncParams(), Progress())


def test_more_keystrokes_than_events_and_fewer(take):
    events, times = take
    # more: the capture has a second pass of the last three events
    more_events = list(events) + list(events[-3:])
    more_times = np.r_[times, times[-1] + 0.4 + np.arange(3) * 0.3]
    cap = make_take(more_events, more_times)
    ons = Onsets(np.arange(len(events)), times + 0.5, [tuple(e) for e in events])
    res = Sync().run({"labelled": cap, "onsets": ons, "score": score_of(events)}, SyncParams(), Progress())
    assert res.report["extra_keystrokes"] >= 3 and res.report["events_missed"] == 0
    # fewer: the capture stops before the last three events
    cap2 = make_take(events[:-3], times[:-3])
    res2 = Sync().run({"labelled": cap2, "onsets": ons, "score": score_of(events)}, SyncParams(), Progress())
    assert res2.report["events_missed"] == 3
    assert any(p.kind == "unreachable" for p in res2.problems)


def test_paper_warp_never_steps_back_when_keystrokes_share_a_frame():
    from pianocg_plugins.sync.warp import paper_frame_map

    c = np.array([1.0, 1.003, 2.0, 3.0])  # the first two keystrokes fall in one frame
    a = np.array([1.0, 1.5, 2.5, 3.2])
    src = paper_frame_map(int(4 * RATE), RATE, c, a)
    assert np.all(np.diff(src[np.isfinite(src)]) >= 0)


def test_robust_anchors_drop_a_mismatched_keystroke():
    from pianocg_plugins.sync.warp import robust_anchors

    a = np.arange(10) * 0.5 + 1.0
    c = a * 1.15 + 0.3
    c[5] = c[4] + 0.004  # a keystroke matched to the wrong event: the map would nearly stop
    cc, aa = robust_anchors(c, a)
    assert len(cc) == 9
    assert a[5] not in aa
    rate = np.diff(cc) / np.diff(aa)
    assert rate.min() > 0.5 and rate.max() < 2.5


# --- robustness to a labeller's mistakes (pass 3) -------------------------------------

HAND_RATE = 120.0
FINGER_NAILS = [f"{h}_{f}_NAIL" for h in "RL" for f in ("THUMB", "INDEX", "MIDDLE", "RING", "LITTLE")]


def key_depression(t, t0, depth=10.0, descent_s=0.025, hold_s=0.12, release_s=0.03):
    """A key's descent as real keys go: fast at first, slowing to the key bed."""
    tau = np.clip((t - t0) / descent_s, 0, 1)
    d = depth * (1 - (1 - tau) ** 2)
    up = np.clip((t - (t0 + hold_s)) / release_s, 0, 1)
    return np.where(t < t0, 0.0, d * (1 - up))


def make_hand_take(events, times, rate=HAND_RATE, seed=0, noise=0.2, offset=(0.0, 0.0, 0.0),
                   contact_mm=3.0, depths=None):
    """Key markers that sink, and nails that come down onto the keys and ride them down:
    each press of event i, rank r uses nail (2 i + r) mod 10. Returns the capture and
    the list of `faults.Press` (the truth)."""
    from pianocg_plugins.sync.faults import Press

    rng = np.random.default_rng(seed)
    kb = standard_keyboard()
    pitches = sorted({p for e in events for p in e})
    F = int((max(times) + 1.0) * rate)
    t = np.arange(F) / rate
    names = [f"KEY_{p}" for p in pitches] + FINGER_NAILS
    pos = np.zeros((F, len(names), 3))
    for j, p in enumerate(pitches):
        k = kb[p]
        pos[:, j] = [k.centre_x, k.y0 + (8.0 if k.black else 10.0), k.top_z]
    presses = []
    nail_plan: dict[int, list] = {n: [] for n in range(10)}
    for i, (ev, tt) in enumerate(zip(events, times)):
        for r, p in enumerate(ev):
            t0 = tt + 0.004 * r
            depth = 10.0 if depths is None else depths[i]
            presses.append(Press(p, float(t0), 1 + r))
            pos[:, pitches.index(p), 2] -= key_depression(t, t0, depth)
            nail_plan[(2 * i + r) % 10].append((p, t0, depth))
    for n, plan in nail_plan.items():
        j = len(pitches) + n
        if not plan:
            pos[:, j] = [100.0 + 40 * n, 200.0, 120.0]
            continue
        z = np.full(F, np.nan)
        x = np.full(F, np.nan)
        y = np.full(F, np.nan)
        for p, t0, depth in plan:
            k = kb[p]
            w = (t >= t0 - 0.1) & (t < t0 + 0.12 + 0.1)
            contact = k.top_z + contact_mm
            zz = np.where(t < t0, contact + 25.0 * (t0 - t) / 0.1,
                          contact - key_depression(t, t0, depth))
            zz = np.where(t > t0 + 0.12, np.maximum(zz, contact + 25.0 * (t - t0 - 0.12) / 0.1), zz)
            z[w], x[w], y[w] = zz[w], k.centre_x, (k.y0 + 25.0 if k.black else 35.0)
        # idle: hover 25 mm above contact over the last key
        for arr in (x, y, z):
            ok = np.isfinite(arr)
            arr[~ok] = np.interp(np.flatnonzero(~ok), np.flatnonzero(ok), arr[ok])
        pos[:, j] = np.stack([x, y, z], 1)
    pos += np.asarray(offset)
    pos += rng.normal(0, noise, pos.shape)
    return Capture(pos, names, rate), presses


def event_times(capture, events, **kw):
    from pianocg_plugins.sync.keystrokes import find_keystrokes

    det = find_keystrokes(capture, **kw)
    matches, extras = align(score_of(events), det.strokes)
    return np.array([m.time_s for m in matches]), extras, det


@pytest.fixture
def hand_take():
    rng = np.random.default_rng(11)
    events = [(60,), (64,), (67,), (60, 64, 67), (62,), (62,), (61, 66), (71,), (72,), (60, 72),
              (65,), (69,), (70,), (64,), (64,), (62, 67), (59,), (60,)]
    times = 0.6 + np.cumsum(rng.uniform(0.2, 0.4, len(events)))
    return events, times


def test_hand_take_detects_every_event_within_a_third_of_a_frame(hand_take):
    events, times = hand_take
    cap, _ = make_hand_take(events, times)
    det, extras, d = event_times(cap, events)
    assert not extras and np.isfinite(det).all()
    assert np.max(np.abs(det - times)) * HAND_RATE < 0.35
    c = d.counts()
    assert c["keystrokes_from_fingertips"] == 0 and c["key_markers_off_key"] == []


def test_swapped_fingertip_over_an_onset_is_rejected_and_the_key_point_taken_back(hand_take):
    events, times = hand_take
    cap, presses = make_hand_take(events, times)
    i = 4  # event (62,): its nail is (2*4) % 10
    j, k = cap.index("KEY_62"), cap.index(FINGER_NAILS[8])
    f0 = int(times[i] * HAND_RATE)
    pos = cap.positions.copy()
    pos[f0 - 2:f0 + 5, [j, k]] = pos[f0 - 2:f0 + 5, [k, j]]  # the labels swap
    bad = Capture(pos, cap.names, HAND_RATE)
    det, extras, d = event_times(bad, events)
    assert abs(det[i] - times[i]) * HAND_RATE < 0.5
    assert d.validation.tracks[62].rejected >= 5 and d.validation.tracks[62].recovered >= 5


def test_ghost_jumps_and_short_spikes_make_no_keystroke(hand_take):
    events, times = hand_take
    cap, _ = make_hand_take(events, times)
    pos = cap.positions.copy()
    j = cap.index("KEY_71")
    rest_frames = int((times[0] - 0.3) * HAND_RATE)
    pos[rest_frames:rest_frames + 6, j] += [12.0, -8.0, -6.0]   # a ghost 16 mm away
    pos[rest_frames + 40:rest_frames + 42, j, 2] -= 8.0          # a 2-frame dip at the key
    bad = Capture(pos, cap.names, HAND_RATE)
    det, extras, d = event_times(bad, events)
    assert not extras
    assert np.max(np.abs(det - times)) * HAND_RATE < 0.5
    assert d.validation.tracks[71].rejected >= 6


def test_dropout_over_the_onset_is_timed_by_the_fingertip(hand_take):
    events, times = hand_take
    cap, _ = make_hand_take(events, times)
    i = 7  # (71,)
    pos = cap.positions.copy()
    f0 = int(times[i] * HAND_RATE)
    pos[f0 - 2:f0 + 5, cap.index("KEY_71")] = np.nan  # the descent is not seen
    det, extras, d = event_times(Capture(pos, cap.names, HAND_RATE), events)
    s = [k for k in d.strokes if k.midi == 71][0]
    assert s.source == "key+tip"
    assert abs(det[i] - times[i]) * HAND_RATE < 1.0


def test_key_marker_missing_over_a_whole_press_falls_back_to_the_fingertips(hand_take):
    events, times = hand_take
    cap, _ = make_hand_take(events, times)
    i = 11  # (69,)
    pos = cap.positions.copy()
    f0 = int(times[i] * HAND_RATE)
    pos[f0 - 3:f0 + 25, cap.index("KEY_69")] = np.nan
    det, extras, d = event_times(Capture(pos, cap.names, HAND_RATE), events)
    s = [k for k in d.strokes if k.midi == 69][0]
    assert s.source == FINGER_NAILS[(2 * i) % 10]
    assert abs(det[i] - times[i]) * HAND_RATE < 1.0
    assert not extras
    # the same with the fingertip fallback off: the event is missed
    det0, _, _ = event_times(Capture(pos, cap.names, HAND_RATE), events, use_fingertips=False)
    assert np.isnan(det0[i])


def test_labeller_fill_across_an_onset_is_not_trusted(hand_take):
    events, times = hand_take
    cap, _ = make_hand_take(events, times)
    i = 8  # (72,)
    j = cap.index("KEY_72")
    pos = cap.positions.copy()
    filled = np.zeros(cap.positions.shape[:2], dtype=bool)
    f0 = int(times[i] * HAND_RATE)
    a, b = f0 - 3, f0 + 4
    # a labeller's straight-line fill from 3 frames before the onset to 3 after
    pos[a:b, j] = np.linspace(pos[a - 1, j], pos[b, j], b - a + 2)[1:-1]
    filled[a:b, j] = True
    bad = Capture(pos, cap.names, HAND_RATE, filled=filled)
    det, _, d = event_times(bad, events)
    assert abs(det[i] - times[i]) * HAND_RATE < 1.0
    assert d.validation.tracks[72].filled_ignored == b - a
    det0, _, _ = event_times(bad, events, validate=False, use_fingertips=False)
    assert abs(det0[i] - times[i]) > abs(det[i] - times[i])


def test_column_off_its_key_is_not_used_and_reported(hand_take):
    events, times = hand_take
    cap, _ = make_hand_take(events, times)
    pos = cap.positions.copy()
    pos[:, cap.index("KEY_65"), 0] += 23.5  # the label sits on the next key's marker spot
    bad = Capture(pos, cap.names, HAND_RATE)
    ons = Onsets(np.arange(len(events)), times + 0.3, [tuple(e) for e in events])
    res = Sync().run({"labelled": bad, "onsets": ons, "score": score_of(events)}, SyncParams(), Progress())
    assert res.report["key_markers_off_key"] == [65]
    assert any(p.marker == "KEY_65" and "not used" in p.message for p in res.problems)
    # its keystroke still found, from the fingertip over the key
    assert res.report["events_missed"] == 0
    i = events.index((65,))
    row = res.report["keystrokes"][i]
    assert abs(row["capture_time_s"] - times[i]) * HAND_RATE < 1.0


def test_keyboard_calibration_offset_is_estimated(hand_take):
    events, times = hand_take
    cap, _ = make_hand_take(events, times, offset=(4.0, -3.0, 2.0))
    det, extras, d = event_times(cap, events)
    # x and z from the key centres and tops; y only as far as a marker would leave its key
    assert np.allclose(d.validation.offset_mm, [4.0, 0.0, 2.0], atol=0.3)
    assert not extras and np.max(np.abs(det - times)) * HAND_RATE < 0.35


def test_soft_presses_repeated_notes_and_grace_notes():
    # a grace note 40 ms before its main note, repeated notes on one key, soft 4.5 mm presses
    events = [(60,), (62,), (64,), (64,), (64,), (65,), (67,), (69,)]
    times = np.array([0.6, 0.96, 1.0, 1.3, 1.55, 1.9, 2.2, 2.5])
    depths = [10, 4.5, 10, 4.5, 10, 10, 4.5, 10]
    cap, _ = make_hand_take(events, times, depths=depths)
    det, extras, _ = event_times(cap, events)
    assert not extras
    assert np.max(np.abs(det - times)) * HAND_RATE < 0.5


def test_injected_faults_checked_beats_unchecked(hand_take):
    from pianocg_plugins.sync.faults import inject_key_faults

    events, times = hand_take
    cap, presses = make_hand_take(events, times)
    bad, faults = inject_key_faults(cap, presses, share=0.2, seed=3)
    assert {f["kind"] for f in faults} == {"swap", "ghost", "dropout"}
    ok = {}
    for label, kw in (("checked", {}), ("unchecked", {"validate": False, "use_fingertips": False})):
        det, extras, _ = event_times(bad, events, **kw)
        correct = np.abs(det - times) * HAND_RATE <= 1.0
        ok[label] = (correct.sum() / (np.isfinite(det).sum() + len(extras)), correct.mean())
    assert ok["checked"][0] >= 0.95 and ok["checked"][1] >= 0.95
    assert ok["checked"][1] > ok["unchecked"][1]


def test_keystroke_times_follow_the_captures_first_frame(hand_take):
    from dataclasses import replace

    events, times = hand_take
    cap, _ = make_hand_take(events, times)
    late = replace(cap, first_frame=240)  # the take's clock starts 2 s before frame 0
    det, _, _ = event_times(late, events)
    assert np.max(np.abs(det - (times + 2.0))) * HAND_RATE < 0.35
    ons = Onsets(np.arange(len(events)), times + 0.5, [tuple(e) for e in events])
    res = Sync().run({"labelled": late, "onsets": ons, "score": score_of(events)}, SyncParams(), Progress())
    rows = res.report["keystrokes"]
    assert max(abs(r["synced_time_s"] - r["onset_s"]) for r in rows) * HAND_RATE < 0.1
    again, _, _ = event_times(res.outputs["synced"], events)
    assert np.max(np.abs(again - (times + 0.5))) * HAND_RATE <= 1.0


def test_jitter_before_a_chord_key_does_not_start_the_chord_early(hand_take):
    # a key of a chord reads 1.5 mm low two frames before it moves, then a filled
    # sample, then back at rest: marker noise, not the key's descent (a key goes down
    # monotonically), so the chord's time comes from the keys' real descents
    events, times = hand_take
    cap, _ = make_hand_take(events, times)
    i = 3  # (60, 64, 67)
    j = cap.index("KEY_64")
    t0 = times[i] + 0.004  # KEY_64 is the chord's second key
    a = int(np.ceil(t0 * HAND_RATE))  # first frame after its onset
    pos = cap.positions.copy()
    filled = np.zeros(cap.positions.shape[:2], dtype=bool)
    rest = standard_keyboard()[64].top_z
    pos[a - 3, j, 2] = rest - 1.5
    pos[a - 2, j, 2] = rest - 1.0
    filled[a - 2, j] = True
    pos[a - 1, j, 2] = rest - 0.9
    det, extras, d = event_times(Capture(pos, cap.names, HAND_RATE, filled=filled), events)
    assert not extras
    assert abs(det[i] - times[i]) * HAND_RATE < 0.5
    s = [k for k in d.strokes if k.midi == 64 and abs(k.time_s - t0) < 0.1][0]
    assert abs(s.time_s - t0) * HAND_RATE < 0.5


def test_fill_over_the_descent_is_bracketed_by_the_measured_samples(hand_take):
    # the labeller filled the key marker from just before the onset until the key was
    # at the bottom, and the last measured rest sample reads 0.9 mm low: the onset lies
    # between that sample and the time the take's descent curve needs to get the key
    # to the depth of the first measured down sample
    events, times = hand_take
    cap, _ = make_hand_take(events, times)
    keys = [n for n in cap.names if n.startswith("KEY_")]
    cap = cap.select(keys)  # no fingertips: the key marker alone
    i = 7  # (71,)
    j = cap.index("KEY_71")
    a = int(np.ceil(times[i] * HAND_RATE))
    pos = cap.positions.copy()
    filled = np.zeros(cap.positions.shape[:2], dtype=bool)
    rest = pos[a - 4, j, 2]
    pos[a - 2, j, 2] = rest - 0.9
    pos[a - 1:a + 3, j, 2] = np.linspace(rest - 0.9, pos[a + 3, j, 2], 6)[1:-1]
    filled[a - 1:a + 3, j] = True
    det, extras, d = event_times(Capture(pos, cap.names, HAND_RATE, filled=filled), events)
    assert not extras and np.isfinite(det).all()
    s = [k for k in d.strokes if k.midi == 71][0]
    assert s.source == "key+curve" and s.uncertain_s > 0
    assert abs(det[i] - times[i]) * HAND_RATE < 1.0
    assert abs(s.time_s - times[i]) <= s.uncertain_s + 0.5 / HAND_RATE


def test_nail_at_the_edge_of_a_black_key_still_presses_it(hand_take):
    # the key marker of a black key is unseen over its whole press and the pressing
    # finger's nail marker sits a little beside the key's footprint (the pad is wider
    # than the nail): the fingertip fallback still finds the press
    events, times = hand_take
    cap, _ = make_hand_take(events, times)
    kb = standard_keyboard()
    i = 6  # (61, 66): KEY_61 pressed by nail (2 * 6) % 10
    pos = cap.positions.copy()
    f0 = int(times[i] * HAND_RATE)
    pos[f0 - 3:f0 + 25, cap.index("KEY_61")] = np.nan
    w = slice(f0 - 12, f0 + 27)
    pos[w, cap.index(FINGER_NAILS[2]), 0] = kb[61].x0 - 0.8
    det, extras, d = event_times(Capture(pos, cap.names, HAND_RATE), events)
    assert not extras
    s = [k for k in d.strokes if k.midi == 61 and abs(k.time_s - times[i]) < 0.1]
    assert s and s[0].source == FINGER_NAILS[2]
    assert abs(det[i] - times[i]) * HAND_RATE < 1.0
