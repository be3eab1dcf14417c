"""The onset DP (SPEC §2): strictly increasing frames t_0 < t_1 < … maximising Σ W_i(t_i),
with a least gap before each onset and an optional skip per event.

W_i(t) = w[s_i, t] − noise · n[s_i, t] is formed on the fly from the per-set feature rows,
so a solve for a new noise coefficient touches each (event, frame) cell once.

A skipped event still takes its place in time (a wrong or missing note was still played
*somewhere* between its neighbours): it keeps its frame and gap but scores −skip instead
of W_i. So the DP maximises Σ max(W_i(t_i), −skip) over t_i ≥ t_{i−1} + gap_i, and
event i can only be at frames L_i = Σ_{j≤i} gap_j … T−1 − Σ_{j>i} gap_j — the rows are
that much shorter. Recurrence (F_i(t): best value of events 0..i with t_i ≤ t):

    F_i(t) = max( F_i(t−1),                                 # t_i before t
                  max(W_i(t), −skip) + F_{i−1}(t−gap_i) )   # t_i = t (placed or skipped)

with F_{−1} = 0. O(n·T) time; never O(n·T²).

Why the kernel looks the way it does (speed: one solve for 1,000 events over 5 minutes
must fit a slider drag, ≤ 50 ms): the running maximum F_i(t−1) → F_i(t) is a serial
chain, so one event at a time runs at the latency of that chain. `_dp_fast` sweeps
**four consecutive events together** over the union of their windows: event i+1 reads
F_i(t − gap) ≥ 1 frame back, already computed in the same sweep, so the four chains are
independent and the CPU overlaps them. It is branch-free (selects, no data-dependent
jumps) and stores only **one bit per cell** for the backtrack ("F_i rose at t": event i
is at t); whether that placement was a skip is recomputed during the backtrack from
W_i(t) < −skip. Cells of the sweep outside an event's own window are computed with
−1e30 sentinels, and nothing inside a window ever reads them. The result — frames and
value — is bit-for-bit that of the one-event-at-a-time `_dp_reference` (kept for the
tests and as the benchmark's baseline).

Large problems are also solved from both ends at once (`solve_dp(split=…)`): the first
half of the events forward in time on the calling thread, the second half backward in
time (the same kernel on time-reversed views) on a worker thread, joined at the middle
event's best frame. With a free core that halves the wall time; the optimum is the same.
"""

from __future__ import annotations

import numba
import numpy as np

CARRY, PLACE, SKIP = 0, 1, 2
NEG = -1e300
SENTINEL = -1e30  # "unreachable" inside the fast kernel (finite: sums stay finite)
GROUP = 4  # events swept together by `_dp_fast`


# ------------------------------------------------------------------ the fast kernel

