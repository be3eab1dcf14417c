"""Bone solver (SPEC §5): anatomy, gradients, keyframes on the keys, strike speeds from
loudness, joint ranges, bad input, the stage and the `animate` command."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from workbench.errors import InputError
from workbench.io import read_c3d, write_pig
from workbench.io.bvh import read_bvh
from workbench.model import Fingering, Note, Score, group_events, standard_keyboard

from pianocg_plugins.bone_solver.anatomy import build_arm
from pianocg_plugins.bone_solver.evaluate import summary
from pianocg_plugins.bone_solver.exercises import scale_arpeggio_exercise
from pianocg_plugins.bone_solver.keyframes import KeyboardSurface, speed_from_velocity
from pianocg_plugins.bone_solver.kinematics import Kinematics, ik_objective, surface_z
from pianocg_plugins.bone_solver.pipeline import animate


def _short(n_events=14):
    score, fing = scale_arpeggio_exercise()
    s = score.truncated(n_events)
    keep = {n.id for e in s.events for n in e.notes}
    notes = [fn for fn in fing.notes if fn.event < n_events]
    return s, Fingering(notes, source="exercise")


@pytest.fixture(scope="module")
def exercise():
    score, fing = scale_arpeggio_exercise()
    anim = animate(score, fing)
    return anim, summary(anim)


def test_anatomy_scales_and_mirrors():
    small, large = build_arm("R", "small"), build_arm("R", "large")
    i = small.index("R_Index_PIP")
    assert np.linalg.norm(large.offsets[i]) > np.linalg.norm(small.offsets[i])
    r, l = build_arm("R"), build_arm("L")
    kr, kl = Kinematics(r), Kinematics(l)
    Pr, Pl = kr.fk(r.relaxed)[0][0], kl.fk(l.relaxed)[0][0]
    mid = 0.5 * (r.shoulder[0] + l.shoulder[0])
    np.testing.assert_allclose(Pl[:, 0], 2 * mid - Pr[:, 0], atol=1e-9)
    np.testing.assert_allclose(Pl[:, 1:], Pr[:, 1:], atol=1e-9)
    assert np.all(r.lo < r.hi) and np.all((r.relaxed >= r.lo) & (r.relaxed <= r.hi))


def test_keyframe_gradient_matches_finite_differences():
    arm = build_arm("L")
    kin = Kinematics(arm)
    surf = KeyboardSurface()
    rng = np.random.default_rng(0)
    q = arm.relaxed + rng.normal(0, 0.2, arm.n_q)
    targets = np.array([400.0, 30.0, 0.0]) + rng.normal(0, 20, (5, 3))
    extra = (targets, np.array([1.0, 0, 1, 0, 0]), np.array([0, 1.0, 0, 1, 1]), 3.0,
             *surf.args(), arm.relaxed * 0.9, np.full(arm.n_q, 5.0), arm.relaxed,
             arm.posture_scale, 1.0, 30.0)
    f, g = ik_objective(q, *kin.objective_args(), *extra)
    num = np.zeros_like(q)
    for i in range(len(q)):
        e = np.zeros_like(q)
        e[i] = 1e-6
        num[i] = (ik_objective(q + e, *kin.objective_args(), *extra)[0]
                  - ik_objective(q - e, *kin.objective_args(), *extra)[0]) / 2e-6
    np.testing.assert_allclose(g, num, rtol=1e-4, atol=1e-3 * np.abs(g).max() * 1e-3 + 1e-2)


def test_keyframe_segment_clearance_gradient_and_effect():
    """The segment term (DIP, distal middle, PIP above the key tops) has an exact gradient,
    and a pose with a finger's DIP inside the keys pays for it."""
    arm = build_arm("R")
    kin = Kinematics(arm)
    surf = KeyboardSurface()
    q = arm.relaxed.copy()
    P = kin.fk(q)[0][0]
    # raise the keyboard so that the index DIP is 4 mm below the key top under it
    dip = P[arm.parents[arm.tips[1]]]
    args = surf.args()
    s0 = surface_z(dip[0], dip[1], *args, 1.0)
    assert s0 > -20.0
    dz = dip[2] + 4.0 - s0
    bx0, bx1, by0, btop, wx0, wtop = args
    extra = (np.zeros((5, 3)), np.zeros(5), np.zeros(5), 3.0, bx0, bx1, by0, btop + dz, wx0,
             wtop + dz, q, np.zeros(arm.n_q), arm.relaxed, arm.posture_scale, 0.0, 0.0)
    f0, _ = ik_objective(q, *kin.objective_args(), *extra, 0.0, 1.5)
    f1, g = ik_objective(q, *kin.objective_args(), *extra, 1.0, 1.5)
    assert f0 == 0.0 and f1 >= (4.0 + 1.5) ** 2 * 0.99
    num = np.zeros_like(q)
    for i in range(len(q)):
        e = np.zeros_like(q)
        e[i] = 1e-6
        num[i] = (ik_objective(q + e, *kin.objective_args(), *extra, 1.0, 1.5)[0]
                  - ik_objective(q - e, *kin.objective_args(), *extra, 1.0, 1.5)[0]) / 2e-6
    np.testing.assert_allclose(g, num, rtol=1e-4, atol=1e-3 * np.abs(g).max() + 1e-6)


def test_segment_floor_follows_the_key_boxes():
    from pianocg_plugins.bone_solver.trajectory import (SEG_CLEAR_MM, key_arrays, seg_floor,
                                                        white_midis)
    kb = standard_keyboard()
    ka, wm = key_arrays(), white_midis()
    cs = kb[61]
    # over a black key: its top; over a white key in front: the white top; own key: none
    assert seg_floor(cs.centre_x, 100.0, *ka, wm, -1, -1) == pytest.approx(cs.z1 + SEG_CLEAR_MM)
    assert seg_floor(kb[60].centre_x, 30.0, *ka, wm, -1, -1) == pytest.approx(
        kb[60].z1 + SEG_CLEAR_MM)
    assert seg_floor(cs.centre_x, 100.0, *ka, wm, 61, -1) < -100.0
    # the back of D between the black keys belongs to D
    d = kb[62]
    x = 0.5 * (kb[61].x1 + kb[63].x0)
    assert seg_floor(x, 120.0, *ka, wm, 62, -1) < -100.0
    assert seg_floor(x, 120.0, *ka, wm, -1, -1) == pytest.approx(d.z1 + SEG_CLEAR_MM)
    assert seg_floor(cs.centre_x, -5.0, *ka, wm, -1, -1) < -100.0


