"""The labeller, third pass: fast hand motion (a rigid cluster that jumps), key markers
fixed to the piano, system swaps in `model-from`'s input, and the kernel's own
rigid fit and assignment solve.

Fixtures are made in code (`benchmarks/labeller_data.py`), as in test_labeller.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from labeller_data import hand_arm_capture, inject_faults  # noqa: E402

from workbench.model import Capture, MarkerSet  # noqa: E402

from pianocg_plugins.labeller.graph import kabsch, kabsch_batch  # noqa: E402
from pianocg_plugins.labeller.learn import learn_model  # noqa: E402
from pianocg_plugins.labeller.pipeline import LabelParams, label_capture  # noqa: E402
from pianocg_plugins.labeller.track import BIG, _assign  # noqa: E402


@pytest.fixture(scope="module")
def model() -> MarkerSet:
    train = hand_arm_capture(12.0, seed=11)
    fx = inject_faults(train, seed=12, dropout=0.3, ghosts=0.0, swaps=0, fall_off=False)
    return learn_model(Capture(fx.measured, train.names, train.rate))


def _accuracy(out: Capture, fx, names: list[str], frames: slice) -> float:
    ti = [fx.truth.names.index(n) for n in names]
    held = fx.held[frames][:, ti]
    err = np.linalg.norm(out.select(names).positions[frames] - fx.measured[frames][:, ti], axis=2)
    return float(((err <= 2.0) & held).sum() / held.sum())


# ------------------------------------------------------------------ kernel pieces
def test_rigid_fit_matches_the_svd_fit():
    rng = np.random.default_rng(0)
    F = 400
    R_true = Rotation.random(F, random_state=1).as_matrix()
    for shape in (rng.normal(size=(6, 3)) * 30, np.c_[rng.normal(size=(5, 2)) * 30, np.zeros(5)]):
        dst = np.einsum("fij,kj->fki", R_true, shape) + rng.normal(size=(F, 1, 3)) * 100
        dst += rng.normal(size=dst.shape) * 0.3
        valid = rng.random(dst.shape[:2]) > 0.25
        R, t, ok = kabsch_batch(shape, dst, valid)
        assert ok.mean() > 0.8 and not ok[valid.sum(axis=1) < 3].any()
        for f in np.flatnonzero(ok)[:50]:
            R1, t1 = kabsch(shape[valid[f]], dst[f][valid[f]])
            assert np.abs(R1 - R[f]).max() < 1e-6 and np.abs(t1 - t[f]).max() < 1e-4
            assert abs(np.linalg.det(R[f]) - 1.0) < 1e-9
    line = np.array([[0.0, 0, 0], [10, 0, 0], [25, 0, 0]])
    assert not kabsch_batch(line, line[None] + 5.0, np.ones((1, 3), bool))[2][0]   # collinear: no fit


def test_kernel_assignment_is_optimal():
    rng = np.random.default_rng(3)
    for _ in range(400):
        nr, nc = int(rng.integers(1, 8)), int(rng.integers(1, 10))
        cost = rng.random((nr, nc)) * 12.0
        cost[rng.random((nr, nc)) < 0.4] = BIG
        cmiss = 9.5
        sr, sc = np.zeros(nr, np.int64), np.zeros(nr, np.int64)
        k = _assign(cost.copy(), nr, nc, cmiss, np.arange(nr), np.arange(nc), sr, sc)
        assert len(set(sc[:k].tolist())) == k and len(set(sr[:k].tolist())) == k
        aug = np.full((nr, nc + nr), BIG)
        aug[:, :nc] = cost
        aug[np.arange(nr), nc + np.arange(nr)] = cmiss
        ri, ci = linear_sum_assignment(aug)
        mine = cost[sr[:k], sc[:k]].sum() + cmiss * (nr - k)
        assert mine == pytest.approx(aug[ri, ci].sum(), abs=1e-9)


# ------------------------------------------------------------------ fast motion
def _jump(clean: Capture, side: str, frame: int, deg: float, shift) -> Capture:
    """The whole arm of one side turned and moved at once from `frame` on (what a solver
    glitch or a very fast leap looks like at the capture rate)."""
    pos = clean.positions.copy()
    cols = [i for i, n in enumerate(clean.names) if n.startswith(side)]
    pivot = pos[frame, clean.names.index(side + "WRIST_RAD")].copy()
    R = Rotation.from_euler("z", deg, degrees=True).as_matrix()
    pos[frame:, cols] = (pos[frame:, cols] - pivot) @ R.T + pivot + np.asarray(shift, float)
    return Capture(pos, clean.names, clean.rate)


def test_a_hand_that_jumps_is_registered_again(model):
    # (20°, 50 mm: with the learned model's chain links of pass 4 the plain tracker
    # follows a 12°, 30 mm jump alone — measured 100 % with and without re-registration)
    clean = _jump(hand_arm_capture(6.0, seed=21), "R_", 700, 20.0, (50.0, 20.0, 0.0))
    fx = inject_faults(clean, seed=22, ghosts=0.5, swaps=0, fall_off=False)
    # a model whose speed limits allow such a move (a frame's reach is the search radius)
    fast = MarkerSet(model.markers, model.links, model.reference, model.clusters,
                     {**model.max_speed_mm_s, **{n: 15000.0 for n in model.names if n.startswith("R_")}},
                     model.key_markers, model.name)
    right = [n for n in fast.names if n.startswith("R_")]
    after = slice(700, 1000)
    ours = _accuracy(label_capture(fx.raw, fast).capture, fx, right, after)
    p = LabelParams()
    p.track.jump_search = False
    without = _accuracy(label_capture(fx.raw, fast, p).capture, fx, right, after)
    assert ours >= 0.995
    assert ours > without + 0.02        # the re-registration is what follows the jump


# ------------------------------------------------------------------ key markers
def _with_keys(clean: Capture, seed: int) -> tuple[Capture, list[str]]:
    """Key markers on the keyboard under the right hand: fixed, each sinking 10 mm in
    its own keystrokes (fast down, slower up)."""
    rng = np.random.default_rng(seed)
    F = clean.n_frames
    tip = clean.marker("R_INDEX_NAIL")
    x0 = np.nanmedian(tip[:, 0])
    keys, cols = [], []
    for k in range(6):
        rest = np.array([x0 - 60.0 + 23.5 * k, 20.0, 0.0])
        z = np.zeros(F)
        for s in rng.integers(0, F - 60, 6):
            z[s:s + 12] = -10.0 * np.minimum(1.0, np.arange(12) / 3.0)
            z[s + 12:s + 40] = -10.0 * (1.0 - np.arange(28) / 28.0)
        cols.append(rest + np.c_[np.zeros(F), np.zeros(F), z])
        keys.append(f"KEY_{60 + k}")
    pos = np.concatenate([clean.positions, np.stack(cols, axis=1)], axis=1)
    return Capture(pos, clean.names + keys, clean.rate), keys


def test_key_markers_are_identified_by_their_place(model):
    clean, keys = _with_keys(hand_arm_capture(6.0, seed=31), 32)
    fx = inject_faults(clean, seed=33, swaps=0, fall_off=False)
    # each key marker is out of sight for a long stretch (a hand over it)
    F = clean.n_frames
    raw = fx.raw.positions.copy()
    held = fx.held.copy()
    for i, k in enumerate(keys):
        j = clean.names.index(k)
        s = 100 + 180 * i
        for f in range(s, s + 150):
            slot = np.flatnonzero(fx.raw_map[f] == j)
            raw[f, slot] = np.nan
        held[s:s + 150, j] = False
    ms = MarkerSet(model.markers + [type(model.markers[0])(k, k) for k in keys], model.links,
                   {**model.reference, **{k: clean.marker(k)[0] for k in keys}}, model.clusters,
                   model.max_speed_mm_s, keys, model.name, 10.0)
    out = label_capture(Capture(raw, fx.raw.names, clean.rate), ms).capture
    ti = [clean.names.index(k) for k in keys]
    err = np.linalg.norm(out.select(keys).positions - fx.measured[:, ti], axis=2)
    h = held[:, ti]
    assert ((err <= 2.0) & h).sum() / h.sum() >= 0.999
    # back at once after each long gap: its place says which key it is
    for i, k in enumerate(keys):
        s = 100 + 180 * i + 150
        assert np.isfinite(out.marker(k)[s:s + 3]).all()
        assert not out.filled[s:s + 3, out.names.index(k)].any()
    # and a key marker never leaves its key's line of travel
    for k in keys:
        p = out.marker(k)
        ok = np.isfinite(p).all(axis=1)
        r = ms.reference[k]
        assert np.abs(p[ok, :2] - r[:2]).max() <= 2.6 and (p[ok, 2] <= r[2] + 2.6).all()
        assert (p[ok, 2] >= r[2] - 12.6).all()


# ------------------------------------------------------------------ model-from
def test_model_from_a_system_capture_with_a_long_swap(model):
    """A system swap of two dorsum markers over 4 % of the take: model-from still finds
    the hand's rigid cluster and its links (the swapped frames are left out)."""
    clean = hand_arm_capture(12.0, seed=41)
    fx = inject_faults(clean, seed=42, dropout=0.1, ghosts=0.0, swaps=0, fall_off=False)
    pos = fx.measured.copy()
    a, b = clean.names.index("R_HAND_D2"), clean.names.index("R_INDEX_PIP")
    F = clean.n_frames
    s, e = F // 3, F // 3 + int(0.04 * F)
    pos[s:e, [a, b]] = pos[s:e, [b, a]]

    def tolerance(ms: MarkerSet) -> float:
        return next(l for l in ms.links if {l.a, l.b} == {"R_HAND_D1", "R_HAND_D2"}).tolerance_mm

    clean_model = learn_model(Capture(fx.measured, clean.names, clean.rate))
    ms = learn_model(Capture(pos, clean.names, clean.rate))
    hand = next(c for c in ms.clusters if "R_HAND_D1" in c)
    assert {"R_HAND_D1", "R_HAND_D2", "R_HAND_D3"} <= set(hand)
    # the swapped frames (the marker 40 mm off) leave the link's tolerance as it was
    assert tolerance(ms) <= tolerance(clean_model) + 0.3


