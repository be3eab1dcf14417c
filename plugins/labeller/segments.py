"""Relabel whole segments: exchange two trajectories' labels over a run of frames, or
give a run of left-over points to a marker, wherever that makes the links hold better.

Why: nearly every error the frame-by-frame tracker leaves is a whole *segment* with the
wrong label — a marker comes back after a gap, takes a neighbour's point (a finger's
DIP and NAIL are 14 mm apart and share a link whose length says nothing about which is
which) or a ghost, and keeps it until its next gap, while the true owner stays missing
or takes something else in turn. Inside a segment the identity is right (continuity at
capture rates is strong); what is wrong is which label the segment carries. A frame
sees too little to tell; a segment of hundreds of frames sees every link of both
markers over all of them, and the one wrong label breaks some link in most of them.

The pass works on columns: the model's markers, then *lanes* holding the tracker's
left-over points chained into tracklets (nearest neighbour under constant velocity).
Moves, all of the form "exchange columns a and b over frames s..e":

* marker ↔ marker, over a segment of a, or its union with an overlapping segment of b
  (b may be missing there: the segment simply moves);
* marker ↔ lane: a left-over tracklet given to a marker (or a wrongly kept segment —
  a ghost, a fallen marker's still point — dropped into an empty lane).

Each move is scored by the change, over the frames it touches, of a robust score per
marker and frame: every link +1 within its tolerance, falling to −1 at twice the
tolerance and beyond; and the point's place in its anchor cluster's frame against the
distribution of that marker's places in this take (Mahalanobis distance to a robust
mean and covariance, learned from the tracker's labels, re-learned as they improve:
the index DIP sits 20 mm to the side of the middle DIP whatever the fingers' flexion,
and a NAIL lies farther along the finger than its DIP); plus continuity terms where the
exchange starts and ends (a jump against constant velocity costs up to `jump_cost`).
Where both points of a pair are sound (every link and the place hold) the pair's gain
is not computed: an exchange there can only lose. Moves are found for every segment, sorted by gain,
re-scored and applied greedily while they still gain; a few passes, as one move can
enable another. The per-frame work is numba.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from .graph import ModelArrays, kabsch_batch


@dataclass
class SegmentParams:
    neighbours: int = 8            # partner markers tried per marker (nearest in the reference pose)
    near_mm: float = 90.0          # ... within this distance in the reference pose
    min_gain: float = 2.0          # least score gain of a marker ↔ marker exchange
    min_gain_lane: float = 4.0     # least gain of a move that involves left-over points
    jump_cost: float = 10.0        # score lost by a jump at an exchange's end
    drop_mean: float = 0.0         # a segment is dropped only if it scores below −this per frame
                                   # (0.5 measured: keeps ghosts a marker took, worse overall)
    place_weight: float = 2.0      # weight of the place-in-the-anchor-frame term
    place_d2: float = 16.0         # squared Mahalanobis distance scored −1 (and beyond)
    place_floor_mm: float = 1.5    # least spread of a place distribution (noise)
    place_trust_d2: float = 9.0    # labels' centre this far from the reference place: use the reference
    place_near_mm: float = 60.0    # no place term for a marker with no other marker this near in the
                                   # reference pose: there is none to take it for (a shoulder's
                                   # place in its forearm's frame follows the elbow's flexion, and a
                                   # take holding the elbow otherwise than the rest dropped it)
    tracklet_gate_mm: float = 6.0  # left-over points chained across frames within this
    passes: int = 6


@nb.njit(cache=True)
def _col(m, f, a, b, s, e):
    """Column holding marker m's point at frame f once a and b are exchanged over s..e."""
    if s <= f <= e:
        if m == a:
            return b
        if m == b:
            return a
    return m


@nb.njit(cache=True)
def _cont(pos, m, bnd, M, jump_cost, a, b, s, e):
    """Continuity of marker m across frame `bnd` (first present frame at or after it
    against constant-velocity motion from the last present frames before it), with
    columns a and b exchanged over s..e (pass s > e for none)."""
    F = pos.shape[1]
    if m >= M or bnd <= 0 or bnd >= F:
        return 0.0
    q = -1
    cq = m
    for f in range(bnd, min(bnd + 12, F)):
        c = _col(m, f, a, b, s, e)
        if not np.isnan(pos[c, f, 0]):
            q = f
            cq = c
            break
    if q < 0:
        return 0.0
    p = -1
    cp = m
    for f in range(bnd - 1, max(bnd - 13, -1), -1):
        c = _col(m, f, a, b, s, e)
        if not np.isnan(pos[c, f, 0]):
            p = f
            cp = c
            break
    if p < 0 or q - p > 13:
        return 0.0
    g = q - p
    hasv = False
    cpp = m
    if p >= 1:
        cpp = _col(m, p - 1, a, b, s, e)
        hasv = not np.isnan(pos[cpp, p - 1, 0])
    err2 = 0.0
    for i in range(3):
        v = pos[cp, p, i] - pos[cpp, p - 1, i] if hasv else 0.0
        d = pos[cq, q, i] - (pos[cp, p, i] + v * g)
        err2 += d * d
    allowed = 5.0 + 0.6 * g * g + (0.0 if hasv else 8.0)
    x = np.sqrt(err2) / allowed - 1.0
    if x <= 0.0:
        return 0.0
    return -jump_cost * min(x, 1.0)


