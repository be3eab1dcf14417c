"""A timing check after the DP: events placed against their neighbours' tempo are re-solved.

Why: the DP maximises Σ W_i and knows nothing of tempo beyond the least gaps. When a
wrong note has the pitch of the *next* event, that event's pitches rise twice — at the
wrong note and at its own onset — and the DP may put it on the wrong note, one event
early. Its neighbours' timing shows the misplacement: a player's local tempo changes
slowly, so event i's time follows from the others around it.

How: a robust local time map. For each event, the local tempo is the median of the
pairwise slopes (audio time over score time) among the placed events within `m` on
either side, and the expected time e_i the median of those neighbours' times carried to
the event along that slope — one or two misplaced events among a dozen do not move it.
An event farther than `tol` (a share of its score gap, at least `tol_min_s`) from e_i is
suspect unless one side alone explains it (within `explained`·tol of what that side's
neighbours expect: a pause the score does not show breaks only one side). Around each
suspect, the events within `span` are solved again by the same DP kernel between the
two fixed events outside that run, with a band prior folded into each suspect's W:
W_j(t) − λ·max(0, |t − e_j| − tol_j)/G_j (G_j its local gap; the other events of the run
keep their W). Inside the band nothing changes; outside it a near-tie goes to the
placement that fits the tempo, while a clear rise still wins. Cost: a few tiny DPs,
only where an event is suspect (~1–7 ms per solve for 1,000+ events).
"""

from __future__ import annotations

import numba
import numpy as np

from .dp import solve_dp


SIDES = {"both": 0, "left": 1, "right": 2}


def expected_times(times: np.ndarray, nominal: np.ndarray, m: int = 6,
                   side: str = "both", cache: dict | None = None,
                   key: str = "") -> tuple[np.ndarray, np.ndarray]:
    """(expected time, local tempo in audio s per score s) of every event from its
    neighbours' times (NaN = not placed; the event itself is left out; NaN where fewer
    than 4 neighbours are placed): the `m` before and after it, or only those on one
    `side` ("left", "right"). Compiled (`_expected`): it runs on every solve.

    `cache` (a dict kept between solves, `key` naming the caller's series): only the
    events with a neighbour whose time changed since the last call with that key and
    the same `nominal` are recomputed (a slider move leaves most events where they
    were); the others keep their values, which are what a full run gives."""
    t = np.ascontiguousarray(times, dtype=np.float64)
    p = np.ascontiguousarray(nominal, dtype=np.float64)
    if cache is None:
        exp = np.full(len(t), np.nan)
        slope = np.full(len(t), np.nan)
        _expected(t, p, int(m), SIDES[side], np.arange(len(t)), exp, slope)
        return exp, slope
    ck = (key, int(m), side)
    old = cache.get(ck)
    if old is not None and len(old[1]) == len(t) and np.array_equal(old[0], p):
        same = (old[1] == t) | (np.isnan(old[1]) & np.isnan(t))
        exp, slope = old[2].copy(), old[3].copy()
        moved = np.r_[0, np.cumsum(~same)]  # events i with a change within i−m … i+m
        n = len(t)
        i = np.arange(n)
        idx = np.flatnonzero(moved[np.minimum(i + m + 1, n)] - moved[np.maximum(i - m, 0)] > 0)
    else:
        exp = np.full(len(t), np.nan)
        slope = np.full(len(t), np.nan)
        idx = np.arange(len(t))
    if len(idx):
        _expected(t, p, int(m), SIDES[side], idx, exp, slope)
    cache[ck] = (p.copy(), t.copy(), exp.copy(), slope.copy())
    return exp, slope