# ------------------------------------------------------------------ learned links
def test_learned_links_hold_every_marker_and_cover_their_range():
    """Pass 4: every marker of a learned model keeps two near links (one leaves a
    fingertip free on a sphere round its PIP), and a link's length is the middle of its
    range, so its tolerance covers the distances the training capture shows."""
    train = hand_arm_capture(12.0, seed=11)
    ms = learn_model(train)
    P, names = train.positions, train.names
    med = np.nanmedian(np.linalg.norm(P[:, :, None] - P[:, None], axis=3), axis=0)
    for i, n in enumerate(names):
        if np.sort(med[i])[2] > 150.0:        # (a shoulder: no two partners that near)
            continue
        near = [l for l in ms.links if n in (l.a, l.b) and l.length_mm <= 150.0]
        assert len(near) >= 2, n
    for l in ms.links:
        d = np.linalg.norm(P[:, names.index(l.a)] - P[:, names.index(l.b)], axis=1)
        d = d[np.isfinite(d)]
        inside = np.abs(d - l.length_mm) <= l.tolerance_mm
        assert inside.mean() >= 0.99, (l.a, l.b)
    nail = [l for l in ms.links if "R_INDEX_NAIL" in (l.a, l.b)]
    assert any(("MCP" in l.a or "MCP" in l.b) for l in nail)     # the chain link to a knuckle