@nb.njit(cache=True)
def _conts(pos, a, b, s, e, M, jump_cost, s0, e0):
    """Continuity terms at both ends of s..e for a and b, exchanged over s0..e0."""
    return (_cont(pos, a, s, M, jump_cost, a, b, s0, e0) + _cont(pos, a, e + 1, M, jump_cost, a, b, s0, e0)
            + _cont(pos, b, s, M, jump_cost, a, b, s0, e0) + _cont(pos, b, e + 1, M, jump_cost, a, b, s0, e0))


@nb.njit(cache=True)
def _cdelta(pos, a, b, s, e, M, jump_cost):
    """Change of the continuity terms when a and b are exchanged over s..e (no literal
    arguments: one specialisation to compile)."""
    return _conts(pos, a, b, s, e, M, jump_cost, s, e) - _conts(pos, a, b, s, e, M, jump_cost, e + 1, e)


@nb.njit(cache=True)
def _ls(pos, f, x, o, k, li, lf, adj_ptr, adj_link):
    """Score of link k between the point in column x and marker o's point."""
    if np.isnan(pos[x, f, 0]) or np.isnan(pos[o, f, 0]):
        return 0.0
    dx = pos[x, f, 0] - pos[o, f, 0]
    dy = pos[x, f, 1] - pos[o, f, 1]
    dz = pos[x, f, 2] - pos[o, f, 2]
    r = (np.sqrt(dx * dx + dy * dy + dz * dz) - lf[k, 0]) / lf[k, 1]
    return 1.0 - 2.0 * min(0.25 * r * r, 1.0)


@nb.njit(cache=True)
def _place(pos, f, m, x, pose, pm, pa, lw):
    """Weighted score of the point in column x as marker m's place in its anchor frame
    (pose: clusters × frames × [R row-major, t], NaN where unknown; pm: markers × [mean,
    inverse covariance]; pa: the anchor, -1 for no place model)."""
    a = pa[m]
    if a < 0:
        return 0.0
    if np.isnan(pose[a, f, 0]) or np.isnan(pos[x, f, 0]):
        return 0.0
    x0 = pos[x, f, 0] - pose[a, f, 9]
    x1 = pos[x, f, 1] - pose[a, f, 10]
    x2 = pos[x, f, 2] - pose[a, f, 11]
    u0 = pose[a, f, 0] * x0 + pose[a, f, 3] * x1 + pose[a, f, 6] * x2 - pm[m, 0]
    u1 = pose[a, f, 1] * x0 + pose[a, f, 4] * x1 + pose[a, f, 7] * x2 - pm[m, 1]
    u2 = pose[a, f, 2] * x0 + pose[a, f, 5] * x1 + pose[a, f, 8] * x2 - pm[m, 2]
    d2 = (pm[m, 3] * u0 * u0 + pm[m, 7] * u1 * u1 + pm[m, 11] * u2 * u2
          + 2.0 * (pm[m, 4] * u0 * u1 + pm[m, 5] * u0 * u2 + pm[m, 8] * u1 * u2))
    return lw[0] * (1.0 - 2.0 * min(d2 / lw[1], 1.0))


@nb.njit(cache=True)
def _marker_scores(pos, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw, S, nl, bad):
    """Per marker and frame (into S, bad; nl is scratch): the score, and whether the
    point is doubtful (a link broken, its place unlikely, or no linked marker seen to
    vouch for it). The buffers are reused: fresh pages are dear on some machines."""
    F = pos.shape[1]
    S[:, :] = 0.0
    nl[:, :] = 0
    bad[:, :] = False
    for k in range(li.shape[0]):
        a, b = li[k, 0], li[k, 1]
        for f in range(F):
            if np.isnan(pos[a, f, 0]) or np.isnan(pos[b, f, 0]):
                continue
            c = _ls(pos, f, a, b, k, li, lf, adj_ptr, adj_link)
            S[a, f] += c
            S[b, f] += c
            nl[a, f] += 1
            nl[b, f] += 1
            if c < 0.0:
                bad[a, f] = True
                bad[b, f] = True
    for m in range(M):
        for f in range(F):
            if np.isnan(pos[m, f, 0]):
                continue
            c = _place(pos, f, m, m, pose, pm, pa, lw)
            S[m, f] += c
            if nl[m, f] == 0 or c < 0.0:
                bad[m, f] = True


