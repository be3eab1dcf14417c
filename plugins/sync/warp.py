"""Time-warping the motion so every keystroke lands on its audio onset (SPEC §3).

The anchors are pairs (capture time c_i, audio time a_i) of events found in both. Two
schemes:

* `paper` — the paper's: cut the motion at keystrokes; each segment is stretched or
  shrunk to the audio interval; when the audio interval is longer, frames are inserted
  evenly and filled by linear interpolation; when shorter, frames are removed evenly.
* `smooth` (default) — one monotone, continuously differentiable map a -> c through the
  anchors (PCHIP), so marker speed changes continuously instead of jumping at every
  keystroke.

Before the first anchor and after the last the motion runs at the neighbouring
segment's rate. Output frames are at the capture's rate on the audio clock, from audio
time 0; frames whose capture time lies outside the take are NaN.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import PchipInterpolator

from workbench.model import Capture


def monotone_anchors(c: np.ndarray, a: np.ndarray, min_step_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Keep the longest chain of anchors increasing in both clocks (drops a mismatched one)."""
    c, a = np.asarray(c, float), np.asarray(a, float)
    ok = np.isfinite(c) & np.isfinite(a)
    c, a = c[ok], a[ok]
    order = np.argsort(c, kind="stable")
    c, a = c[order], a[order]
    n = len(c)
    if n == 0:
        return c, a
    # longest increasing subsequence on a (O(n^2) is fine for a few thousand anchors)
    best = np.ones(n, dtype=int)
    prev = np.full(n, -1)
    for i in range(1, n):
        cand = np.flatnonzero((a[:i] + min_step_s < a[i]) & (c[:i] + min_step_s < c[i]))
        if len(cand):
            j = cand[np.argmax(best[cand])]
            best[i], prev[i] = best[j] + 1, j
    i = int(np.argmax(best))
    chain = []
    while i >= 0:
        chain.append(i)
        i = prev[i]
    chain.reverse()
    return c[chain], a[chain]


