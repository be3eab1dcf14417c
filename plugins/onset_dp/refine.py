"""Sub-frame refinement of the DP's onsets and their confidence.

The DP places each event on a coarse frame. Refinement looks at the event's own rise
w_i at the fine hop (a short-window spectrogram) from `before` fine frames before to
`after` after that frame (never crossing the neighbouring onsets) and takes the
*earliest* fine peak reaching `share` of the window's highest one, then interpolates the
peak parabolically between fine frames.

Rolled chords (`roll_onsets`, after the refinement): the DP frame of a chord sits where
most of its energy rises, which may be the last note of a roll, while the event's onset
is its earliest note (SPEC §2: the keystroke the motion must meet; the synthesizer's truth
is the same). Each pitch of a chord is timed on its own: its highest fine rise in a window
reaching back `reach` fine frames, but never before the middle between the previous
onset and this one. A pitch counts as the roll's earlier note only if its rise there is
(1) well before the chord's onset, (2) `ratio` times its own rise at that onset (not an
echo of a later note's partials), (3) well above the row's median and above everything
the row shows earlier in the window (the low register's beating shows as a train of
equal small peaks, which this rejects), and (4) confirmed by the long-window
(semitone-resolved) rise of that pitch, which must be near its top there. The earliest
such pitch onset starts the event. Synchronous chords and fast music are left alone
because one of the checks fails.

Confidence is the weight margin: how much better W_i is at the chosen frame than at the
best alternative frame the event could take (between its neighbours, ≥ `exclude`
coarse frames away), relative to the event's rise, mapped to [0, 1].
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _event_rise(g_fine, pitches_idx, ptr, i, lo, hi, buf):
    for k in range(hi - lo):
        buf[k] = 0.0
    for j in range(ptr[i], ptr[i + 1]):
        p = pitches_idx[j]
        for k in range(hi - lo):
            buf[k] += g_fine[p, lo + k]


@numba.njit(cache=True)
def _earliest_peak(buf, m, share):
    """(position, top): the earliest local peak of buf[:m] reaching `share` of its top,
    interpolated parabolically; (-1, 0) when nothing rises."""
    top = 0.0
    for k in range(m):
        if buf[k] > top:
            top = buf[k]
    if top <= 0.0:
        return -1.0, 0.0
    sel = 0
    for k in range(m):
        left = buf[k - 1] if k > 0 else -1.0
        right = buf[k + 1] if k + 1 < m else -1.0
        if buf[k] >= share * top and buf[k] >= left and buf[k] >= right:
            sel = k
            break
    pos = float(sel)
    if 0 < sel < m - 1:
        a = buf[sel - 1]
        b = buf[sel]
        c = buf[sel + 1]
        d = a - 2.0 * b + c
        if d < 0.0:
            off = 0.5 * (a - c) / d
            if off > 0.5:
                off = 0.5
            if off < -0.5:
                off = -0.5
            pos += off
    return pos, top


@numba.njit(cache=True)
def refine_frames(frames, sep, g_fine, pitches_idx, ptr, pool, before, after, share):
    """Fine-frame position (float, fine-frame units) of every placed event; NaN if skipped.
    `sep[i]`: least distance in fine frames from the previous refined onset."""
    n = len(frames)
    tf = g_fine.shape[1]
    out = np.full(n, np.nan)
    buf = np.zeros(before + after + 2, dtype=np.float64)
    last = -1.0
    # next placed event's coarse frame, to bound the window on the right
    nxt = np.full(n, -1, dtype=np.int64)
    following = -1
    for i in range(n - 1, -1, -1):
        nxt[i] = following
        if frames[i] >= 0:
            following = frames[i]
    for i in range(n):
        t = frames[i]
        if t < 0:
            continue
        lo = t * pool - before
        hi = t * pool + after + 1
        if last >= 0 and lo <= int(last) + sep[i]:
            lo = int(last) + max(sep[i], 1)
        if nxt[i] >= 0 and hi > nxt[i] * pool - before // 2:
            hi = max(nxt[i] * pool - before // 2, t * pool + 1)
        lo = max(lo, 1)
        hi = min(hi, tf - 1)
        if hi <= lo:
            out[i] = float(t * pool)
            last = out[i]
            continue
        m = hi - lo
        _event_rise(g_fine, pitches_idx, ptr, i, lo, hi, buf)
        pos, top = _earliest_peak(buf, m, share)
        if pos < 0.0:
            out[i] = float(t * pool)
            last = out[i]
            continue
        out[i] = lo + pos
        last = out[i]
    return out


@numba.njit(cache=True)
def _interp_peak(g, lo, k, m):
    """Row g's peak at lo + k (k in 0..m−1 of the window) interpolated parabolically."""
    pos = float(k)
    if 0 < k < m - 1:
        a = g[lo + k - 1]
        b = g[lo + k]
        c = g[lo + k + 1]
        d = a - 2.0 * b + c
        if d < 0.0:
            off = 0.5 * (a - c) / d
            pos += min(max(off, -0.5), 0.5)
    return lo + pos


