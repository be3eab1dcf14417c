"""Gap fill from the neighbours' motion, with an error estimate for every filled point.

For each run of frames a marker is missing, in every frame of it: the marker's place
is carried from each end of the gap by its neighbours (neighbours.py) seen in that
frame — a rigid fit of their configuration at the gap's end onto their places now
(Vicon's "rigid body fill" with the marker's own best partners) — and the two carried
places are blended by time (the nearer end weighs more). Where no neighbour is seen
the place is a cubic Hermite interpolation between the gap's ends (kind
"interpolation"); a gap at the capture's end is carried from its one end only.
A second round fills what the first could not with the first round's fills as
neighbours.

The **error estimate** of a filled point (mm) adds what the fill knows it does not
know: half the disagreement between the two carried places, the rigid fits' rms
residuals, a drift that grows with the distance (frames) to the nearer measured end,
more for a one-sided fill, most for interpolation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from .ntrack import nb_predict

# fill kinds (the `kind` array's codes; 0: not filled)
KINDS = {1: "rigid neighbours", 2: "one-sided neighbours", 3: "interpolation"}


@dataclass
class NFillParams:
    max_gap: int = 100000          # longest gap filled (frames)
    drift_mm: float = 0.02         # error estimate growth per frame from the nearer end (two-sided)
    one_sided_drift_mm: float = 0.1
    interp_drift_mm: float = 0.3


@nb.njit(cache=True)
def _fill_marker(m, pos, present, nbr, s, e, out, est, kind, prm):
    F = pos.shape[0]
    M = pos.shape[1]
    K = nbr.shape[1]
    drift, drift1, drifti = prm[0], prm[1], prm[2]
    have_a = s > 0 and present[s - 1, m]
    have_b = e < F - 1 and present[e + 1, m]
    ta_self = np.zeros((M, 3))
    tb_self = np.zeros((M, 3))
    ta_nb = np.zeros((M, K, 3))
    tb_nb = np.zeros((M, K, 3))
    ta_ok = np.zeros((M, K), dtype=np.bool_)
    tb_ok = np.zeros((M, K), dtype=np.bool_)
    if have_a:
        for i in range(3):
            ta_self[m, i] = pos[s - 1, m, i]
        for k in range(K):
            o = nbr[m, k]
            if o >= 0 and present[s - 1, o]:
                ta_ok[m, k] = True
                for i in range(3):
                    ta_nb[m, k, i] = pos[s - 1, o, i]
    if have_b:
        for i in range(3):
            tb_self[m, i] = pos[e + 1, m, i]
        for k in range(K):
            o = nbr[m, k]
            if o >= 0 and present[e + 1, o]:
                tb_ok[m, k] = True
                for i in range(3):
                    tb_nb[m, k, i] = pos[e + 1, o, i]
    pa = np.zeros(3)
    pb = np.zeros(3)
    L = e - s + 2
    for g in range(s, e + 1):
        ka, ra, kb, rb = 0, 0.0, 0, 0.0
        if have_a:
            ka, ra = nb_predict(m, nbr, ta_self, ta_nb, ta_ok, pos[g], present[g], pa)
        if have_b:
            kb, rb = nb_predict(m, nbr, tb_self, tb_nb, tb_ok, pos[g], present[g], pb)
        da = g - s + 1
        db = e + 1 - g
        if ka > 0 and kb > 0:
            wa = db / L
            dd = 0.0
            for i in range(3):
                out[g, m, i] = wa * pa[i] + (1 - wa) * pb[i]
                dd += (pa[i] - pb[i]) ** 2
            est[g, m] = 0.5 * np.sqrt(dd) + wa * ra + (1 - wa) * rb + drift * min(da, db)
            kind[g, m] = 1
        elif ka > 0 or kb > 0:
            # a one-sided carry: the side with neighbours
            if ka > 0:
                for i in range(3):
                    out[g, m, i] = pa[i]
                est[g, m] = ra + drift1 * da + (5.0 if ka < 3 else 0.0)
            else:
                for i in range(3):
                    out[g, m, i] = pb[i]
                est[g, m] = rb + drift1 * db + (5.0 if kb < 3 else 0.0)
            kind[g, m] = 2
        elif have_a and have_b:
            # cubic Hermite between the ends (velocities from the frames beside them)
            t = da / L
            h00 = 2 * t ** 3 - 3 * t ** 2 + 1
            h10 = t ** 3 - 2 * t ** 2 + t
            h01 = -2 * t ** 3 + 3 * t ** 2
            h11 = t ** 3 - t ** 2
            for i in range(3):
                va = 0.0
                vb = 0.0
                if s >= 2 and present[s - 2, m]:
                    va = (pos[s - 1, m, i] - pos[s - 2, m, i]) * L
                if e + 2 < F and present[e + 2, m]:
                    vb = (pos[e + 2, m, i] - pos[e + 1, m, i]) * L
                out[g, m, i] = (h00 * pos[s - 1, m, i] + h10 * va + h01 * pos[e + 1, m, i] + h11 * vb)
            est[g, m] = drifti * min(da, db) + 1.0
            kind[g, m] = 3


@nb.njit(cache=True)
def _fill_all(pos, present, nbr, starts, ends, marks, out, est, kind, prm):
    for r in range(len(starts)):
        _fill_marker(marks[r], pos, present, nbr, starts[r], ends[r], out, est, kind, prm)


def _runs(missing: np.ndarray, max_gap: int):
    """(starts, ends, markers) of the runs of True per column (inclusive ends)."""
    F, M = missing.shape
    pad = np.zeros((1, M), dtype=bool)
    d = np.diff(np.concatenate([pad, missing, pad]).astype(np.int8), axis=0)
    m_s, f_s = np.nonzero(d.T == 1)      # (row-major over markers: runs in order)
    _, f_e = np.nonzero(d.T == -1)
    starts, ends, marks = f_s.astype(np.int64), (f_e - 1).astype(np.int64), m_s.astype(np.int64)
    keep = (ends - starts + 1) <= max_gap
    return starts[keep], ends[keep], marks[keep]


def fill_neighbours(pos: np.ndarray, nbr: np.ndarray, params: NFillParams | None = None):
    """Fill every gap of `pos` (frames × markers × 3, NaN gaps) it can (module docstring).
    Returns (positions, filled flags, error estimate in mm (NaN where not filled),
    kind codes (KINDS; 0 not filled))."""
    p = params or NFillParams()
    F, M, _ = pos.shape
    prm = np.array([p.drift_mm, p.one_sided_drift_mm, p.interp_drift_mm])
    out = pos.copy()
    est = np.full((F, M), np.nan)
    kind = np.zeros((F, M), dtype=np.int8)
    nbr = np.ascontiguousarray(nbr, dtype=np.int64)
    for _ in range(2):
        present = ~np.isnan(out).any(axis=2)
        missing = ~present
        if not missing.any():
            break
        s, e, m = _runs(missing, p.max_gap)
        # markers never seen have no end to carry from
        seen = present.any(axis=0)
        k = seen[m]
        _fill_all(np.ascontiguousarray(np.nan_to_num(out)), np.ascontiguousarray(present), nbr, s[k], e[k], m[k],
                  out, est, kind, prm)
    return out, kind > 0, est, kind