@nb.njit(cache=True)
def _after_at(pos, a, b, f, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw):
    """Score at frame f of a and b once exchanged, without the a–b link."""
    g = 0.0
    for side in range(2):
        m = a if side == 0 else b
        x = b if side == 0 else a
        if m >= M:
            continue
        for q in range(adj_ptr[m], adj_ptr[m + 1]):
            k = adj_link[q]
            o = li[k, 1] if li[k, 0] == m else li[k, 0]
            if o == a or o == b:
                continue
            g += _ls(pos, f, x, o, k, li, lf, adj_ptr, adj_link)
        g += _place(pos, f, m, x, pose, pm, pa, lw)
    return g


@nb.njit(cache=True)
def _rescore(pos, m, s, e, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw, S, bad):
    """S and bad of marker m over frames s..e afresh (after an exchange there)."""
    for f in range(s, e + 1):
        S[m, f] = 0.0
        bad[m, f] = False
        if np.isnan(pos[m, f, 0]):
            continue
        n = 0
        for q in range(adj_ptr[m], adj_ptr[m + 1]):
            k = adj_link[q]
            o = li[k, 1] if li[k, 0] == m else li[k, 0]
            if np.isnan(pos[o, f, 0]):
                continue
            c = _ls(pos, f, m, o, k, li, lf, adj_ptr, adj_link)
            S[m, f] += c
            n += 1
            if c < 0.0:
                bad[m, f] = True
        c = _place(pos, f, m, m, pose, pm, pa, lw)
        S[m, f] += c
        if n == 0 or c < 0.0:
            bad[m, f] = True


@nb.njit(cache=True)
def _link_id(a, b, li, lf, adj_ptr, adj_link):
    if b < 0:
        return -1
    for q in range(adj_ptr[a], adj_ptr[a + 1]):
        k = adj_link[q]
        if li[k, 0] == b or li[k, 1] == b:
            return k
    return -1


@nb.njit(cache=True)
def _gain_f(pos, a, b, f, kab, S, bad, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw):
    """Gain at frame f of exchanging a (a marker) and b (a marker or a lane), from the
    scores before (S: both ends of an a–b link count it, taken out as it keeps its
    length); computed where either point is doubtful or a lane's point would become a
    marker's; where both are sound an exchange can only lose: scored as losing both."""
    ha = not np.isnan(pos[a, f, 0])
    hb = not np.isnan(pos[b, f, 0])
    if not (ha or hb):
        return 0.0
    if b >= M:
        before = S[a, f] if ha else 0.0
        if hb:
            return _after_at(pos, a, b, f, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw) - before
        return -before
    before = S[a, f] + S[b, f]
    if (ha and bad[a, f]) or (hb and bad[b, f]):
        if kab >= 0:
            before -= 2.0 * _ls(pos, f, a, b, kab, li, lf, adj_ptr, adj_link)
        return _after_at(pos, a, b, f, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw) - before
    return -before


@nb.njit(cache=True)
def _pair_gains(pos, a, b, S, bad, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw, cum):
    """Cumulated per-frame gains of exchanging markers a and b over all frames (the gain
    over s..e is cum[e+1] - cum[s]); `_gain_f` with its cheap cases inline."""
    F = pos.shape[1]
    kab = _link_id(a, b, li, lf, adj_ptr, adj_link)
    cum[0] = 0.0
    for f in range(F):
        ha = not np.isnan(pos[a, f, 0])
        hb = not np.isnan(pos[b, f, 0])
        g = 0.0
        if ha or hb:
            if (ha and bad[a, f]) or (hb and bad[b, f]):
                g = _gain_f(pos, a, b, f, kab, S, bad, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw)
            else:
                g = -(S[a, f] + S[b, f])
        cum[f + 1] = cum[f] + g


@nb.njit(cache=True)
def _delta_fast(pos, a, b, s, e, S, bad, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw, jump_cost):
    """Gain of exchanging columns a and b over frames s..e (scores S, bad up to date)."""
    kab = _link_id(a, b, li, lf, adj_ptr, adj_link) if b < M else -1
    g = 0.0
    for f in range(s, e + 1):
        ha = not np.isnan(pos[a, f, 0])
        hb = not np.isnan(pos[b, f, 0])
        if not (ha or hb):
            continue
        if b < M and not ((ha and bad[a, f]) or (hb and bad[b, f])):
            g -= S[a, f] + S[b, f]
        elif b >= M and not hb:
            g -= S[a, f]
        else:
            g += _gain_f(pos, a, b, f, kab, S, bad, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw)
    return g + _cdelta(pos, a, b, s, e, M, jump_cost)


