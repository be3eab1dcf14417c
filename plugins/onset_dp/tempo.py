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

import numpy as np

from .dp import solve_dp


def expected_times(times: np.ndarray, nominal: np.ndarray, m: int = 6,
                   side: str = "both") -> tuple[np.ndarray, np.ndarray]:
    """(expected time, local tempo in audio s per score s) of every event from its
    neighbours' times (NaN = not placed; the event itself is left out; NaN where fewer
    than 4 neighbours are placed): the `m` before and after it, or only those on one
    `side` ("left", "right"). Vectorised over events: an (n × 2m) neighbour table."""
    n = len(times)
    left, right = np.arange(-m, 0), np.arange(1, m + 1)
    offs = {"both": np.concatenate([left, right]), "left": left, "right": right}[side]
    idx = np.arange(n)[:, None] + offs[None, :]
    inside = (idx >= 0) & (idx < n)
    idx = np.clip(idx, 0, n - 1)
    tj = np.where(inside, times[idx], np.nan)
    pj = np.where(inside, nominal[idx], np.nan)
    a, b = np.triu_indices(len(offs), 1)
    dp = pj[:, b] - pj[:, a]
    with np.errstate(invalid="ignore", divide="ignore"):
        sl = np.where(dp > 1e-9, (tj[:, b] - tj[:, a]) / dp, np.nan)
        enough = np.sum(np.isfinite(tj), axis=1) >= min(4, len(offs))
        slope = np.full(n, np.nan)
        rows = enough & np.any(np.isfinite(sl), axis=1)
        if rows.any():
            slope[rows] = np.nanmedian(sl[rows], axis=1)
        slope[~(slope > 0)] = np.nan
        exp = np.full(n, np.nan)
        ok = np.isfinite(slope)
        if ok.any():
            exp[ok] = np.nanmedian(tj[ok] + slope[ok, None] * (nominal[ok, None] - pj[ok]), axis=1)
    return exp, slope


def tempo_check(frames: np.ndarray, w: np.ndarray, n: np.ndarray, event_set: np.ndarray,
                noise: float, skip_cost: float | None, gap: np.ndarray, nominal_s: np.ndarray,
                hop_s: float, *, m: int = 6, tol_share: float = 0.5, tol_min_s: float = 0.04,
                weight: float = 2.0, span: int = 2, explained: float = 0.6) -> tuple[np.ndarray, int]:
    """(frames with suspect runs re-solved under the band prior, number of events moved).
    `frames`: the DP's (−1 = skipped); `gap`: least gaps in frames; `nominal_s`: each
    event's score time stretched to the audio (seconds)."""
    ne = len(frames)
    T = w.shape[1]
    out = frames.copy()
    if ne < 2 * m:
        return out, 0
    t = np.where(frames >= 0, (frames.astype(np.float64) - 0.5) * hop_s, np.nan)
    exp, slope = expected_times(t, nominal_s, m)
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
        e_s, _ = expected_times(t, nominal_s, m, side)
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
        s_ = event_set[ev]
        W = w[s_, f_lo:f_hi + 1].astype(np.float64) - noise * n[s_, f_lo:f_hi + 1]
        e = np.where(np.isfinite(exp[ev]), exp[ev], np.nan)
        dev = np.abs(tt[None, :] - e[:, None]) - tol[ev][:, None]
        pen = weight * np.maximum(dev, 0.0) / np.maximum(local[ev], 1e-3)[:, None]
        pen = np.where(np.isfinite(pen) & far[ev][:, None], pen, 0.0)  # only suspects
        loc, _ = solve_dp((W - pen).astype(np.float32), np.zeros_like(W, dtype=np.float32),
                          np.arange(len(ev)), 0.0, skip_cost, g[ev])
        new = np.where(loc >= 0, loc + f_lo, -1)
        moved += int(np.sum(new != out[ev]))
        out[ev] = new
    return out, moved
