"""Keystrokes in the motion: where a key marker sinks (SPEC §3), robust to mislabelling.

The key markers' samples are first checked against the keyboard (`validate`): a sample
off its key, out of the key's height range, a spike, or a point the labeller filled is
not used. A keystroke is then a run of validated heights more than `threshold_mm` below
the rest height, lasting at least `min_down_s`, whose descent looks like a key's (the
depression does not fall back on the way down). Its time is the instant the key leaves
its rest position (the fingertip meets the key top at the onset, then presses it down),
estimated below the frame period. A key goes down monotonically, so a descent sample
deeper than a later one is marker noise and is not used to time it. A key slows down
as it nears the key bed, so a line through the descent starts it too early: the take's
own median descent curve (depression over depth against time since onset, built from
the line fits of the fully seen descents, then refined once) is fitted to the earliest
sample on the way down; the line serves where the take has too few presses to build
the curve.

Where the departure from rest itself was not seen (a gap just before the key went
down), the curve times it from a sample early on the descent if there is one, else the
fingertip over the key crossing its contact height if a nail saw it, else the middle of
the window the onset must lie in (after the last sample within a tenth of the depth of
rest, early enough to reach the depth of the first measured down sample); such a
keystroke carries that window's half-width as `uncertain_s`.
Where the key marker is missing or rejected over a whole press (or the key has no usable
marker), the fingertips alone find it (`fingertips`): a nail over the key coming down
through its contact height while the key marker is not seen resting.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from workbench.model import Capture, standard_keyboard
from workbench.model.capture import true_runs

from .fingertips import (TipPress, calibrate_contact, calibrate_ride, nail_columns, nail_tracks,
                         ride_onset, tip_presses)
from .validate import KeyTrack, Validation, key_markers, rest_height, validate_key_markers

__all__ = ["Keystroke", "Detection", "detect_keystrokes", "find_keystrokes", "detect_key",
           "key_markers", "rest_height"]


@dataclass(frozen=True)
class Keystroke:
    midi: int
    time_s: float      # capture clock: the key starts to go down
    release_s: float   # the key is back above the threshold
    depth_mm: float    # deepest depression seen
    source: str        # "key" (key marker), "key+tip" (descent timed by a fingertip),
    #                    "key+curve" (descent timed by the take's descent curve), or the
    #                    fingertip marker's name
    uncertain_s: float = 0.0  # half-width of the window the onset is known to lie in
    #                           when it was not seen (0: timed from seen samples)


@dataclass
class Detection:
    strokes: list[Keystroke]
    validation: Validation | None = None
    contact_mm: dict[str, float] = field(default_factory=dict)
    rejected_presses: int = 0   # down-runs whose shape is not a key's
    tip_rejected: int = 0       # fingertip presses where the key marker was seen at rest
    ride_mm: float | None = None  # nail height at onset above (its lowest + key depth)

    def counts(self) -> dict:
        src = [s.source for s in self.strokes]
        out = {"keystrokes_detected": len(self.strokes),
               "keystrokes_from_key_markers": sum(1 for s in src if s.startswith("key")),
               "keystrokes_descent_from_fingertip": src.count("key+tip"),
               "keystrokes_descent_from_curve": src.count("key+curve"),
               "keystrokes_from_fingertips": sum(1 for s in src if not s.startswith("key")),
               "presses_rejected_by_shape": self.rejected_presses,
               "fingertip_presses_rejected": self.tip_rejected}
        if self.validation is not None:
            out.update(self.validation.counts())
        out["nail_contact_mm"] = {k: round(v, 2) for k, v in sorted(self.contact_mm.items())}
        out["nail_ride_mm"] = None if self.ride_mm is None else round(self.ride_mm, 2)
        return out


def _fill_short_nans(z: np.ndarray, max_gap: int) -> np.ndarray:
    """Linear fill of gaps up to `max_gap` frames (the detector's view only)."""
    z = z.copy()
    nan = np.isnan(z)
    if nan.all() or not nan.any():
        return z
    idx = np.arange(len(z))
    for s, last in true_runs(nan):
        e = last + 1  # one past the run
        if e - s <= max_gap and s > 0 and e < len(z):
            z[s:e] = np.interp(idx[s:e], [s - 1, e], [z[s - 1], z[e]])
    return z


@dataclass(frozen=True)
class _Press:
    first: int          # first frame below the threshold
    end: int            # one past the last
    start_f: float      # onset, fractional frame (NaN: descent not seen)
    depth: float
    last_rest: int      # last observed frame before the press above 15 % of the threshold
    descent: tuple[tuple[int, float], ...]  # observed (frame, depression) on the way down


def _presses(z: np.ndarray, rest: float, rate: float, threshold_mm: float, min_down_s: float,
             max_gap_frames: int = 6, fallback_tol_mm: float = 1.5,
             noise_mm: float = 0.0) -> tuple[list[_Press], int]:
    """Presses in one validated height track, and how many down-runs were not key-like.
    The key has left its rest once it is 15 % of the threshold, or 2.5 noise sigmas,
    below it."""
    dep_obs = rest - z                      # NaN where unseen
    dep = rest - _fill_short_nans(z, max_gap_frames)
    down = np.nan_to_num(dep, nan=0.0) > threshold_mm
    min_frames = max(1, int(round(min_down_s * rate)))
    low = min(max(0.15 * threshold_mm, 2.5 * noise_mm), 0.5 * threshold_mm)
    out, bad = [], 0
    prev_end = 0
    for s, last in true_runs(down):
        e = last + 1
        if e - s < min_frames:
            continue
        floor, prev_end = prev_end, e
        seen = np.flatnonzero(np.isfinite(dep_obs[s:e])) + s
        if len(seen) < 2:          # a run made up by the gap filling
            bad += 1
            continue
        # the descent: observed frames from the last rest sample to the deepest point
        # (the descent ends where the key is first 85 % of the way to its deepest point)
        deepest = np.max(dep_obs[seen])
        peak_i = int(seen[np.argmax(dep_obs[seen] >= 0.85 * deepest)])
        j = s - 1
        while j >= floor and not (np.isfinite(dep_obs[j]) and dep_obs[j] <= low):
            j -= 1
        if j < floor:
            # a repeated press from a key that did not come all the way up: the turn-around
            between = np.arange(floor, s)
            between = between[np.isfinite(dep_obs[between])]
            j = int(between[np.argmin(dep_obs[between])]) if len(between) else -1
        last_rest = j
        seg = np.arange(max(last_rest, 0), peak_i + 1)
        seg = seg[np.isfinite(dep_obs[seg])]
        d = dep_obs[seg]
        # monotone descent: the depression never falls back by more than noise
        if len(d) >= 2 and np.max(np.maximum.accumulate(d) - d) > fallback_tol_mm:
            bad += 1
            continue
        descent = _monotone_descent([(int(f), float(v)) for f, v in zip(seg, d) if low < v])
        start_f = _descent_start(dep_obs, s, threshold_mm, last_rest, low)
        out.append(_Press(s, e, start_f, float(np.nanmax(dep_obs[s:e])), last_rest, descent))
    return out, bad


def _monotone_descent(samples: list[tuple[int, float]]) -> tuple[tuple[int, float], ...]:
    """The samples of a descent that a key's monotone way down allows: a sample deeper
    than a later one is noise (a marker jitter of a millimetre just before the key
    moves would otherwise start the key a frame or two early), so only the samples no
    deeper than every later sample are kept."""
    out: list[tuple[int, float]] = []
    floor = np.inf
    for f, v in reversed(samples):
        if v <= floor:
            out.append((f, v))
            floor = v
    return tuple(reversed(out))


def _descent_start(dep: np.ndarray, first_down: int, threshold_mm: float,
                   last_rest: int, low: float) -> float:
    """Fractional frame where the depression left 0: a line through the observed frames
    of the contiguous descent (between 15 % of the threshold and 85 % of the deepest
    point), extrapolated back to 0. NaN when the frames around the departure from rest
    were not seen (the caller times those another way)."""
    n = len(dep)
    if not np.isfinite(dep[first_down]):
        # the first down frame is an interpolated one: find the first seen down frame
        k = first_down
        while k < n and not np.isfinite(dep[k]):
            k += 1
        if k >= n:
            return float("nan")
        first_down = k
    stop = first_down
    while stop + 1 < n and np.isfinite(dep[stop + 1]) and dep[stop + 1] > dep[stop]:
        stop += 1
    peak = dep[stop]
    high = max(0.85 * peak, threshold_mm)
    start = first_down
    while start - 1 > last_rest and np.isfinite(dep[start - 1]) and dep[start - 1] > low:
        start -= 1
    if last_rest < 0 or start - 1 != last_rest:
        return float("nan")  # a gap between the rest and the descent
    idx = np.arange(start, stop + 1)
    idx = idx[(dep[idx] > low) & (dep[idx] < high)]
    if len(idx) >= 2:
        slope, icpt = np.polyfit(idx.astype(float), dep[idx], 1)
        if slope > 1e-6:
            t0 = -icpt / slope
            if start - 2 <= t0 <= first_down + 1:
                return float(t0)
    if len(idx) == 1 and idx[0] > 0 and np.isfinite(dep[idx[0] - 1]):
        # one frame on the descent: interpolate from the frame before it
        i = idx[0]
        a, b = dep[i - 1], dep[i]
        if b > a:
            return float(i - b / (b - a))
    # fall back: the threshold crossing, interpolated
    a = dep[first_down - 1] if first_down > 0 else np.nan
    b = dep[first_down]
    if np.isfinite(a) and b > a:
        return float(first_down - 1 + (threshold_mm - a) / (b - a))
    return float(first_down)


class _DescentCurve:
    """The take's median key descent: depression / depth against frames since onset,
    from the presses whose descent was fully seen; inverted to time a gapped one."""

    GRID = np.arange(0.0, 8.01, 0.25)

    def __init__(self, presses: list[_Press]):
        taus, vals = [], []
        for p in presses:
            if np.isfinite(p.start_f) and p.depth > 0:
                for f, v in p.descent:
                    taus.append(f - p.start_f)
                    vals.append(v / p.depth)
        self.ok = len(taus) >= 20
        if not self.ok:
            return
        taus, vals = np.array(taus), np.array(vals)
        counts = np.array([(np.abs(taus - c) <= 0.25).sum() for c in self.GRID])
        enough = max(5, 0.05 * counts.max())  # a thin bin is a few odd presses: not the take's
        g = np.full(len(self.GRID), np.nan)
        g[0] = 0.0  # the key leaves its rest at the onset
        for i, c in enumerate(self.GRID[1:], start=1):
            if counts[i] >= enough:
                g[i] = np.median(vals[np.abs(taus - c) <= 0.25])
        fin = np.isfinite(g)
        if fin.sum() < 4:
            self.ok = False
            return
        g = np.interp(self.GRID, self.GRID[fin], g[fin])
        self.g = np.clip(np.maximum.accumulate(g), 0.0, 1.0)

    def time_to(self, r: float) -> float:
        """Frames from the onset until the key is the fraction `r` of its depth down."""
        k = int(np.searchsorted(self.g, r))
        return float(self.GRID[min(k, len(self.GRID) - 1)])

    def onset(self, p: _Press) -> float:
        """Onset frame from the earliest seen descent sample."""
        if not self.ok:
            return float("nan")
        est = []
        for f, v in p.descent:
            r = v / p.depth
            if 0.1 < r < 0.9 and self.g[0] < r < self.g[-1]:
                # the first grid point where the curve reaches r
                k = int(np.searchsorted(self.g, r))
                if 0 < k < len(self.g):
                    g0, g1 = self.g[k - 1], self.g[k]
                    tau = self.GRID[k - 1] + (r - g0) / max(g1 - g0, 1e-9) * (self.GRID[k] - self.GRID[k - 1])
                    est.append(f - tau)
            if est:
                break  # the earliest sample: the curve is steepest, and best known, there
        if not est:
            return float("nan")
        t0 = est[0]
        lo = p.last_rest if p.last_rest >= 0 else -np.inf
        return float(np.clip(t0, lo, p.first))


def _take_curve(presses: list[_Press]) -> _DescentCurve:
    """The take's descent curve, built from the line-fit onsets and then once more from
    the onsets the first curve gives (the line misses the key's deceleration)."""
    first = _DescentCurve(presses)
    if not first.ok:
        return first
    again = []
    for p in presses:
        f = first.onset(p) if np.isfinite(p.start_f) else float("nan")
        again.append(replace(p, start_f=f) if np.isfinite(f) else p)
    second = _DescentCurve(again)
    return second if second.ok else first


def _onset(p: _Press, curve: _DescentCurve) -> tuple[float, str, float]:
    """Onset frame of a press from its key marker, how it was timed, and the half-width
    (frames) of the window it is only known to lie in (0 when timed from seen samples)."""
    f = curve.onset(p) if curve.ok else float("nan")
    if np.isfinite(p.start_f):
        return (f if np.isfinite(f) else p.start_f), "key", 0.0
    if not np.isfinite(f) and p.last_rest >= 0 and p.descent:
        # the first sample seen down is already near the bottom: the onset lies between
        # the last sample seen (nearly) at rest and the time the curve needs to get that
        # deep; take the middle. Samples within a tenth of the depth are still at rest
        # (marker noise), not the first one down.
        deep = [(fr, v) for fr, v in p.descent if v > 0.1 * p.depth]
        lo = float(max([p.last_rest] + [fr for fr, v in p.descent if v <= 0.1 * p.depth]))
        seen, v = deep[0] if deep else p.descent[0]
        need = curve.time_to(min(0.9, v / p.depth)) if curve.ok else 1.0
        hi = max(lo, seen - need)
        return 0.5 * (lo + hi), "key+curve", 0.5 * (hi - lo)
    return f, "key+curve", 0.0


def detect_key(z: np.ndarray, rate: float, threshold_mm: float, min_down_s: float,
               max_gap_frames: int = 6) -> list[tuple[float, float, float]]:
    """(start_s, release_s, depth_mm) of every press in one key marker's height track
    (frame 0 at 0 s; samples taken as they are, without the keyboard check)."""
    z = np.asarray(z, float)
    rest = rest_height(z)
    if not np.isfinite(rest):
        return []
    presses, _ = _presses(z, rest, rate, threshold_mm, min_down_s, max_gap_frames)
    curve = _take_curve(presses)
    out = []
    for p in presses:
        f = _onset(p, curve)[0]
        if not np.isfinite(f):
            f = float(p.first)
        out.append((f / rate, p.end / rate, p.depth))
    return out


def find_keystrokes(capture: Capture, threshold_mm: float = 3.0, min_down_s: float = 0.025,
                    use_fingertips: bool = True, nail_height_mm: float = 8.0,
                    validate: bool = True, fallback_midis: list[int] | None = None,
                    tip_threshold_mm: float = 4.0) -> Detection:
    """All keystrokes (sorted by time then pitch) with what it took to find them.

    `fallback_midis`: keys to look for with the fingertips even though the capture has
    no marker for them (the score's pitches); keys with an unusable marker column are
    always looked for when `use_fingertips`.
    """
    rate, ff = capture.rate, capture.first_frame
    if validate:
        val = validate_key_markers(capture)
    else:
        tracks = {}
        for midi, j in key_markers(capture).items():
            z = capture.positions[:, j, 2].copy()
            tracks[midi] = KeyTrack(midi, j, z, np.r_[np.nan, np.nan, rest_height(z)])
        val = Validation(tracks, np.zeros(3))
    det = Detection([], val if validate else None)
    per_key: dict[int, list[_Press]] = {}
    for midi, t in val.tracks.items():
        if not t.usable or not np.isfinite(t.rest[2]):
            continue
        presses, bad = _presses(t.z, t.rest[2], rate, threshold_mm, min_down_s,
                                noise_mm=t.noise_mm)
        per_key[midi] = presses
        det.rejected_presses += bad
    curve = _take_curve([p for ps in per_key.values() for p in ps])
    has_nails = bool(nail_columns(capture)) and use_fingertips
    if has_nails:
        timed = [(m, (_onset(p, curve)[0] + ff) / rate, val.tracks[m].rest[2])
                 for m, ps in per_key.items() for p in ps if np.isfinite(p.start_f)]
        det.contact_mm = calibrate_contact(capture, timed, val.offset_mm)
        extra = {}
        for m, t in val.tracks.items():
            if t.foreign is not None and t.foreign.any():
                p = np.full((capture.n_frames, 3), np.nan)
                p[t.foreign] = capture.positions[t.foreign, t.column]
                extra[f"{capture.names[t.column]}?"] = p
        tracks = nail_tracks(capture, extra)
        ride = calibrate_ride(tracks, [(m, _onset(p, curve)[0], p.first, p.end, p.depth)
                                       for m, ps in per_key.items() for p in ps
                                       if np.isfinite(p.start_f)], val.offset_mm)
        det.ride_mm = ride
    strokes: list[Keystroke] = []
    for midi, presses in per_key.items():
        t = val.tracks[midi]
        tips: list[TipPress] = []
        if has_nails:
            tips = tip_presses(capture, midi, t.rest[2], val.offset_mm, det.contact_mm,
                               nail_height_mm, tip_threshold_mm, min_down_s, tracks)
        used_tip = set()
        for p in presses:
            f, source, unc = _onset(p, curve)
            if not np.isfinite(p.start_f):
                # the departure from rest was not seen: the take's descent curve when a
                # sample early on the descent was seen, else a fingertip over the key
                early = bool(p.descent) and p.descent[0][1] <= 0.75 * p.depth
                near = [i for i, tp in enumerate(tips) if tp.crossing_seen
                        and p.last_rest - 1 <= tp.time_s * rate - ff <= p.first + 1]
                if near and not (early and np.isfinite(f) and unc == 0):
                    i = near[0]
                    f, source, unc = tips[i].time_s * rate - ff, "key+tip", 0.0
                    if ride is not None:
                        # the nail rode the key down by the depth the key marker showed
                        g = ride_onset(tracks, tips[i], p.depth, ride)
                        if np.isfinite(g) and p.last_rest - 1 <= g <= p.first + 1:
                            f = g
                    used_tip.add(i)
                elif not np.isfinite(f):
                    f = float(p.first)
            strokes.append(Keystroke(midi, float((f + ff) / rate), (p.end + ff) / rate,
                                     p.depth, source, float(unc / rate)))
        # presses only the fingertips saw: the key marker unseen, not seen resting
        obs = t.observed
        dep = t.rest[2] - t.z
        for i, tp in enumerate(tips):
            if i in used_tip:
                continue
            if any(p.first - 2 <= tp.end and tp.first <= p.end + 2 for p in presses):
                continue  # the key marker saw this press
            core = slice(tp.first, tp.end)
            seen = obs[core]
            if seen.any() and np.nanmax(dep[core][seen]) <= threshold_mm:
                det.tip_rejected += 1   # the key marker was seen resting all along
                continue
            if seen.mean() > 0.5:
                det.tip_rejected += 1   # mostly seen, and the key marker found no press
                continue
            strokes.append(Keystroke(midi, tp.time_s, tp.release_s, tp.depth_mm, tp.nail))
    # keys without a usable marker: fingertips alone
    blind = sorted({m for m, t in val.tracks.items() if not t.usable or not np.isfinite(t.rest[2])}
                   | {m for m in (fallback_midis or []) if m not in val.tracks})
    if has_nails and blind:
        rest_of = float(val.offset_mm[2])
        kb = standard_keyboard()
        for midi in blind:
            for tp in tip_presses(capture, midi, kb[midi].top_z + rest_of, val.offset_mm,
                                  det.contact_mm, nail_height_mm, tip_threshold_mm, min_down_s,
                                  tracks):
                strokes.append(Keystroke(midi, tp.time_s, tp.release_s, tp.depth_mm, tp.nail))
    strokes.sort(key=lambda k: (k.time_s, k.midi))
    det.strokes = strokes
    return det


def detect_keystrokes(capture: Capture, threshold_mm: float = 3.0, min_down_s: float = 0.025,
                      fallback_midis: list[int] | None = None,
                      nail_height_mm: float = 8.0, use_fingertips: bool = True,
                      validate: bool = True) -> list[Keystroke]:
    """All keystrokes, sorted by time then pitch (see `find_keystrokes`)."""
    return find_keystrokes(capture, threshold_mm, min_down_s, use_fingertips, nail_height_mm,
                           validate, fallback_midis).strokes