@numba.njit(cache=True, nogil=True)
def _dp_fast(w, n, event_set, noise, floor, lo, hi, gaps, pad, bits, bbase, rows, pc, pw, lam, cap):
    """F for every event; bit j of bits[bbase[i] + t] (j = i's place in its group) says
    F_i rose at t. `rows` ((GROUP+1) × (pad + T), float64) is scratch; returns the index
    of the row holding the last event's F (at rows[p, pad + t])."""
    n_ev = len(event_set)
    T = w.shape[1]
    P = pad
    nz = noise
    nr = GROUP + 1
    rows[0, :] = 0.0  # F_{-1} = 0
    p = 0
    a = 0
    while a + GROUP <= n_ev:
        rp = rows[p]
        r0 = rows[(p + 1) % nr]
        r1 = rows[(p + 2) % nr]
        r2 = rows[(p + 3) % nr]
        r3 = rows[(p + 4) % nr]
        g0, g1, g2, g3 = gaps[a], gaps[a + 1], gaps[a + 2], gaps[a + 3]
        w0, n0 = w[event_set[a]], n[event_set[a]]
        w1, n1 = w[event_set[a + 1]], n[event_set[a + 1]]
        w2, n2 = w[event_set[a + 2]], n[event_set[a + 2]]
        w3, n3 = w[event_set[a + 3]], n[event_set[a + 3]]
        c0, c1, c2, c3 = pc[a], pc[a + 1], pc[a + 2], pc[a + 3]
        q0, q1, q2, q3 = pw[a], pw[a + 1], pw[a + 2], pw[a + 3]
        t0, t1, b = lo[a], hi[a + 3], bbase[a]
        mg = max(g1, max(g2, g3))
        for k in range(P + t0 - mg, P + t0):  # before the sweep: unreachable
            r0[k] = SENTINEL
            r1[k] = SENTINEL
            r2[k] = SENTINEL
        l0 = l1 = l2 = l3 = SENTINEL
        for t in range(t0, t1 + 1):
            q = P + t
            x = w0[t] - nz * n0[t]
            d = (t - c0) * q0
            x -= lam * (d * d if d * d < cap else cap)
            x = floor if x < floor else x
            v = rp[q - g0] + x
            u0 = v > l0
            l0 = v if u0 else l0
            r0[q] = l0

            x = w1[t] - nz * n1[t]
            d = (t - c1) * q1
            x -= lam * (d * d if d * d < cap else cap)
            x = floor if x < floor else x
            v = r0[q - g1] + x
            u1 = v > l1
            l1 = v if u1 else l1
            r1[q] = l1

            x = w2[t] - nz * n2[t]
            d = (t - c2) * q2
            x -= lam * (d * d if d * d < cap else cap)
            x = floor if x < floor else x
            v = r1[q - g2] + x
            u2 = v > l2
            l2 = v if u2 else l2
            r2[q] = l2

            x = w3[t] - nz * n3[t]
            d = (t - c3) * q3
            x -= lam * (d * d if d * d < cap else cap)
            x = floor if x < floor else x
            v = r2[q - g3] + x
            u3 = v > l3
            l3 = v if u3 else l3
            r3[q] = l3
            bits[b + t] = np.uint8(u0) | (np.uint8(u1) << 1) | (np.uint8(u2) << 2) | (np.uint8(u3) << 3)
        # a banded window may end before the next events read: F carries on past its end
        for k in range(P + t1 + 1, P + min(hi[min(a + 2 * GROUP - 1, n_ev - 1)], T - 1) + 1):
            r3[k] = l3
        p = (p + GROUP) % nr
        a += GROUP
    while a < n_ev:  # the last n mod GROUP events, one at a time
        rp = rows[p]
        r0 = rows[(p + 1) % nr]
        g0 = gaps[a]
        w0, n0 = w[event_set[a]], n[event_set[a]]
        c0, q0 = pc[a], pw[a]
        b = bbase[a]
        l0 = SENTINEL
        for t in range(lo[a], hi[a] + 1):
            q = P + t
            x = w0[t] - nz * n0[t]
            d = (t - c0) * q0
            x -= lam * (d * d if d * d < cap else cap)
            x = floor if x < floor else x
            v = rp[q - g0] + x
            u0 = v > l0
            l0 = v if u0 else l0
            r0[q] = l0
            bits[b + t] = np.uint8(u0)
        for k in range(P + hi[a] + 1, P + min(hi[min(a + 1, n_ev - 1)], T - 1) + 1):
            r0[k] = l0
        p = (p + 1) % nr
        a += 1
    return p


@numba.njit(cache=True, nogil=True)
def _backtrack_bits(bits, bbase, gend, w, n, event_set, noise, floor, gaps, hi_last, pc, pw, lam,
                    cap):
    """Frames from the rise bits: event i is at the last t where F_i rose; −2−t if its
    W there was below the skip floor (a skip that keeps its frame). `gend[i]`: the end of
    the sweep that computed F_i (it carries on unchanged after it)."""
    n_ev = len(event_set)
    frames = np.full(n_ev, -1, dtype=np.int64)
    i = n_ev - 1
    t = hi_last
    while i >= 0 and t >= 0:
        if t > gend[i]:
            t = gend[i]
        if (bits[bbase[i] + t] >> (i % GROUP if i < n_ev - n_ev % GROUP else 0)) & 1 == 0:
            t -= 1
            continue
        s = event_set[i]
        x = w[s, t] - noise * n[s, t]
        d = (t - pc[i]) * pw[i]
        x -= lam * (d * d if d * d < cap else cap)
        frames[i] = -2 - t if x < floor else t
        t -= gaps[i]
        i -= 1
    return frames


def _bit_layout(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, int]:
    """Where each event's rise bits start (index base, so bits[base + t]), and the size.
    A group of GROUP events shares one byte per frame of its sweep lo[a] … hi[a+3]."""
    ne = len(lo)
    full = ne - ne % GROUP
    start = np.empty(ne, dtype=np.int64)
    length = np.empty(ne, dtype=np.int64)
    g_lo, g_hi = lo[0:full:GROUP], hi[GROUP - 1:full:GROUP]
    length[:full] = 0
    length[0:full:GROUP] = g_hi - g_lo + 1
    length[full:] = hi[full:] - lo[full:] + 1
    offs = np.concatenate([[0], np.cumsum(length)])
    start[:] = offs[:-1]
    start[:full] = np.repeat(offs[:-1][0:full:GROUP], GROUP)
    sweep_lo = lo.copy()
    sweep_lo[:full] = np.repeat(g_lo, GROUP)
    return start - sweep_lo, int(offs[-1])


