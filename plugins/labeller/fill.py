"""Gap filling from the model; every inserted point is flagged.

For each run of frames a marker is missing, in order of preference:

1. **rigid-cluster fill** — the marker belongs to a rigid cluster: its position in the
   cluster's frame (taken on both sides of the gap, interpolated across it) carried by
   the cluster's pose fitted (Kabsch) to the members seen in each frame; works at the
   capture's ends and for a marker that fell off, as long as 3 members are seen;
2. **link-constrained interpolation** — an interior gap no longer than `max_gap`
   frames, with the marker's anchor cluster seen: the marker's place in the anchor's
   frame carried, from each end of the gap, by the motion of its linked markers seen
   in each frame (a NAIL goes where its DIP and PIP go during a keystroke), the two
   ends blended by time; cubic Hermite interpolation of the place where no linked
   marker is seen; placed by the anchor's pose, then moved to keep its links (Gauss–
   Newton on the link residuals with a pull towards the guess, in a trust region).
   Frames farther than `unsupported_s` from both ends with no linked marker seen are
   left empty: nothing supports a position there;
3. **spline fill** — a short interior gap (≤ `max_spline_gap` frames) with no anchor:
   a cubic spline through the frames on either side, then the same link correction.

Anything else is left NaN and reported as a gap the model cannot support.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from workbench.model.capture import true_runs
from scipy.interpolate import CubicSpline

from .graph import ModelArrays, kabsch_batch


@dataclass
class FillParams:
    max_gap: int = 240          # longest interior gap filled by link-constrained interpolation
    max_spline_gap: int = 24    # longest gap filled by a plain spline (no anchor seen)
    link_pull: float = 1.0      # weight of the interpolated point against the links
    unsupported_s: float = 0.1  # a frame this far from a gap's ends with no linked marker seen is left empty
    chain_fit: bool = True      # fill a chain marker from its neighbour's place by a fitted linear map (_Chains)


class _Poses:
    """Every cluster's pose in every frame (reference → measured), fitted once."""

    def __init__(self, ma: ModelArrays, pos: np.ndarray) -> None:
        self.R, self.t, self.ok = [], [], []
        for mem in ma.clusters:
            ref = ma.reference[mem]
            P = pos[:, mem]
            valid = ~np.isnan(P).any(axis=2) & ~np.isnan(ref).any(axis=1)[None]
            R, t, ok = kabsch_batch(np.nan_to_num(ref), P, valid)
            self.R.append(R)
            self.t.append(t)
            self.ok.append(ok)

    def __call__(self, c: int, frames: np.ndarray):
        return self.R[c][frames], self.t[c][frames], self.ok[c][frames]


def _to_local(R, t, x):
    return np.matmul((x - t)[:, None, :], R)[:, 0]


def _to_world(R, t, loc):
    return np.matmul(R, loc[:, :, None])[:, :, 0] + t


def _hermite(p0, v0, p1, v1, n):
    """n points strictly between p0 (at 0) and p1 (at n+1) with end slopes v0, v1 (per frame)."""
    T = n + 1
    s = (np.arange(1, n + 1) / T)[:, None]
    h00 = 2 * s ** 3 - 3 * s ** 2 + 1
    h10 = s ** 3 - 2 * s ** 2 + s
    h01 = -2 * s ** 3 + 3 * s ** 2
    h11 = s ** 3 - s ** 2
    return h00 * p0 + h10 * T * v0 + h01 * p1 + h11 * T * v1


def _link_correct(ma: ModelArrays, m: int, frames: np.ndarray, guess: np.ndarray, pos: np.ndarray,
                  pull: float, iters: int = 6, reach: float = 20.0) -> np.ndarray:
    """Move guesses (n × 3) so links of m to markers seen in those frames hold."""
    nbs = ma.neighbours(m)
    if not nbs:
        return guess
    # only the linked markers' columns gathered (not every marker of those frames);
    # the kernel reads a point only where it is seen, so NaNs can stay
    Xn = pos[frames[:, None], np.array([o for o, _ in nbs])[None, :]]      # n × k × 3
    ok = ~np.isnan(Xn).any(axis=2)
    if not ok.any():
        return guess
    L = ma.llen[[k for _, k in nbs]].astype(float)
    tol = ma.ltol[[k for _, k in nbs]].astype(float)
    return _gauss_newton(np.ascontiguousarray(guess, dtype=float), Xn, ok, L, tol,
                         float(pull), int(iters), float(reach))


