"""`model-from`: learn a marker-set model from a labelled capture of any marker set.

What is learned, and how:
* **links** — pairs whose distance is stable over the frames. For every pair both
  present (leaving out frames far outside its 5–95 % range: a system's swaps), the robust range of the distance (0.5–99.5 % quantiles) is compared with the
  distance itself: a pair is linked when the range is small in mm or relative to the
  length; a minimum spanning tree over the relative range adds the best link of any
  marker that would otherwise be left alone; and every marker keeps *local* links to
  its nearest partners whose distance varies by at most `local_rel` of itself and
  `local_mm` (a skin marker over a joint moves a few mm against the next joint's: such
  a link is loose but it is what ties a finger to its hand — without it a fingertip
  pair hangs on one symmetric link and the place of each is unknown). `tolerance_mm`
  covers the observed range with a margin for noise.
* **rigid clusters** — groups of ≥ 3 markers whose pairwise distances vary no more than
  measurement noise explains (per-marker noise is estimated from second differences and
  taken out of the distance variance), grown greedily as cliques.
* **reference pose** — the mean pose: each marker's mean position in the frame of its
  anchor cluster (mean shape for cluster members), placed by that cluster's pose in the
  first frame where the whole cluster is seen.
* **speed limits** — per marker, 1.5 × the 99.9th percentile speed + 300 mm/s.
* **key markers** (`KEY_<midi>`) — fixed to the piano: no cluster; the reference is the
  key at rest (the top of its travel), and `key_travel_mm` the keyboard's dip (10 mm).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import minimum_spanning_tree

from workbench.errors import InputError
from workbench.model import Capture, Link, Marker, MarkerSet

from .graph import KEY_DIP_MM, anchors, kabsch, kabsch_batch

MAX_FRAMES = 6000


def calibration_frames(present: np.ndarray, a: int, b: int) -> tuple[np.ndarray, dict[int, tuple[int, int]]]:
    """The frames a model is learned from: `a:b`, and for every marker never seen there
    the same number of frames from its first appearance after (or before) that range —
    a marker occluded through the calibration frames is still part of the marker set.
    Returns (sorted frame indices, {marker: (first, end) of its own frames})."""
    n = b - a
    take = [np.arange(a, b)]
    late: dict[int, tuple[int, int]] = {}
    F = present.shape[0]
    for m in np.flatnonzero(~present[a:b].any(axis=0)):
        f = np.flatnonzero(present[:, m])
        f0 = int(f[f >= b][0]) if (f >= b).any() else int(f[0])
        span = (f0, min(F, f0 + n))
        late[int(m)] = span
        take.append(np.arange(*span))
    return np.unique(np.concatenate(take)), late


def learn_model(cap: Capture, frames: tuple[int, int] | None = None, link_mm: float = 6.0,
                link_rel: float = 0.06, rigid_std_mm: float = 0.35, name: str = "",
                local_links: int = 3, local_rel: float = 0.3, local_mm: float = 15.0,
                min_links: int = 2, wide_rel: float = 0.7, wide_mm: float = 150.0,
                report: dict | None = None) -> MarkerSet:
    """A `MarkerSet` learned from a labelled capture (see module docstring). Markers
    never seen in `frames` are learned from their own first frames (`calibration_frames`);
    `report`, when given, receives the frames used (`frames`, `late_markers`)."""
    src = cap.source or None
    names = [n for n in cap.names if not n.startswith("*")]
    if not names:
        raise InputError(src, "capture is not labelled (only raw slots *0, *1, …): model-from needs marker names")
    if len(names) < 2:
        raise InputError(src, "capture labels fewer than two markers")
    if cap.rate <= 0 or not np.isfinite(cap.rate):
        raise InputError(src, f"frame rate {cap.rate} is not positive")
    sel = cap.select(names)
    whole = sel.present
    if not whole.any():
        raise InputError(src, "every frame of the capture is empty (all NaN)")
    never = [n for n, k in zip(names, whole.sum(axis=0)) if k == 0]
    if never:
        raise InputError(src, f"markers never seen in the capture: {', '.join(never[:5])}"
                              + (f" and {len(never) - 5} more" if len(never) > 5 else ""))
    if frames is not None:
        a, b = frames
        if not (0 <= a < b <= sel.n_frames):
            raise InputError(src, f"--frames {a}:{b} is outside the capture's 0:{sel.n_frames}")
    else:
        a, b = 0, sel.n_frames
    take, late = calibration_frames(whole, a, b)
    if report is not None:
        report["frames"] = (a, b)
        report["late_markers"] = {names[m]: span for m, span in late.items()}
    P = sel.positions[take]
    pres = whole[take]
    # consecutive rows of P that are not consecutive frames (a late marker's own frames
    # follow the calibration range): no velocity across them
    joins = np.flatnonzero(np.diff(take) != 1)
    M = len(names)
    is_key = np.array([n.upper().startswith("KEY_") for n in names], dtype=bool)
    stride = max(1, P.shape[0] // MAX_FRAMES)
    Q = P[::stride]
    # per-marker noise from second differences (robust to the motion itself)
    d2 = P[2:] - 2 * P[1:-1] + P[:-2]
    if len(joins):
        d2[np.clip(np.concatenate([joins - 1, joins]), 0, max(len(d2) - 1, 0))] = np.nan
    mad = np.nanmedian(np.abs(d2 - np.nanmedian(d2, axis=0)), axis=(0, 2)) if len(d2) else np.zeros(M)
    noise = np.nan_to_num(1.4826 * mad / np.sqrt(6.0), nan=0.5)
    # pair statistics
    iu, ju = np.triu_indices(M, 1)
    med = np.full(len(iu), np.nan)
    mid_ = np.full(len(iu), np.nan)
    rng_ = np.full(len(iu), np.inf)
    std = np.full(len(iu), np.inf)
    count = np.zeros(len(iu), dtype=int)
    for k0 in range(0, len(iu), 256):
        ii, jj = iu[k0:k0 + 256], ju[k0:k0 + 256]
        d = np.linalg.norm(Q[:, ii] - Q[:, jj], axis=2)
        with np.errstate(all="ignore"):
            # frames far outside the pair's usual range are the system's swaps and
            # strays, not the pair's motion: left out of its statistics
            q05, mid, q95 = np.nanquantile(d, [0.05, 0.5, 0.95], axis=0)
            d[np.abs(d - mid) > 1.5 * (q95 - q05) + 2.0] = np.nan
            lo, mid, hi = np.nanquantile(d, [0.005, 0.5, 0.995], axis=0)
            med[k0:k0 + 256] = mid
            mid_[k0:k0 + 256] = 0.5 * (lo + hi)
            rng_[k0:k0 + 256] = hi - lo
            std[k0:k0 + 256] = np.nanstd(d, axis=0)
        count[k0:k0 + 256] = (~np.isnan(d)).sum(axis=0)
    # (no pair with a key marker: see below)
    # (a pair counts when seen together in a fifth of the frames where the rarer of the
    # two is seen: a late marker's frames are a fraction of all the frames learned from)
    seen = (~np.isnan(Q).any(axis=2)).sum(axis=0)
    enough = (count >= np.maximum(10, 0.2 * np.minimum(seen[iu], seen[ju]))) & ~(is_key[iu] | is_key[ju])
    rel = np.where(enough & (med > 0), rng_ / np.maximum(med, 1e-9), np.inf)
    stable = enough & (((rng_ <= link_mm) & (rel <= 0.3)) | ((rel <= link_rel) & (rng_ <= 3 * link_mm)))
    # spanning tree over relative range: no marker left without a link if one is usable
    W = np.zeros((M, M))
    fin = np.isfinite(rel) & (rel <= 0.15)
    W[iu[fin], ju[fin]] = rel[fin] + 1e-6
    mst = minimum_spanning_tree(W).tocoo()
    tree = {(min(a, b), max(a, b)) for a, b in zip(mst.row, mst.col)}
    pair_id = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(iu, ju))}
    chosen = set(np.flatnonzero(stable).tolist()) | {pair_id[p] for p in tree}
    # local links: each marker's nearest partners at a loosely stable distance
    loose = enough & (rel <= local_rel) & (rng_ <= local_mm)
    for i in range(M):
        ks = np.flatnonzero(loose & ((iu == i) | (ju == i)))
        for k in ks[np.argsort(med[ks])][:local_links]:
            chosen.add(int(k))
    # every marker keeps at least `min_links` near links: one link leaves a marker free
    # on a sphere about its partner (a fingertip on its PIP alone is found anywhere
    # round it). The extra link goes along the chain — to a partner of its partners
    # (a NAIL's MCP through its PIP: ±20 mm, yet it holds the tip to its own finger;
    # measured: without it the learned model lost 6 % of the fingertips, and with the
    # least-varying partner of all instead, the hand's dorsum, two fingertips took
    # each other's points), the least varying such partner; else any near partner.
    near = np.zeros(len(iu), dtype=bool)
    near[list(chosen)] = True
    near &= med <= wide_mm
    wide = enough & (rel <= wide_rel) & (med <= wide_mm)
    for i in np.flatnonzero(~is_key):
        mine = np.flatnonzero(near & ((iu == i) | (ju == i)))
        need = min_links - len(mine)
        if need <= 0:
            continue
        partners = set(np.where(iu[mine] == i, ju[mine], iu[mine]).tolist())
        two: dict[int, float] = {}      # partner of a partner: the range of that link
        for p in partners:
            pk = np.flatnonzero(near & ((iu == p) | (ju == p)))
            for k, q in zip(pk, np.where(iu[pk] == p, ju[pk], iu[pk])):
                if q != i and q not in partners:
                    two[int(q)] = min(two.get(int(q), np.inf), float(rng_[k]))
        ks = np.flatnonzero(wide & ~near & ((iu == i) | (ju == i)))
        other = np.where(iu[ks] == i, ju[ks], iu[ks])
        on = np.isin(other, list(two))
        # along the straightest chain: through the partner's tightest link (a middle
        # NAIL's PIP is tied to its own MCP more tightly than to the index's)
        chain = ks[on][np.argsort([two[int(q)] for q in other[on]], kind="stable")]
        for pool in (chain, ks[np.argsort(rng_[ks])]):
            pool = np.array([k for k in pool if not near[k]], dtype=int)
            for k in pool[:need]:
                chosen.add(int(k))
                near[k] = True
                need -= 1
            if need <= 0:
                break
    links = []
    for k in sorted(chosen):
        a, b = int(iu[k]), int(ju[k])
        if is_key[a] or is_key[b]:
            # a key marker is fixed to the piano: its distance to a still marker (a
            # shoulder, another key) is stable only while the key is up — such a link
            # is false during every keystroke; the tracker holds a key marker to its
            # key's line of travel instead
            continue
        # the link's length is the middle of its observed range, not the median: a
        # finger's links spend most time near one end (measured: a NAIL–PIP median
        # 2 mm from the top of its range made the learned tolerance reject fingertips)
        tol = 0.5 * rng_[k] * 1.25 + 2.0 * np.hypot(noise[a], noise[b]) + 0.5
        links.append(Link(names[a], names[b], float(mid_[k]), float(tol)))
    # rigid clusters: noise-corrected distance spread
    var_true = std ** 2 - (noise[iu] ** 2 + noise[ju] ** 2)
    rigid = enough & (np.sqrt(np.maximum(var_true, 0.0)) <= rigid_std_mm) & (med < 400.0)
    # keys are fixed to the piano, not a rigid body: two keys never pressed together
    # keep their distance, yet each moves alone
    rigid &= ~(is_key[iu] | is_key[ju])
    R = np.zeros((M, M), dtype=bool)
    R[iu[rigid], ju[rigid]] = True
    R |= R.T
    clusters = _cliques(R)
    cluster_of = np.full(M, -1)
    for ci, c in enumerate(clusters):
        cluster_of[c] = ci
    li = {n: i for i, n in enumerate(names)}
    la = np.array([li[l.a] for l in links], dtype=np.int64)
    lb = np.array([li[l.b] for l in links], dtype=np.int64)
    ll = np.array([l.length_mm for l in links])
    anc = anchors(M, la, lb, ll, cluster_of)
    reference = _mean_pose(P, pres, clusters, anc)
    # speed limits
    v = np.linalg.norm(np.diff(P, axis=0), axis=2) * sel.rate
    v[joins] = np.nan
    with np.errstate(all="ignore"):
        q = np.nanquantile(v, 0.999, axis=0) if len(v) else np.zeros(M)
    q = np.nan_to_num(q, nan=1000.0)
    speeds = {n: float(1.5 * s + 300.0) for n, s in zip(names, q)}
    speeds["*"] = float(max(speeds.values()))
    markers = [Marker(n, f"cluster{cluster_of[i]}" if cluster_of[i] >= 0 else "") for i, n in enumerate(names)]
    ref = {names[i]: reference[i] for i in range(M) if np.all(np.isfinite(reference[i]))}
    key_markers = [n for n in names if n.upper().startswith("KEY_")]
    for i in np.flatnonzero(is_key):
        # a key marker's reference is its key at rest: the top of its travel
        # (robustly: the system's labels put other points on a key marker at times —
        # a fingertip above the key — so the top of all its heights is no rest pose;
        # a key is up most of the time: its median place, then the top of the points
        # on its line of travel near it)
        z = P[pres[:, i], i]
        med = np.median(z, axis=0)
        on = (np.linalg.norm(z[:, :2] - med[:2], axis=1) <= 3.0) & (np.abs(z[:, 2] - med[2]) <= KEY_DIP_MM + 3.0)
        z = z[on] if on.sum() >= 3 else z
        rest = z[z[:, 2] >= np.quantile(z[:, 2], 0.9) - 1.0]
        ref[names[i]] = np.median(rest, axis=0)
    ms = MarkerSet(markers, links, ref, [[names[i] for i in c] for c in clusters], speeds,
                   key_markers, name or "learned")
    if key_markers:
        # the key dip is the keyboard's (DESIGN §7), not learned: a system capture's
        # swaps and strays make a key marker's range of heights look twice as deep
        ms.key_travel_mm = KEY_DIP_MM
    return ms


def _cliques(R: np.ndarray) -> list[list[int]]:
    """Greedy disjoint cliques of ≥ 3 in a boolean adjacency matrix (largest first)."""
    M = len(R)
    free = np.ones(M, dtype=bool)
    out = []
    while True:
        deg = np.where(free, (R & free[None, :]).sum(axis=1), -1)
        seed = int(np.argmax(deg))
        if deg[seed] < 2:
            break
        clique = [seed]
        cand = [j for j in np.argsort(-deg) if free[j] and R[seed, j]]
        for j in cand:
            if all(R[j, k] for k in clique):
                clique.append(int(j))
        if len(clique) >= 3:
            out.append(sorted(clique))
            free[clique] = False
        else:
            free[seed] = False
    return out


def _mean_pose(P: np.ndarray, pres: np.ndarray, clusters: list[list[int]], anc: np.ndarray) -> np.ndarray:
    """Mean local positions in each anchor cluster's frame, all placed by the clusters'
    poses at one frame (the first with the most markers seen); markers without an anchor
    keep their position at that frame (or their first seen one)."""
    F, M, _ = P.shape
    f_ref = int(np.argmax(pres.sum(axis=1)))
    ref = np.full((M, 3), np.nan)
    for i in range(M):
        f = np.flatnonzero(pres[:, i])
        if len(f):
            ref[i] = P[f_ref, i] if pres[f_ref, i] else P[f[0], i]
    for ci, c in enumerate(clusters):
        c = np.asarray(c)
        full = np.flatnonzero(pres[:, c].all(axis=1))
        if len(full) == 0:
            continue
        take = full[:: max(1, len(full) // 2000)]
        shape = P[take[0], c]
        for _ in range(2):   # Procrustes mean shape
            Rb, tb, ok = kabsch_batch(shape, P[take][:, c], np.ones((len(take), len(c)), bool))
            local = np.einsum("fji,fkj->fki", Rb, P[take][:, c] - tb[:, None])
            shape = local.mean(axis=0)
        Rb, tb, ok = kabsch_batch(shape, P[:, c], pres[:, c])
        okf = np.flatnonzero(ok)
        f0 = int(okf[np.argmin(np.abs(okf - f_ref))])
        R0, t0 = Rb[f0], tb[f0]
        ref[c] = shape @ R0.T + t0
        members = np.flatnonzero((anc == ci) & ~np.isin(np.arange(M), c))
        for i in members:
            g = ok & pres[:, i]
            if not g.any():
                continue
            loc = np.einsum("fji,fj->fi", Rb[g], P[g, i] - tb[g]).mean(axis=0)
            ref[i] = R0 @ loc + t0
    return ref