def _sweep_ends(hi: np.ndarray) -> np.ndarray:
    ne = len(hi)
    full = ne - ne % GROUP
    end = hi.copy()
    end[:full] = np.repeat(hi[GROUP - 1:full:GROUP], GROUP)
    return end


def _windows(ne: int, T: int, gap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    gaps = np.broadcast_to(np.maximum(np.asarray(gap, dtype=np.int64), 1), (ne,)).copy()
    if ne == 0:
        raise ValueError("no events")
    gaps[0] = 0
    lo = np.cumsum(gaps)
    hi = (T - 1) - (lo[-1] - lo)
    if lo[-1] > T - 1:
        raise ValueError(f"{ne} events with these gaps need more than {T} frames")
    gaps[0] = 1
    return gaps, lo, hi


@numba.njit(cache=True)
def _meet(ff, gb, pad, lo_m, hi_m, g_next, T):
    """Best frame of the middle event m: argmax_t F_m(t) + G_{m+1}(t + gap_{m+1}), with G
    (best of the later events, the next one at or after a frame) in reversed frames."""
    best = -np.inf
    arg = lo_m
    for t in range(lo_m, hi_m + 1):
        v = ff[pad + t] + gb[pad + T - 1 - t - g_next]
        if v > best:
            best = v
            arg = t
    return arg, best


class TimePrior:
    """Where each event is expected (frame `center`, NaN/any where `inv_width` is 0) and
    how sharply: the DP subtracts `lam`·min(((t − center)·inv_width)², `cap`) from W_i(t).
    Why: W alone cannot tell a soft note buried in a pedalled sustain from the partials of
    its neighbours, but a player's local tempo changes slowly; a cap keeps a clear rise
    far from the expectation (a real rubato or pause) able to win."""

    def __init__(self, center: np.ndarray, inv_width: np.ndarray, lam: float, cap: float) -> None:
        c = np.asarray(center, dtype=np.float64)
        q = np.asarray(inv_width, dtype=np.float64)
        ok = np.isfinite(c) & np.isfinite(q)
        self.center = np.where(ok, c, 0.0)
        self.inv_width = np.where(ok, q, 0.0)
        self.lam, self.cap = float(lam), float(cap)

    @classmethod
    def none(cls, ne: int) -> "TimePrior":
        p = cls.__new__(cls)
        p.center = p.inv_width = np.zeros(ne)
        p.lam = p.cap = 0.0
        return p

    def arrays(self):
        return (np.ascontiguousarray(self.center), np.ascontiguousarray(self.inv_width),
                self.lam, self.cap)


_POOL = None
SPLIT_MIN_CELLS = 2_000_000  # below this, one thread (the split costs a thread hop)


def _pool():
    global _POOL
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="onset-dp")
    return _POOL


def _run_half(w, n, es, noise, floor, lo, hi, gaps, pad, pr):
    bbase, size = _bit_layout(lo, hi)
    bits = np.empty(size, dtype=np.uint8)
    rows = np.full((GROUP + 1, pad + w.shape[1]), SENTINEL)
    p = _dp_fast(w, n, es, noise, floor, lo, hi, gaps, pad, bits, bbase, rows, *pr)
    return bits, (bbase, _sweep_ends(hi)), rows, p, pad


BAND_EDGE = 8  # frames: a banded optimum this close to a band's edge is re-solved in full


def band_windows(lo: np.ndarray, hi: np.ndarray, gaps: np.ndarray, center: np.ndarray,
                 half: int) -> tuple[np.ndarray, np.ndarray]:
    """Each event's window cut to `center` ± `half` frames, the starts raised where needed
    so that lo_i ≥ lo_{i−1} + gap_i (every read of the previous event's F below its
    window is an unreachable sentinel) and the ends nondecreasing (past its end F carries
    on: `_dp_fast` fills it as far as the next events read)."""
    L = lo - lo[0]  # Σ gaps up to each event
    c = np.where(np.isfinite(center), center, (lo + hi) / 2.0)
    b_lo = np.maximum(lo, np.floor(c - half).astype(np.int64))
    b_hi = np.minimum(hi, np.ceil(c + half).astype(np.int64))
    b_lo = np.maximum.accumulate(b_lo - L) + L
    b_hi = np.maximum.accumulate(b_hi)
    return np.minimum(b_lo, hi), np.minimum(np.maximum(b_hi, b_lo), hi)