@nb.njit(cache=True)
def _solve3(H, g):
    """H⁻¹ g for a 3 × 3 symmetric positive-definite H (Cholesky, no allocation but
    the result: `np.linalg.solve` costs a LAPACK call and copies per step)."""
    l00 = np.sqrt(H[0, 0])
    l10 = H[1, 0] / l00
    l20 = H[2, 0] / l00
    l11 = np.sqrt(H[1, 1] - l10 * l10)
    l21 = (H[2, 1] - l20 * l10) / l11
    l22 = np.sqrt(H[2, 2] - l20 * l20 - l21 * l21)
    y0 = g[0] / l00
    y1 = (g[1] - l10 * y0) / l11
    y2 = (g[2] - l20 * y0 - l21 * y1) / l22
    out = np.empty(3)
    out[2] = y2 / l22
    out[1] = (y1 - l21 * out[2]) / l11
    out[0] = (y0 - l10 * out[1] - l20 * out[2]) / l00
    return out


@nb.njit(cache=True)
def _gauss_newton(guess, Xn, ok, L, tol, pull, iters, reach):
    """Per frame: Gauss–Newton on the link residuals (weights 1/tolerance²) with a pull
    towards the guess (trusted to about 3 mm); steps of at most 5 mm, and never farther
    than `reach` from the guess (far-reaching links can pull a point to a mirror
    solution). Loops, not batched numpy: gaps are many and short."""
    n, K = Xn.shape[0], Xn.shape[1]
    out = guess.copy()
    lam = pull / 9.0
    H = np.zeros((3, 3))
    g = np.zeros(3)
    for f in range(n):
        x = out[f].copy()
        for _ in range(iters):
            for i in range(3):
                g[i] = lam * (x[i] - guess[f, i])
                for j in range(3):
                    H[i, j] = lam if i == j else 0.0
            for k in range(K):
                if not ok[f, k]:
                    continue
                d0 = x[0] - Xn[f, k, 0]
                d1 = x[1] - Xn[f, k, 1]
                d2 = x[2] - Xn[f, k, 2]
                d = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + 1e-9
                w = 1.0 / (tol[k] * tol[k])
                r = d - L[k]
                J = (d0 / d, d1 / d, d2 / d)
                for i in range(3):
                    g[i] += w * r * J[i]
                    for j in range(3):
                        H[i, j] += w * J[i] * J[j]
            step = _solve3(H, g)
            sn = np.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2)
            sc = min(1.0, 5.0 / max(sn, 1e-12))
            on2 = 0.0
            for i in range(3):
                x[i] -= step[i] * sc
                on2 += (x[i] - guess[f, i]) ** 2
            on = np.sqrt(on2)
            if on > reach:
                for i in range(3):
                    x[i] = guess[f, i] + (x[i] - guess[f, i]) * reach / on
        out[f] = x
    return out


def _carry(ma: ModelArrays, m: int, frames: np.ndarray, f0: int, f1: int, loc: np.ndarray, l0: np.ndarray,
           l1: np.ndarray, R: np.ndarray, t: np.ndarray, ends, src: np.ndarray, present: np.ndarray,
           near_mm: float = np.inf):
    """Marker m's places (anchor frame) over a gap carried by its linked markers seen:
    from each end, its place there moved as its seen neighbours moved since (weighted
    by 1 / link length), the two ends blended by time; frames with no neighbour seen
    keep `loc` (the interpolation). Returns (places, carried: frames with a neighbour)."""
    # (near_mm can keep only near neighbours; measured: cutting the far ones of a body
    # model, 150 mm, leaves more gaps and no better fills)
    nbs = [(o, k) for o, k in ma.neighbours(m) if ma.cluster_of[o] != ma.anchor[m] and ma.llen[k] <= near_mm]
    n = len(frames)
    carried = np.zeros(n, dtype=bool)
    if not nbs:
        return loc, carried
    Re, te, oke = ends
    if not oke.all():
        return loc, carried
    nb_o = np.array([o for o, _ in nbs], dtype=np.int64)
    nb_w = np.array([1.0 / max(ma.llen[k], 5.0) for _, k in nbs])
    return _carry_core(frames, int(f0), int(f1), np.ascontiguousarray(loc, dtype=float), l0, l1, R, t, Re, te,
                       src, present, nb_o, nb_w)