def robust_anchors(c: np.ndarray, a: np.ndarray, max_ratio: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Drop anchors that would make the warp run implausibly fast or slow.

    A keystroke matched to the wrong event (a mislabelled key marker, an extra key) bends
    the map into a near-stop or a jump: any segment whose rate (capture s per audio s)
    is off the median rate by more than `max_ratio` loses the anchor at its worse end,
    until none is left. The tempo difference between the takes stays well inside that.
    """
    c, a = np.asarray(c, float), np.asarray(a, float)
    keep = np.ones(len(c), dtype=bool)
    while keep.sum() > 2:
        cc, aa = c[keep], a[keep]
        rate = np.diff(cc) / np.diff(aa)
        med = np.median(rate)
        bad = np.abs(np.log(rate / med))
        worst = int(np.argmax(bad))
        if bad[worst] <= np.log(max_ratio):
            break
        # remove the end of the worst segment whose own neighbourhood is worse
        idx = np.flatnonzero(keep)
        left, right = idx[worst], idx[worst + 1]
        left_bad = bad[worst - 1] if worst > 0 else 0.0
        right_bad = bad[worst + 1] if worst + 1 < len(bad) else 0.0
        keep[left if left_bad >= right_bad else right] = False
    return c[keep], a[keep]


def capture_times(audio_t: np.ndarray, c: np.ndarray, a: np.ndarray, method: str) -> np.ndarray:
    """Capture time shown at each audio time."""
    audio_t = np.asarray(audio_t, float)
    if len(c) == 0:
        return audio_t.copy()
    if len(c) == 1:
        return audio_t - a[0] + c[0]
    first_rate = (c[1] - c[0]) / (a[1] - a[0])
    last_rate = (c[-1] - c[-2]) / (a[-1] - a[-2])
    out = np.empty_like(audio_t)
    lo, hi = audio_t < a[0], audio_t > a[-1]
    mid = ~lo & ~hi
    out[lo] = c[0] + (audio_t[lo] - a[0]) * first_rate
    out[hi] = c[-1] + (audio_t[hi] - a[-1]) * last_rate
    if method == "smooth" and len(c) >= 3:
        out[mid] = PchipInterpolator(a, c)(audio_t[mid])
    else:
        out[mid] = np.interp(audio_t[mid], a, c)
    return out


def _sample(positions: np.ndarray, frame_pos: np.ndarray) -> np.ndarray:
    """Positions at fractional frame indices by linear interpolation (NaN outside the take
    and inside gaps; next to a gap, the nearer sample)."""
    F = positions.shape[0]
    out = np.full((len(frame_pos),) + positions.shape[1:], np.nan)
    ok = (frame_pos >= 0) & (frame_pos <= F - 1)
    fp = frame_pos[ok]
    i0 = np.floor(fp).astype(int)
    i1 = np.minimum(i0 + 1, F - 1)
    w = (fp - i0)[:, None, None]
    out[ok] = positions[i0] * (1 - w) + positions[i1] * w
    # at a gap's edge the nearer sample stands in (a gap does not grow by resampling);
    # exact frames keep their value
    near = np.where(w[:, 0, 0] < 0.5, i0, i1)
    edge = np.isnan(out[ok]) & ~np.isnan(positions[near])
    sub = out[ok]
    sub[edge] = positions[near][edge]
    out[ok] = sub
    return out


def paper_frame_map(n_out: int, rate: float, c: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Fractional source frame for every output frame, by the paper's scheme."""
    src = np.full(n_out, np.nan)
    cf = c * rate
    af = np.round(a * rate).astype(int)
    # head and tail run at the neighbouring segment's rate, as in `capture_times`
    t_out = np.arange(n_out) / rate
    ct = capture_times(t_out, c, a, "linear") * rate
    src[:] = ct
    for k in range(len(c) - 1):
        j0, j1 = af[k], af[k + 1]
        if j1 <= j0:
            continue
        n_a = j1 - j0                       # frames the audio interval needs
        s0 = int(round(cf[k]))
        n_c = int(round(cf[k + 1])) - s0  # frames the motion segment has (0: one frame)
        j = np.arange(n_a)
        if n_c <= 0:
            # two keystrokes inside one capture frame: hold that frame
            pos = np.full(n_a, float(s0))
        elif n_a >= n_c:
            # insert frames evenly, filled by linear interpolation
            pos = s0 + j * (n_c / n_a)
        else:
            # remove frames evenly: keep whole source frames
            pos = s0 + np.floor(j * (n_c / n_a) + 1e-9)
        sel = (j0 + j >= 0) & (j0 + j < n_out)
        src[(j0 + j)[sel]] = pos[sel]
    return src


def warp_capture(capture: Capture, c: np.ndarray, a: np.ndarray, method: str = "smooth",
                 duration_s: float | None = None) -> tuple[Capture, np.ndarray]:
    """The capture resampled onto the audio clock, and the source frame of each output frame."""
    rate = capture.rate
    if duration_s is None:
        end_s = (capture.first_frame + capture.n_frames) / rate  # the take's last instant
        duration_s = float(capture_times(np.array([end_s]), a, c, "linear")[0]) \
            if len(c) else capture.duration_s
    n_out = max(1, int(np.ceil(duration_s * rate)))
    if method == "paper":
        src = paper_frame_map(n_out, rate, c, a)
    else:
        src = capture_times(np.arange(n_out) / rate, c, a, method) * rate
    src = src - capture.first_frame
    pos = _sample(capture.positions, src)
    filled_src = capture.filled.astype(float)[:, :, None]
    # an output point is filled when its nearer source sample was (weight ≥ ½)
    filled = _sample(np.repeat(filled_src, 3, axis=2), src)[:, :, 0] >= 0.5
    out = Capture(pos, list(capture.names), rate, filled=filled & np.isfinite(pos).all(axis=2),
                  source=capture.source, meta=dict(capture.meta))
    return out, src
