"""Frame-by-frame labelling: prediction, gating, one global assignment per frame.

The paper's scheme (SPEC §1) done globally. For each frame:

1. **predict** every marker: from its own motion (constant velocity) when it was seen in
   the previous frame; when it is missing, from its *anchor* rigid cluster (its position
   in the cluster's frame, stored when it was last seen, carried by the cluster's
   current pose — a Kabsch fit), else by the motion of its linked markers, else by
   coasting for a few frames;
2. **gate**: a point is a candidate for a marker when it lies in the marker's admissible
   region (a ball around the prediction whose radius grows with the time missing), is
   reachable at the marker's speed limit, and — for a marker coming back — keeps every
   link to the markers already placed within its tolerance;
3. **assign** all candidates at once: cost = squared prediction distance in units of the
   gate + the mean squared link residual to the neighbours' predictions (in units of
   each link's tolerance) − a small bonus for a system label that agrees. The bipartite
   gate graph splits into components; one-edge components are taken directly and the
   rest go together to one assignment solve (the Hungarian method, in the kernel) with
   a "missing" option per marker (its cost is the gate), which gives the same optimum
   as one big solve;
4. **re-acquire**: markers lost for longer (or never found) then compete only for the
   points left over, predicted from the clusters' *measured* pose in this frame, with
   hard link gates; what is left after that are ghosts.

The per-frame work is one numba kernel, assignment solves included; it returns to
Python only every `recover_s` (to search for clusters lost for long).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from .graph import ModelArrays, rigid_fit

BIG = 1e9

# indices into the float parameter vector of the kernel
(P_GATE, P_GROW, P_REACQ, P_LINKW, P_LINKGATE, P_CMISS, P_HINT, P_SHORT, P_RIGID, P_RATE, P_KTRAVEL,
 P_KSLACK, P_JUMP) = range(13)


@dataclass
class TrackParams:
    gate_mm: float = 10.0          # admissible radius around a tracked marker's prediction
    grow_mm_per_frame: float = 0.6  # growth of the radius while a marker is missing
    reacquire_mm: float = 60.0     # largest radius for a marker coming back after a long gap
    link_weight: float = 1.0       # weight of link consistency in the assignment cost
    link_gate: float = 1.6         # hard link gate (× tolerance) for returning markers
    hint_bonus: float = 0.5        # cost bonus when the system's label agrees
    short_gap: int = 12            # frames a marker may be missing and still compete in phase A
    rigid_gate_mm: float = 6.0     # radius for a missing cluster member predicted rigidly
    recover_s: float = 0.5         # how often lost clusters are searched for afresh
    key_travel_mm: float = 0.0     # key markers' dip (0: the model's key_travel_mm, else DESIGN's 10 mm)
    key_slack_mm: float = 2.5      # how far a key marker's point may lie off its key's line of travel
    jump_search: bool = True       # re-register a rigid cluster whose prediction finds no points


# weighted rigid fit src → dst: R, t, ok (Horn's closed form, graph.rigid_fit)
_kabsch = rigid_fit


@nb.njit(cache=True)
def _cluster_pose(c, cl_ptr, cl_idx, ref, pos, use, Rc, tc, okc):
    """Pose of cluster c mapping its reference onto `pos` rows flagged in `use`."""
    k0, k1 = cl_ptr[c], cl_ptr[c + 1]
    K = k1 - k0
    src = np.empty((K, 3))
    dst = np.empty((K, 3))
    w = np.zeros(K)
    for k in range(K):
        m = cl_idx[k0 + k]
        for i in range(3):
            src[k, i] = ref[m, i]
            dst[k, i] = pos[m, i]
        if use[m] and not np.isnan(ref[m, 0]):
            w[k] = 1.0
    R, t, ok = _kabsch(src, dst, w)
    for i in range(3):
        tc[c, i] = t[i]
        for j in range(3):
            Rc[c, i, j] = R[i, j]
    okc[c] = ok


@nb.njit(cache=True)
def _find(parent, x):
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@nb.njit(cache=True)
def _link_term(m, p, pts_f, f, adj_ptr, adj_link, la, lb, llen, ltol, nbpos, nbok, lgate, hard):
    """Mean squared link residual of point p for marker m against neighbours placed in
    `nbpos` (flagged by nbok); returns (term, count, violated)."""
    s = 0.0
    cnt = 0
    bad = False
    for q in range(adj_ptr[m], adj_ptr[m + 1]):
        k = adj_link[q]
        o = lb[k] if la[k] == m else la[k]
        if not nbok[o]:
            continue
        dx = pts_f[p, 0] - nbpos[o, 0]
        dy = pts_f[p, 1] - nbpos[o, 1]
        dz = pts_f[p, 2] - nbpos[o, 2]
        r = (np.sqrt(dx * dx + dy * dy + dz * dz) - llen[k]) / ltol[k]
        if hard and abs(r) > lgate:
            bad = True
        s += r * r
        cnt += 1
    if cnt == 0:
        return 0.0, 0, bad
    return s / cnt, cnt, bad


@nb.njit(cache=True)
def _in_key_box(x, r, prm):
    """Whether point x lies where key marker r (its rest position) can be: within the
    slack of it across, and from the slack above it to its travel (the dip) below."""
    h = prm[P_KSLACK]
    return (abs(x[0] - r[0]) <= h and abs(x[1] - r[1]) <= h
            and r[2] - prm[P_KTRAVEL] - h <= x[2] <= r[2] + h)


@nb.njit(cache=True)
def _clamp_key(x, r, prm):
    x[0] = r[0]
    x[1] = r[1]
    x[2] = min(max(x[2], r[2] - prm[P_KTRAVEL]), r[2])


@nb.njit(cache=True)
def _build(f, phase, pts, npts, hint, pred, rad, mode, gap, x_last, last_f, vmax, prm, kref,
           adj_ptr, adj_link, la, lb, llen, ltol, nbpos, nbok, taken, asg,
           er, ec, ecost, buf_rows, buf_cols, buf_cost, wkf, wki):
    """Candidate edges of one phase; one-edge components are assigned at once. Returns the
    number of rows/cols of the rest, whose cost matrix is left in buf_*. wkf (2 rows) and
    wki (7 rows) of markers + points entries are scratch: no allocation per frame."""
    M = pred.shape[0]
    S = npts[f]
    pts_f = pts[f]
    ne = 0
    rate = prm[P_RATE]
    best1 = wkf[0]
    best2 = wkf[1]
    p1 = wki[0]
    p2 = wki[1]
    rcnt = wki[2]
    for m in range(M):
        best1[m] = BIG
        best2[m] = BIG
        rcnt[m] = 0
    for m in range(M):
        if mode[m] != phase:
            continue
        weak = rad[m] < 0
        r2 = rad[m] * rad[m] if not weak else 1e30
        sig2 = (rad[m] / 3.0) ** 2 if not weak else (3.0 * prm[P_REACQ]) ** 2
        hard = phase == 2 or gap[m] > 1
        # tracked markers keep a looser hard gate: a point that breaks a link by far is
        # not the marker (e.g. a fallen marker's point lying still)
        lg = prm[P_LINKGATE] if hard else 2.0 * prm[P_LINKGATE]
        for p in range(S):
            if taken[p]:
                continue
            dx = pts_f[p, 0] - pred[m, 0]
            dy = pts_f[p, 1] - pred[m, 1]
            dz = pts_f[p, 2] - pred[m, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 > r2:
                continue
            if not np.isnan(kref[m, 0]) and not _in_key_box(pts_f[p], kref[m], prm):
                continue
            if last_f[m] >= 0:
                reach = vmax[m] * gap[m] / rate + 2.0 * prm[P_GATE]
                ex = pts_f[p, 0] - x_last[m, 0]
                ey = pts_f[p, 1] - x_last[m, 1]
                ez = pts_f[p, 2] - x_last[m, 2]
                if ex * ex + ey * ey + ez * ez > reach * reach:
                    continue
            lt, cnt, bad = _link_term(m, p, pts_f, f, adj_ptr, adj_link, la, lb, llen, ltol,
                                      nbpos, nbok, lg, True)
            if bad:
                continue
            if phase == 2 and (cnt == 0 or (weak and cnt < 2)):
                continue
            c = d2 / sig2 + prm[P_LINKW] * min(lt, 9.0)
            if hint[f, p] == m:
                c -= prm[P_HINT]
            if c > prm[P_CMISS]:
                continue
            er[ne] = m
            ec[ne] = p
            ecost[ne] = c
            ne += 1
            rcnt[m] = cnt
            if c < best1[m]:
                best2[m] = best1[m]
                p2[m] = p1[m]
                best1[m] = c
                p1[m] = p
            elif c < best2[m]:
                best2[m] = c
                p2[m] = p
    if phase == 2 and ne > 0:
        # a returning marker held by a single link waits while two points fit it about
        # equally (it would take its finger neighbour's point as often as its own)
        k = 0
        for e in range(ne):
            m = er[e]
            close = False
            if best2[m] < BIG:
                dx = pts_f[p1[m], 0] - pts_f[p2[m], 0]
                dy = pts_f[p1[m], 1] - pts_f[p2[m], 1]
                dz = pts_f[p1[m], 2] - pts_f[p2[m], 2]
                close = dx * dx + dy * dy + dz * dz < (2.5 * prm[P_GATE]) ** 2
            if rcnt[m] >= 2 or not close or best2[m] - best1[m] >= 3.0:
                er[k] = er[e]
                ec[k] = ec[e]
                ecost[k] = ecost[e]
                k += 1
        ne = k
    if ne == 0:
        return 0, 0
    # components of the gate graph: rows 0..M-1, cols M..M+S-1
    parent = wki[3]
    size = wki[4]
    for i in range(M + S):
        parent[i] = i
        size[i] = 0
    for e in range(ne):
        a = _find(parent, er[e])
        b = _find(parent, M + ec[e])
        if a != b:
            parent[a] = b
    for e in range(ne):
        size[_find(parent, er[e])] += 1
    nr = 0
    nc = 0
    rowpos = wki[5]
    colpos = wki[6]
    for i in range(M):
        rowpos[i] = -1
    for i in range(S):
        colpos[i] = -1
    for e in range(ne):
        root = _find(parent, er[e])
        if size[root] == 1:
            asg[er[e]] = ec[e]
            taken[ec[e]] = True
        else:
            if rowpos[er[e]] < 0:
                rowpos[er[e]] = nr
                buf_rows[nr] = er[e]
                nr += 1
            if colpos[ec[e]] < 0:
                colpos[ec[e]] = nc
                buf_cols[nc] = ec[e]
                nc += 1
    if nr == 0:
        return 0, 0
    for i in range(nr):
        for j in range(nc):
            buf_cost[i, j] = BIG
    for e in range(ne):
        i = rowpos[er[e]]
        if i >= 0:
            buf_cost[i, colpos[ec[e]]] = ecost[e]
    return nr, nc


@nb.njit(cache=True)
def _neighbourhood_pred(m, lf, a, cl_ptr, cl_idx, adj_ptr, adj_link, la, lb, ref, out_slot,
                        pts, nbpos, nbok, x_last):
    """Prediction of marker m from its anchor cluster's and linked markers placed now:
    a rigid fit of their positions when m was last seen (or of their reference pose if
    m was never seen) onto their positions now; a shift when fewer than 3 are placed."""
    n0 = 0
    if a >= 0:
        n0 = cl_ptr[a + 1] - cl_ptr[a]
    n1 = adj_ptr[m + 1] - adj_ptr[m]
    src = np.zeros((n0 + n1, 3))
    dst = np.zeros((n0 + n1, 3))
    w = np.zeros(n0 + n1)
    pt = np.zeros(3)
    for i in range(3):
        pt[i] = x_last[m, i] if lf >= 0 else ref[m, i]
    if np.isnan(pt[0]):
        return 0, 0.0, 0.0, 0.0
    K = 0
    for q in range(n0 + n1):
        if q < n0:
            o = cl_idx[cl_ptr[a] + q]
        else:
            k = adj_link[adj_ptr[m] + q - n0]
            o = lb[k] if la[k] == m else la[k]
        if o == m or not nbok[o]:
            continue
        dup = False
        for r in range(K):
            if w[r] == o + 1:
                dup = True
        if dup:
            continue
        if lf >= 0:
            if out_slot[lf, o] < 0:
                continue
            for i in range(3):
                src[K, i] = pts[lf, out_slot[lf, o], i]
        else:
            if np.isnan(ref[o, 0]):
                continue
            for i in range(3):
                src[K, i] = ref[o, i]
        for i in range(3):
            dst[K, i] = nbpos[o, i]
        w[K] = o + 1
        K += 1
    if K == 0:
        return 0, 0.0, 0.0, 0.0
    ww = np.zeros(K)
    for r in range(K):
        ww[r] = 1.0
    if K >= 3:
        R, t, ok = _kabsch(src[:K], dst[:K], ww)
        if ok:
            o0 = R[0, 0] * pt[0] + R[0, 1] * pt[1] + R[0, 2] * pt[2] + t[0]
            o1 = R[1, 0] * pt[0] + R[1, 1] * pt[1] + R[1, 2] * pt[2] + t[1]
            o2 = R[2, 0] * pt[0] + R[2, 1] * pt[1] + R[2, 2] * pt[2] + t[2]
            return K, o0, o1, o2
    if K >= 2:
        # two points: the smallest rotation taking the old pair's direction to the new
        # one (Rodrigues), about the pair's midpoint; loops rather than `@`/cross
        u = src[1] - src[0]
        v = dst[1] - dst[0]
        nu = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        nv = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if nu > 1e-6 and nv > 1e-6:
            u = u / nu
            v = v / nv
            ax = np.array([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]])
            sn = np.sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2])
            cs = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
            R = np.eye(3)
            if sn > 1e-9:
                ax = ax / sn
                Kx = np.array([[0.0, -ax[2], ax[1]], [ax[2], 0.0, -ax[0]], [-ax[1], ax[0], 0.0]])
                for i in range(3):
                    for j in range(3):
                        kk = Kx[i, 0] * Kx[0, j] + Kx[i, 1] * Kx[1, j] + Kx[i, 2] * Kx[2, j]
                        R[i, j] += sn * Kx[i, j] + (1.0 - cs) * kk
            q = np.zeros(3)
            for i in range(3):
                q[i] = pt[i] - 0.5 * (src[0, i] + src[1, i])
            o = np.zeros(3)
            for i in range(3):
                o[i] = R[i, 0] * q[0] + R[i, 1] * q[1] + R[i, 2] * q[2] + 0.5 * (dst[0, i] + dst[1, i])
            return 3, o[0], o[1], o[2]
    sh = np.zeros(3)
    for r in range(K):
        for i in range(3):
            sh[i] += dst[r, i] - src[r, i]
    return 1, pt[0] + sh[0] / K, pt[1] + sh[1] / K, pt[2] + sh[2] / K


@nb.njit(cache=True)
def _votes(pts_f, S, pred, gap, cl_idx, k0, k1, t0, t1, t2):
    cnt = 0
    for k in range(k0, k1):
        m = cl_idx[k]
        if gap[m] != 1:
            continue
        for q in range(S):
            dx = pts_f[q, 0] - pred[m, 0] - t0
            dy = pts_f[q, 1] - pred[m, 1] - t1
            dz = pts_f[q, 2] - pred[m, 2] - t2
            if dx * dx + dy * dy + dz * dz <= 9.0:
                cnt += 1
                break
    return cnt


@nb.njit(cache=True)
def _correct_clusters(pts_f, S, pred, nbpos, gap, anchor, cl_ptr, cl_idx, gate):
    """Robust per-cluster translation of the predictions: a fast hand motion the constant
    velocity model misses moves every marker of the hand the same way, and a shift by
    one finger spacing would still keep all links. Two tracked members of each cluster
    propose translations (their prediction to a nearby point); the one that puts the
    most members within 3 mm of a point, if it beats no translation, is applied to
    every tracked marker anchored on the cluster."""
    C = cl_ptr.shape[0] - 1
    M = pred.shape[0]
    for c in range(C):
        k0, k1 = cl_ptr[c], cl_ptr[c + 1]
        base = _votes(pts_f, S, pred, gap, cl_idx, k0, k1, 0.0, 0.0, 0.0)
        tracked = 0
        for k in range(k0, k1):
            if gap[cl_idx[k]] == 1:
                tracked += 1
        if tracked < 3 or base == tracked:
            continue
        best = base
        bt = np.zeros(3)
        used = 0
        for k in range(k0, k1):
            m0 = cl_idx[k]
            if gap[m0] != 1:
                continue
            used += 1
            if used > 2:
                break
            for p in range(S):
                t0 = pts_f[p, 0] - pred[m0, 0]
                t1 = pts_f[p, 1] - pred[m0, 1]
                t2 = pts_f[p, 2] - pred[m0, 2]
                if t0 * t0 + t1 * t1 + t2 * t2 > (2.5 * gate) ** 2:
                    continue
                v = _votes(pts_f, S, pred, gap, cl_idx, k0, k1, t0, t1, t2)
                if v > best:
                    best = v
                    bt[0] = t0
                    bt[1] = t1
                    bt[2] = t2
        if best > base and best >= 3:
            for m in range(M):
                if anchor[m] == c and gap[m] == 1:
                    for i in range(3):
                        pred[m, i] += bt[i]
                        nbpos[m, i] = pred[m, i]


@nb.njit(cache=True)
def _jump_clusters(pts_f, S, pred, nbpos, rad, gap, anchor, cluster_of, cl_ptr, cl_idx, ref, x_last,
                   vmax, prm, jumped):
    """Re-register a rigid cluster that jumped: when the constant-velocity prediction of
    a cluster's recently seen members finds points for too few of them (a hand that
    moved farther in one frame than a finger spacing, faster than it has been moving),
    its pose in this frame is searched afresh among the points within reach (the
    members' speed limit): point triples whose distances match three well-spread
    members, each fitted rigidly and scored by the members it puts on a point (within
    3 mm). A pose that puts at least 4 members on points (all of a smaller cluster), and 2
    more than the prediction did (less, chance could give among many points), moves the
    predictions of every tracked marker anchored on the cluster — members by the pose,
    others (the fingers) by the cluster's motion since the last frame — and flags them
    `jumped`. No cost when predictions hold."""
    C = cl_ptr.shape[0] - 1
    M = pred.shape[0]
    gate = prm[P_GATE]
    rate = prm[P_RATE]
    short = prm[P_SHORT]
    hit_r2 = gate * gate
    tol = 2.5
    for m in range(M):
        jumped[m] = False
    for c in range(C):
        k0, k1 = cl_ptr[c], cl_ptr[c + 1]
        K = k1 - k0
        T = 0
        hits = 0
        for k in range(k0, k1):
            m = cl_idx[k]
            if gap[m] <= short and not np.isnan(ref[m, 0]):
                T += 1
            if gap[m] == 1:
                for p in range(S):
                    dx = pts_f[p, 0] - pred[m, 0]
                    dy = pts_f[p, 1] - pred[m, 1]
                    dz = pts_f[p, 2] - pred[m, 2]
                    if dx * dx + dy * dy + dz * dz <= hit_r2:
                        hits += 1
                        break
        if T < 3 or (hits >= 3 and 2 * hits >= T):
            continue
        # the recent members: their reference (the rigid shape) and last positions
        src = np.zeros((T, 3))
        dst = np.zeros((T, 3))
        mem = np.zeros(T, dtype=np.int64)
        n = 0
        for k in range(k0, k1):
            m = cl_idx[k]
            if gap[m] <= short and not np.isnan(ref[m, 0]):
                for i in range(3):
                    src[n, i] = ref[m, i]
                    dst[n, i] = x_last[m, i]
                mem[n] = m
                n += 1
        Rp, tp, okp = _kabsch(src, dst, np.ones(T))
        if not okp:
            continue
        # the best-spread triple of them
        ba = -1.0
        ia, ib, ic = 0, 1, 2
        for i in range(T):
            for j in range(i + 1, T):
                for l in range(j + 1, T):
                    u0 = src[j, 0] - src[i, 0]
                    u1 = src[j, 1] - src[i, 1]
                    u2 = src[j, 2] - src[i, 2]
                    v0 = src[l, 0] - src[i, 0]
                    v1 = src[l, 1] - src[i, 1]
                    v2 = src[l, 2] - src[i, 2]
                    w0 = u1 * v2 - u2 * v1
                    w1 = u2 * v0 - u0 * v2
                    w2 = u0 * v1 - u1 * v0
                    ar = w0 * w0 + w1 * w1 + w2 * w2
                    if ar > ba:
                        ba = ar
                        ia, ib, ic = i, j, l
        dab = np.sqrt(((src[ia] - src[ib]) ** 2).sum())
        dac = np.sqrt(((src[ia] - src[ic]) ** 2).sum())
        dbc = np.sqrt(((src[ib] - src[ic]) ** 2).sum())
        ma_ = mem[ia]
        reach = vmax[ma_] * min(gap[ma_], short) / rate + gate
        tri = np.zeros((3, 3))
        for i in range(3):
            tri[0, i] = src[ia, i]
            tri[1, i] = src[ib, i]
            tri[2, i] = src[ic, i]
        hit = np.zeros((3, 3))
        best = max(hits, 2)
        bR = np.eye(3)
        bt = np.zeros(3)
        found = False
        allref = np.zeros((K, 3))
        for k in range(K):
            for i in range(3):
                allref[k, i] = ref[cl_idx[k0 + k], i]
        for p in range(S):
            ex = pts_f[p, 0] - x_last[ma_, 0]
            ey = pts_f[p, 1] - x_last[ma_, 1]
            ez = pts_f[p, 2] - x_last[ma_, 2]
            if ex * ex + ey * ey + ez * ez > reach * reach:
                continue
            for q in range(S):
                if q == p:
                    continue
                if abs(np.sqrt(((pts_f[p] - pts_f[q]) ** 2).sum()) - dab) > tol:
                    continue
                for r in range(S):
                    if r == p or r == q:
                        continue
                    if abs(np.sqrt(((pts_f[p] - pts_f[r]) ** 2).sum()) - dac) > tol:
                        continue
                    if abs(np.sqrt(((pts_f[q] - pts_f[r]) ** 2).sum()) - dbc) > tol:
                        continue
                    for i in range(3):
                        hit[0, i] = pts_f[p, i]
                        hit[1, i] = pts_f[q, i]
                        hit[2, i] = pts_f[r, i]
                    R, t, ok = _kabsch(tri, hit, np.ones(3))
                    if not ok:
                        continue
                    cnt = 0
                    for k in range(K):
                        if np.isnan(allref[k, 0]):
                            continue
                        x0 = R[0, 0] * allref[k, 0] + R[0, 1] * allref[k, 1] + R[0, 2] * allref[k, 2] + t[0]
                        x1 = R[1, 0] * allref[k, 0] + R[1, 1] * allref[k, 1] + R[1, 2] * allref[k, 2] + t[1]
                        x2 = R[2, 0] * allref[k, 0] + R[2, 1] * allref[k, 1] + R[2, 2] * allref[k, 2] + t[2]
                        for o in range(S):
                            dx = pts_f[o, 0] - x0
                            dy = pts_f[o, 1] - x1
                            dz = pts_f[o, 2] - x2
                            if dx * dx + dy * dy + dz * dz <= 9.0:
                                cnt += 1
                                break
                    if cnt > best:
                        best = cnt
                        bR = R
                        bt = t
                        found = True
        # a pose that chance could give (three points at the right distances among many)
        # is not taken: at least 4 members on points (all of a smaller cluster), 2 more
        # than the prediction found
        nref = 0
        for k in range(K):
            if not np.isnan(allref[k, 0]):
                nref += 1
        if not found or best < min(nref, 4) or best < hits + 2:
            continue
        # the cluster's motion since the last frame: x → bR Rpᵀ (x − tp) + bt
        D = np.zeros((3, 3))
        for i in range(3):
            for j in range(3):
                D[i, j] = bR[i, 0] * Rp[j, 0] + bR[i, 1] * Rp[j, 1] + bR[i, 2] * Rp[j, 2]
        for m in range(M):
            if anchor[m] != c or gap[m] != 1:
                continue
            if cluster_of[m] == c and not np.isnan(ref[m, 0]):
                for i in range(3):
                    pred[m, i] = bR[i, 0] * ref[m, 0] + bR[i, 1] * ref[m, 1] + bR[i, 2] * ref[m, 2] + bt[i]
                rad[m] = prm[P_RIGID]
            else:
                y0 = x_last[m, 0] - tp[0]
                y1 = x_last[m, 1] - tp[1]
                y2 = x_last[m, 2] - tp[2]
                for i in range(3):
                    pred[m, i] = D[i, 0] * y0 + D[i, 1] * y1 + D[i, 2] * y2 + bt[i]
                rad[m] = 1.5 * gate
            for i in range(3):
                nbpos[m, i] = pred[m, i]
            jumped[m] = True


@nb.njit(cache=True)
def _assign(cost, nr, nc, cmiss, rows, cols, sol_r, sol_c):
    """The frame's assignment solve in the kernel (no return to Python): rows (markers)
    to columns (points) or to their own "missing" option at cost `cmiss`, minimising
    the total — the Hungarian method by shortest augmenting paths on the nr × (nc + nr)
    matrix (`cost[:nr, :nc]`, BIG = no edge). Writes the markers and points matched by
    a real edge into sol_r/sol_c; returns their number."""
    n = nr
    m = nc + nr
    INF = 1e300
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    p = np.zeros(m + 1, dtype=np.int64)
    way = np.zeros(m + 1, dtype=np.int64)
    minv = np.empty(m + 1)
    used = np.empty(m + 1, dtype=np.bool_)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        for j in range(m + 1):
            minv[j] = INF
            used[j] = False
        while True:
            used[j0] = True
            i0 = p[j0]
            delta = INF
            j1 = 0
            for j in range(1, m + 1):
                if not used[j]:
                    if j <= nc:
                        a = cost[i0 - 1, j - 1]
                    else:
                        a = cmiss if j - nc == i0 else BIG
                    cur = a - u[i0] - v[j]
                    if cur < minv[j]:
                        minv[j] = cur
                        way[j] = j0
                    if minv[j] < delta:
                        delta = minv[j]
                        j1 = j
            for j in range(m + 1):
                if used[j]:
                    u[p[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while True:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
            if j0 == 0:
                break
    k = 0
    for j in range(1, nc + 1):
        i = p[j]
        if i > 0 and cost[i - 1, j - 1] < BIG:
            sol_r[k] = rows[i - 1]
            sol_c[k] = cols[j - 1]
            k += 1
    return k


@nb.njit(cache=True, nogil=True)
def advance(f, stage, sol_r, sol_c, n_sol, pts, npts, hint,
            la, lb, llen, ltol, adj_ptr, adj_link, cl_ptr, cl_idx, ref, anchor, cluster_of,
            vmax, lever, prm, kref, out_slot, last_f, x_last, vel, vel_ok, loc, loc_ok, f_stop,
            pred, rad, mode, gap, taken, asg, nbpos, nbok, er, ec, ecost,
            buf_rows, buf_cols, buf_cost, jumped, nsolve):
    """Run frames from `f` to `f_stop` (returns 0, f_stop, 0, 0): every frame's
    assignment is solved here (`_assign`), with no return to Python."""
    F = min(pts.shape[0], f_stop)
    M = pred.shape[0]
    C = cl_ptr.shape[0] - 1
    Rc = np.zeros((max(C, 1), 3, 3))
    tc = np.zeros((max(C, 1), 3))
    okc = np.zeros(max(C, 1), dtype=np.bool_)
    gate = prm[P_GATE]
    short = int(prm[P_SHORT])
    SS = pts.shape[1]
    wkf = np.zeros((2, M + SS + 1))                  # _build's scratch
    prevpos = np.zeros((M, 3))
    wki = np.zeros((7, M + SS + 1), dtype=np.int64)
    while f < F:
        S = npts[f]
        if stage == 0:
            for p in range(S):
                taken[p] = False
            for m in range(M):
                asg[m] = -1
                mode[m] = 0
                nbok[m] = False
                g = f - last_f[m] if last_f[m] >= 0 else 1 << 30
                gap[m] = g
                if g == 1:
                    for i in range(3):
                        pred[m, i] = x_last[m, i] + vel[m, i]
                        nbpos[m, i] = pred[m, i]
                    rad[m] = gate + 0.2 * np.sqrt(vel[m, 0] ** 2 + vel[m, 1] ** 2 + vel[m, 2] ** 2)
                    if not vel_ok[m]:
                        rad[m] += 0.5 * vmax[m] / prm[P_RATE]
                    if not np.isnan(kref[m, 0]):
                        # a key marker stays on its key: the prediction kept in its box
                        _clamp_key(pred[m], kref[m], prm)
                        for i in range(3):
                            nbpos[m, i] = pred[m, i]
                    mode[m] = 1
                    nbok[m] = True
            _correct_clusters(pts[f], S, pred, nbpos, gap, anchor, cl_ptr, cl_idx, gate)
            if prm[P_JUMP] > 0:
                _jump_clusters(pts[f], S, pred, nbpos, rad, gap, anchor, cluster_of, cl_ptr, cl_idx, ref,
                               x_last, vmax, prm, jumped)
            # anchor poses from the markers tracked into this frame, where a missing
            # marker needs one
            for c in range(C):
                okc[c] = False
            for m in range(M):
                a = anchor[m]
                # (a marker lost for long is looked for every 4th frame only, see below)
                if gap[m] > 1 and a >= 0 and not okc[a] and loc_ok[m]:
                    _cluster_pose(a, cl_ptr, cl_idx, ref, pred, nbok, Rc, tc, okc)
            for m in range(M):
                g = gap[m]
                if g == 1:
                    continue
                if not np.isnan(kref[m, 0]):
                    # a key marker's place is known whenever it is missing: its key
                    for i in range(3):
                        pred[m, i] = kref[m, i]
                    pred[m, 2] -= 0.5 * prm[P_KTRAVEL]
                    rad[m] = 0.5 * prm[P_KTRAVEL] + 2.0 * prm[P_KSLACK]
                    mode[m] = 1
                    continue
                a = anchor[m]
                if a >= 0 and okc[a] and loc_ok[m]:
                    for i in range(3):
                        pred[m, i] = (Rc[a, i, 0] * loc[m, 0] + Rc[a, i, 1] * loc[m, 1]
                                      + Rc[a, i, 2] * loc[m, 2] + tc[a, i])
                    if cluster_of[m] == a and g < (1 << 30):
                        rad[m] = prm[P_RIGID] + 0.02 * min(g, 500)
                        mode[m] = 1
                    elif g <= short:
                        rad[m] = gate + prm[P_GROW] * g
                        mode[m] = 1
                    else:
                        mode[m] = 2
                elif g <= short and last_f[m] >= 0:
                    for i in range(3):
                        pred[m, i] = x_last[m, i] + vel[m, i] * g
                    rad[m] = gate + prm[P_GROW] * g
                    mode[m] = 1
                else:
                    mode[m] = 2
            nr, nc = _build(f, stage + 1, pts, npts, hint, pred, rad, mode, gap, x_last, last_f, vmax, prm, kref,
                            adj_ptr, adj_link, la, lb, llen, ltol, nbpos, nbok, taken, asg,
                            er, ec, ecost, buf_rows, buf_cols, buf_cost, wkf, wki)
            n_sol = 0
            if nr > 0:
                n_sol = _assign(buf_cost, nr, nc, prm[P_CMISS], buf_rows, buf_cols, sol_r, sol_c)
                nsolve[0] += 1
            stage = 1
        if stage == 1:
            for k in range(n_sol):
                asg[sol_r[k]] = sol_c[k]
                taken[sol_c[k]] = True
            n_sol = 0
            # measured positions of this frame's phase-A markers
            any2 = False
            for m in range(M):
                nbok[m] = asg[m] >= 0
                if nbok[m]:
                    for i in range(3):
                        nbpos[m, i] = pts[f, asg[m], i]
                if mode[m] == 2:
                    # long-lost markers are looked for every 4th frame (the backward
                    # pass covers the frames between)
                    if gap[m] > 48 and (f + m) % 4 != 0:
                        mode[m] = 0
                    else:
                        any2 = True
            if any2:
                for c in range(C):
                    okc[c] = False
                done_c = np.zeros(max(C, 1), dtype=np.bool_)
                for m in range(M):
                    a = anchor[m]
                    if mode[m] == 2 and a >= 0 and not done_c[a]:
                        _cluster_pose(a, cl_ptr, cl_idx, ref, nbpos, nbok, Rc, tc, okc)
                        done_c[a] = True
                for m in range(M):
                    if mode[m] != 2:
                        continue
                    g = gap[m]
                    a = anchor[m]
                    mode[m] = 0
                    if a >= 0 and okc[a] and loc_ok[m]:
                        for i in range(3):
                            pred[m, i] = (Rc[a, i, 0] * loc[m, 0] + Rc[a, i, 1] * loc[m, 1]
                                          + Rc[a, i, 2] * loc[m, 2] + tc[a, i])
                        rad[m] = min(gate + prm[P_GROW] * min(g, 1 << 20), prm[P_REACQ] * lever[m])
                        mode[m] = 2
                    else:
                        # carried by its anchor's and linked markers placed in this frame
                        lf = last_f[m]
                        K, px, py, pz = _neighbourhood_pred(m, lf, a, cl_ptr, cl_idx, adj_ptr,
                                                            adj_link, la, lb, ref, out_slot, pts,
                                                            nbpos, nbok, x_last)
                        if K > 0:
                            pred[m, 0] = px
                            pred[m, 1] = py
                            pred[m, 2] = pz
                            if lf < 0 or K < 3:
                                rad[m] = -1.0   # a weak prediction: the links decide
                            else:
                                rad[m] = min(gate + prm[P_GROW] * min(g, 1 << 20), prm[P_REACQ] * lever[m])
                            mode[m] = 2
                nr, nc = _build(f, stage + 1, pts, npts, hint, pred, rad, mode, gap, x_last, last_f, vmax,
                                prm, kref, adj_ptr, adj_link, la, lb, llen, ltol, nbpos, nbok, taken, asg,
                                er, ec, ecost, buf_rows, buf_cols, buf_cost, wkf, wki)
                if nr > 0:
                    n_sol = _assign(buf_cost, nr, nc, prm[P_CMISS], buf_rows, buf_cols, sol_r, sol_c)
                    nsolve[0] += 1
            stage = 2
        if stage == 2:
            for k in range(n_sol):
                asg[sol_r[k]] = sol_c[k]
                taken[sol_c[k]] = True
            n_sol = 0
            # commit the frame
            for m in range(M):
                out_slot[f, m] = asg[m]
            # anchor poses of the previous frame, for markers just lost
            need = False
            for m in range(M):
                if asg[m] < 0 and last_f[m] == f - 1 and anchor[m] >= 0:
                    need = True
            if need and f > 0:
                for m in range(M):
                    nbok[m] = out_slot[f - 1, m] >= 0
                    if nbok[m]:
                        for i in range(3):
                            prevpos[m, i] = pts[f - 1, out_slot[f - 1, m], i]
                for c in range(C):
                    okc[c] = False
                done_c = np.zeros(max(C, 1), dtype=np.bool_)
                for m in range(M):
                    a = anchor[m]
                    if asg[m] < 0 and last_f[m] == f - 1 and a >= 0 and not done_c[a]:
                        _cluster_pose(a, cl_ptr, cl_idx, ref, prevpos, nbok, Rc, tc, okc)
                        done_c[a] = True
            for m in range(M):
                p = asg[m]
                if p >= 0:
                    g = gap[m]
                    if g == 1:
                        for i in range(3):
                            vel[m, i] = pts[f, p, i] - x_last[m, i]
                        vel_ok[m] = True
                    else:
                        # velocity of the anchor cluster members seen in both frames
                        a = anchor[m]
                        cnt = 0
                        v = np.zeros(3)
                        if a >= 0 and f > 0:
                            for k in range(cl_ptr[a], cl_ptr[a + 1]):
                                o = cl_idx[k]
                                if o != m and out_slot[f, o] >= 0 and out_slot[f - 1, o] >= 0:
                                    cnt += 1
                                    for i in range(3):
                                        v[i] += pts[f, out_slot[f, o], i] - pts[f - 1, out_slot[f - 1, o], i]
                        for i in range(3):
                            vel[m, i] = v[i] / cnt if cnt > 0 else 0.0
                        vel_ok[m] = cnt > 0
                    for i in range(3):
                        x_last[m, i] = pts[f, p, i]
                    last_f[m] = f
                elif last_f[m] == f - 1 and f > 0:
                    a = anchor[m]
                    if a >= 0 and okc[a]:
                        for i in range(3):
                            s = 0.0
                            for j in range(3):
                                s += Rc[a, j, i] * (x_last[m, j] - tc[a, j])
                            loc[m, i] = s
                        loc_ok[m] = True
            f += 1
            stage = 0
    return 0, f, 0, 0


@dataclass
class TrackResult:
    slot: np.ndarray      # frames × markers: slot of the assigned point, -1 none
    pts: np.ndarray       # the compacted points tracked (frames × slots × 3), not a copy
    solves: int           # frames that needed an assignment solve

    @property
    def pos(self) -> np.ndarray:
        """frames × markers × 3 positions of the labels (NaN where none); made on demand:
        at capture sizes it is a large array, and most callers need the slots only."""
        return positions_of(self.pts, self.slot)


def positions_of(pts: np.ndarray, slot: np.ndarray) -> np.ndarray:
    """frames × markers × 3 from compacted points and slots (-1: NaN)."""
    F, M = slot.shape
    out = np.full((F, M, 3), np.nan)
    ok = slot >= 0
    f = np.nonzero(ok)[0]
    out[ok] = pts[f, slot[ok]]
    return out


def compact_points(positions: np.ndarray, hint_ids: np.ndarray | None = None):
    """Valid points of each frame moved to the front: (pts F×S×3, npts F, order F×S)."""
    valid = ~np.isnan(positions).any(axis=2)
    order = np.argsort(~valid, axis=1, kind="stable")
    pts = np.take_along_axis(positions, order[:, :, None], axis=1)
    npts = valid.sum(axis=1).astype(np.int64)
    hint = np.full(valid.shape, -1, dtype=np.int64)
    if hint_ids is not None:
        hint = np.take_along_axis(np.broadcast_to(hint_ids, valid.shape), order, axis=1).astype(np.int64)
    return np.ascontiguousarray(pts), npts, order, np.ascontiguousarray(hint)


def track(model: ModelArrays, pts: np.ndarray, npts: np.ndarray, hint: np.ndarray, rate: float,
          start: int, start_slots: np.ndarray, params: TrackParams, progress=None,
          recover=None) -> TrackResult:
    """Label frames start..end given the identification `start_slots` (markers → slot at
    frame `start`, -1 unknown). `pts` are compacted points (see `compact_points`)."""
    F, S, _ = pts.shape
    M = model.n
    out_slot = np.full((F, M), -1, dtype=np.int64)
    last_f = np.full(M, -1, dtype=np.int64)
    x_last = np.zeros((M, 3))
    vel = np.zeros((M, 3))
    loc = np.nan_to_num(model.reference.copy())
    loc_ok = ~np.isnan(model.reference).any(axis=1)
    for m in range(M):
        p = start_slots[m]
        if p >= 0:
            out_slot[start, m] = p
            last_f[m] = start
            x_last[m] = pts[start, p]
    cl_ptr = np.zeros(len(model.clusters) + 1, dtype=np.int64)
    for i, c in enumerate(model.clusters):
        cl_ptr[i + 1] = cl_ptr[i] + len(c)
    cl_idx = np.concatenate(model.clusters).astype(np.int64) if model.clusters else np.zeros(0, np.int64)
    ref = np.ascontiguousarray(model.reference)
    # a marker far from its anchor is predicted less well when it comes back: its
    # re-acquisition radius grows with that lever (per 100 mm)
    lever = np.ones(M)
    for m in range(M):
        a = model.anchor[m]
        if a >= 0 and model.cluster_of[m] != a and not np.isnan(ref[m]).any():
            cen = np.nanmean(ref[model.clusters[a]], axis=0)
            lever[m] = max(1.0, float(np.linalg.norm(ref[m] - cen)) / 100.0)
    prm = np.zeros(13)
    prm[P_GATE] = params.gate_mm
    prm[P_GROW] = params.grow_mm_per_frame
    prm[P_REACQ] = params.reacquire_mm
    prm[P_LINKW] = params.link_weight
    prm[P_LINKGATE] = params.link_gate
    prm[P_CMISS] = 9.0 + params.link_weight * params.link_gate ** 2
    prm[P_HINT] = params.hint_bonus
    prm[P_SHORT] = params.short_gap
    prm[P_RIGID] = params.rigid_gate_mm
    prm[P_RATE] = rate
    prm[P_KTRAVEL] = params.key_travel_mm if params.key_travel_mm > 0 else model.key_travel_mm
    prm[P_KSLACK] = params.key_slack_mm
    prm[P_JUMP] = 1.0 if params.jump_search else 0.0
    kref = np.full((M, 3), np.nan)
    if model.is_key.any() and prm[P_KTRAVEL] > 0:
        kref[model.is_key] = model.reference[model.is_key]
    scratch = dict(pred=np.zeros((M, 3)), rad=np.zeros(M), mode=np.zeros(M, np.int64),
                   gap=np.zeros(M, np.int64), taken=np.zeros(max(S, 1), np.bool_),
                   asg=np.full(M, -1, np.int64), nbpos=np.zeros((M, 3)), nbok=np.zeros(M, np.bool_),
                   er=np.zeros(M * max(S, 1), np.int64), ec=np.zeros(M * max(S, 1), np.int64),
                   ecost=np.zeros(M * max(S, 1)), buf_rows=np.zeros(M, np.int64),
                   buf_cols=np.zeros(max(S, 1), np.int64), buf_cost=np.zeros((M, max(S, 1))),
                   jumped=np.zeros(M, np.bool_), nsolve=np.zeros(1, np.int64))
    sol_r = np.zeros(M, np.int64)
    sol_c = np.zeros(M, np.int64)
    vel_ok = np.zeros(M, np.bool_)
    f, stage, n_sol = start + 1, 0, 0
    chunk = max(int(round(params.recover_s * rate)), 1)
    f_stop = min(F, f + chunk)
    while f < F:
        status, f, nr, nc = advance(
            f, stage, sol_r, sol_c, n_sol, pts, npts, hint, model.la, model.lb, model.llen, model.ltol,
            model.adj_ptr, model.adj_link, cl_ptr, cl_idx, ref, model.anchor, model.cluster_of,
            model.vmax, lever, prm, kref, out_slot, last_f, x_last, vel, vel_ok, loc, loc_ok, f_stop,
            **scratch)
        if status == 0:
            if f >= F:
                break
            # every so often: re-identify clusters lost for long among the left-over points
            if recover is not None:
                lost = (last_f < f - chunk) & (model.cluster_of >= 0)
                if lost.any():
                    left = np.ones(npts[f - 1], dtype=bool)
                    used = out_slot[f - 1][out_slot[f - 1] >= 0]
                    left[used[used < len(left)]] = False
                    found = recover(f - 1, out_slot[f - 1], np.flatnonzero(lost), np.flatnonzero(left))
                    for m, p in found.items():
                        out_slot[f - 1, m] = p
                        last_f[m] = f - 1
                        x_last[m] = pts[f - 1, p]
                        vel[m] = 0.0
                        vel_ok[m] = False
            if progress is not None:
                progress((f - start) / max(F - start, 1), f"frame {f}")
            f_stop = min(F, f + chunk)
            stage, n_sol = 0, 0
            continue
        raise RuntimeError(f"tracking kernel stopped with status {status}")   # (it solves in place)
    return TrackResult(out_slot, pts, int(scratch["nsolve"][0]))