@nb.njit(cache=True)
def _swap(pos, slot, a, b, s, e):
    for f in range(s, e + 1):
        for i in range(3):
            t = pos[a, f, i]
            pos[a, f, i] = pos[b, f, i]
            pos[b, f, i] = t
        u = slot[f, a]
        slot[f, a] = slot[f, b]
        slot[f, b] = u


@nb.njit(cache=True)
def _runs_csr(pos):
    """Present stretches of every column: ptr (C+1), starts, ends."""
    C, F = pos.shape[0], pos.shape[1]
    cnt = np.zeros(C + 1, dtype=np.int64)
    for c in range(C):
        prev = False
        for f in range(F):
            cur = not np.isnan(pos[c, f, 0])
            if cur and not prev:
                cnt[c + 1] += 1
            prev = cur
    ptr = np.cumsum(cnt)
    rs = np.empty(ptr[C], dtype=np.int64)
    re = np.empty(ptr[C], dtype=np.int64)
    for c in range(C):
        k = ptr[c]
        prev = False
        for f in range(F):
            cur = not np.isnan(pos[c, f, 0])
            if cur and not prev:
                rs[k] = f
            if prev and not cur:
                re[k] = f - 1
                k += 1
            prev = cur
        if prev:
            re[k] = F - 1
    return ptr, rs, re


@nb.njit(cache=True)
def _empty_lane(pos, M, s, e):
    for g in range(M, pos.shape[0]):
        ok = True
        for f in range(s, e + 1):
            if not np.isnan(pos[g, f, 0]):
                ok = False
                break
        if ok:
            return g
    return -1


@nb.njit(cache=True)
def _best_stretch(cum, s, e):
    """Frames ks..ke within s..e with the largest sum of per-frame gains (cum holds
    their running sum); -1, -1 when none is positive (Kadane's scan)."""
    best = 0.0
    bs, be = -1, -1
    lo = s           # start of the current stretch
    low = cum[s]     # running sum before it
    for f in range(s, e + 1):
        if cum[f] < low:
            low = cum[f]
            lo = f
        v = cum[f + 1] - low
        if v > best:
            best = v
            bs, be = lo, f
    return bs, be


@nb.njit(cache=True)
def _push(cand, n, g, a, b, s, e):
    if n == cand.shape[0]:
        bigger = np.empty((2 * n, 5))
        for i in range(n):
            for j in range(5):
                bigger[i, j] = cand[i, j]
        cand = bigger
    cand[n, 0] = g
    cand[n, 1] = a
    cand[n, 2] = b
    cand[n, 3] = s
    cand[n, 4] = e
    return cand, n + 1


@nb.njit(cache=True)
def _any_touch(ptr, rs, re, a, wcum):
    for r in range(ptr[a], ptr[a + 1]):
        if wcum[re[r] + 1] > wcum[rs[r]]:
            return True
    return False


@nb.njit(cache=True)
def _segment_moves(pos, a, b, cum, ptr, rs, re, M, jump_cost, min_gain, cand, n, wcum):
    """Exchanges of a with b over each segment of a (that touches the window), its
    union with an overlapping segment of b, or the best stretch inside it (cum: the
    pair's cumulated gains)."""
    for r in range(ptr[a], ptr[a + 1]):
        s, e = rs[r], re[r]
        if wcum[e + 1] == wcum[s]:
            continue
        best = cum[e + 1] - cum[s] + _cdelta(pos, a, b, s, e, M, jump_cost)
        bs, be = s, e
        for r2 in range(ptr[b], ptr[b + 1]):
            if rs[r2] > e:
                break
            if re[r2] < s:
                continue
            s2 = min(s, rs[r2])
            e2 = max(e, re[r2])
            if s2 == s and e2 == e:
                continue
            d = cum[e2 + 1] - cum[s2] + _cdelta(pos, a, b, s2, e2, M, jump_cost)
            if d > best:
                best = d
                bs, be = s2, e2
        # the best stretch inside the segment: an exchange the tracker made
        # mid-segment (two markers passing close) is undone from where it began
        ks, ke = _best_stretch(cum, s, e)
        if ks >= 0 and not (ks == s and ke == e):
            d = cum[ke + 1] - cum[ks] + _cdelta(pos, a, b, ks, ke, M, jump_cost)
            if d > best:
                best = d
                bs, be = ks, ke
        if best > min_gain:
            cand, n = _push(cand, n, best, a, b, bs, be)
    return cand, n


