"""A slip check after the DP and the tempo check: a run of events displaced together, by
about one event, is solved again against the time its two ends span.

Why: a slip starts at an event with no rise of its own (a note the piano hardly sounded,
or one not played). The DP may then move it, and the events after it, each onto the
next one's rise — a soft note onto a thump or a pedal noise, a single note onto the next
chord that shares its pitch — until one event has to give its own rise up and the rest
falls back into place. Every event of such a run still sits near a rise, so the run's
confidence stays high in parts, and the tempo check (`tempo.tempo_check`) cannot see it
once the run is longer than half its neighbourhood: its expected times are the medians
of neighbours that are themselves displaced, and one side alone explains each of them.

What shows it is the gaps. Seen against the local tempo where the run starts
(`tempo.expected_times`' slope at its first bound: inside the run the slopes are pulled by
the displaced events), the gap before the run's first event is too long (or too short) by
most of a beat, the gaps inside keep the run displaced, and a few events later the drift
is given back. Real rubato does not do that with an event that
shows no rise: a held note is followed by the same tempo, not by a catch-up within a few
events. So a run qualifies when (1) its first gap is off by more than `start_share` of the
local gap, (2) the running drift keeps that sign and is given back to within
`back_share` of it within `max_run` events, and (3) one of its events sits where its W is
below `weak` (the event that started it), and (4) both its bounds fit the tempo of the
events outside it (a misplaced event makes the gap beside it look off). Its events are solved again by the same DP
between the two events that bound it, each with a band prior towards the time the run's
ends give it (the score's spacing between them, linearly):
W_j(t) − λ·max(0, |t − e_j| − tol_j)/G_j − μ·|t − e_j|/G_j, as in the tempo check plus
a slight pull μ (`PULL`) that only decides where W is flat. A clear rise far from the
expected time still wins.
"""

from __future__ import annotations

import numpy as np

from .tempo import expected_times, resolve_run

START_SHARE = 0.75  # the run's first gap is off by more than this share of its local gap
BACK_SHARE = 0.15  # … and the drift comes back within this share of that within MAX_RUN
MAX_RUN = 10  # events
WEAK_W = 0.2  # an event of the run sits where its W is below this (it started the slip)
PULL = 0.25  # inside the band, W loses this per local gap from the expected time: an event
# with no rise of its own (flat W) sits where its ends put it, any real rise still wins
MIN_GAP_S = 0.06  # gaps of the score shorter than this (ornaments, chords' spread) are not read


def slip_runs(times: np.ndarray, nominal_s: np.ndarray, slope: np.ndarray, weight_at: np.ndarray,
              bound_ok: tuple[np.ndarray, np.ndarray] | None = None, *, start_share: float = START_SHARE, back_share: float = BACK_SHARE,
              max_run: int = MAX_RUN, weak: float = WEAK_W) -> list[tuple[int, int]]:
    """(a, b): the events strictly between a and b (both placed) form a displaced run.
    `times`: seconds (NaN = skipped); `slope`: local audio s per score s; `weight_at`: W
    of each event where it was placed; `bound_ok` (may start a run, may end one): whether
    each event fits the tempo of the events before it (after it) — a misplaced event
    makes the gap beside it look off too, and must not anchor the re-solve."""
    placed = np.flatnonzero(np.isfinite(times))
    if len(placed) < 3:
        return []
    ok = np.isfinite(slope) & (slope > 0)
    s_all = float(np.median(slope[ok])) if ok.any() else 1.0
    sl = np.where(ok, slope, s_all)[placed]
    t = times[placed]
    dn = np.diff(nominal_s[placed])
    gaps = np.diff(t)
    readable = dn >= MIN_GAP_S
    wk = weight_at[placed]
    runs: list[tuple[int, int]] = []
    ng = len(gaps)
    k = 0
    while k < ng:
        # the drift is read against the tempo before the run (the slope of its first bound:
        # the slopes inside a run are pulled by the displaced events themselves)
        unit = sl[k]
        d0 = gaps[k] - unit * dn[k]
        if not readable[k] or abs(d0) <= start_share * unit * dn[k]:
            k += 1
            continue
        sign = 1.0 if d0 > 0 else -1.0
        drift = d0
        end = None
        for j in range(k + 1, min(k + max_run + 1, ng)):
            drift += gaps[j] - unit * dn[j]
            if sign * drift <= back_share * abs(d0):
                end = j
                break
        if end is None:
            k += 1
            continue
        a, b = k, end + 1  # placed indices: the run is placed[a + 1 .. b − 1]
        inner = wk[a + 1:b]
        fits = bound_ok is None or (bound_ok[0][placed[a]] and bound_ok[1][placed[b]])
        if len(inner) and np.nanmin(inner) < weak and fits:
            runs.append((int(placed[a]), int(placed[b])))
            k = end + 1
        else:
            k += 1
    return runs


