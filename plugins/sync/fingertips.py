"""Keystrokes seen through the fingertips, where a key's own marker cannot be seen.

The finger's pad meets the key top at the keystroke and then rides the key down, so a
nail marker over a key crosses a fixed *contact height* above the key top at the onset.
That height depends on the finger (marker on the nail, pad thickness): it is calibrated
from the take itself, as the median height above the key rest of the nail that was over
a key at the keystrokes the key markers timed; `default_height_mm` serves where no such
keystroke exists. A nail counts as over a key up to `SIDE_MARGIN_MM` beside its
footprint (the pad is wider than the nail marker). A press is a run of frames where a
nail over the key is more than `threshold_mm` below that contact height for at least
`min_down_s`; its onset is where that nail came down through the contact height
(interpolated between frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.model import Capture, standard_keyboard
from workbench.model.capture import true_runs


@dataclass(frozen=True)
class TipPress:
    midi: int
    time_s: float       # the nail crossed the contact height
    release_s: float
    depth_mm: float     # how far below the contact height the nail went
    nail: str
    first: int          # first frame below the contact height − threshold
    end: int            # one past the last such frame
    crossing_seen: bool = True  # False: the nail was not seen above the contact height
    #                            just before (its time is only the first frame seen below)


def nail_columns(capture: Capture) -> list[int]:
    return [j for j, n in enumerate(capture.names) if n.endswith("_NAIL")]


def nail_tracks(capture: Capture, extra: dict[str, np.ndarray] | None = None
                ) -> tuple[list[str], np.ndarray]:
    """Names and F × N × 3 positions of the nails, measured samples only (a point the
    labeller filled is its guess, not the finger), plus `extra` tracks: the samples a
    key-marker column holds that are not its key marker (a swapped-in fingertip)."""
    nails = nail_columns(capture)
    names = [capture.names[j] for j in nails]
    pos = capture.positions[:, nails].copy()
    if capture.filled is not None:
        pos[capture.filled[:, nails]] = np.nan
    if extra:
        names += list(extra)
        pos = np.concatenate([pos, np.stack(list(extra.values()), axis=1)], axis=1)
    return names, pos


#: how far beside a key's footprint (across the keys) a nail may be and still press it:
#: the nail marker sits on the finger's midline, the pad is wider, so a finger playing a
#: key near its edge has its nail marker a millimetre or two over the neighbour
SIDE_MARGIN_MM = 2.0


def _over(pos: np.ndarray, midi: int, offset: np.ndarray,
          margin_mm: float = 0.0) -> np.ndarray:
    k = standard_keyboard()[midi]
    x, y = pos[..., 0] - offset[0], pos[..., 1] - offset[1]
    return ((x >= k.x0 - margin_mm) & (x <= k.x1 + margin_mm) & (y >= k.y0) & (y <= k.y1))


def calibrate_contact(capture: Capture, onsets: list[tuple[int, float, float]],
                      offset: np.ndarray) -> dict[str, float]:
    """Per nail name: median height above the key rest at the given key-marker onsets
    (midi, time_s, rest_z) of the lowest nail over that key (plus "*": all nails)."""
    nails = nail_columns(capture)
    if not nails:
        return {}
    pos = capture.positions[:, nails]
    F = capture.n_frames
    per: dict[str, list[float]] = {}
    for midi, t, rest_z in onsets:
        f = t * capture.rate - capture.first_frame
        i0 = int(np.floor(f))
        if i0 < 0 or i0 + 1 >= F:
            continue
        w = f - i0
        p = pos[i0] * (1 - w) + pos[i0 + 1] * w  # N × 3 at the onset
        over = _over(p, midi, offset) & np.isfinite(p[:, 2])
        if not over.any():
            continue
        cand = np.flatnonzero(over)
        n = cand[np.argmin(p[cand, 2])]
        h = float(p[n, 2] - rest_z)
        if -10.0 < h < 15.0:
            per.setdefault(capture.names[nails[n]], []).append(h)
    out = {name: float(np.median(v)) for name, v in per.items() if len(v) >= 5}
    allv = [h for v in per.values() for h in v]
    if len(allv) >= 3:
        out["*"] = float(np.median(allv))
    return out


def tip_presses(capture: Capture, midi: int, rest_z: float, offset: np.ndarray,
                contact: dict[str, float], default_height_mm: float = 8.0,
                threshold_mm: float = 3.0, min_down_s: float = 0.025,
                tracks: tuple[list[str], np.ndarray] | None = None) -> list[TipPress]:
    """Presses of one key seen from the nails over it (see the module docstring);
    `tracks` as from `nail_tracks` (computed here when not given)."""
    names, pos = tracks if tracks is not None else nail_tracks(capture)
    if not names:
        return []
    base = contact.get("*", default_height_mm)
    h = np.array([contact.get(n, base) for n in names])
    # the side margin for the named nails; a key column's stray points ("KEY_…?")
    # may be ghosts beside the key, so they must be over it
    margin = np.array([0.0 if n.endswith("?") else SIDE_MARGIN_MM for n in names])
    over = _over(pos, midi, offset, margin[None, :])
    # how far each nail over the key is below its contact height
    below = np.where(over, rest_z + h[None, :] - pos[..., 2], -np.inf)
    below = np.where(np.isfinite(pos[..., 2]), below, -np.inf)
    min_frames = max(1, int(round(min_down_s * capture.rate)))
    ff = capture.first_frame
    cands = []
    for n in np.flatnonzero((below > threshold_mm).any(axis=0)):
        d = rest_z + h[n] - pos[:, n, 2]  # that nail, over the key or not
        for s, last in true_runs(below[:, n] > threshold_mm):
            e = last + 1
            if e - s < min_frames:
                continue
            # walk back to where the nail was above its contact height
            i = s
            while i > 0 and np.isfinite(d[i - 1]) and d[i - 1] > 0:
                i -= 1
            seen = i > 0 and np.isfinite(d[i - 1]) and d[i] > d[i - 1]
            start = i - 1 + (0 - d[i - 1]) / (d[i] - d[i - 1]) if seen else float(i)
            cands.append(TipPress(midi, float((start + ff) / capture.rate),
                                  (e + ff) / capture.rate, float(below[s:e, n].max()),
                                  names[n], s, e, bool(seen)))
    # one press per overlapping group: a crossing seen first, a named nail before a
    # key column's stray points ("KEY_…?"), then the earliest
    cands.sort(key=lambda c: c.first)
    out: list[TipPress] = []
    group: list[TipPress] = []
    for c in cands + [None]:
        if c is not None and group and c.first <= max(g.end for g in group):
            group.append(c)
            continue
        if group:
            out.append(min(group, key=lambda g: (not g.crossing_seen, g.nail.endswith("?"),
                                                 g.time_s)))
        group = [c] if c is not None else []
    return out


def _nail_at(pos: np.ndarray, f: float) -> np.ndarray:
    i0 = int(np.floor(f))
    w = f - i0
    return pos[i0] * (1 - w) + pos[min(i0 + 1, len(pos) - 1)] * w


def calibrate_ride(tracks: tuple[list[str], np.ndarray], presses: list[tuple[int, float, int, int, float]],
                   offset: np.ndarray) -> float | None:
    """How high the nail is at the onset above (its lowest point in the press + the
    key's depth): the finger rides the key down, so this is nearly the same for every
    press of a take. From key-marker presses (midi, onset frame, first, end, depth):
    the lowest nail over the key at the onset; the median, or None with too few."""
    names, pos = tracks
    if not names:
        return None
    vals = []
    for midi, f, first, end, depth in presses:
        if not (1 <= f < len(pos) - 1):
            continue
        p = _nail_at(pos, f)
        over = _over(p, midi, offset) & np.isfinite(p[:, 2])
        if not over.any():
            continue
        n = np.flatnonzero(over)[np.argmin(p[over, 2])]
        zb = pos[first:end, n, 2]
        if np.isfinite(zb).sum() < 2:
            continue
        v = p[n, 2] - (np.nanmin(zb) + depth)
        if -6.0 < v < 6.0:
            vals.append(v)
    return float(np.median(vals)) if len(vals) >= 5 else None


def ride_onset(tracks: tuple[list[str], np.ndarray], tip: TipPress, depth: float,
               ride_mm: float) -> float:
    """Onset frame of a press the key marker saw go down (depth known) but not leave its
    rest: where the pressing nail came down through (its lowest point + depth + ride)."""
    names, pos = tracks
    n = names.index(tip.nail)
    z = pos[:, n, 2]
    zb = z[tip.first:tip.end]
    if np.isfinite(zb).sum() < 2:
        return float("nan")
    contact = np.nanmin(zb) + depth + ride_mm
    d = contact - z
    i = int(np.nanargmax(np.where(np.isfinite(zb), -zb, -np.inf))) + tip.first  # the bottom
    while i > 0 and np.isfinite(d[i - 1]) and d[i - 1] > 0:
        i -= 1
    if i > 0 and np.isfinite(d[i - 1]) and d[i] > d[i - 1]:
        return float(i - 1 + (0 - d[i - 1]) / (d[i] - d[i - 1]))
    return float("nan")