@numba.njit(cache=True)
def _expected(times, nominal, m, side, idx, exp, slope):
    """Fills exp[i], slope[i] for the events i in idx."""
    n = len(times)
    width = m if side else 2 * m
    need = min(4, width)
    tj = np.empty(width)
    pj = np.empty(width)
    sl = np.empty(width * (width - 1) // 2)
    ev = np.empty(width)
    for ii in range(len(idx)):
        i = idx[ii]
        exp[i] = np.nan
        slope[i] = np.nan
        k = 0
        lo = i - m if side != 2 else i + 1
        hi = i + m if side != 1 else i - 1
        for j in range(lo, hi + 1):
            if j == i or j < 0 or j >= n or not np.isfinite(times[j]):
                continue
            tj[k] = times[j]
            pj[k] = nominal[j]
            k += 1
        if k < need:
            continue
        c = 0
        for a in range(k):
            for b in range(a + 1, k):
                d = pj[b] - pj[a]
                if d > 1e-9:
                    sl[c] = (tj[b] - tj[a]) / d
                    c += 1
        if c == 0:
            continue
        s_ = np.median(sl[:c])
        if not s_ > 0:
            continue
        slope[i] = s_
        for a in range(k):
            ev[a] = tj[a] + s_ * (nominal[i] - pj[a])
        exp[i] = np.median(ev[:k])
    return exp, slope


def resolve_run(out: np.ndarray, ev: np.ndarray, f_lo: int, f_hi: int, w: np.ndarray,
                n: np.ndarray, event_set: np.ndarray, noise: float, skip_cost: float,
                gap: np.ndarray, penalty: np.ndarray) -> int:
    """Solve the events `ev` again by the DP inside frames `f_lo`..`f_hi` on their weight
    W − noise·n minus `penalty` (len(ev) × frames), writing their new frames (−1: skipped)
    into `out`; returns how many moved. The tempo check and the slip check share it."""
    si = event_set[ev]
    W = w[si, f_lo:f_hi + 1].astype(np.float64) - noise * n[si, f_lo:f_hi + 1]
    loc, _ = solve_dp((W - penalty).astype(np.float32), np.zeros_like(W, dtype=np.float32),
                      np.arange(len(ev)), 0.0, skip_cost, gap[ev])
    new = np.where(loc >= 0, loc + f_lo, -1)
    moved = int(np.sum(new != out[ev]))
    out[ev] = new
    return moved


def tempo_check(frames: np.ndarray, w: np.ndarray, n: np.ndarray, event_set: np.ndarray,
                noise: float, skip_cost: float | None, gap: np.ndarray, nominal_s: np.ndarray,
                hop_s: float, *, m: int = 6, tol_share: float = 0.5, tol_min_s: float = 0.04,
                weight: float = 2.0, span: int = 2, explained: float = 0.6,
                cache: dict | None = None) -> tuple[np.ndarray, int]:
    """(frames with suspect runs re-solved under the band prior, number of events moved).
    `frames`: the DP's (−1 = skipped); `gap`: least gaps in frames; `nominal_s`: each
    event's score time stretched to the audio (seconds); `cache`: see `expected_times`."""
    ne = len(frames)
    T = w.shape[1]
    out = frames.copy()
    if ne < 2 * m:
        return out, 0
    t = np.where(frames >= 0, (frames.astype(np.float64) - 0.5) * hop_s, np.nan)
    exp, slope = expected_times(t, nominal_s, m, cache=cache, key="check")
    prev_g = np.diff(nominal_s, prepend=nominal_s[0])
    next_g = np.append(prev_g[1:], np.inf)
    prev_g = np.where(prev_g > 0, prev_g, np.inf)
    short = np.minimum(prev_g, next_g)  # the shorter score gap beside each event
    short = np.where(np.isfinite(short), short, 0.0)
    local = np.maximum(np.where(np.isfinite(slope), slope, 1.0) * short, 1e-3)  # seconds
    tol = np.maximum(tol_share * local, tol_min_s)
    # suspect: off the time map of both sides (a pause the score does not show — a
    # fermata, a breath — breaks one side only, and the events beside it fit the other)
    far = np.isfinite(exp) & np.isfinite(t) & (np.abs(t - exp) > tol)
    for side in ("left", "right"):
        e_s, _ = expected_times(t, nominal_s, m, side, cache=cache, key="check")
        far &= ~(np.abs(t - e_s) <= explained * tol)
    suspect = np.flatnonzero(far)
    if len(suspect) == 0:
        return out, 0
    # runs of events to re-solve: each suspect ± span, merged
    runs: list[list[int]] = []
    for i in suspect:
        a, b = max(0, i - span), min(ne - 1, i + span)
        if runs and a <= runs[-1][1] + 1:
            runs[-1][1] = max(runs[-1][1], b)
        else:
            runs.append([a, b])
    g = np.maximum(np.asarray(gap, dtype=np.int64), 1)
    moved = 0
    for a, b in runs:
        # fixed placed events outside the run bound its frames
        left = next((j for j in range(a - 1, -1, -1) if out[j] >= 0), None)
        right = next((j for j in range(b + 1, ne) if out[j] >= 0), None)
        a2 = a if left is None else left + 1
        b2 = b if right is None else right - 1
        f_lo = 0 if left is None else int(out[left]) + int(g[a2])
        f_hi = T - 1 if right is None else int(out[right]) - int(g[right])
        ev = np.arange(a2, b2 + 1)
        if len(ev) == 0 or f_hi - f_lo + 1 <= int(g[ev[1:]].sum()) + 1:
            continue
        tt = (np.arange(f_lo, f_hi + 1) - 0.5) * hop_s
        e = np.where(np.isfinite(exp[ev]), exp[ev], np.nan)
        dev = np.abs(tt[None, :] - e[:, None]) - tol[ev][:, None]
        pen = weight * np.maximum(dev, 0.0) / np.maximum(local[ev], 1e-3)[:, None]
        pen = np.where(np.isfinite(pen) & far[ev][:, None], pen, 0.0)  # only suspects
        moved += resolve_run(out, ev, f_lo, f_hi, w, n, event_set, noise, skip_cost, g, pen)
    return out, moved