def solve_dp(w: np.ndarray, n: np.ndarray, event_set: np.ndarray, noise: float,
             skip_cost: float | None, gap, split: bool | None = None,
             prior: "TimePrior | None" = None,
             band: "tuple[np.ndarray, int] | None" = None) -> tuple[np.ndarray, float]:
    """Best frames (−1 = skipped) and the optimum value Σ max(W_i, −skip).

    `gap` (frames, ≥ 1) is one number or one per event: `gap[i]` is the least distance
    from event i−1's frame to event i's (`gap[0]` is ignored). A skipped event scores
    −skip_cost (negative: a positive floor, so events whose W stays below it are left
    out); `skip_cost=None` forbids skipping. Needs Σ gap[1:] < T frames (raises
    ValueError otherwise).

    Large problems (`split=None`: from SPLIT_MIN_CELLS cells) are solved from both ends
    at once on two threads — the first half of the events forward in time, the second
    half backward (the same kernel on time-reversed views) — and joined at the middle
    event's best frame: the same optimum (up to the rounding of the sum's order; ties
    between equally good paths may be broken differently).

    `prior` (a `TimePrior`) subtracts from each event's W its distance from an expected
    frame: W_i(t) − λ·min(((t − c_i)/σ_i)², cap) — the tempo-continuity term.

    `band` (centre frame per event, half-width in frames) restricts each event's DP to
    centre ± half (`band_windows`): the cells — and the time — shrink by the window's
    width over the band's. The banded optimum is kept only if no event sits within
    `BAND_EDGE` frames of a band edge that cuts its full window; otherwise the full DP
    is solved (a band never changes the result where the true path lies inside it)."""
    ne = len(event_set)
    T = w.shape[1]
    gaps, lo, hi = _windows(ne, T, gap)
    if band is not None:
        b_lo, b_hi = band_windows(lo, hi, gaps, np.asarray(band[0], dtype=np.float64), int(band[1]))
        if np.sum(b_hi - b_lo) < 0.9 * np.sum(hi - lo):
            fr, val = _solve_windows(w, n, event_set, noise, skip_cost, gaps, b_lo, b_hi, False,
                                     prior, keep=True)  # forward only: the reversed half needs
            # the full windows' shape the other way round
            t = np.where(fr >= 0, fr, -2 - fr)
            cut_lo = (b_lo > lo) & (t < b_lo + BAND_EDGE)
            cut_hi = (b_hi < hi) & (t > b_hi - BAND_EDGE)
            if not (cut_lo | cut_hi).any():
                return np.where(fr >= 0, fr, -1), val
    fr, val = _solve_windows(w, n, event_set, noise, skip_cost, gaps, lo, hi, split, prior)
    return fr, val


def _solve_windows(w, n, event_set, noise, skip_cost, gaps, lo, hi, split, prior, keep=False):
    ne = len(event_set)
    T = w.shape[1]
    allow = skip_cost is not None and np.isfinite(skip_cost)
    floor = -float(skip_cost) if allow else -np.inf
    noise = float(noise)
    w = np.ascontiguousarray(w, dtype=np.float32)
    n = np.ascontiguousarray(n, dtype=np.float32)
    es = np.ascontiguousarray(event_set, dtype=np.int64)
    if split is None:
        split = ne >= 2 * GROUP and float(np.sum(hi - lo + 1)) >= SPLIT_MIN_CELLS
    pad = int(gaps.max()) + 1
    pr = (prior or TimePrior.none(ne)).arrays()
    if not split or ne < 2:
        bits, bbase, rows, p, pad = _run_half(w, n, es, noise, floor, lo, hi, gaps, pad, pr)
        cd = _backtrack_bits(bits, *bbase, w, n, es, noise, floor, gaps, int(hi[-1]), *pr)
        return (cd if keep else np.where(cd >= 0, cd, -1)), float(rows[p, pad + hi[-1]])
    m = ne // 2 - 1  # events 0..m forward, m+1..ne−1 backward
    rb = np.arange(ne - 1, m, -1)  # the backward half, in its (reversed) order
    gb = np.empty(len(rb), dtype=np.int64)
    gb[0] = 1
    gb[1:] = gaps[rb[:-1]]
    wr, nr = w[:, ::-1], n[:, ::-1]
    lo_b, hi_b = (T - 1) - hi[rb], (T - 1) - lo[rb]
    pc, pw, lam, cap = pr
    pr_f = (pc[:m + 1], pw[:m + 1], lam, cap)
    pr_b = (np.ascontiguousarray((T - 1) - pc[rb]), np.ascontiguousarray(pw[rb]), lam, cap)
    back = _pool().submit(_run_half, wr, nr, es[rb], noise, floor, lo_b, hi_b, gb, pad, pr_b)
    f_bits, f_base, f_rows, f_p, _ = _run_half(w, n, es[:m + 1], noise, floor, lo[:m + 1],
                                               hi[:m + 1], gaps[:m + 1], pad, pr_f)
    b_bits, b_base, b_rows, b_p, _ = back.result()
    g_next = int(gaps[m + 1])
    t_m, value = _meet(f_rows[f_p], b_rows[b_p], pad, int(lo[m]), int(hi[m]), g_next, T)
    coded = np.empty(ne, dtype=np.int64)
    coded[:m + 1] = _backtrack_bits(f_bits, *f_base, w, n, es[:m + 1], noise, floor, gaps[:m + 1], t_m,
                                    *pr_f)
    cb = _backtrack_bits(b_bits, *b_base, wr, nr, es[rb], noise, floor, gb, T - 1 - t_m - g_next,
                         *pr_b)
    coded[rb] = np.where(cb >= 0, (T - 1) - cb, -2 - ((T - 1) - (-2 - cb)))
    return (coded if keep else np.where(coded >= 0, coded, -1)), float(value)