@nb.njit(cache=True)
def _carry_core(frames, f0, f1, loc, l0, l1, R, t, Re, te, src, present, nb_o, nb_w):
    """`_carry`'s per-gap work in one loop (was a dozen small numpy arrays per gap):
    (places n × 3, carried n)."""
    n = frames.shape[0]
    acc = np.zeros((n, 2, 3))
    wsum = np.zeros((n, 2))
    lo = np.empty(3)
    le = np.empty((2, 3))
    for q in range(nb_o.shape[0]):
        o = nb_o[q]
        w = nb_w[q]
        have_e = np.zeros(2, dtype=np.bool_)
        for j in range(2):
            fe = f0 if j == 0 else f1
            if not present[fe, o]:
                continue
            have_e[j] = True
            for c in range(3):
                le[j, c] = ((src[fe, o, 0] - te[j, 0]) * Re[j, 0, c] + (src[fe, o, 1] - te[j, 1]) * Re[j, 1, c]
                            + (src[fe, o, 2] - te[j, 2]) * Re[j, 2, c])
        if not (have_e[0] or have_e[1]):
            continue
        for i in range(n):
            f = frames[i]
            if not present[f, o]:
                continue
            for c in range(3):
                lo[c] = ((src[f, o, 0] - t[i, 0]) * R[i, 0, c] + (src[f, o, 1] - t[i, 1]) * R[i, 1, c]
                         + (src[f, o, 2] - t[i, 2]) * R[i, 2, c])
            for j in range(2):
                if have_e[j]:
                    for c in range(3):
                        acc[i, j, c] += w * (lo[c] - le[j, c])
                    wsum[i, j] += w
    out = loc.copy()
    carried = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        a = (frames[i] - f0) / (f1 - f0)
        w0 = (1.0 - a) if wsum[i, 0] > 0 else 0.0
        w1 = a if wsum[i, 1] > 0 else 0.0
        tot = w0 + w1
        if tot > 0:
            carried[i] = True
            for c in range(3):
                e0 = l0[c] + acc[i, 0, c] / max(wsum[i, 0], 1e-12)
                e1 = l1[c] + acc[i, 1, c] / max(wsum[i, 1], 1e-12)
                out[i, c] = (w0 * e0 + w1 * e1) / tot
    return out, carried


