"""The optical capture simulator: occlusion follows the geometry, faults follow their
parameters, the exports and the truth agree, and the marker-set model is sound."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.io import read_c3d, read_markerset, write_markerset
from workbench.model import Capture, Motion, Skeleton, standard_keyboard
from workbench.synth.cameras import Capsules, piano_boxes, ring_rig, visibility
from workbench.synth.capture import (SimParams, build_markerset, capsules_from_motion,
                                     default_segment, simulate_capture, write_capture_files)
from workbench.synth.faults import runs

FINGERS = ("INDEX", "MIDDLE", "RING", "LITTLE")
# right hand, palm down, fingers along +y: MCP offsets from the wrist, phalanx lengths, radii
MCP_BASE = {"INDEX": (-24.0, 86.0, 0.0), "MIDDLE": (-4.0, 89.0, 0.0),
            "RING": (15.0, 84.0, 0.0), "LITTLE": (32.0, 76.0, 0.0)}
LENGTHS = {"INDEX": (44, 26, 21), "MIDDLE": (48, 29, 22), "RING": (45, 28, 21),
           "LITTLE": (36, 21, 19)}
RADII = (9.0, 8.0, 7.0)
NO_FAULTS = dict(burst_marker_share=0.0, camera_loss_per_s=0.0, frame_drop_per_s=0.0,
                 falloff_count=0, ghost_per_s=0.0, swap_per_min=0.0)


def _dir(phi):
    return np.stack([np.zeros_like(phi), np.cos(phi), -np.sin(phi)], axis=-1)


def _dorsal(phi):
    return np.stack([np.zeros_like(phi), np.sin(phi), np.cos(phi)], axis=-1)


def make_hand(wrist: np.ndarray, flex: dict[str, np.ndarray], thumb_curl: np.ndarray,
              keys: dict[int, np.ndarray] | None = None):
    """A right hand as markers (common names) and bone capsules, per frame.

    `wrist` frames × 3; `flex[finger]` frames × 3 joint flexions (MCP, PIP, DIP, rad);
    `thumb_curl` frames (0 = out, 1 = under the palm); `keys` midi -> frames key dip (mm)."""
    n = len(wrist)
    mk: dict[str, np.ndarray] = {}
    caps_a, caps_b, radii, cnames = [], [], [], []

    def cap(name, a, b, r):
        caps_a.append(a)
        caps_b.append(b)
        radii.append(r)
        cnames.append(name)

    for f in FINGERS:
        m = wrist + np.array(MCP_BASE[f])
        th = flex[f]
        phi = np.cumsum(th, axis=1)
        l1, l2, l3 = LENGTHS[f]
        pip = m + l1 * _dir(phi[:, 0])
        dip = pip + l2 * _dir(phi[:, 1])
        tip = dip + l3 * _dir(phi[:, 2])
        cap(f"R_{f}_META", wrist + np.array([MCP_BASE[f][0] * 0.4, 10.0, 0.0]), m, 10.0)
        cap(f"R_{f}_PROX", m, pip, RADII[0])
        cap(f"R_{f}_MID", pip, dip, RADII[1])
        cap(f"R_{f}_DIST", dip, tip, RADII[2])
        mk[f"R_{f}_MCP"] = m + np.array([0, 0, 12.0])
        mk[f"R_{f}_PIP"] = pip + (RADII[0] + 2) * _dorsal(phi[:, 0])
        mk[f"R_{f}_DIP"] = dip + (RADII[1] + 2) * _dorsal(phi[:, 1])
        mk[f"R_{f}_NAIL"] = tip - 6 * _dir(phi[:, 2]) + (RADII[2] + 1.5) * _dorsal(phi[:, 2])
    # thumb: from the carpus, swinging from out-and-forward to under the palm
    c = wrist + np.array([-22.0, 20.0, -8.0])
    u_out = np.array([-0.55, 0.78, -0.30])
    u_in = np.array([0.80, 0.45, -0.40])
    s = thumb_curl[:, None]
    u = (1 - s) * u_out + s * u_in
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    tm = c + 42 * u_out
    t1 = tm + 32 * u
    t2 = t1 + 26 * u
    up = np.array([0, 0, 1.0])
    cap("R_THUMB_META", c, tm, 11.0)
    cap("R_THUMB_PROX", tm, t1, 9.0)
    cap("R_THUMB_DIST", t1, t2, 8.0)
    mk["R_THUMB_CMC"] = c + 14 * up
    mk["R_THUMB_MCP"] = tm + 13 * up
    mk["R_THUMB_IP"] = t1 + 11 * up
    mk["R_THUMB_NAIL"] = t2 - 5 * u + 9.5 * up
    elbow = wrist + np.array([0.0, -250.0, 110.0])
    cap("R_FOREARM", elbow, wrist, 28.0)
    mk["R_WRIST_RAD"] = wrist + np.array([-30.0, 0, 0])
    mk["R_WRIST_ULN"] = wrist + np.array([30.0, 0, 0])
    mk["R_HAND_D1"] = wrist + np.array([-12.0, 40, 14])
    mk["R_HAND_D2"] = wrist + np.array([16.0, 44, 14])
    mk["R_HAND_D3"] = wrist + np.array([0.0, 66, 14])
    mk["R_FOREARM"] = wrist + np.array([0.0, -130, 88])
    mk["R_ELBOW"] = elbow + np.array([0.0, 0, 30])
    kb = standard_keyboard()
    for midi, dip_mm in (keys or {}).items():
        k = kb[midi]
        mk[f"KEY_{midi}"] = np.stack([np.full(n, k.centre_x), np.full(n, 12.0),
                                      k.top_z - dip_mm], axis=1)
    names = list(mk)
    pos = np.stack([mk[k] for k in names], axis=1)
    caps = Capsules(np.stack(caps_a, 1), np.stack(caps_b, 1), np.array(radii), cnames)
    return Capture(pos, names, 120.0), caps


def playing_hand(seconds: float = 60.0, rate: float = 120.0, wrist_y: float = -70.0):
    """A hand moving along the keys with fast finger taps (3–4 Hz) and thumb crossings."""
    n = int(seconds * rate)
    t = np.arange(n) / rate
    wrist = np.stack([600 + 90 * np.sin(2 * np.pi * 0.15 * t), np.full(n, wrist_y),
                      np.full(n, 75.0) + 6 * np.sin(2 * np.pi * 0.5 * t)], axis=1)
    flex = {}
    for i, f in enumerate(FINGERS):
        tap = np.clip(np.sin(2 * np.pi * (3.0 + 0.3 * i) * t + 1.7 * i), 0, None)
        flex[f] = np.stack([0.25 + 0.45 * tap, 0.35 + 0.25 * tap, 0.2 + 0.15 * tap], axis=1)
    curl = 0.5 + 0.5 * np.sin(2 * np.pi * 0.4 * t)
    keys = {60: 10 * (np.sin(2 * np.pi * 2 * t) > 0.6), 64: 10 * (np.sin(2 * np.pi * 2.5 * t) > 0.6)}
    cap, caps = make_hand(wrist, flex, curl, keys)
    return Capture(cap.positions, cap.names, rate), caps


@pytest.fixture(scope="module")
def take():
    truth, caps = playing_hand()
    params = SimParams(seed=3, burst_marker_share=0.3, burst_frame_share=0.05,
                       burst_min_frames=20, burst_max_frames=250, ghost_per_s=2.0,
                       swap_per_min=6.0, falloff_count=2, falloff_mode="mixed",
                       camera_loss_per_s=2.0, frame_drop_per_s=0.1)
    return truth, caps, params, simulate_capture(truth, caps, params)


# --------------------------------------------------------------------------- geometry
def test_sight_line_blocked_by_a_capsule_and_by_the_piano():
    rig = ring_rig((600.0, 75.0, 0.0), n=8)
    pts = np.array([[[600.0, 75.0, 50.0], [600.0, 75.0, 50.0]]])
    # a bar right above the first point, crossing the ray to the camera straight above
    above = ring_rig((600.0, 75.0, 0.0), n=2, heights_mm=(2500.0,), radius_mm=10.0)
    bar = Capsules(np.array([[[500.0, 75.0, 150.0]]]), np.array([[[700.0, 75.0, 150.0]]]), [20.0])
    assert not visibility(pts[:, :1], above, bar).any()
    assert visibility(pts[:, :1], above, None).all()
    # a point on a capsule's axis is not hidden by it; one inside its skin (the bone it
    # sits on) is hidden by it from the far side only
    inside = Capsules(np.array([[[590.0, 75.0, 50.0]]]), np.array([[[610.0, 75.0, 50.0]]]), [5.0])
    assert visibility(pts[:, :1], rig, inside).sum() == visibility(pts[:, :1], rig, None).sum()
    skin = Capsules(np.array([[[590.0, 75.0, 46.0]]]), np.array([[[610.0, 75.0, 46.0]]]), [6.0])
    up = visibility(pts[:, :1], rig, skin)
    assert up.all()  # every camera is above this dorsal marker
    below = ring_rig((600.0, 75.0, 0.0), n=8, heights_mm=(-2000.0,), radius_mm=800.0)
    assert visibility(pts[:, :1], below, None).all()
    assert not visibility(pts[:, :1], below, skin).any()  # its own bone hides it from below
    # a marker in a key well is seen from above but not along the keyboard at key level
    low = np.array([[[600.0, 30.0, -8.0]]])
    flat = ring_rig((600.0, 75.0, 0.0), n=4, heights_mm=(40.0,), radius_mm=2000.0, start_deg=0.0)
    assert visibility(low, ring_rig((600.0, 75.0, 0.0)), None, piano_boxes()).sum() >= 2
    v = visibility(low, flat, None, piano_boxes())[0, 0]
    assert not v[0] and not v[2]  # the cameras at ±x look across the neighbouring keys
    assert visibility(low, flat, None, None)[0, 0].all()


def test_curled_finger_nail_is_hidden_and_flat_finger_nail_is_seen():
    n = 2
    wrist = np.tile([600.0, -60.0, 90.0], (n, 1))
    flat = np.tile([0.15, 0.2, 0.1], (n, 1))
    curled = np.array([[0.15, 0.2, 0.1], [1.55, 1.75, 1.0]])  # frame 1: middle finger curled
    flex = {f: (curled if f == "MIDDLE" else flat) for f in FINGERS}
    truth, caps = make_hand(wrist, flex, np.zeros(n))
    j = truth.index("R_MIDDLE_NAIL")
    tip = truth.positions[1, j]
    assert tip[2] < wrist[0, 2] - 10 and -60 < tip[1] < 40  # under the palm
    rig = ring_rig(np.nanmean(truth.positions.reshape(-1, 3), 0), n=12)
    seen = visibility(truth.positions, rig, caps, piano_boxes())
    assert seen[0, j].sum() >= 8  # flat: almost every camera sees the nail
    assert seen[1, j].sum() < 2   # curled under the palm: not reconstructable
    behind = rig.positions[:, 1] > wrist[0, 1] + 1000  # the far side of the hand
    assert behind.sum() >= 4 and not seen[1, j, behind].any()
    res = simulate_capture(truth, caps, SimParams(**NO_FAULTS))
    assert res.system.present[0, j] and not res.system.present[1, j]
    assert res.causes["occlusion"][1, j]
    assert any(e["kind"] == "occlusion" and e["marker"] == "R_MIDDLE_NAIL" for e in res.faults)


def test_a_hand_above_a_key_marker_hides_it():
    n = 2
    kb = standard_keyboard()
    flex = {f: np.tile([0.15, 0.2, 0.1], (n, 1)) for f in FINGERS}
    x = kb[62].centre_x
    wrist = np.array([[x + 4, -200.0, 60.0], [x + 4, -90.0, 35.0]])  # frame 1: hand over D4
    truth, caps = make_hand(wrist, flex, np.zeros(n), {62: np.array([0.0, 10.0])})
    j = truth.index("KEY_62")
    res = simulate_capture(truth, caps, SimParams(**NO_FAULTS))
    assert res.cameras_seeing[0, j] >= 6
    assert res.cameras_seeing[1, j] < res.cameras_seeing[0, j] - 3


def test_a_marker_with_a_clear_view_is_always_seen():
    truth, caps = playing_hand(seconds=5)
    names = truth.names + ["FREE"]
    free = np.tile([600.0, 400.0, 600.0], (truth.n_frames, 1))[:, None]
    truth2 = Capture(np.concatenate([truth.positions, free], 1), names, truth.rate)
    res = simulate_capture(truth2, caps, SimParams(**NO_FAULTS, piano="none"))
    j = names.index("FREE")
    assert res.system.present[:, j].all()
    assert (res.cameras_seeing[:, j] == res.rig.n).all()
    # raw holds exactly the measured points, each mapped to its marker
    assert (res.raw_source[res.raw.present] == 1).all()
    m = res.raw_map
    ok = m >= 0
    f_idx = np.nonzero(ok)[0]
    d = np.linalg.norm(res.raw.positions[ok] - res.truth.positions[f_idx, m[ok]], axis=1)
    assert d.max() < 5 * 0.5
    assert res.raw.present.sum() == res.system.present.sum()


# --------------------------------------------------------------------------- faults
def test_dropout_bursts_follow_their_parameters(take):
    truth, _, p, res = take
    bursts = res.faults_of("dropout")
    hit = sorted({e["marker"] for e in bursts})
    body = [n for n in truth.names if not n.startswith("KEY_")]
    assert len(hit) == round(p.burst_marker_share * len(body))
    target = round(p.burst_frame_share * truth.n_frames)
    lengths = []
    for name in hit:
        mine = [e for e in bursts if e["marker"] == name]
        assert sum(e["frames"] for e in mine) == target
        mask = np.zeros(truth.n_frames, bool)
        for e in mine:
            mask[e["start"]:e["end"] + 1] = True
        assert len(runs(mask)) == len(mine)
        lengths += [e["frames"] for e in mine]
        # the burst frames really are missing in both exports
        j = truth.index(name)
        assert not res.system.present[mask, j].any()
        assert not (res.raw_map[mask] == j).any()
    assert max(lengths) <= p.burst_max_frames
    assert max(lengths) >= 100  # bursts of up to hundreds of frames
    assert np.median(lengths) >= p.burst_min_frames
    assert res.summary()["longest_gap_frames"] >= max(lengths)


def test_noise_level_matches_per_marker_sigma(take):
    truth, _, p, res = take
    assert (res.sigma_mm >= p.noise_min_mm).all() and (res.sigma_mm <= p.noise_max_mm).all()
    swapped = np.zeros(res.system.present.shape, bool)
    for a, b, s, e in res.swaps:
        swapped[s:e + 1, [a, b]] = True
    for e in res.faults_of("stray_labelled"):
        swapped[e["start"]:e["end"] + 1, truth.index(e["marker"])] = True
    err = res.system.positions - truth.positions
    for j in range(truth.n_markers):
        ok = res.system.present[:, j] & ~swapped[:, j]
        est = err[ok, j].std()
        assert est == pytest.approx(res.sigma_mm[j], rel=0.08), truth.names[j]


def test_swaps_are_real_label_exchanges_between_neighbours(take):
    truth, _, p, res = take
    swaps = res.faults_of("swap")
    assert len(swaps) == round(p.swap_per_min * truth.duration_s / 60)
    # find the swaps back from the exports alone: system label a holds b's true position
    sysp, tp = res.system.positions, truth.positions
    found = 0
    for a, b, s, e in res.swaps:
        assert e - s + 1 >= 1
        d_ab = np.linalg.norm(sysp[s:e + 1, a] - tp[s:e + 1, b], axis=1)
        assert (d_ab < 3).all()
        before = s - 1
        if res.system.present[before, a] and res.system.present[before, b]:
            assert np.linalg.norm(sysp[before, a] - tp[before, a]) < 3
        assert np.linalg.norm(tp[s, a] - tp[s, b]) < p.swap_distance_mm
        found += 1
    assert found == len(swaps)
    no_keys = simulate_capture(truth, take[1], SimParams(seed=3, swap_per_min=30.0,
                                                         swap_key_markers=False))
    assert no_keys.faults_of("swap")
    assert not any(e[k].startswith("KEY_") for e in no_keys.faults_of("swap") for k in "ab")
    # nowhere else does a label sit on another marker's position
    mis = np.zeros(sysp.shape[:2], bool)
    for a, b, s, e in res.swaps:
        mis[s:e + 1, [a, b]] = True
    for e in res.faults_of("stray_labelled"):
        mis[e["start"]:e["end"] + 1, truth.index(e["marker"])] = True
    ok = res.system.present & ~mis
    assert (np.linalg.norm(sysp - tp, axis=2)[ok] < 3).all()


def test_ghosts_follow_their_rate_and_distance(take):
    truth, _, p, res = take
    ghosts = res.faults_of("ghost")
    assert len(ghosts) == round(p.ghost_per_s * truth.duration_s)
    n_pts = sum(min(e["end"], truth.n_frames - 1) - e["start"] + 1 for e in ghosts)
    dropped = {e["start"] for e in res.faults_of("frame_drop")}
    lost = sum(1 for e in ghosts for f in range(e["start"], e["end"] + 1) if f in dropped)
    assert (res.raw_source == 2).sum() == n_pts - lost
    assert all(1 <= e["end"] - e["start"] + 1 <= p.ghost_max_frames for e in ghosts)
    assert all(p.ghost_min_mm <= e["distance_mm"] <= p.ghost_max_mm for e in ghosts)
    g = res.raw_source == 2
    f_idx = np.nonzero(g)[0]
    d = np.linalg.norm(res.raw.positions[g][:, None] - truth.positions[f_idx], axis=2).min(1)
    assert d.max() < p.ghost_max_mm + 10 and np.median(d) > 1.0
    assert (res.raw_map[g] == -1).all()


def test_fall_off_gone_and_stray(take):
    truth, _, p, res = take
    falls = res.faults_of("falloff")
    assert len(falls) == p.falloff_count
    for e in falls:
        j = truth.index(e["marker"])
        assert not (res.raw_map[e["start"]:] == j).any()
        assert res.causes["falloff"][e["start"]:, j].all()
        if e["mode"] == "stray":
            s = res.raw_source == 3
            pts = res.raw.positions[s]
            assert len(pts) > 0
            assert np.linalg.norm(pts[:, :2] - np.array(e["position_mm"][:2]), axis=1).max() < 3
            lab = [x for x in res.faults_of("stray_labelled") if x["marker"] == e["marker"]]
            if lab:  # the system follows the lying marker under the old name
                f = lab[0]["start"]
                assert np.linalg.norm(res.system.positions[f, j] - np.array(e["position_mm"])) < 3
        else:
            assert not res.system.present[e["start"]:, j].any()


def test_a_marker_falling_onto_the_keys_lies_there_as_a_stray():
    truth, caps = playing_hand(seconds=10, wrist_y=-20.0)
    nails = tuple(f"R_{f}_NAIL" for f in FINGERS)
    p = SimParams(seed=8, **{**NO_FAULTS, "falloff_count": 2, "falloff_mode": "stray",
                             "falloff_markers": nails})
    res = simulate_capture(truth, caps, p)
    falls = res.faults_of("falloff")
    assert len(falls) == 2 and all(e["mode"] == "stray" and e["marker"] in nails for e in falls)
    kb = standard_keyboard()
    strays = res.raw_source == 3
    assert not strays[:min(e["start"] for e in falls)].any()
    for e in falls:
        key = kb[e["key"]]
        x, y, z = e["position_mm"]
        assert key.x0 <= x <= key.x1 and key.y0 <= y <= key.y1 and z == pytest.approx(key.top_z + 3)
        near = np.linalg.norm(res.raw.positions - np.array(e["position_mm"]), axis=2) < 3
        after = near[e["start"]:] & strays[e["start"]:]
        assert after.any(axis=1).mean() > 0.5  # mostly seen lying there
        assert (res.raw_map[e["start"]:][after] == -1).all()
        j = truth.index(e["marker"])
        lab = [x for x in res.faults_of("stray_labelled") if x["marker"] == e["marker"]]
        assert len(lab) == 1  # the system follows the lying marker under the old name
        f0, f1 = lab[0]["start"], lab[0]["end"]
        assert f0 == e["start"] and f1 > f0
        assert np.linalg.norm(res.system.positions[f0:f1 + 1, j] - np.array(e["position_mm"]),
                              axis=1).max() < 3
        assert not res.system.present[f1 + 1:, j].any()


def test_bandwidth_losses_and_frame_drops(take):
    truth, _, p, res = take
    drops = res.faults_of("frame_drop")
    assert len(drops) == round(p.frame_drop_per_s * truth.duration_s)
    for e in drops:
        assert not res.raw.present[e["start"]].any()
    assert len(res.faults_of("camera_loss")) == round(p.camera_loss_per_s * truth.duration_s)


def test_raw_slots_are_shuffled_and_map_back_to_the_truth(take):
    truth, _, p, res = take
    ok = res.raw_map >= 0
    f_idx = np.nonzero(ok)[0]
    d = np.linalg.norm(res.raw.positions[ok] - truth.positions[f_idx, res.raw_map[ok]], axis=1)
    assert d.max() < 5 * p.noise_max_mm
    # slot identity means nothing across frames
    first = res.raw_map[:, 0]
    assert len(set(first[first >= 0].tolist())) > 10
    # NaN padding only after the points of a frame; every measured system point is in raw
    pres = res.raw.present
    assert (np.diff(pres.astype(int), axis=1) <= 0).all()
    assert ((res.raw_source == 1).sum(1) <= res.system.present.sum(1)).all()
    # occlusion follows the motion: the thumb passing under the palm loses its cameras
    j = truth.index("R_THUMB_NAIL")
    curl = 0.5 + 0.5 * np.sin(2 * np.pi * 0.4 * truth.times)
    seen = res.cameras_seeing[:, j]
    assert seen[curl > 0.95].mean() < 0.5 * seen[curl < 0.2].mean()
    occl = res.causes["occlusion"][:, j]
    assert occl[curl > 0.95].mean() > 0.1 and not occl[curl < 0.2].any()


def test_deterministic_with_the_seed():
    truth, caps = playing_hand(seconds=4)
    a = simulate_capture(truth, caps, SimParams(seed=1, ghost_per_s=3))
    b = simulate_capture(truth, caps, SimParams(seed=1, ghost_per_s=3))
    c = simulate_capture(truth, caps, SimParams(seed=2, ghost_per_s=3))
    assert np.array_equal(a.raw.positions, b.raw.positions, equal_nan=True)
    assert np.array_equal(a.raw_map, b.raw_map) and a.faults == b.faults
    assert not np.array_equal(a.raw.positions, c.raw.positions, equal_nan=True)


def test_system_fills_short_gaps_itself():
    truth, caps = playing_hand(seconds=6)
    res = simulate_capture(truth, caps, SimParams(seed=4, system_fill_max_frames=6,
                                                  camera_loss_per_s=3, frame_drop_per_s=0.5))
    fills = res.faults_of("system_fill")
    assert fills
    for e in fills:
        j = truth.index(e["marker"])
        assert e["end"] - e["start"] + 1 <= 6
        seg = slice(e["start"], e["end"] + 1)
        assert res.system.filled[seg, j].all() and (res.system.residuals[seg, j] == 0).all()
        assert np.linalg.norm(res.system.positions[seg, j] - truth.positions[seg, j], axis=1).max() < 8


# --------------------------------------------------------------------------- files, model
def test_files_round_trip(tmp_path, take):
    truth, _, p, res = take
    short = simulate_capture(Capture(truth.positions[:600], truth.names, truth.rate),
                             Capsules(take[1].a[:600], take[1].b[:600], take[1].radius),
                             SimParams(seed=5))
    paths = write_capture_files(short, tmp_path)
    raw = read_c3d(paths["raw_capture"])
    assert raw.is_raw and raw.n_frames == 600
    assert np.array_equal(np.isnan(raw.positions), np.isnan(short.raw.positions))
    sysc = read_c3d(paths["system_capture"])
    assert sysc.names == truth.names
    tl = read_c3d(paths["truth_labelled"])
    assert np.allclose(tl.positions, truth.positions[:600], atol=1e-3)
    z = np.load(paths["truth_raw_map"])
    assert z["raw_map"].shape == (600, raw.n_markers) and list(z["names"]) == truth.names
    doc = json.loads(paths["truth_faults"].read_text())
    assert doc["summary"]["frames"] == 600 and doc["faults"] == json.loads(json.dumps(short.faults))


def test_markerset_model(tmp_path):
    truth, _ = playing_hand(seconds=5)
    ms = build_markerset(truth, calibration_frames=(0, 20))
    assert ms.names == truth.names
    assert ms.segment_of("R_INDEX_NAIL") == "R_INDEX_DISTAL"
    assert ms.key_markers == ["KEY_60", "KEY_64"]
    # rigid clusters: the dorsum with the MCP heads (here the wrist does not bend: the
    # forearm's markers are rigid with them too); no marker in two clusters
    assert len(ms.clusters) == 1
    assert {"R_HAND_D1", "R_HAND_D2", "R_HAND_D3", "R_INDEX_MCP", "R_LITTLE_MCP"} <= set(ms.clusters[0])
    assert not {"R_INDEX_PIP", "R_INDEX_NAIL", "R_THUMB_NAIL"} & set(ms.clusters[0])
    for c in ms.clusters:
        for a in c:
            for b in c:
                d = np.linalg.norm(truth.marker(a) - truth.marker(b), axis=1)
                assert d.std() <= 0.5
    pairs = {frozenset((l.a, l.b)) for l in ms.links}
    assert frozenset(("R_HAND_D1", "R_HAND_D2")) in pairs        # rigid hand
    assert frozenset(("R_INDEX_MCP", "R_HAND_D3")) in pairs
    assert frozenset(("R_INDEX_NAIL", "R_HAND_D1")) not in pairs  # across moving joints
    assert not any(l.a.startswith("KEY_") or l.b.startswith("KEY_") for l in ms.links)
    # links along each finger chain, with the range of motion as tolerance
    assert {frozenset(("R_INDEX_NAIL", "R_INDEX_DIP")), frozenset(("R_INDEX_DIP", "R_INDEX_PIP")),
            frozenset(("R_INDEX_PIP", "R_INDEX_MCP")), frozenset(("R_THUMB_NAIL", "R_THUMB_IP")),
            frozenset(("R_INDEX_PIP", "R_MIDDLE_MCP"))} <= pairs
    for l in ms.links:
        d = np.linalg.norm(truth.marker(l.a) - truth.marker(l.b), axis=1)
        assert np.abs(d - l.length_mm).max() <= l.tolerance_mm
    body = [n for n in truth.names if not n.startswith("KEY_")]
    assert all(ms.links_of(n) for n in body)
    ref = ms.reference_array()
    body_i = [truth.index(n) for n in body]
    assert np.abs(ref[body_i] - truth.positions[:20, body_i].mean(0)).max() < 0.5
    # key markers: fixed to the piano — the key at rest, a travel of the 10 mm dip
    assert ms.key_travel_mm == 10.0
    for k in ms.key_markers:
        z = truth.marker(k)[:, 2]
        assert abs(ms.reference[k][2] - z.max()) < 0.5 and z.max() - z.min() <= ms.key_travel_mm + 0.5
    assert ms.speed_limit("R_INDEX_NAIL") > np.nanmax(
        np.linalg.norm(np.gradient(truth.marker("R_INDEX_NAIL"), axis=0), axis=1) * truth.rate)
    path = write_markerset(tmp_path / "hands.toml", ms)
    back = read_markerset(path)
    assert back.names == ms.names and len(back.links) == len(ms.links)
    assert back.clusters == ms.clusters and back.key_markers == ms.key_markers
    assert back.key_travel_mm == ms.key_travel_mm


def test_default_segments():
    assert default_segment("L_THUMB_IP") == "L_THUMB_PROXIMAL"
    assert default_segment("R_RING_MCP") == "R_HAND"
    assert default_segment("R_WRIST_ULN") == "R_FOREARM"
    assert default_segment("L_ELBOW") == "L_UPPERARM"
    assert default_segment("KEY_61") == "KEY_61"
    assert default_segment("CLAVICLE") == ""


def test_capsules_from_motion():
    sk = Skeleton(["root", "a", "b", "c"], [-1, 0, 1, 2],
                  [[0, 0, 0], [0, 50, 0], [0, 30, 0], [0, 20, 0]])
    f = 3
    rot = np.tile(np.eye(3), (f, 4, 1, 1))
    mo = Motion(sk, rot, np.tile([100.0, 0, 50], (f, 1)), 120.0,
                meta={"radii_mm": {"a": 10.0, "b": 8.0, "c": 0.0}})
    caps = capsules_from_motion(mo)
    assert caps.names == ["a", "b"] and caps.n_frames == f
    assert np.allclose(caps.a[0, 1], [100, 50, 50]) and np.allclose(caps.b[0, 1], [100, 80, 50])
    assert np.allclose(caps.radius, [10, 8])
    with pytest.raises(ValueError):
        capsules_from_motion(Motion(sk, rot, np.zeros((f, 3)), 120.0))


def test_the_players_torso_hides_markers_from_cameras_behind_the_player():
    from workbench.synth.capture import body_capsules

    n = 1
    sh_r, sh_l = np.array([[800.0, -330.0, 380.0]]), np.array([[440.0, -330.0, 380.0]])
    # a marker at the height of the player's chest, just in front of it (toward the keys)
    chest = np.array([[620.0, -330.0 + 150.0, 200.0]])
    truth = Capture(np.stack([sh_r, sh_l, chest], 1), ["R_SHOULDER", "L_SHOULDER", "X"], 120.0)
    body = body_capsules(truth)
    assert body.names == ["TORSO", "HEAD"]
    rig = ring_rig((620.0, 0.0, 0.0), n=12, heights_mm=(900.0,))
    seen = visibility(truth.positions, rig, body)[0, 2]
    behind = rig.positions[:, 1] < -2000  # the cameras right behind the player
    assert behind.any() and not seen[behind].any() and seen[rig.positions[:, 1] > 0].all()
    p = SimParams(**NO_FAULTS, piano="none")
    on = simulate_capture(truth, None, p)
    off = simulate_capture(truth, None, SimParams(**NO_FAULTS, piano="none", body=False))
    assert on.cameras_seeing[0, 2] < off.cameras_seeing[0, 2]


def test_simulate_from_motion_and_markers_missing_in_the_truth():
    from workbench.synth.capture import simulate_from_motion

    sk = Skeleton(["root", "a", "b"], [-1, 0, 1], [[0, 0, 0], [0, 60, 0], [0, 40, 0]])
    f = 20
    rot = np.tile(np.eye(3), (f, 3, 1, 1))
    mo = Motion(sk, rot, np.tile([600.0, 0, 80], (f, 1)), 120.0,
                meta={"radii_mm": [0.0, 10.0, 9.0]})
    world = mo.world_positions()
    mk = np.stack([world[:, 1] + [0, 0, 12.0], world[:, 2] + [0, 0, 11.0],
                   world[:, 1] + [0, 0, -40.0]], 1)  # the last one sits under the bone
    mk[5:8, 0] = np.nan  # the bone solver gave no position here
    markers = Capture(mk, ["R_A", "R_B", "R_UNDER"], 120.0)
    res = simulate_from_motion(mo, markers, SimParams(**NO_FAULTS))
    assert not res.system.present[5:8, 0].any() and res.system.present[8:, 0].all()
    assert not res.causes["occlusion"][5:8, 0].any()
    assert not any(e["kind"] == "occlusion" and e["marker"] == "R_A" for e in res.faults)
    # cameras are all above: the marker under the bone loses the ones looking down on it
    assert (res.cameras_seeing[:, 2] < res.cameras_seeing[:, 1]).all()
    with pytest.raises(ValueError):
        simulate_from_motion(mo, Capture(mk[:10], markers.names, 120.0))


def test_visibility_kernel_agrees_with_a_sampled_reference():
    """Random points, capsules and boxes: the kernel's verdict equals a brute-force one
    that samples each sight line densely (cases within 0.3 mm of a surface left out)."""
    rng = np.random.default_rng(0)
    n_f, n_p, n_k = 3, 20, 8
    pts = rng.uniform([450, -60, -5], [750, 160, 120], size=(n_f, n_p, 3))
    a = rng.uniform([450, -60, 0], [750, 160, 120], size=(n_f, n_k, 3))
    b = a + rng.normal(scale=40, size=a.shape)
    r = rng.uniform(5, 15, size=n_k)
    boxes = piano_boxes(style="grand", music_desk=True)
    rig = ring_rig((600.0, 50.0, 0.0), n=6)
    got = visibility(pts, rig, Capsules(a, b, r), boxes)
    ab = b - a
    checked = 0
    for f in range(n_f):
        for m in range(n_p):
            p = pts[f, m]
            u0 = np.clip(((p - a[f]) * ab[f]).sum(1) / (ab[f] ** 2).sum(1), 0, 1)
            d_own = np.linalg.norm(p - (a[f] + u0[:, None] * ab[f]), axis=1)
            r_use = np.where(d_own < r, d_own - 1.0, r)  # the bone it sits on passes under it
            own = r_use <= 0
            holds = ((p >= boxes.lo - 0.5) & (p <= boxes.hi + 0.5)).all(1)
            for c in range(rig.n):
                cam = rig.positions[c]
                # every occluder lies below z = 500: sample the sight line up to there
                s_max = min(1.0, (500.0 - p[2]) / (cam[2] - p[2]))
                line = p + np.linspace(0, s_max, 1200)[1:, None] * (cam - p)
                w = line[:, None] - a[f]
                u = np.clip((w * ab[f]).sum(2) / (ab[f] ** 2).sum(1), 0, 1)
                d = np.linalg.norm(w - u[..., None] * ab[f], axis=2).min(0)[~own]
                near = ~holds & (boxes.lo <= line.max(0) + 1).all(1) & (boxes.hi >= line.min(0) - 1).all(1)
                lo, hi = boxes.lo[near], boxes.hi[near]
                box_d = np.maximum(np.maximum(lo - line[:, None], line[:, None] - hi), 0)
                gap = np.where((box_d == 0).all(2), -np.min(np.minimum(line[:, None] - lo,
                                                                       hi - line[:, None]), 2),
                               np.linalg.norm(box_d, axis=2)).min(0)  # signed distance
                gap = np.append(gap, np.inf)
                if (np.abs(d - r_use[~own]) < 0.3).any() or (np.abs(gap) < 0.3).any():
                    continue
                blocked = (d < r_use[~own]).any() or (gap < 0).any()
                to_cam = (cam - p) / np.linalg.norm(cam - p)
                in_view = -to_cam @ rig.aims[c] >= np.cos(np.deg2rad(rig.fov_deg) / 2)
                assert got[f, m, c] == (in_view and not blocked), (f, m, c)
                checked += 1
    assert checked > 0.8 * n_f * n_p * rig.n
    assert 0.2 < got.mean() < 0.95  # the case mixes seen and hidden sight lines


def test_camera_rig_arc_and_camera_switch_jumps():
    rig = ring_rig((600.0, 0.0, 0.0), n=5, arc_deg=180.0, start_deg=180.0, radius_mm=2000.0)
    assert np.allclose(rig.positions[0, :2], [-1400.0, 0.0]) and np.allclose(rig.positions[-1, :2], [2600.0, 0.0])
    assert (rig.positions[:, 1] <= 1e-6).all()  # all on the player's side
    assert np.allclose(np.linalg.norm(rig.aims, axis=1), 1.0)
    truth, caps = playing_hand(seconds=8)
    base = dict(NO_FAULTS, seed=2)
    calm = simulate_capture(truth, caps, SimParams(**base))
    jumpy = simulate_capture(truth, caps, SimParams(**base, camera_switch_jump_mm=0.5))
    j = truth.index("R_INDEX_NAIL")  # its camera set changes often
    e0 = np.nanstd(calm.system.positions[:, j] - truth.positions[:, j])
    e1 = np.nanstd(jumpy.system.positions[:, j] - truth.positions[:, j])
    assert e1 > 1.3 * e0


@pytest.mark.parametrize("bad", [dict(ghost_per_s=-1.0), dict(min_cameras=0), dict(n_cameras=1),
                                 dict(noise_min_mm=0.6), dict(falloff_mode="lost"),
                                 dict(falloff_window=(0.8, 0.2)), dict(burst_frame_share=0.95)])
def test_impossible_parameters_are_refused(bad):
    truth, caps = playing_hand(seconds=1)
    with pytest.raises(ValueError):
        simulate_capture(truth, caps, SimParams(**bad))