# ------------------------------------------------- the reference (previous) kernel

@numba.njit(cache=True)
def _dp_reference(w: np.ndarray, n: np.ndarray, event_set: np.ndarray, noise: float, skip: float,
                  lo: np.ndarray, hi: np.ndarray, gaps: np.ndarray, allow_skip: bool):
    n_ev = len(event_set)
    T = w.shape[1]
    choice = np.zeros((n_ev, T), dtype=np.int8)  # CARRY outside each event's window
    rows = np.full((2, T), NEG)  # F_{i-1} and F_i, swapped each event
    floor = -skip if allow_skip else NEG
    for i in range(n_ev):
        prev = rows[i % 2]
        cur = rows[(i + 1) % 2]
        s = event_set[i]
        gap = gaps[i]
        wr = w[s]
        nr = n[s]
        ch = choice[i]
        left = NEG
        for t in range(lo[i], hi[i] + 1):
            pv = prev[t - gap] if i > 0 else 0.0
            x = wr[t] - noise * nr[t]
            c = PLACE
            if x < floor:
                x = floor
                c = SKIP
            v = pv + x
            if v > left:
                left = v
                ch[t] = c
            cur[t] = left
    return rows[n_ev % 2][hi[n_ev - 1]], choice


@numba.njit(cache=True)
def _backtrack_reference(choice: np.ndarray, gaps: np.ndarray, hi_last: int) -> np.ndarray:
    n_ev, T = choice.shape
    frames = np.full(n_ev, -1, dtype=np.int64)
    i = n_ev - 1
    t = hi_last
    while i >= 0 and t >= 0:
        c = choice[i, t]
        if c == CARRY:
            t -= 1
            continue
        frames[i] = t if c == PLACE else -2 - t
        t -= gaps[i]
        i -= 1
    return frames


def solve_dp_reference(w: np.ndarray, n: np.ndarray, event_set: np.ndarray, noise: float,
                       skip_cost: float | None, gap) -> tuple[np.ndarray, float]:
    """The same problem one event at a time with a byte of choice per cell (the first
    implementation): `solve_dp` must return exactly its frames and value."""
    ne = len(event_set)
    T = w.shape[1]
    gaps, lo, hi = _windows(ne, T, gap)
    allow = skip_cost is not None and np.isfinite(skip_cost)
    value, choice = _dp_reference(np.ascontiguousarray(w, dtype=np.float32),
                                  np.ascontiguousarray(n, dtype=np.float32),
                                  np.ascontiguousarray(event_set, dtype=np.int64), float(noise),
                                  float(skip_cost) if allow else 0.0, lo, hi, gaps, bool(allow))
    coded = _backtrack_reference(choice, gaps, int(hi[-1]))
    return np.where(coded >= 0, coded, -1), float(value)


def path_value(w: np.ndarray, n: np.ndarray, event_set: np.ndarray, noise: float,
               skip_cost: float | None, frames: np.ndarray) -> float:
    """Objective of a given assignment (−1 = skipped; checks the DP against brute force)."""
    total = 0.0
    for i, t in enumerate(frames):
        s = event_set[i]
        if t < 0:
            total -= float(skip_cost)
        else:
            total += float(w[s, t]) - noise * float(n[s, t])
    return total