class _Chains:
    """Per marker off its anchor cluster, its place in the anchor's frame as a linear
    function of one linked chain neighbour's place there (a NAIL from its PIP: a
    finger flexes in one plane, its joints coupled, so the tip's place follows the
    PIP's far more closely than a shift by the PIP's displacement does), fitted by
    least squares on the capture's own labelled frames (trimmed once). The neighbour
    with the smallest residual is kept; none where fewer than `min_frames` frames or
    the residual is over `max_rms_mm`."""

    def __init__(self, ma: ModelArrays, src: np.ndarray, present: np.ndarray, poses: "_Poses",
                 min_frames: int = 200, max_rms_mm: float = 6.0, shift_share: float = 0.5) -> None:
        self.fit: dict[int, tuple[int, np.ndarray, float]] = {}
        for m in range(ma.n):
            a = ma.anchor[m]
            if a < 0 or ma.cluster_of[m] == a or ma.is_key[m]:
                continue
            R, t, ok = poses.R[a], poses.t[a], poses.ok[a]
            best = None
            for o, _ in ma.neighbours(m):
                if ma.cluster_of[o] == a or ma.is_key[o]:
                    continue
                fr = np.flatnonzero(ok & present[:, m] & present[:, o])
                if len(fr) < min_frames:
                    continue
                fr = fr[:: max(1, len(fr) // 4000)]
                um = _to_local(R[fr], t[fr], src[fr, m])
                uo = _to_local(R[fr], t[fr], src[fr, o])
                X = np.concatenate([uo, np.ones((len(fr), 1))], axis=1)
                A = np.linalg.lstsq(X, um, rcond=None)[0]
                r = np.linalg.norm(X @ A - um, axis=1)
                keep = r <= max(3.0 * np.median(r), 2.0)     # the system's swaps, strays
                if keep.sum() < min_frames // 2:
                    continue
                A = np.linalg.lstsq(X[keep], um[keep], rcond=None)[0]
                rms = float(np.sqrt(np.mean(np.sum((X[keep] @ A - um[keep]) ** 2, axis=1))))
                # kept only where it beats the plain shift by the neighbour's motion
                # (what `_carry` does) clearly: measured, on fingers whose tips move
                # freely of their PIPs a weak fit made the fills worse
                dv = um[keep] - uo[keep]
                shift = float(np.sqrt(np.mean(np.sum((dv - dv.mean(axis=0)) ** 2, axis=1))))
                if rms > shift_share * shift:
                    continue
                if rms <= max_rms_mm and (best is None or rms < best[2]):
                    best = (o, A, rms)
            if best is not None:
                self.fit[m] = best

    def predict(self, m: int, R: np.ndarray, t: np.ndarray, frames: np.ndarray, src: np.ndarray,
                present: np.ndarray):
        """(places n × 3 in the anchor's frame, valid n) for marker m over `frames`."""
        o, A, _ = self.fit[m]
        ok = present[frames, o]
        out = np.full((len(frames), 3), np.nan)
        if ok.any():
            uo = _to_local(R[ok], t[ok], src[frames[ok], o])
            out[ok] = np.concatenate([uo, np.ones((int(ok.sum()), 1))], axis=1) @ A
        return out, ok


def fill_gaps(ma: ModelArrays, pos: np.ndarray, rate: float, params: FillParams | None = None,
              inplace: bool = False):
    """Returns (positions, filled mask, fills [{marker, start, end, method}],
    gaps left [{marker, start, end, why}]). With `inplace` the fills are written into
    `pos` itself (a caller that no longer needs it saves a copy of a large array)."""
    params = params or FillParams()
    src = pos.copy()            # fills are computed from measured points only
    if not inplace:
        pos = pos.copy()
    F, M, _ = pos.shape
    filled = np.zeros((F, M), dtype=bool)
    fills: list[dict] = []
    gaps: list[dict] = []
    present = ~np.isnan(src).any(axis=2)
    poses = _Poses(ma, src)
    chains = _Chains(ma, src, present, poses) if params.chain_fit else None
    for m in range(M):
        if not present[:, m].any():
            gaps.append({"marker": ma.names[m], "start": 0, "end": F - 1, "why": "never seen"})
            continue
        for s, e in true_runs(~present[:, m]):
            n = e - s + 1
            interior = s > 0 and e < F - 1
            frames = np.arange(s, e + 1)
            done = np.zeros(n, dtype=bool)
            method = ""
            c = ma.cluster_of[m]
            if c >= 0:
                R, t, ok = poses(c, frames)
                ends = [f for f in (s - 1, e + 1) if 0 <= f < F]
                locs = []
                for f in ends:
                    Re, te, oke = poses(c, np.array([f]))
                    if oke[0]:
                        locs.append((f, _to_local(Re, te, src[f:f + 1, m])[0]))
                if locs and ok.any():
                    if len(locs) == 2:
                        a = (frames - locs[0][0]) / (locs[1][0] - locs[0][0])
                        loc = (1 - a)[:, None] * locs[0][1] + a[:, None] * locs[1][1]
                    else:
                        loc = np.broadcast_to(locs[0][1], (n, 3))
                    pos[frames[ok], m] = _to_world(R[ok], t[ok], loc[ok])
                    done |= ok
                    method = "rigid cluster"
            a_c = ma.anchor[m]
            if not done.all() and interior and n <= params.max_gap and a_c >= 0 and c != a_c:
                ext = np.arange(max(s - 3, 0), min(e + 4, F))
                R, t, ok = poses(a_c, ext)
                okm = ok & present[ext, m]
                i0 = np.flatnonzero(okm & (ext < s))
                i1 = np.flatnonzero(okm & (ext > e))
                inner = (ext >= s) & (ext <= e)
                if len(i0) and len(i1) and ok[inner].all():
                    loc_all = _to_local(R[okm], t[okm], src[ext[okm], m])
                    lo = dict(zip(ext[okm].tolist(), loc_all))
                    f0, f1 = ext[i0[-1]], ext[i1[0]]
                    p0, p1 = lo[f0], lo[f1]
                    v0 = (p0 - lo[ext[i0[-2]]]) / (f0 - ext[i0[-2]]) if len(i0) >= 2 else np.zeros(3)
                    v1 = (lo[ext[i1[1]]] - p1) / (ext[i1[1]] - f1) if len(i1) >= 2 else np.zeros(3)
                    damp = min(1.0, 8.0 / n)   # long gaps: trust end velocities less
                    loc = _hermite(p0, v0 * damp, p1, v1 * damp, f1 - f0 - 1)[(s - f0 - 1):(s - f0 - 1) + n]
                    Ri, ti_ = R[inner], t[inner]
                    loc, carried = _carry(ma, m, frames, f0, f1, loc, lo[f0], lo[f1], Ri, ti_, poses(a_c, np.array([f0, f1])),
                                          src, present)
                    if chains is not None and m in chains.fit:
                        # the chain fit where its neighbour is seen, its residuals at
                        # the gap's two ends carried across (blended by time)
                        pe, oke2 = chains.predict(m, *poses(a_c, np.array([f0, f1]))[:2], np.array([f0, f1]),
                                                  src, present)
                        pc, okc = chains.predict(m, Ri, ti_, frames, src, present)
                        if okc.any() and oke2.any():
                            r0 = lo[f0] - pe[0] if oke2[0] else lo[f1] - pe[1]
                            r1 = lo[f1] - pe[1] if oke2[1] else r0
                            w = ((frames - f0) / (f1 - f0))[:, None]
                            loc = np.array(loc, dtype=float, copy=True)
                            loc[okc] = pc[okc] + ((1 - w) * r0 + w * r1)[okc]
                            carried = carried | okc
                    guess = _to_world(Ri, ti_, loc)
                    # a frame far from both ends with no linked marker seen: nothing
                    # supports a position there (a guess would be the interpolation
                    # of a limb swinging through a stride): left as a gap
                    edge = np.minimum(frames - s + 1, e + 1 - frames)
                    supported = carried | (edge <= max(1, int(params.unsupported_s * rate)))
                    sel = ~done & supported
                    if sel.any():
                        pos[frames[sel], m] = _link_correct(ma, m, frames[sel], guess[sel], src, params.link_pull)
                    done |= sel
                    method = method + " + anchor interpolation" if method else "link-constrained interpolation"
            if not done.all() and interior and n <= params.max_spline_gap:
                k0 = np.flatnonzero(present[max(s - 6, 0):s, m]) + max(s - 6, 0)
                k1 = np.flatnonzero(present[e + 1:e + 7, m]) + e + 1
                if len(k0) and len(k1):
                    knots = np.concatenate([k0, k1])
                    cs = CubicSpline(knots, src[knots, m], axis=0)
                    sel = ~done
                    guess = cs(frames[sel])
                    pos[frames[sel], m] = _link_correct(ma, m, frames[sel], guess, src, params.link_pull)
                    done[:] = True
                    method = method + " + spline" if method else "spline"
            filled[frames[done], m] = True
            # (most gaps are filled whole or not at all: no runs to look for)
            n_done = int(done.sum())
            runs_done = [(0, n - 1)] if n_done == n else [] if n_done == 0 else true_runs(done)
            runs_left = [] if n_done == n else [(0, n - 1)] if n_done == 0 else true_runs(~done)
            for a, b in runs_done:
                fills.append({"marker": ma.names[m], "start": s + a, "end": s + b, "method": method})
            for a, b in runs_left:
                why = ("longer than the longest fillable gap" if n > params.max_gap else
                       "at the capture's start or end" if not interior else "no cluster or anchor seen")
                gaps.append({"marker": ma.names[m], "start": s + a, "end": s + b, "why": why})
    return pos, filled, fills, gaps