def test_ik_segment_floor_ramps_up_to_the_black_keys():
    """The hand IK's segment floor over a white key rises continuously toward a black key's
    top in front of it and beside it (no step at the black key's face, which a free tip
    low over the keys could only jump over); far from the black keys, over a black key and
    over a key the finger plays it is the key boxes' floor."""
    from pianocg_plugins.bone_solver.trajectory import (SEG_CLEAR_MM, SEG_GROW_MM, SEG_SLOPE,
                                                        key_arrays, seg_floor, seg_floor_ik,
                                                        white_midis)
    kb = standard_keyboard()
    ka, wm = key_arrays(), white_midis()
    cs, c = kb[61], kb[60]
    front = cs.y0 - SEG_GROW_MM
    ys = np.linspace(front - 8.0, front - 1e-6, 200)
    fl = np.array([seg_floor_ik(cs.centre_x, y, *ka, wm, -1, -1) for y in ys])
    assert np.all(np.diff(fl) >= -1e-9)                       # rising toward the face ...
    assert fl[-1] == pytest.approx(cs.z1 + SEG_CLEAR_MM, abs=1e-3)   # ... to its top there
    assert seg_floor(cs.centre_x, ys[-1], *ka, wm, -1, -1) == pytest.approx(c.z1 + SEG_CLEAR_MM)
    assert np.max(np.abs(np.diff(fl))) <= SEG_SLOPE * (ys[1] - ys[0]) + 1e-9   # no step
    # beside the black key (over C's back part, left of C#)
    x = cs.x0 - SEG_GROW_MM - 1.0
    assert c.z1 + SEG_CLEAR_MM < seg_floor_ik(x, 100.0, *ka, wm, -1, -1) < cs.z1 + SEG_CLEAR_MM
    # unchanged: far in front, over the black key
    assert seg_floor_ik(c.centre_x, 20.0, *ka, wm, -1, -1) == pytest.approx(c.z1 + SEG_CLEAR_MM)
    assert seg_floor_ik(cs.centre_x, 100.0, *ka, wm, -1, -1) == pytest.approx(cs.z1 + SEG_CLEAR_MM)
    # over the finger's own key: open (below its key bed) except near the white key beside it
    assert seg_floor_ik(x, 100.0, *ka, wm, 60, -1) < c.z1 - 20.0
    assert seg_floor_ik(c.centre_x, 30.0, *ka, wm, 60, -1) < c.z1 - 20.0
    near = seg_floor_ik(c.x0 + 0.25, 30.0, *ka, wm, 60, -1)
    assert c.z1 - 2.0 < near < c.z1 + SEG_CLEAR_MM
    assert seg_floor_ik(c.x0 + 0.25, 30.0, *ka, wm, 60, 59) < c.z1 - 20.0   # both played


def test_ik_segment_rows_carry_the_floors_slope():
    """The hand IK's segment residual takes the floor's slope where it ramps (a DIP low in
    front of a black key may move forward off the ramp, not only up), none on a flat
    floor, and none for the tip (its target places it)."""
    from pianocg_plugins.bone_solver.trajectory import (NSEG, SEG_CLEAR_MM, SEG_GROW_MM,
                                                        SEG_SLOPE, _seg_resid, key_arrays,
                                                        white_midis)
    kb = standard_keyboard()
    cs, c = kb[61], kb[60]
    parents = np.array([-1, 0, 1, 2], dtype=np.int64)     # PIP, DIP, tip hang in a chain
    tips = np.array([3], dtype=np.int64)

    def slope_at(y, z):
        P = np.array([[cs.centre_x, y - 30.0, 30.0], [cs.centre_x, y - 20.0, 15.0],
                      [cs.centre_x, y, z], [cs.centre_x, y + 15.0, c.z1 - 30.0]])
        es, segw = np.zeros(NSEG), np.zeros(NSEG)
        segj, segg = np.full((NSEG, 2), -1, np.int64), np.zeros((NSEG, 2))
        ka = key_arrays()
        _seg_resid(P, parents, tips, np.full((1, 4), -1, np.int64), *ka, white_midis(),
                   np.ones(1), es, segj, segw, segg, np.max(ka[3]) + SEG_CLEAR_MM)
        return es, segj, segg

    es, segj, segg = slope_at(cs.y0 - SEG_GROW_MM - 1.0, c.z1 + 2.0)   # the DIP on the ramp
    assert es[0] > 0 and segj[0, 0] == 2
    assert segg[0, 1] == pytest.approx(SEG_SLOPE, rel=1e-6) and abs(segg[0, 0]) < 1e-9
    assert np.all(segg[3] == 0.0)                              # the tip: height only
    es, segj, segg = slope_at(20.0, c.z1 + 0.5)                # far in front: flat
    assert es[0] > 0 and np.all(segg[0] == 0.0)

def test_speed_map_is_monotone():
    v = [speed_from_velocity(x) for x in (1, 30, 64, 100, 127)]
    assert all(a < b for a, b in zip(v, v[1:]))
    assert 0.05 < v[0] < 0.15 and 1.0 < v[-1] < 2.0


def test_exercise_is_played(exercise):
    anim, rep = exercise
    rows = [r for r in rep["keystrokes"] if not r.get("unreachable")]
    assert len(rep["keystrokes"]) == len(anim.strikes) == 90
    assert len(rows) >= 0.95 * len(rep["keystrokes"])
    errs = np.array([r["error_mm"] for r in rows])
    # every keystroke within 2 mm of its target (the closing left-hand chord 5-2-1, at the
    # edge of the hand's reach, included)
    assert errs.max() <= 2.0 and np.median(errs) < 0.3
    assert rep["targets_on_key"] == len(rep["keystrokes"])
    assert rep["joint_limit_violations"] == 0
    assert rep["speed_within_15pct"] >= 0.95
    m = anim.motion
    assert m.keys_down.shape == (m.n_frames, 88)
    assert len(m.meta["radii_mm"]) == len(m.skeleton.names)
    # every played key goes down by the key dip at some point, the others never
    played = {s.midi for s in anim.strikes}
    down = m.keys_down.max(axis=0)
    for midi in range(21, 109):
        if midi in played:
            assert down[midi - 21] > 5.0
        else:
            assert down[midi - 21] == 0.0
    names = anim.markers.names
    for n in ("R_INDEX_NAIL", "L_THUMB_CMC", "R_WRIST_RAD", "L_HAND_D3", "R_ELBOW", "KEY_60"):
        assert n in names
    k = anim.markers.index("KEY_60")
    assert np.nanmin(anim.markers.positions[:, k, 2]) == pytest.approx(-10.0, abs=0.5)