@nb.njit(cache=True)
def _candidates(pos, M, pairs, li, lf, adj_ptr, adj_link, pose, pm, pa, lw, prm, active, moved, wcum, fresh,
                Ssc, nl, bad, cum):
    """Every candidate move that gains — marker ↔ marker for pairs with a `moved`
    marker, the others for `active` markers — over segments that touch the frames
    flagged in the window (`wcum`: its running count; after the first pass, the frames
    near the moves just applied: elsewhere nothing changed): rows (gain, a, b, s, e).
    Ssc/bad (per-marker scores) are recomputed when `fresh`, else kept up to date by
    `_apply`."""
    min_gain, min_lane, jump_cost, drop_mean = prm[0], prm[1], prm[2], prm[3]
    C, F = pos.shape[0], pos.shape[1]
    ptr, rs, re = _runs_csr(pos)
    cand = np.empty((1024, 5))
    n = np.int64(0)   # not a literal 0: one specialisation of _push
    if fresh:
        _marker_scores(pos, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw, Ssc, nl, bad)
    # 1. marker ↔ marker over a segment of a, or its union with an overlapping one of b;
    # the per-frame gains of a pair are the same both ways: computed once per pair
    for k in range(pairs.shape[0]):
        a, b, way = pairs[k, 0], pairs[k, 1], pairs[k, 2]
        if not (moved[a] or moved[b]):
            continue
        ta = (way & 1) != 0 and _any_touch(ptr, rs, re, a, wcum)
        tb = (way & 2) != 0 and _any_touch(ptr, rs, re, b, wcum)
        if not (ta or tb):
            continue
        _pair_gains(pos, a, b, Ssc, bad, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw, cum)
        if ta:
            cand, n = _segment_moves(pos, a, b, cum, ptr, rs, re, M, jump_cost, min_gain, cand, n, wcum)
        if tb:
            cand, n = _segment_moves(pos, b, a, cum, ptr, rs, re, M, jump_cost, min_gain, cand, n, wcum)
    # 2. a marker's segment dropped (its points become left-overs): it loses its score
    for a in range(M):
        if not active[a] or not _any_touch(ptr, rs, re, a, wcum):   # (no segment of a in the window)
            continue
        cum[0] = 0.0
        for f in range(F):
            cum[f + 1] = cum[f] + Ssc[a, f]
        for r in range(ptr[a], ptr[a + 1]):
            s, e = rs[r], re[r]
            if wcum[e + 1] == wcum[s]:
                continue
            if cum[e + 1] - cum[s] > -max(min_lane, drop_mean * (e - s + 1)):
                continue
            g = _empty_lane(pos, M, s, e)
            if g < 0:
                continue
            d = cum[s] - cum[e + 1] + _cdelta(pos, a, g, s, e, M, jump_cost)
            if d > min_lane:
                cand, n = _push(cand, n, d, a, g, s, e)
    # 3. a left-over tracklet given to a marker whose links it could satisfy
    for c in range(M, C):
        for r in range(ptr[c], ptr[c + 1]):
            s, e = rs[r], re[r]
            if wcum[e + 1] == wcum[s]:
                continue
            mid = (s + e) // 2
            for m in range(M):
                if not active[m]:
                    continue
                hit = False
                for q in range(adj_ptr[m], adj_ptr[m + 1]):
                    k = adj_link[q]
                    o = li[k, 1] if li[k, 0] == m else li[k, 0]
                    if np.isnan(pos[o, mid, 0]):
                        continue
                    dx = pos[c, mid, 0] - pos[o, mid, 0]
                    dy = pos[c, mid, 1] - pos[o, mid, 1]
                    dz = pos[c, mid, 2] - pos[o, mid, 2]
                    if abs(np.sqrt(dx * dx + dy * dy + dz * dz) - lf[k, 0]) < 2.5 * lf[k, 1]:
                        hit = True
                        break
                if not hit:
                    continue
                d = _delta_fast(pos, m, c, s, e, Ssc, bad, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw, jump_cost)
                if d > min_lane:
                    cand, n = _push(cand, n, d, m, c, s, e)
    return cand[:n]