@numba.njit(cache=True)
def roll_onsets(pos, g_fine, g, pitches_idx, ptr, pool, reach, lead, ratio, snr=2.0,
                above_before=1.4, coarse_share=0.7, coarse_above=1.3):
    """Refined fine positions `pos` (NaN = skipped) with every rolled chord moved to its
    earliest note (see the module docstring); `reach`, `lead` in fine frames."""
    n = len(pos)
    out = pos.copy()
    tf = g_fine.shape[1]
    tc = g.shape[1]
    last = -1.0
    for i in range(n):
        base = pos[i]
        if np.isnan(base):
            continue
        if ptr[i + 1] - ptr[i] > 1 and reach > 0:
            lo_f = base - reach
            if last >= 0.0:
                lo_f = max(lo_f, last + 0.5 * (base - last))
            lo = int(np.ceil(max(lo_f, 1.0)))
            b = int(round(base))
            hi = min(b + 3, tf - 2)
            m = hi - lo + 1
            if m > 4:
                clo = int(np.floor((lo - 0.5) / pool + 0.5))
                chi = min(int(np.ceil((hi - 0.5) / pool + 0.5)), tc - 1)
                best = np.inf
                for j in range(ptr[i], ptr[i + 1]):
                    row = g_fine[pitches_idx[j]]
                    k = 0
                    top = -1.0
                    for u in range(m):
                        if row[lo + u] > top:
                            top = row[lo + u]
                            k = u
                    if top <= 0.0 or lo + k >= base - lead:
                        continue
                    at_base = max(row[max(b - 1, 0)], max(row[b], row[min(b + 1, tf - 1)]))
                    if top < ratio * at_base:
                        continue
                    med = np.median(row[lo:hi + 1])
                    if top < snr * max(med, 1e-9):
                        continue
                    pre = 0.0
                    for u in range(k - 2):
                        pre = max(pre, row[lo + u])
                    if top < above_before * pre:
                        continue
                    # the long-window rise of the pitch confirms it
                    gc = g[pitches_idx[j]]
                    jc = int(round((lo + k - 0.5) / pool + 0.5))
                    here = 0.0
                    for u in range(max(jc - 1, 0), min(jc + 2, tc)):
                        here = max(here, gc[u])
                    ctop = 0.0
                    for u in range(max(clo, 0), chi + 1):
                        ctop = max(ctop, gc[u])
                    cpre = 0.0
                    if jc - 1 > clo:
                        for u in range(max(clo - 1, 0), jc - 1):
                            cpre = max(cpre, gc[u])
                    if here < coarse_share * ctop or here < coarse_above * cpre:
                        continue
                    q = _interp_peak(row, lo, k, m)
                    if q < best:
                        best = q
                if best < np.inf:
                    out[i] = best
        last = out[i]
    return out


@numba.njit(cache=True)
def margins(frames, w, n, event_set, noise, gap, exclude):
    """(W at the chosen frame, best W among the alternatives) per placed event."""
    ne = len(frames)
    T = w.shape[1]
    chosen = np.full(ne, np.nan)
    alt = np.full(ne, np.nan)
    prev_t = -1
    for i in range(ne):
        t = frames[i]
        if t < 0:
            continue
        nt = T
        for j in range(i + 1, ne):
            if frames[j] >= 0:
                nt = frames[j]
                break
        s = event_set[i]
        chosen[i] = w[s, t] - noise * n[s, t]
        lo = prev_t + gap if prev_t >= 0 else 0
        hi = nt - gap if nt < T else T - 1
        best = -1e300
        for u in range(lo, hi + 1):
            if u > t - exclude and u < t + exclude:
                continue
            v = w[s, u] - noise * n[s, u]
            if v > best:
                best = v
        if best > -1e300:
            alt[i] = best
        prev_t = t
    return chosen, alt