def test_loudness_changes_speeds_not_contacts():
    score, fing = _short()
    soft = animate(score, fing, loudness_scale=0.6)
    loud = animate(score, fing, loudness_scale=1.5)
    for h in (0, 1):
        a, b = soft.hands[h], loud.hands[h]
        for ka, kb in zip(a.frames, b.frames):
            np.testing.assert_allclose(ka.q, kb.q, atol=1e-9)   # same keyframes
    ra, rb = summary(soft)["keystrokes"], summary(loud)["keystrokes"]
    for x, y in zip(ra, rb):
        # same contact points: the keyframes are identical; on the trajectory the hand IK
        # shares the wrist among the fingers and regularises toward the base, so another
        # finger's different approach may move a striking tip by a fraction of a mm
        np.testing.assert_allclose(x["tip_mm"], y["tip_mm"], atol=0.5)
        assert y["target_speed_m_s"] > 1.5 * x["target_speed_m_s"]
        assert y["speed_m_s"] > 1.5 * x["speed_m_s"]
    # but the approach differs
    t = np.linspace(0.6, 1.2, 50)
    assert np.abs(soft.hands[0].traj.q(t) - loud.hands[0].traj.q(t)).max() > 1e-3


def test_exercise_keeps_fingers_out_of_other_keys(exercise):
    """Fingertips, distal segments and DIP/PIP joints stay out of the keys they do not
    play (a few shallow events remain: the bound says how few), far fewer than under
    linear interpolation of the same keyframes."""
    anim, rep = exercise
    pen = rep["penetration"]
    assert set(pen["by_point"]) == {"tip", "distal", "dip", "pip"}
    assert sum(pen["by_point"].values()) == pen["events"]
    assert pen["events"] <= 8 and pen["by_point"]["tip"] <= 4 and pen["max_mm"] < 6.0
    from pianocg_plugins.bone_solver.evaluate import linear_baseline, penetration
    lin = penetration(anim, linear_baseline(anim))
    assert lin["events"] > 20 * max(pen["events"], 1)
    assert lin["by_point"]["dip"] > 0      # the segments are checked, not only the tips


def test_exercise_motion_is_plausible(exercise):
    """No single-frame jumps of the virtual markers; the hand and the fingertips move at
    speeds a pianist's do (the closing left-hand leap of an octave in an eighth of a
    second is the fastest moment)."""
    _, rep = exercise
    mo = rep["motion"]
    assert mo["jump_frames"] == 0 and mo["max_dev_mm"] < 15.0
    assert mo["fingertip_speed_p999_m_s"] < 3.5 and mo["fingertip_speed_max_m_s"] < 4.5
    assert mo["hand_speed_max_m_s"] < 2.5 and mo["arm_speed_max_m_s"] < 2.0
    assert mo["accel_max_m_s2"] < 250.0


def _spread_chords(spread_s: float):
    """A left-hand stride pattern (octave 5-1 on A2/A3, then the chord A3-C4-E4 5-3-1)
    played three times at 90 bpm eighths, every chord rolled up over `spread_s`."""
    from workbench.model import FingeredNote
    from workbench.io.pig import midi_to_spelled

    pattern = [((45, 57), (5, 1)), ((57, 60, 64), (5, 3, 1))] * 3
    notes, fn = [], []
    for i, (pitches, fingers) in enumerate(pattern):
        for j, p in enumerate(pitches):
            t = 0.2 + i / 3.0 + j * spread_s / (len(pitches) - 1)
            notes.append(Note(pitch=p, hand=1, staff=2, position=0.5 * i, duration=0.45,
                              velocity=70, time_s=t, duration_s=0.28, id=len(notes)))
    score = Score(group_events(notes), tempo_bpm=90.0)
    for e in score.events:
        for n in sorted(e.notes, key=lambda n: (n.pitch, n.hand)):
            f = dict(zip(*pattern[e.index]))[n.pitch]
            fn.append(FingeredNote(len(fn), n.time_s, n.time_s + 0.28, n.pitch,
                                   midi_to_spelled(n.pitch), 70, 64, 1, -f, str(-f), e.index))
    return score, Fingering(fn, source="spread")


def test_spread_chord_is_one_keyframe_and_the_hand_does_not_jump():
    """A performed chord (its notes a few ms apart) is one keyframe: solved note by note,
    each pose knew nothing of the next note 12 ms later and the hand jumped between them."""
    from pianocg_plugins.bone_solver import keyframes
    from pianocg_plugins.bone_solver.evaluate import marker_motion

    score, fing = _spread_chords(0.024)
    anim = animate(score, fing)
    frames = anim.hands[1].frames
    assert len(frames) == 6 and [len(k.strikes) for k in frames] == [2, 3] * 3
    assert not anim.unreachable
    mo = marker_motion(anim)
    assert mo["jump_frames"] == 0 and mo["hand_speed_max_m_s"] < 2.0
    assert mo["fingertip_speed_max_m_s"] < 3.0
    rows = summary(anim)["keystrokes"]
    assert max(r["error_mm"] for r in rows) <= 2.0
    # note by note (the chord tolerance of an unperformed score) the same music jumps
    old = keyframes.CHORD_SPREAD_S
    try:
        keyframes.CHORD_SPREAD_S = 0.0
        bad = animate(score, fing)
    finally:
        keyframes.CHORD_SPREAD_S = old
    assert len(bad.hands[1].frames) > 6
    mb = marker_motion(bad)
    assert mb["jump_frames"] > 0 and mb["fingertip_speed_max_m_s"] > 2.0 * mo["fingertip_speed_max_m_s"]


def test_held_fingertip_stays_on_its_key(exercise):
    """While a key is held the fingertip stays pinned where it struck, at the key bed,
    whatever the arm does (a few shortest holds in the closing chords cannot reach the
    bed fully: the bound is on the median and the 90th percentile)."""
    anim, _ = exercise
    devs = []
    for h, hs in anim.hands.items():
        tr = hs.traj
        for f, engs in tr.engagements.items():
            for e in engs:
                s = e.strike
                if s.release_s - s.time_s <= e.tau:
                    continue
                t = np.linspace(s.time_s + e.tau, s.release_s, 12)
                tips = hs.kin.tips_of(tr.q(t))[:, f]
                devs.append(max(np.hypot(tips[:, 0] - e.x, tips[:, 1] - e.y).max(),
                                np.abs(tips[:, 2] - (e.top - e.depth)).max()))
    assert len(devs) > 40
    # (the keyframes keep every finger's DIP and distal segment above the key tops: a few
    # 32 ms holds of the closing chords now sit a little further from the bed)
    assert np.median(devs) < 0.8 and np.percentile(devs, 90) < 1.6