def _short_gaps(nominal_s: np.ndarray) -> np.ndarray:
    """Per event, the shorter of its score gaps (to the previous and the next event)."""
    prev_g = np.diff(nominal_s, prepend=nominal_s[0])
    next_g = np.append(prev_g[1:], np.inf)
    short = np.minimum(np.where(prev_g > 0, prev_g, np.inf), next_g)
    return np.where(np.isfinite(short), short, 0.0)


def slip_check(frames: np.ndarray, w: np.ndarray, n: np.ndarray, event_set: np.ndarray,
               noise: float, skip_cost: float | None, gap: np.ndarray, nominal_s: np.ndarray,
               hop_s: float, *, m: int = 6, tol_share: float = 0.5, tol_min_s: float = 0.04,
               weight: float = 2.0, pull: float = PULL, cache: dict | None = None) -> tuple[np.ndarray, int]:
    """(frames with every displaced run re-solved, number of events moved). Arguments as
    `tempo.tempo_check`'s (`frames` −1 = skipped)."""
    out = frames.copy()
    ne = len(frames)
    if ne < 2 * m:
        return out, 0
    t = np.where(frames >= 0, (frames.astype(np.float64) - 0.5) * hop_s, np.nan)
    _, slope = expected_times(t, nominal_s, m, cache=cache, key="slip")
    bound_ok = []
    for side in ("left", "right"):
        e_s, sl_s = expected_times(t, nominal_s, m, side, cache=cache, key="slip")
        tol_b = np.maximum(tol_share * np.where(np.isfinite(sl_s), sl_s, 1.0) * _short_gaps(nominal_s),
                           tol_min_s)
        bound_ok.append(~(np.abs(t - e_s) > tol_b))  # NaN (too few neighbours): no objection
    placed = frames >= 0
    wat = np.full(ne, np.nan)
    s_ = event_set[placed]
    wat[placed] = w[s_, frames[placed]] - noise * n[s_, frames[placed]]
    g = np.maximum(np.asarray(gap, dtype=np.int64), 1)
    moved = 0
    for a, b in slip_runs(t, nominal_s, slope, wat, (bound_ok[0], bound_ok[1])):
        ev = np.arange(a + 1, b)
        f_lo = int(out[a]) + int(g[a + 1])
        f_hi = int(out[b]) - int(g[b])
        if f_hi - f_lo + 1 <= int(g[ev[1:]].sum()) + 1:
            continue
        span = nominal_s[b] - nominal_s[a]
        if not span > 0:
            continue
        ta, tb = (out[a] - 0.5) * hop_s, (out[b] - 0.5) * hop_s
        e = ta + (tb - ta) * (nominal_s[ev] - nominal_s[a]) / span
        unit = (tb - ta) / span  # the run's own tempo
        prev_g = nominal_s[ev] - nominal_s[ev - 1]
        next_g = nominal_s[ev + 1] - nominal_s[ev]
        local = np.maximum(unit * np.minimum(np.where(prev_g > 0, prev_g, np.inf), next_g), 1e-3)
        local = np.where(np.isfinite(local), local, 1e-3)
        tol = np.maximum(tol_share * local, tol_min_s)
        tt = (np.arange(f_lo, f_hi + 1) - 0.5) * hop_s
        dev = np.abs(tt[None, :] - e[:, None]) - tol[:, None]
        near = np.abs(tt[None, :] - e[:, None]) / local[:, None]
        pen = weight * np.maximum(dev, 0.0) / local[:, None] + pull * near
        moved += resolve_run(out, ev, f_lo, f_hi, w, n, event_set, noise, skip_cost, g, pen)
    return out, moved