# ------------------------------------------------------------------ chain fill
def test_chain_fit_fills_a_finger_marker_from_its_neighbour():
    """Pass 4: a finger marker's gap, its linked chain neighbour seen, is filled from the
    fitted map neighbour place → its place (fill._Chains), far closer than by the
    neighbour's displacement alone (measured: NAIL p95 10.6 → 2.0 mm)."""
    from pianocg_plugins.labeller.fill import FillParams, fill_gaps
    from pianocg_plugins.labeller.graph import model_arrays

    cap = hand_arm_capture(8.0, seed=31)
    ma = model_arrays(learn_model(cap))
    P = cap.select(ma.names).positions
    for name in ("R_INDEX_NAIL", "R_INDEX_PIP"):
        m = ma.names.index(name)
        cut = P.copy()
        for s0 in range(100, len(P) - 100, 300):
            cut[s0:s0 + 60, m] = np.nan
        gap = np.isnan(cut[:, m, 0])
        err = {}
        for on in (False, True):
            out, filled, _, _ = fill_gaps(ma, cut, cap.rate, FillParams(chain_fit=on))
            assert filled[gap, m].all()
            err[on] = np.linalg.norm(out[gap, m] - P[gap, m], axis=1)
        assert np.quantile(err[True], 0.95) <= 4.0, name
        assert err[True].mean() < err[False].mean(), name