def test_fingertip_plan_is_c2_and_dip_reaches_the_key_bed():
    from pianocg_plugins.bone_solver.trajectory import dip_profile, quintic
    from pianocg_plugins.bone_solver.keyframes import Strike
    s = Strike(0, 0, 0, 2, 60, 1.0, 1.5, 80, 0.5, np.zeros(3), release_s=1.4)
    tau, depth = dip_profile(s)
    assert depth == pytest.approx(10.0) and tau == pytest.approx(0.04)
    c = quintic(0.0, -500.0, 0.0, -depth, 0.0, 0.0, tau)
    u = np.linspace(0, tau, 400)
    v = np.polyval(np.polyder(c[::-1]), u)
    assert v.max() <= 1e-9                      # monotone press
    assert np.polyval(c[::-1], tau) == pytest.approx(-10.0)
    assert np.polyval(np.polyder(c[::-1], 2), [0.0, tau]) == pytest.approx([0.0, 0.0], abs=1e-6)


def test_key_floor_excludes_only_the_own_key():
    from pianocg_plugins.bone_solver.trajectory import key_arrays, key_floor
    ka = key_arrays()
    kb = __import__("workbench.model", fromlist=["standard_keyboard"]).standard_keyboard()
    c4, d4, cs4 = kb[60], kb[62], kb[61]
    assert key_floor(c4.centre_x, 30.0, *ka, -1, -1) > 1.0            # above the white tops
    assert key_floor(c4.centre_x, 30.0, *ka, 60, -1) < -30.0         # own key: no floor
    assert key_floor(d4.centre_x, 30.0, *ka, 60, -1) > 1.0           # the neighbour still counts
    assert key_floor(cs4.centre_x, 100.0, *ka, -1, -1) > 12.0        # over the black keys
    assert key_floor(cs4.centre_x, 100.0, *ka, 61, -1) < -30.0


def test_chord_span_is_reported_against_the_hand():
    from pianocg_plugins.bone_solver.keyframes import max_span
    small, large = build_arm("L", "small"), build_arm("L", "large")
    assert 150.0 < max_span(small, 0, 4) < max_span(large, 0, 4) < 260.0   # ~ a ninth to a tenth
    assert max_span(large, 1, 2) < max_span(large, 0, 4)


def test_fingering_must_match_the_score():
    score, fing = _short()
    wrong = list(fing.notes)
    wrong[3] = replace(wrong[3], pitch=wrong[3].pitch + 1)
    with pytest.raises(InputError, match="fingering note 4"):
        animate(score, Fingering(wrong, source="f.txt"))
    with pytest.raises(InputError, match="notes but the score"):
        animate(score, Fingering(list(fing.notes)[:-1], source="f.txt"))


def test_unreachable_keystroke_is_reported_and_rest_played():
    score, fing = _short(10)
    notes = list(score.notes)
    bad = Note(pitch=24, hand=0, position=0.25 * 4, duration=0.25, velocity=80, id=999)
    s2 = Score(group_events(notes + [bad]), tempo_bpm=score.tempo_bpm)
    fn = []
    from workbench.model import FingeredNote
    for e in s2.events:
        for n in sorted(e.notes, key=lambda n: (n.pitch, n.hand)):
            if n.id == 999:
                fn.append(FingeredNote(len(fn), 0, 0, 24, "C1", 80, 64, 0, 5, "5", e.index))
            else:
                src = next(f for f in fing.notes if f.pitch == n.pitch and f.event == e.index)
                fn.append(replace(src, id=len(fn), event=e.index))
    from pianocg_plugins.bone_solver import BoneSolver
    from workbench.stages import Progress, make_params

    res = BoneSolver().run({"score": s2, "fingering": Fingering(fn)},
                           make_params(BoneSolver.Params), Progress())
    un = [p for p in res.problems if p.kind == "unreachable"]
    assert len(un) == 1 and "MIDI 24" in un[0].message
    rows = [r for r in res.report["keystrokes"] if not r.get("unreachable")]
    assert len(rows) == len(res.report["keystrokes"]) - 1
    assert max(r["error_mm"] for r in rows) <= 2.0


def test_unison_is_one_keystroke():
    """Two notes of one event on one key (two voices in unison; both hands' staves on the
    same note) are played as one keystroke: none is unreachable, the key is struck once,
    as loud as the louder and held as long as the longer note, and the merged note's
    report row is its keystroke's."""
    from workbench.model import FingeredNote

    score, fing = _short(10)
    notes = list(score.notes)
    ev = {e.index: e for e in score.events}
    rh4 = next(n for n in ev[4].notes if n.hand == 0)
    rh6 = next(n for n in ev[6].notes if n.hand == 0)
    extra = [Note(pitch=rh4.pitch, hand=0, position=rh4.position, duration=0.75, velocity=110,
                  id=900),
             Note(pitch=rh6.pitch, hand=1, position=rh6.position, duration=0.25, velocity=80,
                  id=901)]
    s2 = Score(group_events(notes + extra), tempo_bpm=score.tempo_bpm)
    fn = []
    for e in s2.events:
        for n in sorted(e.notes, key=lambda n: (n.pitch, n.hand)):
            src = next(f for f in fing.notes if f.pitch == n.pitch and f.event == e.index)
            if n.id == 901:             # the left hand's thumb on the right hand's note
                src = replace(src, channel=1, finger=-1, finger_text="-1")
            fn.append(replace(src, id=len(fn), event=e.index))
    anim = animate(s2, Fingering(fn))
    assert not anim.unreachable
    dup = [s for s in anim.strikes if s.unison_of >= 0]
    assert len(dup) == 2
    by_note = {s.note: s for s in anim.strikes}
    for d in dup:
        p = by_note[d.unison_of]
        assert p.unison_of < 0 and p.midi == d.midi and p.hand == 0
        assert (d.hand, d.finger, d.time_s, d.release_s) == (p.hand, p.finger, p.time_s,
                                                             p.release_s)
    # the louder and the longer of the two notes on event 4's key
    p4 = next(s for s in anim.strikes if s.midi == rh4.pitch and s.unison_of < 0
              and s.event == dup[0].event)
    assert p4.velocity == 110 and p4.off_s - p4.time_s == pytest.approx(0.75 * 60.0 / 120.0)
    rows = summary(anim)["keystrokes"]
    assert len(rows) == len(anim.strikes) and not any(r.get("unreachable") for r in rows)
    assert max(r["error_mm"] for r in rows) <= 2.0
    for d in dup:
        a, b = (next(r for r in rows if r.get("note") == k) for k in (d.note, d.unison_of))
        assert a["tip_mm"] == b["tip_mm"] and a["unison_of_note"] == d.unison_of


