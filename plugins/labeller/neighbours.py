"""Each marker's rigid neighbourhood: the markers that move with it, from the model.

The local-rigidity model of the neighbour tracker (ntrack.py) and fill (nfill.py): a
marker's place is predicted from its neighbours' motion by a rigid fit of their
configuration at a frame where all were seen (a *template*) onto where they are now.
Markers on one body segment, or across a joint near it, keep their configuration from
one frame to the next to within millimetres, whatever the body does over the take —
so the prediction generalises beyond the poses of the calibration frames, unlike a
table of distances with the ranges seen there.

Neighbours are ranked by how little the link to them varied in the calibration frames
(the model's link tolerance, which covers the range seen) plus a small share of the
link's length (nearer markers share more of a segment); markers with too few links
take their nearest markers in the reference pose.
"""

from __future__ import annotations

import numpy as np

from .graph import ModelArrays

# how many neighbours a marker is predicted from (≥ 3 for a rigid fit; a few more
# survive dropouts and out-vote one that moved)
N_NEIGHBOURS = 6
# weight of a link's length against its tolerance when ranking neighbours (mm per mm)
LENGTH_WEIGHT = 0.05
# a neighbour's score may be at most this multiple of the best one's, plus SCORE_SLACK_MM
# (a marker on a still object keeps only its still partners, not the body beside it)
SCORE_RATIO = 3.0
SCORE_SLACK_MM = 5.0


def neighbour_table(ma: ModelArrays, k: int = N_NEIGHBOURS, length_weight: float = LENGTH_WEIGHT) -> np.ndarray:
    """markers × k table of neighbour indices (-1 pads), best first (module docstring)."""
    M = ma.n
    out = np.full((M, k), -1, dtype=np.int64)
    ref = ma.reference
    ref_ok = ~np.isnan(ref).any(axis=1)
    D = np.linalg.norm(ref[:, None] - ref[None], axis=2) if M else np.zeros((0, 0))
    for m in range(M):
        score: dict[int, float] = {}
        for q in range(ma.adj_ptr[m], ma.adj_ptr[m + 1]):
            li = int(ma.adj_link[q])
            o = int(ma.lb[li] if ma.la[li] == m else ma.la[li])
            if o == m or ma.is_key[o] != ma.is_key[m]:
                continue
            s = float(ma.ltol[li] + length_weight * ma.llen[li])
            score[o] = min(score.get(o, np.inf), s)
        best = sorted(score, key=score.get)[:k]
        if best:
            lim = SCORE_RATIO * score[best[0]] + SCORE_SLACK_MM
            best = [o for o in best if score[o] <= lim]
        if len(best) < 3 and ref_ok[m]:
            d = np.where(ref_ok & (np.arange(M) != m) & (ma.is_key == ma.is_key[m]), D[m], np.inf)
            for o in np.argsort(d):
                if len(best) >= 3 or not np.isfinite(d[o]):
                    break
                if int(o) not in best:
                    best.append(int(o))
        out[m, :len(best)] = best
    return out


# pair statistics of a labelled take: at most this many frames are sampled
TAKE_FRAMES = 1500
TAKE_SLACK_MM = 2.0
# the range of a pair's distance over the take: this many standard deviations (a pair
# that parts for a few frames only, a sprinter's foot leaving the block, is no rigid pair)
TAKE_SPREAD = 4.0
# a pair counts when both are seen in this share of the sampled frames
TAKE_MIN_SHARE = 0.2


def take_neighbour_table(pos: np.ndarray, fallback: np.ndarray, k: int = N_NEIGHBOURS,
                         length_weight: float = 0.01) -> np.ndarray:
    """markers × k neighbours learned from a labelled take itself (frames × markers × 3,
    NaN unseen): each marker's partners whose distance varied least over the take (4 standard
    deviations of it, plus `length_weight` of the distance) — the model's calibration
    frames see a few poses only (a sprinter in the blocks is as still as the blocks),
    the tracked take sees them all. Markers seen too rarely keep `fallback`'s row."""
    F, M, _ = pos.shape
    Q = pos[:: max(1, F // TAKE_FRAMES)]
    seen = ~np.isnan(Q).any(axis=2)
    out = fallback.copy()
    with np.errstate(all="ignore"):
        for m in range(M):
            if seen[:, m].sum() < 10:
                continue
            d = np.linalg.norm(Q - Q[:, m:m + 1], axis=2)
            # (4 standard deviations: a quantile range costs ten times as much)
            spread = TAKE_SPREAD * np.nanstd(d, axis=0)
            med = np.nanmean(d, axis=0)
            both = (seen & seen[:, m:m + 1]).sum(axis=0)
            score = spread + length_weight * med
            score[(both < TAKE_MIN_SHARE * seen[:, m].sum()) | (np.arange(M) == m)] = np.inf
            score[~np.isfinite(score)] = np.inf
            best = [int(o) for o in np.argsort(score)[:k] if np.isfinite(score[o])]
            if len(best) < 3:
                continue
            lim = SCORE_RATIO * score[best[0]] + TAKE_SLACK_MM
            best = [o for o in best if score[o] <= lim]
            if len(best) < 3:
                best = [int(o) for o in np.argsort(score)[:3]]
            out[m] = -1
            out[m, :len(best)] = best
    return out


def neighbour_links(ma: ModelArrays, nbr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(length, tolerance) of the model's link to each neighbour in `nbr` (0, 0 where the
    model has no link between them)."""
    L = np.zeros(nbr.shape)
    T = np.zeros(nbr.shape)
    look = {}
    for k in range(len(ma.la)):
        look[(int(ma.la[k]), int(ma.lb[k]))] = k
        look[(int(ma.lb[k]), int(ma.la[k]))] = k
    for m in range(nbr.shape[0]):
        for j, o in enumerate(nbr[m]):
            k = look.get((m, int(o)))
            if o >= 0 and k is not None:
                L[m, j], T[m, j] = ma.llen[k], ma.ltol[k]
    return L, T