@nb.njit(cache=True)
def _apply(pos, slot, M, cand, order, li, lf, adj_ptr, adj_link, pose, pm, pa, lw, prm, Ssc, bad):
    """Candidate moves in `order` (best first), re-scored and applied while they still
    gain, keeping the scores up to date. Returns the applied moves (a, b, s, e)."""
    min_gain, min_lane, jump_cost = prm[0], prm[1], prm[2]
    n = order.shape[0]
    out = np.empty((n, 4), dtype=np.int64)
    k = 0
    for i in order:
        a, b, s, e = int(cand[i, 1]), int(cand[i, 2]), int(cand[i, 3]), int(cand[i, 4])
        thr = min_gain if b < M else min_lane
        d = _delta_fast(pos, a, b, s, e, Ssc, bad, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw, jump_cost)
        if d > thr:
            _swap(pos, slot, a, b, s, e)
            for side in range(2):
                m = a if side == 0 else b
                if m >= M:
                    continue
                _rescore(pos, m, s, e, M, li, lf, adj_ptr, adj_link, pose, pm, pa, lw, Ssc, bad)
                for q in range(adj_ptr[m], adj_ptr[m + 1]):
                    kk = adj_link[q]
                    _rescore(pos, li[kk, 1] if li[kk, 0] == m else li[kk, 0], s, e, M, li, lf, adj_ptr,
                             adj_link, pose, pm, pa, lw, Ssc, bad)
            out[k, 0] = a
            out[k, 1] = b
            out[k, 2] = s
            out[k, 3] = e
            k += 1
    return out[:k]


@nb.njit(cache=True)
def _tracklets(pts, npts, used, gate):
    """Chain left-over points (not `used`) into tracklets and pack them into lanes with
    at least one empty frame between tracklets of one lane. Returns lane → slot (F×G)."""
    F, S = pts.shape[0], pts.shape[1]
    G = max(S, 1) * 2
    lane = np.full((F, G), -1, dtype=np.int64)
    lane_last = np.full(G, -10, dtype=np.int64)
    # active tracklets: lane id, last slot, velocity
    act_lane = np.full(G, -1, dtype=np.int64)
    act_slot = np.full(G, -1, dtype=np.int64)
    act_v = np.zeros((G, 3))
    act_hasv = np.zeros(G, dtype=np.bool_)
    na = 0
    g2 = gate * gate
    for f in range(F):
        S_f = npts[f]
        took = np.zeros(max(S_f, 1), dtype=np.bool_)
        new_lane = np.full(G, -1, dtype=np.int64)
        new_slot = np.full(G, -1, dtype=np.int64)
        new_v = np.zeros((G, 3))
        new_hasv = np.zeros(G, dtype=np.bool_)
        nn = 0
        if f > 0 and na > 0:
            # greedy nearest matches, best first
            matched = np.zeros(na, dtype=np.bool_)
            while True:
                bd = g2
                bi = -1
                bp = -1
                for i in range(na):
                    if matched[i]:
                        continue
                    p0 = act_slot[i]
                    for p in range(S_f):
                        if used[f, p] or took[p]:
                            continue
                        d = 0.0
                        for k in range(3):
                            pr = pts[f - 1, p0, k] + (act_v[i, k] if act_hasv[i] else 0.0)
                            t = pts[f, p, k] - pr
                            d += t * t
                        if d < bd:
                            bd = d
                            bi = i
                            bp = p
                if bi < 0:
                    break
                matched[bi] = True
                took[bp] = True
                g = act_lane[bi]
                lane[f, g] = bp
                lane_last[g] = f
                new_lane[nn] = g
                new_slot[nn] = bp
                for k in range(3):
                    new_v[nn, k] = pts[f, bp, k] - pts[f - 1, act_slot[bi], k]
                new_hasv[nn] = True
                nn += 1
        for p in range(S_f):
            if used[f, p] or took[p]:
                continue
            g = -1
            for j in range(G):
                if lane_last[j] < f - 1:
                    g = j
                    break
            if g < 0 or nn >= G:
                continue
            lane[f, g] = p
            lane_last[g] = f
            new_lane[nn] = g
            new_slot[nn] = p
            new_hasv[nn] = False
            nn += 1
        for i in range(nn):
            act_lane[i] = new_lane[i]
            act_slot[i] = new_slot[i]
            for k in range(3):
                act_v[i, k] = new_v[i, k]
            act_hasv[i] = new_hasv[i]
        na = nn
    return lane


@nb.njit(cache=True)
def _used(slot, S):
    """frames × slots: True where a marker holds the point."""
    F, M = slot.shape
    out = np.zeros((F, S), dtype=np.bool_)
    for f in range(F):
        for m in range(M):
            if slot[f, m] >= 0:
                out[f, slot[f, m]] = True
    return out


@nb.njit(cache=True)
def _gather_columns(pts, sl):
    """columns × frames × 3 positions of the slots `sl` (frames × columns, -1: NaN),
    written straight in that layout (no frames-first copy to transpose)."""
    F, C = sl.shape
    out = np.empty((C, F, 3))
    for c in range(C):
        for f in range(F):
            p = sl[f, c]
            for i in range(3):
                out[c, f, i] = pts[f, p, i] if p >= 0 else np.nan
    return out