def test_animate_command(tmp_path):
    from workbench.cli import main

    score, fing = scale_arpeggio_exercise()
    # a PIG file is also a score (with note times); give the same file as fingering
    pig = tmp_path / "ex.txt"
    write_pig(pig, fing)
    out, mk, rp = tmp_path / "a.bvh", tmp_path / "m.c3d", tmp_path / "r.json"
    rc = main(["animate", str(pig), "--fingering", str(pig), "-o", str(out), "--markers", str(mk),
               "--report", str(rp)])
    assert rc == 0
    rep = json.loads(rp.read_text())
    assert {"keystrokes", "joint_limit_violations", "solve_s", "compile_s", "music_s"} <= set(rep)
    assert rep["compile_s"] >= 0.0 and rep["solve_s"] > 0.0
    assert rep["parallel"] in ("process", "thread", "none")
    assert set(rep["hand_cpu_s"]) == {"right", "left"}
    k = rep["keystrokes"][0]
    assert {"time_s", "midi", "finger", "hand", "target_mm", "tip_mm", "error_mm", "speed_m_s",
            "target_speed_m_s"} <= set(k)
    m = read_bvh(out)
    assert "R_Index_MCP" in m.skeleton.names and m.n_frames == rep["frames"]
    cap = read_c3d(mk)
    assert "R_INDEX_NAIL" in cap.names and any(n.startswith("KEY_") for n in cap.names)
    # bad input: one line, status 2, nothing written over the input
    bad = tmp_path / "bad.txt"
    bad.write_text("//Version: PianoFingering_v170101\n0\t0.0\t0.1\tC4\t64\t64\t0\t1\n")
    before = pig.read_bytes()
    assert main(["animate", str(pig), "--fingering", str(bad), "-o", str(out)]) == 2
    assert main(["animate", str(pig), "--fingering", str(pig), "-o", str(pig)]) == 2
    assert pig.read_bytes() == before


def test_warmup_command(capsys):
    """`pianocg warmup` makes every kernel ready (compiled, or loaded from numba's cache)
    and says how many; afterwards a solve in this process compiles nothing first."""
    import re

    from workbench.cli import main

    from pianocg_plugins.bone_solver.warmup import warm_kernels

    assert main(["warmup"]) == 0
    m = re.search(r"warmup: (\d+) bone-solver kernels", capsys.readouterr().out)
    assert m and int(m.group(1)) >= 20
    assert warm_kernels() == 0.0


def _three_finger_melody():
    """Right hand C4-D4-E4-D4 with fingers 1-2-3, quarter notes at 100 bpm for 4 bars: the
    ring and little fingers never play."""
    from workbench.model import FingeredNote
    from workbench.io.pig import midi_to_spelled

    pitches = [60, 62, 64, 62] * 4
    fingers = {60: 1, 62: 2, 64: 3}
    notes = [Note(pitch=p, hand=0, staff=1, position=float(i), duration=1.0, velocity=64,
                  time_s=0.3 + 0.6 * i, duration_s=0.5, id=i) for i, p in enumerate(pitches)]
    score = Score(group_events(notes), tempo_bpm=100.0)
    fn = [FingeredNote(i, n.time_s, n.time_s + 0.5, n.pitch, midi_to_spelled(n.pitch), 64, 64,
                       0, fingers[n.pitch], str(fingers[n.pitch]), e.index)
          for i, (e, n) in enumerate((e, n) for e in score.events for n in e.notes)]
    return score, Fingering(fn, source="melody")


def test_free_fingers_relax():
    """Fingers away from their keystrokes are drawn toward the relaxed posture (the load's
    posture term), staying out of the keys: the unused ring and little fingers' posture
    load is below that of linear interpolation of the same keyframes and below the same
    solve without relaxation; the playing fingers still strike on target."""
    from pianocg_plugins.bone_solver import trajectory
    from pianocg_plugins.bone_solver.evaluate import linear_baseline, penetration

    score, fing = _three_finger_melody()

    def posture(anim, qfun=None):
        hs = anim.hands[0]
        q = qfun(0, anim.times) if qfun else anim.q[0]
        qi = np.concatenate([hs.arm.finger_all_q[3], hs.arm.finger_all_q[4]])
        return float(np.sum(((q[:, qi] - hs.arm.relaxed[qi]) / hs.arm.posture_scale[qi]) ** 2))

    anim = animate(score, fing)
    saved = trajectory.RELAX_ALPHA, trajectory.SMOOTH_RELAX_W
    try:
        trajectory.RELAX_ALPHA, trajectory.SMOOTH_RELAX_W = 0.0, 0.0
        plain = animate(score, fing)
    finally:
        trajectory.RELAX_ALPHA, trajectory.SMOOTH_RELAX_W = saved
    ours = posture(anim)
    assert ours < 0.8 * posture(plain)
    assert ours < posture(anim, linear_baseline(anim))
    rep = summary(anim)
    assert max(r["error_mm"] for r in rep["keystrokes"]) <= 2.0
    assert penetration(anim)["events"] <= penetration(plain)["events"]


def test_repair_strengthens_clearance_only_away_from_strikes(exercise):
    """The verify-and-repair pass of `smooth_hand` raises a finger's segment clearance
    weight only between 1 and REPAIR_MAX, and never at a strike of that hand."""
    from pianocg_plugins.bone_solver import trajectory as tr
    anim, _ = exercise
    seen = False
    for hs in anim.hands.values():
        if hs.traj is None or hs.traj.boost is None:
            continue
        t, b = hs.traj.boost
        assert b.shape == (len(t), 5)
        assert b.min() >= 1.0 - 1e-9 and b.max() <= tr.REPAIR_MAX + 1e-6
        seen |= bool(b.max() > 1.0 + 1e-6)
        strikes = [e.strike.time_s for es in hs.traj.engagements.values() for e in es]
        near = np.min(np.abs(t[:, None] - np.array(strikes)[None]), axis=1) <= tr.REPAIR_STRIKE_S
        assert np.allclose(b[near], 1.0)
    assert seen          # the exercise has windows the IK alone left inside a key


def test_repair_leaves_fewer_points_inside_keys(exercise, monkeypatch):
    """With the repair rounds off, the same exercise has at least as many samples with a
    finger point inside a key it does not play."""
    from pianocg_plugins.bone_solver import trajectory as tr
    from pianocg_plugins.bone_solver.evaluate import penetration
    anim, rep = exercise
    monkeypatch.setattr(tr, "REPAIR_ROUNDS", 0)
    score, fing = scale_arpeggio_exercise()
    plain = penetration(animate(score, fing))
    assert rep["penetration"]["samples"] <= plain["samples"]
    assert rep["penetration"]["max_mm"] <= plain["max_mm"] + 1e-9


