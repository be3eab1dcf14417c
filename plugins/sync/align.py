"""Keystrokes to score events: an order-preserving alignment by which keys went down.

Dynamic programme over (event i, keystroke k): event i takes a block of consecutive
keystrokes k..k+m-1 (a chord's keys go down in any order within the block), costing one
per pitch of the event missing from the block and one per keystroke of the block not in
the event, plus a penalty when the block spreads wider than a chord can; an event may
take no keystroke (all its pitches missed) and a keystroke may belong to no event
(a wrong or extra key). Vectorised along k; O(events × keystrokes × block size).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.model import Score

from .keystrokes import Keystroke


@dataclass(frozen=True)
class EventMatch:
    event: int
    time_s: float            # earliest matched keystroke of the event (capture clock), NaN if none
    keystrokes: tuple[int, ...]  # indices into the keystroke list
    missing: tuple[int, ...]     # pitches of the event with no keystroke


def align(score: Score, strokes: list[Keystroke], chord_window_s: float = 0.08,
          spread_cost: float = 2.0) -> tuple[list[EventMatch], list[int]]:
    """Per-event matches, and the indices of keystrokes matched to no event."""
    n, K = len(score.events), len(strokes)
    pitch = np.array([s.midi for s in strokes], dtype=int)
    t = np.array([s.time_s for s in strokes], dtype=float)
    INF = 1e18
    D = np.full((n + 1, K + 1), INF)
    back_m = np.zeros((n + 1, K + 1), dtype=np.int16)   # block size taken by event i-1
    back_x = np.zeros((n + 1, K + 1), dtype=np.int32)   # predecessor k after extras
    row = np.zeros(K + 1)
    row[:] = np.arange(K + 1)  # before any event: all keystrokes so far are extras
    D[0] = row
    kk = np.arange(K + 1)
    for i, ev in enumerate(score.events):
        P = ev.pitches
        H = len(P)
        M = H + 2
        best = D[i] + H  # m = 0: event skipped
        best_m = np.zeros(K + 1, dtype=np.int16)
        # indicator cumsums per pitch of the event
        cs = [np.concatenate([[0], np.cumsum(pitch == p)]) for p in P]
        for m in range(1, M + 1):
            if m > K:
                break
            k0 = np.arange(0, K - m + 1)  # block start
            matched = np.zeros(len(k0))
            for c in cs:
                matched += (c[k0 + m] - c[k0]) > 0
            cost = (H - matched) + (m - matched)
            span = t[k0 + m - 1] - t[k0]
            cost = cost + spread_cost * np.clip(span - chord_window_s, 0, None) / chord_window_s
            cand = D[i, k0] + cost
            tgt = k0 + m
            better = cand < best[tgt]
            best[tgt[better]] = cand[better]
            best_m[tgt[better]] = m
        # extras after this event: D[i+1,k] = min_j<=k best[j] + (k - j)
        shifted = best - kk
        run_min = np.minimum.accumulate(shifted)
        arg = np.maximum.accumulate(np.where(shifted <= run_min, kk, 0)).astype(np.int32)
        D[i + 1] = shifted[arg] + kk
        back_x[i + 1] = arg
        back_m[i + 1] = best_m[arg]
    # backtrack from the best end state (trailing keystrokes are extras)
    matches: list[EventMatch] = [None] * n  # type: ignore[list-item]
    used = np.zeros(K, dtype=bool)
    k = K
    for i in range(n, 0, -1):
        j = back_x[i, k]
        m = int(back_m[i, k])
        block = list(range(j - m, j))
        ev = score.events[i - 1]
        P = set(ev.pitches)
        hit = [b for b in block if pitch[b] in P]
        seen: set[int] = set()
        hit_unique = []
        for b in sorted(hit, key=lambda b: t[b]):
            if pitch[b] not in seen:
                seen.add(pitch[b])
                hit_unique.append(b)
        used[hit_unique] = True
        time = float(min(t[b] for b in hit_unique)) if hit_unique else float("nan")
        matches[i - 1] = EventMatch(ev.index, time, tuple(hit_unique),
                                    tuple(sorted(P - seen)))
        k = j - m
    extras = [int(i) for i in np.flatnonzero(~used)]
    return matches, extras


def split_extras(strokes: list[Keystroke], extras: list[int]) -> tuple[list[int], list[int]]:
    """Extra keystrokes the key markers saw (wrong or extra keys), and fingertip-only
    presses no score event wants: the fingertip detector is the weaker witness (a finger
    resting low on a key, a hand marker under a swapped label), so such a press counts
    as unconfirmed rather than as an extra key."""
    keyed = [k for k in extras if strokes[k].source.startswith("key")]
    tips = [k for k in extras if not strokes[k].source.startswith("key")]
    return keyed, tips
