"""The marker-set model as arrays the labeller's loops use: link table, parts, anchors.

* links as index arrays (a, b, length, tolerance) and a CSR adjacency;
* *parts*: connected components of the link graph (e.g. each arm with its hand);
* each marker's *anchor*: the rigid cluster it is predicted from when it is missing —
  its own cluster, else the cluster nearest along the links (fewest hops, then
  shortest link length), else none;
* Kabsch rigid fits, shared by init, tracking and fill.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numba as nb
import numpy as np

from workbench.model import MarkerSet

# DESIGN §7: a key dips 10 mm — the travel of a key marker when the model states none
KEY_DIP_MM = 10.0


@dataclass
class ModelArrays:
    names: list[str]
    la: np.ndarray          # links: marker index a
    lb: np.ndarray          # links: marker index b
    llen: np.ndarray        # link length (mm)
    ltol: np.ndarray        # link tolerance (mm)
    adj_ptr: np.ndarray     # CSR over markers: link ids touching each marker
    adj_link: np.ndarray
    clusters: list[np.ndarray]
    cluster_of: np.ndarray  # marker → its own cluster id or -1
    anchor: np.ndarray      # marker → cluster id it is predicted from, or -1
    part_of: np.ndarray     # marker → connected component id
    n_parts: int
    reference: np.ndarray   # markers × 3 (NaN where the model has none)
    vmax: np.ndarray        # max speed per marker (mm/s)
    is_key: np.ndarray      # markers fixed to the piano (the model's key_markers)
    key_travel_mm: float    # their travel below the reference (the key dip)

    @property
    def n(self) -> int:
        return len(self.names)

    def neighbours(self, i: int) -> list[tuple[int, int]]:
        """(other marker, link id) for every link of marker i."""
        out = []
        for k in self.adj_link[self.adj_ptr[i]: self.adj_ptr[i + 1]]:
            out.append((int(self.lb[k] if self.la[k] == i else self.la[k]), int(k)))
        return out


def model_arrays(ms: MarkerSet, default_speed: float = 4000.0, complete: bool = True) -> ModelArrays:
    """The model as arrays; with `complete`, markers the model leaves loosely tied (no
    link, or no path along links to a rigid cluster) get *reference links*
    to their nearest markers in the reference pose (see `reference_links`)."""
    names = ms.names
    idx = {n: i for i, n in enumerate(names)}
    M = len(names)
    la = np.array([idx[l.a] for l in ms.links], dtype=np.int64)
    lb = np.array([idx[l.b] for l in ms.links], dtype=np.int64)
    llen = np.array([l.length_mm for l in ms.links], dtype=float)
    ltol = np.array([max(l.tolerance_mm, 0.3) for l in ms.links], dtype=float)
    clusters = [np.array([idx[n] for n in c if n in idx], dtype=np.int64) for c in ms.clusters]
    clusters = [c for c in clusters if len(c) >= 3]
    cluster_of = np.full(M, -1, dtype=np.int64)
    for ci, c in enumerate(clusters):
        cluster_of[c] = ci
    if complete:
        keys = np.array([n in set(ms.key_markers) for n in names], dtype=bool)
        ea, eb, el, et = reference_links(ms.reference_array(), la, lb, llen, cluster_of, keys)
        la, lb = np.concatenate([la, ea]), np.concatenate([lb, eb])
        llen, ltol = np.concatenate([llen, el]), np.concatenate([ltol, et])
    ptr, lst = csr_links(M, la, lb)
    part = components(M, la, lb)
    anchor = anchors(M, la, lb, llen, cluster_of)
    vmax = np.array([ms.speed_limit(n, default_speed) for n in names], dtype=float)
    is_key = np.array([n in set(ms.key_markers) for n in names], dtype=bool)
    travel = float(getattr(ms, "key_travel_mm", 0.0)) or KEY_DIP_MM
    return ModelArrays(names, la, lb, llen, ltol, ptr, lst, clusters, cluster_of, anchor, part,
                       int(part.max()) + 1 if M else 0, ms.reference_array(), vmax, is_key, travel)


def reference_links(ref: np.ndarray, la: np.ndarray, lb: np.ndarray, llen: np.ndarray,
                    cluster_of: np.ndarray, keys: np.ndarray, k: int = 3, near_mm: float = 120.0,
                    rel_tol: float = 0.25, min_tol: float = 3.0, far_mm: float = 400.0):
    """Links to add for markers the model leaves loosely tied — no link, or no path
    along links to a rigid cluster, or a single link (a calibration that links only what stayed
    within 2 mm leaves a finger's NAIL–PIP pair hanging alone, key markers unlinked):
    to the marker's `k` nearest in the reference pose within `near_mm` (its two
    nearest within `far_mm` when none is that near; markers on keys
    only to markers on keys, others only to others), length from the reference pose,
    tolerance `rel_tol` of it (≥ `min_tol`) — loose, as the pose changes, but it ties
    the marker to its neighbourhood. Returns arrays (a, b, length, tolerance)."""
    M = len(ref)
    ok = ~np.isnan(ref).any(axis=1)
    deg = np.bincount(np.concatenate([la, lb]).astype(np.int64), minlength=M)
    anc = anchors(M, la, lb, llen, cluster_of)
    have = {(int(min(a, b)), int(max(a, b))) for a, b in zip(la, lb)}
    out: list[tuple[int, int, float, float]] = []
    D = np.linalg.norm(ref[:, None] - ref[None], axis=2) if M else np.zeros((0, 0))
    for m in np.flatnonzero(ok & ((deg < 2) | (anc < 0))):
        d = np.where(ok & (keys == keys[m]) & (np.arange(M) != m), D[m], np.inf)
        order = np.argsort(d)
        # the near ones; a marker with none near (an elbow) takes its two nearest
        near = [j for j in order[:k] if d[j] <= near_mm] or [j for j in order[:2] if d[j] <= far_mm]
        for j in near:
            p = (int(min(m, j)), int(max(m, j)))
            if p in have:
                continue
            have.add(p)
            out.append((p[0], p[1], float(d[j]), max(min_tol, rel_tol * float(d[j]))))
    if not out:
        return (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
    a, b, L, T = zip(*out)
    return np.array(a, np.int64), np.array(b, np.int64), np.array(L), np.array(T)


def csr_links(M: int, la: np.ndarray, lb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ends = np.concatenate([la, lb])
    lid = np.concatenate([np.arange(len(la)), np.arange(len(la))])
    order = np.argsort(ends, kind="stable")
    ptr = np.zeros(M + 1, dtype=np.int64)
    np.add.at(ptr, ends + 1, 1)
    return np.cumsum(ptr), lid[order].astype(np.int64)


def components(M: int, la: np.ndarray, lb: np.ndarray) -> np.ndarray:
    parent = list(range(M))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in zip(la, lb):
        ra, rb = find(int(a)), find(int(b))
        if ra != rb:
            parent[ra] = rb
    roots = [find(i) for i in range(M)]
    uniq = {r: k for k, r in enumerate(dict.fromkeys(roots))}
    return np.array([uniq[r] for r in roots], dtype=np.int64)


def anchors(M: int, la: np.ndarray, lb: np.ndarray, llen: np.ndarray,
            cluster_of: np.ndarray) -> np.ndarray:
    """Nearest cluster along the links (fewest hops, then shortest path length)."""
    adj: list[list[tuple[int, float]]] = [[] for _ in range(M)]
    for a, b, L in zip(la, lb, llen):
        adj[int(a)].append((int(b), float(L)))
        adj[int(b)].append((int(a), float(L)))
    out = np.full(M, -1, dtype=np.int64)
    for i in range(M):
        if cluster_of[i] >= 0:
            out[i] = cluster_of[i]
            continue
        best = (np.inf, np.inf, -1)
        seen = {i: (0, 0.0)}
        q = deque([i])
        while q:
            u = q.popleft()
            h, d = seen[u]
            if h > best[0]:
                break
            if cluster_of[u] >= 0 and (h, d) < best[:2]:
                best = (h, d, int(cluster_of[u]))
            for v, L in adj[u]:
                if v not in seen or seen[v][0] == h + 1 and seen[v][1] > d + L:
                    if v not in seen:
                        q.append(v)
                    seen[v] = (h + 1, d + L)
        out[i] = best[2]
    return out


def kabsch(src: np.ndarray, dst: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimising Σ w |R src + t − dst|² (rows are points)."""
    if w is None:
        w = np.ones(len(src))
    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    H = (src - cs).T @ ((dst - cd) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ D @ U.T
    return R, cd - R @ cs


@nb.njit(cache=True)
def _jacobi4(N, V):
    """Eigen-decomposition of a symmetric 4×4 matrix by cyclic Jacobi rotations: N is
    overwritten with (nearly) its eigenvalues on the diagonal, V with the eigenvectors
    (columns). A fixed small problem: loops beat a LAPACK call's overhead."""
    for i in range(4):
        for j in range(4):
            V[i, j] = 1.0 if i == j else 0.0
    for sweep in range(12):
        off = 0.0
        scale = 0.0
        for i in range(4):
            scale += N[i, i] * N[i, i]
            for j in range(i + 1, 4):
                off += N[i, j] * N[i, j]
        if off <= 1e-22 * max(scale, 1e-300):
            return
        for p in range(3):
            for q in range(p + 1, 4):
                apq = N[p, q]
                if abs(apq) < 1e-300:
                    continue
                theta = (N[q, q] - N[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                sn = t * c
                for k in range(4):
                    akp = N[k, p]
                    akq = N[k, q]
                    N[k, p] = c * akp - sn * akq
                    N[k, q] = sn * akp + c * akq
                for k in range(4):
                    apk = N[p, k]
                    aqk = N[q, k]
                    N[p, k] = c * apk - sn * aqk
                    N[q, k] = sn * apk + c * aqk
                for k in range(4):
                    vkp = V[k, p]
                    vkq = V[k, q]
                    V[k, p] = c * vkp - sn * vkq
                    V[k, q] = sn * vkp + c * vkq


@nb.njit(cache=True)
def rigid_fit(src, dst, w):
    """Weighted rigid fit src → dst (K×3 each, rows with w > 0): Horn's closed form —
    the rotation is the unit quaternion of the largest eigenvalue of a symmetric 4×4
    matrix built from the cross-covariance; always a proper rotation, exact for
    coplanar points. Returns R (3×3), t (3,), ok (≥ 3 points, not collinear)."""
    R = np.eye(3)
    t = np.zeros(3)
    sw = 0.0
    cs = np.zeros(3)
    cd = np.zeros(3)
    n = 0
    for k in range(src.shape[0]):
        if w[k] > 0:
            n += 1
            sw += w[k]
            for i in range(3):
                cs[i] += w[k] * src[k, i]
                cd[i] += w[k] * dst[k, i]
    if n < 3:
        return R, t, False
    for i in range(3):
        cs[i] /= sw
        cd[i] /= sw
    H = np.zeros((3, 3))
    for k in range(src.shape[0]):
        if w[k] > 0:
            for i in range(3):
                a = w[k] * (src[k, i] - cs[i])
                for j in range(3):
                    H[i, j] += a * (dst[k, j] - cd[j])
    Sxx, Sxy, Sxz = H[0, 0], H[0, 1], H[0, 2]
    Syx, Syy, Syz = H[1, 0], H[1, 1], H[1, 2]
    Szx, Szy, Szz = H[2, 0], H[2, 1], H[2, 2]
    N = np.empty((4, 4))
    N[0, 0] = Sxx + Syy + Szz
    N[0, 1] = Syz - Szy
    N[0, 2] = Szx - Sxz
    N[0, 3] = Sxy - Syx
    N[1, 1] = Sxx - Syy - Szz
    N[1, 2] = Sxy + Syx
    N[1, 3] = Szx + Sxz
    N[2, 2] = -Sxx + Syy - Szz
    N[2, 3] = Syz + Szy
    N[3, 3] = -Sxx - Syy + Szz
    for i in range(4):
        for j in range(i):
            N[i, j] = N[j, i]
    V = np.empty((4, 4))
    _jacobi4(N, V)
    b = 0
    for i in range(1, 4):
        if N[i, i] > N[b, b]:
            b = i
    l2 = -1e300
    for i in range(4):
        if i != b and N[i, i] > l2:
            l2 = N[i, i]
    # collinear points: the two largest eigenvalues coincide (any turn about the line fits)
    if N[b, b] - l2 <= 1e-6 * max(abs(N[b, b]), 1e-12):
        return R, t, False
    q0, qx, qy, qz = V[0, b], V[1, b], V[2, b], V[3, b]
    R[0, 0] = q0 * q0 + qx * qx - qy * qy - qz * qz
    R[0, 1] = 2.0 * (qx * qy - q0 * qz)
    R[0, 2] = 2.0 * (qx * qz + q0 * qy)
    R[1, 0] = 2.0 * (qy * qx + q0 * qz)
    R[1, 1] = q0 * q0 - qx * qx + qy * qy - qz * qz
    R[1, 2] = 2.0 * (qy * qz - q0 * qx)
    R[2, 0] = 2.0 * (qz * qx - q0 * qy)
    R[2, 1] = 2.0 * (qz * qy + q0 * qx)
    R[2, 2] = q0 * q0 - qx * qx - qy * qy + qz * qz
    for i in range(3):
        t[i] = cd[i] - (R[i, 0] * cs[0] + R[i, 1] * cs[1] + R[i, 2] * cs[2])
    return R, t, True


@nb.njit(cache=True)
def _fit_frames(src, dst, valid, R, t, ok):
    F = dst.shape[0]
    K = dst.shape[1]
    w = np.zeros(K)
    for f in range(F):
        for k in range(K):
            w[k] = 1.0 if valid[f, k] else 0.0
        Rf, tf, okf = rigid_fit(src[f], dst[f], w)
        R[f] = Rf
        t[f] = tf
        ok[f] = okf


def kabsch_batch(src: np.ndarray, dst: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame rigid fits. src: K×3 (a fixed shape) or F×K×3; dst F×K×3; valid F×K.
    Returns R (F×3×3), t (F×3) and ok (F: at least 3 valid points, not collinear)."""
    F, K, _ = dst.shape
    if src.ndim == 2:
        src = np.broadcast_to(src, (F, K, 3))
    valid = valid & ~np.isnan(dst).any(axis=2) & ~np.isnan(src).any(axis=2)
    R = np.tile(np.eye(3), (F, 1, 1))
    t = np.zeros((F, 3))
    ok = np.zeros(F, dtype=np.bool_)
    _fit_frames(np.ascontiguousarray(np.nan_to_num(src), dtype=float), np.ascontiguousarray(np.nan_to_num(dst), dtype=float),
                np.ascontiguousarray(valid), R, t, ok)
    return R, t, ok