def _neighbour_table(ma: ModelArrays, k: int, near_mm: float) -> np.ndarray:
    ref = ma.reference
    M = ma.n
    out = np.full((M, k), -1, dtype=np.int64)
    ok = ~np.isnan(ref).any(axis=1)
    D = np.linalg.norm(ref[:, None] - ref[None], axis=2)
    for m in range(M):
        if not ok[m]:
            continue
        d = np.where(ok & (ma.part_of == ma.part_of[m]) & (np.arange(M) != m), D[m], np.inf)
        cand = [int(j) for j in np.argsort(d)[:k] if d[j] <= near_mm]
        out[m, :len(cand)] = cand
    return out


def _pair_table(nbr: np.ndarray) -> np.ndarray:
    """Unordered marker pairs (a < b) of the neighbour table with which way(s) they are
    tried: bit 1 — a's segments with partner b, bit 2 — b's with partner a."""
    ways: dict[tuple[int, int], int] = {}
    for a in range(nbr.shape[0]):
        for b in nbr[a]:
            if b < 0:
                continue
            key = (min(a, int(b)), max(a, int(b)))
            ways[key] = ways.get(key, 0) | (1 if a == key[0] else 2)
    if not ways:
        return np.zeros((0, 3), dtype=np.int64)
    return np.array([(a, b, w) for (a, b), w in sorted(ways.items())], dtype=np.int64)


def _cluster_poses(ma: ModelArrays, P: np.ndarray):
    """Every anchor cluster's pose per frame from the labels `P` (markers × frames × 3)."""
    F = P.shape[1]
    C = max(len(ma.clusters), 1)
    Rp = np.tile(np.eye(3), (C, F, 1, 1))
    tp = np.zeros((C, F, 3))
    okp = np.zeros((C, F), dtype=bool)
    for c, mem in enumerate(ma.clusters):
        ref = ma.reference[mem]
        X = P[mem].transpose(1, 0, 2)
        valid = ~np.isnan(X).any(axis=2) & ~np.isnan(ref).any(axis=1)[None]
        R, t, ok = kabsch_batch(np.nan_to_num(ref), X, valid)
        Rp[c], tp[c], okp[c] = R, t, ok
    return Rp, tp, okp