def test_nudge_lifts_fingers_out_of_keys_after_the_smoothing(monkeypatch):
    """Without the smoother's last step (`_nudge_out`: a C2 lift of a finger still inside a
    key by its own joints), the exercise solved without what keeps fingers out of keys
    before it (no verify-and-repair rounds, `REPAIR_ROUNDS` 0, and a playing finger's
    segment floor soft, `SEG_W_CONTACT` 1: the full solver leaves the nudge nothing to
    do there) has points deeper inside keys than the nudge's SMOOTH_NUDGE_TOL_MM; with it,
    fewer such events, fewer samples, none deeper, and the motion no jerkier than a tenth
    more."""
    from pianocg_plugins.bone_solver import trajectory as tr
    from pianocg_plugins.bone_solver.evaluate import load_and_jerk, penetration
    monkeypatch.setattr(tr, "REPAIR_ROUNDS", 0)
    monkeypatch.setattr(tr, "SEG_W_CONTACT", 1.0)
    score, fing = scale_arpeggio_exercise()
    anim = animate(score, fing)
    ours = penetration(anim, tol_mm=tr.SMOOTH_NUDGE_TOL_MM)
    monkeypatch.setattr(tr, "SMOOTH_NUDGE_ROUNDS", 0)
    plain_anim = animate(score, fing)
    plain = penetration(plain_anim, tol_mm=tr.SMOOTH_NUDGE_TOL_MM)
    assert plain["events"] > 0
    assert ours["events"] < plain["events"]
    assert ours["samples"] < plain["samples"]
    assert ours["max_mm"] <= plain["max_mm"] + 1e-9
    assert load_and_jerk(anim)["jerk"] <= 1.1 * load_and_jerk(plain_anim)["jerk"]


def test_stretched_chord_is_reached_with_fingers_clear_of_the_keys():
    """The Maple Leaf Rag's stretched right-hand chord B-flat3-D4-F4-B-flat4 (1-2-3-5),
    and C-D-F-B-flat, after keyframes that leave the hand in other poses: each is reached
    (its keyframe tips on their keys, no finger segment inside a key behind), its strike
    points still on their own keys within the allowed parts, the joints within range.
    (The warm start alone left these chords 1.2-2 mm off, and one out of reach.)"""
    from threadpoolctl import threadpool_limits

    from pianocg_plugins.bone_solver import keyframes as K

    kb = standard_keyboard()
    arm = build_arm("R", "medium")
    kin = Kinematics(arm)
    surf = K.KeyboardSurface()
    bb, cd = ((1, 70), (2, 74), (3, 77), (5, 82)), ((1, 72), (2, 74), (3, 77), (5, 82))
    for before in ([((1, 72), (2, 74), (4, 77))], [cd], [((1, 70), (5, 82))]):
        strikes = []
        for j, chord in enumerate(before + [bb, cd, bb]):
            for f, m in chord:
                t = 0.5 + 0.4 * j
                strikes.append(K.Strike(note=len(strikes), event=j, hand=0, finger=f, midi=m,
                                        time_s=t, off_s=t + 0.2, velocity=70, speed_m_s=0.5,
                                        target=kb[m].strike_point(), release_s=t + 0.2))
        frames, _ = K.group_keyframes(strikes, 0)
        with threadpool_limits(1):   # (as the pipeline: L-BFGS-B is slow with a BLAS pool)
            assert not K.solve_keyframes(arm, kin, frames, K.IKSettings())
        for kf in frames[len(before):]:
            assert len(kf.strikes) == 4 and max(kf.error_mm.values()) <= 0.8
            assert K._seg_violation_mm(arm, kin, kf, kf.q, surf) <= 0.5
            assert np.all(kf.q >= arm.lo - 1e-9) and np.all(kf.q <= arm.hi + 1e-9)
            for s in kf.strikes.values():
                k = kb[s.midi]
                assert kb.key_at(s.target[0], s.target[1]).midi == s.midi
                if k.black:
                    assert k.y0 + K.BLACK_FRONT_MM - 1e-9 <= s.target[1] <= 0.5 * (k.y0 + k.y1)
                else:
                    assert s.target[1] <= K.WHITE_BACK_LIMIT_MM
                    assert abs(s.target[0] - k.centre_x) <= K.WHITE_SQUEEZE_MM + 1e-9


def _strike_segments_below_tops(settings):
    """The exercise's keyframes solved with `settings`: how many striking or holding
    fingers (2-5) have their DIP or distal middle below the top of the key under it."""
    from threadpoolctl import threadpool_limits

    from pianocg_plugins.bone_solver import keyframes as K

    score, fing = scale_arpeggio_exercise()
    strikes = K.strikes_from(score, fing)
    K.plan_releases(strikes)
    surf = K.KeyboardSurface()
    low = 0
    for hand, side in ((0, "R"), (1, "L")):
        arm = build_arm(side, "medium")
        kin = Kinematics(arm)
        frames, _ = K.group_keyframes(strikes, hand)
        with threadpool_limits(1):
            assert not K.solve_keyframes(arm, kin, frames, settings)
        for kf in frames:
            assert max(kf.error_mm.values()) <= 1.0
            P = kin.fk(kf.q[None])[0][0]
            for f in set(kf.strikes) | set(kf.holds):
                if f == 0:
                    continue
                tip = arm.tips[f]
                dip = arm.parents[tip]
                for p in (P[dip], 0.5 * (P[dip] + P[tip])):
                    top = surface_z(p[0], p[1], *surf.args(), 1.0)
                    if top > -20.0 and p[1] > 0.0 and p[2] < top:
                        low += 1
                        break
    return low


def test_strike_seg_settings_keep_the_dip_above_the_keys():
    """With `STRIKE_SEG` the keyframes hold the striking (and holding) fingers' DIP and
    distal middle above the key tops, also where the contact is stiffened (`seg_stiff`),
    the keystrokes still on their keys. (With the default segment term, 1 per mm² against
    a stiffened contact of 100, the exercise has left-hand strikes with the DIP below the
    key tops.)"""
    from pianocg_plugins.bone_solver.keyframes import STRIKE_SEG, IKSettings

    assert _strike_segments_below_tops(IKSettings(**STRIKE_SEG)) == 0
    assert _strike_segments_below_tops(IKSettings()) > 0


def test_arch_terms_gradient():
    """The striking fingers' arch and across-the-key terms (`_arch_terms`) have an exact
    gradient."""
    from pianocg_plugins.bone_solver.kinematics import _arch_terms

    arm = build_arm("L")
    kin = Kinematics(arm)
    args = kin.objective_args()[:10]
    rng = np.random.default_rng(1)
    q = np.clip(arm.relaxed + rng.normal(0, 0.3, arm.n_q), arm.lo, arm.hi)
    P = kin.fk(q[None])[0][0]
    xd = P[arm.parents[arm.tips], 0]
    xlo = np.array([0.0, xd[1] + 5, xd[2] - 50, xd[3] + 3, xd[4] - 3])  # DIPs outside
    xhi = xlo + 3.0
    w = np.array([0.0, 1.0, 1.0, 1.0, 1.0])

    def F(x):
        return _arch_terms(x, *args, w, 30.0, xlo, xhi, 2.0, False)[:2]

    f, g = F(q)
    assert f > 0.0
    num = np.array([(F(q + 1e-6 * e)[0] - F(q - 1e-6 * e)[0]) / 2e-6 for e in np.eye(arm.n_q)])
    np.testing.assert_allclose(g, num, rtol=1e-5, atol=1e-6 * np.abs(g).max())