def _places(ma: ModelArrays, P: np.ndarray, poses, params: SegmentParams, only: np.ndarray | None = None,
            prev=None):
    """The place model: each marker's robust mean and inverse covariance of its place in
    its anchor cluster's frame (poses from `_cluster_poses`), from the labels `P`
    (the reference pose's place where the labels' centre is far from it). Local
    coordinates are the reference pose's: a cluster's pose maps its reference on it.
    With `prev` (an earlier result) only the markers flagged in `only` are learned
    afresh (a marker's place depends on its own labels alone: the others' are the same)."""
    Rp, tp, okp = poses
    M = P.shape[0]
    mu = np.zeros((M, 3))
    Sinv = np.tile(np.eye(3), (M, 1, 1))
    has = np.zeros(M, dtype=bool)
    if prev is not None:
        mu = prev[1][:, :3].copy()
        Sinv = prev[1][:, 3:].reshape(M, 3, 3).copy()
        has = prev[2] >= 0
    floor = params.place_floor_mm ** 2
    ref = ma.reference
    d = np.linalg.norm(ref[:, None, :] - ref[None, :, :], axis=2)
    d[np.arange(M), np.arange(M)] = np.inf
    lonely = ~(np.nan_to_num(d, nan=np.inf) <= params.place_near_mm).any(axis=1) \
        & np.isfinite(ref).all(axis=1) & (ma.cluster_of < 0)   # (a cluster's own: rigid)
    for m in range(M):
        if only is not None and not only[m]:
            continue
        has[m] = False
        a = int(ma.anchor[m])
        if a < 0 or not ma.clusters or lonely[m]:
            continue
        sel = okp[a] & ~np.isnan(P[m, :, 0])
        if sel.sum() < 50:
            continue
        fr = np.flatnonzero(sel)[:: max(1, int(sel.sum()) // 2000)]
        u = np.matmul((P[m, fr] - tp[a, fr])[:, None, :], Rp[a, fr])[:, 0]
        c = np.median(u, axis=0)
        cov = np.diag(np.maximum((1.4826 * np.median(np.abs(u - c), axis=0)) ** 2, floor))
        for _ in range(3):
            d = u - c
            d2 = ((d @ np.linalg.inv(cov)) * d).sum(axis=1)
            inl = d2 <= 11.3
            if inl.sum() < 20:
                break
            c = u[inl].mean(axis=0)
            # a 3-D Gaussian trimmed at its 99 % radius keeps ~0.83 of its variance
            cov = np.cov(u[inl].T) / 0.83 + floor * np.eye(3)
        Si = np.linalg.inv(cov)
        # the labels' own centre, unless it sits far (in its own spread) from the
        # model's reference place: then the labels are mostly another marker's (a
        # finger shifted by one from the start) and the reference says where to be
        r = ma.reference[m]
        if np.isfinite(r).all() and (c - r) @ Si @ (c - r) > params.place_trust_d2:
            c = r
        mu[m] = c
        Sinv[m] = Si
        has[m] = True
    lw = np.array([params.place_weight, params.place_d2])
    if prev is not None:
        pose = prev[0]
    else:
        C, F = Rp.shape[0], Rp.shape[1]
        pose = np.concatenate([Rp.reshape(C, F, 9), tp], axis=2)
        pose[~okp] = np.nan
        pose = np.ascontiguousarray(pose)
    pm = np.concatenate([mu, Sinv.reshape(M, 9)], axis=1)
    pa = np.where(has, ma.anchor, -1).astype(np.int64)
    return pose, np.ascontiguousarray(pm), pa, lw


def relabel_segments(ma: ModelArrays, pts: np.ndarray, npts: np.ndarray, slot: np.ndarray,
                     params: SegmentParams | None = None) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Tracker labels (slot: frames × markers, -1 none; compacted points `pts`) → the
    relabelled (positions F×M×3, slot F×M) and the moves applied
    [{a, b (marker name or None for left-over points), start, end}]."""
    params = params or SegmentParams()
    F, M = slot.shape
    S = pts.shape[1]
    used = _used(slot, max(S, 1))
    lanes = _tracklets(pts, npts, used, float(params.tracklet_gate_mm))
    keep = (lanes >= 0).any(axis=0)
    lanes = lanes[:, keep]
    extra = 4   # empty lanes for segments dropped as ghosts
    G = lanes.shape[1] + extra
    sl = np.full((F, M + G), -1, dtype=np.int64)
    sl[:, :M] = slot
    sl[:, M:M + lanes.shape[1]] = lanes
    pos = _gather_columns(pts, sl)   # columns × frames × 3: frame loops on contiguous memory
    pairs = _pair_table(_neighbour_table(ma, params.neighbours, params.near_mm))
    lk = (np.ascontiguousarray(np.stack([ma.la, ma.lb], axis=1).astype(np.int64)),
          np.ascontiguousarray(np.stack([ma.llen, ma.ltol], axis=1).astype(float)), ma.adj_ptr, ma.adj_link)
    prm = np.array([params.min_gain, params.min_gain_lane, params.jump_cost, params.drop_mean])
    moves: list[dict] = []
    poses = _cluster_poses(ma, pos[:M])
    lc = _places(ma, pos[:M], poses, params)
    work = (np.zeros((M, F)), np.zeros((M, F), dtype=np.int64), np.zeros((M, F), dtype=np.bool_),
            np.zeros(F + 1))
    active = np.ones(M, dtype=bool)
    moved_m = np.ones(M, dtype=bool)
    wcum = np.arange(F + 1, dtype=np.int64)        # first pass: every frame
    for it in range(params.passes):
        cand = _candidates(pos, M, pairs, *lk, *lc, prm, active, moved_m, wcum, it == 0, *work)
        done = _apply(pos, sl, M, cand, np.argsort(-cand[:, 0], kind="stable"), *lk, *lc, prm, work[0], work[2])
        for a, b, s, e in done:
            moves.append({"a": ma.names[a] if a < M else None, "b": ma.names[b] if b < M else None,
                          "start": int(s), "end": int(e)})
        if len(done) == 0:
            break
        # next pass: the markers moved and their linked ones (nothing changed for the
        # others); after the first, the places of the moved re-learned from the better labels
        active[:] = False
        moved = np.unique(done[:, :2])
        moved = moved[moved < M]
        active[moved] = True
        # the next pass looks only near the moves (with their continuity reach) and
        # exchanges markers only in pairs with a moved one: nothing else changed
        moved_m = active.copy()
        win = np.zeros(F, dtype=np.int64)
        for _, _, s, e in done:
            win[max(s - 13, 0):min(e + 14, F)] = 1
        wcum = np.concatenate([[0], np.cumsum(win)]).astype(np.int64)
        if it == 0:
            lc = _places(ma, pos[:M], poses, params, only=active.copy(), prev=lc)
            for m in moved:   # their scores with their new places (the rest are up to date)
                _rescore(pos, int(m), 0, F - 1, M, *lk, *lc, work[0], work[2])
        for m in moved:
            for o, _ in ma.neighbours(int(m)):
                active[o] = True
    return np.ascontiguousarray(pos[:M].transpose(1, 0, 2)), np.ascontiguousarray(sl[:, :M]), moves