def test_strike_pose_at_risk_is_solved_again_arched_over_its_key():
    """A left-hand middle finger striking C4 with the thumb on G4 (the opening of K.545's
    left hand): the plain keyframe solve leaves the middle finger's DIP beside its key over
    D4, low (`_strike_risk`: the key's travel takes it into D4); `_arch_fix` solves it
    again with the DIP over its own key, the keystrokes still on their keys."""
    from pianocg_plugins.bone_solver import keyframes as K

    kb = standard_keyboard()
    arm = build_arm("L")
    kin = Kinematics(arm)

    def solve(st):
        strikes = [K.Strike(i, i, 1, f, m, 1.0, 1.1, 64, 0.5, kb[m].strike_point(), 0.5)
                   for i, (f, m) in enumerate(((3, 60), (1, 67)))]
        K.plan_releases(strikes)
        frames, _ = K.group_keyframes(strikes, 1)
        K.solve_keyframes(arm, kin, frames, st)
        return frames[0]

    plain = solve(K.IKSettings(fix_w_arch=0.0, fix_w_lat=0.0))
    assert K._strike_risk(arm, kin, plain, plain.q, K.IKSettings())
    kf = solve(K.IKSettings())
    assert not K._strike_risk(arm, kin, kf, kf.q, K.IKSettings())
    assert max(kf.error_mm.values()) <= K.IKSettings().fix_err_mm
    P = kin.fk(kf.q[None])[0][0]
    dip = P[arm.parents[arm.tips[2]]]
    assert kb[60].x0 - 0.5 <= dip[0] <= kb[60].x1 + 0.5


def test_strike_pose_with_a_pip_low_over_a_black_key_is_solved_again():
    """A right-hand chord D#4-F4-A4 struck with 2-3-5: the plain keyframe solve leaves a
    striking finger's PIP low over a black key beside its own (`_segment_sink_mm`: under
    `fix_seg_mm` above its top, where the hand IK cannot lift it off without taking the
    tip off its key), with no `_arch_risk` (so only the segment test can call the fix).
    `_arch_fix` solves it again: every striking finger's PIP at least `fix_seg_mm` above
    the black keys beside, the keystrokes still on their keys."""
    from pianocg_plugins.bone_solver import keyframes as K

    kb = standard_keyboard()
    arm = build_arm("R")
    kin = Kinematics(arm)

    def solve(st):
        strikes = [K.Strike(i, 0, 0, f, m, 1.0, 1.3, 64, 0.7, kb[m].strike_point())
                   for i, (f, m) in enumerate(((2, 63), (3, 65), (5, 69)))]
        K.plan_releases(strikes)
        frames, _ = K.group_keyframes(strikes, 0)
        K.solve_keyframes(arm, kin, frames, st)
        return frames[0]

    st = K.IKSettings()
    plain = solve(K.IKSettings(fix_w_arch=0.0, fix_w_lat=0.0))
    assert not K._arch_risk(arm, kin, plain, plain.q, st)
    assert K._segment_sink_mm(arm, kin, plain, plain.q, st) > 0.5
    kf = solve(st)
    assert K._segment_sink_mm(arm, kin, kf, kf.q, st) == 0.0
    assert not K._strike_risk(arm, kin, kf, kf.q, st)
    assert max(kf.error_mm.values()) <= st.fix_err_mm


def test_nudge_step_leaves_out_a_joint_at_its_limit():
    """The nudge's step (`_nudge_step`) does not push a joint past its range: a joint at
    its limit whose depth gradient asks for more (the little finger's spread at its limit
    in a leap over a black key) is left out and the others lift the point — before, the
    whole step went into the clamped joint and the finger stayed in the key."""
    from pianocg_plugins.bone_solver import trajectory as tr
    g = np.array([-30.0, 10.0, -2.0])            # mm of depth per rad of each joint
    lo, hi = np.array([-0.6, -0.8, 0.0]), np.array([0.175, 1.6, 1.7])
    q = np.array([0.175, 0.5, 0.8])              # the first joint at its upper limit
    step = tr._nudge_step(g, 2.0, q, lo, hi)
    assert step[0] == 0.0
    assert step[1] < 0.0 and step[2] > 0.0       # the others lift (depth falls)
    assert np.all(q + step <= hi + 1e-12) and np.all(q + step >= lo - 1e-12)
    lin = 2.0 + g @ step
    assert lin < 2.0 - 0.1                       # the point comes up
    free = tr._nudge_step(g, 2.0, np.array([0.0, 0.5, 0.8]), lo, hi)
    assert free[0] > 0.0                         # away from the limit it takes its share
    assert tr._nudge_step(np.array([-30.0, 0.0, 0.0]), 2.0, q, lo, hi) is None


def test_smoothing_checks_the_motion_that_is_played(exercise):
    """`smooth_hand` checks (and repairs) the base with the joints outside the IK clamped
    to their ranges (`_clamp_base`) — exactly the motion `q` gives."""
    from pianocg_plugins.bone_solver import trajectory as tr
    anim, _ = exercise
    for hs in anim.hands.values():
        traj = hs.traj
        if traj is None or traj.smooth is None:
            continue
        sp, col = traj.smooth
        t = anim.times[::7]
        ik = col >= 0
        qb = tr._clamp_base(traj, traj.base(t), col)
        want = qb.copy()
        want[:, ik] = np.clip(qb[:, ik] + sp(t), traj.arm.lo[ik], traj.arm.hi[ik])
        assert np.allclose(traj.q(t), want, atol=1e-12)


def test_hand_ik_holds_a_striking_dip_out_of_the_next_key(monkeypatch):
    """The left hand's middle finger on C4 with the thumb on G4, struck again and again
    (then 5-2 on G3-E4), its keyframes solved without `_arch_fix` (their DIP beside C4,
    low over D4: see the test above). While the finger plays C4 the hand IK weighs its
    segment floor as firmly as the contact (SEG_W_CONTACT = IK_CONTACT): as the key goes
    down the DIP stays out of D4 (at 1 it sank into it with the tip)."""
    import functools

    from workbench.io.pig import midi_to_spelled
    from workbench.model import FingeredNote

    from pianocg_plugins.bone_solver import keyframes as K
    from pianocg_plugins.bone_solver import pipeline as pl
    from pianocg_plugins.bone_solver import trajectory as tr

    pattern = [((60, 67), (3, 1)), ((55, 64), (5, 2))] * 3
    notes, fn = [], []
    for i, (pitches, _) in enumerate(pattern):
        for p in pitches:
            notes.append(Note(pitch=p, hand=1, staff=2, position=0.5 * i, duration=0.45,
                              velocity=70, time_s=0.2 + i / 3.0, duration_s=0.28, id=len(notes)))
    score = Score(group_events(notes), tempo_bpm=90.0)
    for e in score.events:
        for n in sorted(e.notes, key=lambda n: n.pitch):
            f = dict(zip(*pattern[e.index]))[n.pitch]
            fn.append(FingeredNote(len(fn), n.time_s, n.time_s + 0.28, n.pitch,
                                   midi_to_spelled(n.pitch), 70, 64, 1, -f, str(-f), e.index))
    fing = Fingering(fn, source="test")
    monkeypatch.setattr(pl, "IKSettings",
                        functools.partial(K.IKSettings, fix_w_arch=0.0, fix_w_lat=0.0))

    def dip_depth():
        traj = animate(score, fing).hands[1].traj
        t = np.arange(0.0, 2.2, 0.002)
        eng = traj.engaged(2, t)
        on = eng >= 0
        assert set(eng[on]) == {60}
        P = traj.kin.points(np.clip(traj.q_ik(t[on]), traj.arm.lo, traj.arm.hi))
        dip = np.ascontiguousarray(tr.finger_points(traj.arm, P, 2)["dip"])
        ex = np.stack([eng[on], -np.ones(on.sum(), dtype=np.int64)], axis=1)
        return float(tr.seg_depths(dip, ex, *tr.key_arrays(), tr.white_midis()).max())

    assert tr.SEG_W_CONTACT == tr.IK_CONTACT
    firm = dip_depth()
    monkeypatch.setattr(tr, "SEG_W_CONTACT", 1.0)
    soft = dip_depth()
    # the firm floor keeps the DIP out of D4 (within half a millimetre of its top), at
    # least half a millimetre further out than the contact-soft floor lets it sink
    assert firm < 0.5 and soft > firm + 0.5, (firm, soft)


def test_nudge_sees_a_black_keys_front_face_and_the_whole_bump():
    """The nudge (`_nudge_out`) measures a finger point at a black key by its distance to
    the key box's nearest face (`_Repair.face_depths`): continuous as a DIP passes the
    front face below the top (the height under it jumps there, which a finite-difference
    gradient cannot see), > 0 exactly where the point is inside; and its step
    (`_nudge_step` with rows) puts every moment of the bump out, where the step of the
    deepest moment alone takes another into the key."""
    from pianocg_plugins.bone_solver import trajectory as tr
    ka = (*tr.key_arrays(), tr.white_midis())
    kx0, kx1, ky0, ktop, kblack, _ = ka
    b = 78 - 21
    assert kblack[b]
    rep = tr._Repair.__new__(tr._Repair)
    rep.ka = ka
    y = np.arange(ky0[b] - 10.0, ky0[b] + 5.0, 0.05)
    pts = np.stack([np.full(len(y), 0.5 * (kx0[b] + kx1[b])), y,
                    np.full(len(y), ktop[b] - 6.0)], axis=1)
    own = np.full((len(y), 2), -1, dtype=np.int64)
    height = tr.seg_depths(np.ascontiguousarray(pts), own, *ka)   # (the repair's test)
    face = rep.face_depths([pts], own)
    assert np.max(np.abs(np.diff(height))) > 5.0          # the height under it jumps
    assert np.max(np.abs(np.diff(face))) < 0.051          # the distance to the face does not
    inside = height > 0.0                                 # (in the grown box, under the black top)
    assert np.array_equal(face > 0, inside)
    assert np.allclose(face[inside], np.minimum(y[inside] - (ky0[b] - tr.SEG_GROW_MM), 6.0))
    # two moments of a bump: the deepest (1 mm in) and one 1 mm out that the deepest's own
    # step would push 0.6 mm in
    g = np.array([[1.0, -10.0], [-10.0, 10.0]])
    d = np.array([1.0, -1.0])
    q, lo, hi = np.zeros(2), np.full(2, -1.0), np.full(2, 1.0)
    one = tr._nudge_step(g[0], d[0], q, lo, hi)
    assert d[1] + g[1] @ one > 0.0
    both = tr._nudge_step(g, d, q, lo, hi, np.ones(2))
    assert np.all(d + g @ both <= -tr.SMOOTH_NUDGE_MARGIN_MM + 1e-3)
    # the tip kept (its Jacobian rows): the point still comes out, the tip stays
    tip = np.array([[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    kept = tr._nudge_step(g[0], d[0], q, lo, hi, None, tip)
    assert abs(tip[0] @ kept) <= tr.SMOOTH_NUDGE_TIP_MM + 1e-3
    assert d[0] + g[0] @ kept <= -tr.SMOOTH_NUDGE_MARGIN_MM + 1e-3


def test_finger_depths_is_the_deepest_of_the_four_segment_points():
    """The repair's one-pass depth test (`finger_depths`) gives exactly the deepest of
    `seg_depths` over the finger's four points (`finger_points`), its own keys open,
    wherever a point is inside a key (a finger above every key top: clear, −1e3)."""
    from pianocg_plugins.bone_solver import trajectory as tr
    from pianocg_plugins.bone_solver.anatomy import build_arm

    arm = build_arm("R", "medium")
    ka = (*tr.key_arrays(), tr.white_midis())
    rng = np.random.default_rng(5)
    n, J = 4000, len(arm.parents)
    P = np.stack([rng.uniform(500.0, 800.0, (n, J)), rng.uniform(-5.0, 155.0, (n, J)),
                  rng.uniform(-12.0, 30.0, (n, J))], axis=2)
    own = np.stack([rng.integers(55, 80, n), np.full(n, -1)], axis=1).astype(np.int64)
    for f in range(5):
        pts = tr.finger_points(arm, P, f)
        ref = np.max([tr.seg_depths(np.ascontiguousarray(pts[k]), own, *ka)
                      for k in tr.SEGMENT_POINTS], axis=0)
        tip = int(arm.tips[f])
        dip = int(arm.parents[tip])
        got = tr.finger_depths(P, tip, dip, int(arm.parents[dip]), own, *ka)
        assert np.array_equal(np.maximum(got, 0.0), np.maximum(ref, 0.0))
        # (the distal middle lies between the tip and the DIP: never lower than both)
        high = P[:, [tip, dip, int(arm.parents[dip])], 2].min(axis=1) >= ka[3].max()
        assert high.any() and np.all(got[high] == -1e3)
        assert (got > 0).any()
