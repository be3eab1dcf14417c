"""Key-marker samples checked against the keyboard: a key marker is fixed to the piano.

A labeller can hand the sync stage a KEY_<midi> column that, for a few frames, holds a
fingertip (a swap), a ghost, or a point it filled across a gap. None of those can be
trusted to time a keystroke, but they are easy to recognise: the marker of a key only
ever moves straight down by at most the key dip, over its own key. So, per column:

* its rest position is estimated robustly from the take (median x/y of its measured
  samples, the upper mode of their heights);
* a calibration offset of the whole keyboard (the take's frame against DESIGN §7) is the
  median over the key markers of rest minus the key's nominal top / centre;
* a column whose rest, less that offset, is not on its key's footprint is off its key
  as a whole (the label belongs to some other marker) and is not used;
* a sample is valid when it was measured (not filled), lies within 4 sigma of the
  marker's own x/y noise (between 1 mm and `tol_xy_mm`) of the rest x/y and inside the key's footprint, and its height is between rest + margin and
  rest − dip − margin; a lone sample that jumps further than the key can move in one
  frame and straight back is a spike;
* a point of another column (a label swapped away from the key marker) that sits at the
  key marker's rest x/y with a plausible height is taken as the key marker's sample
  where the column itself is not valid, or holds a point higher than it by more than
  noise (a fingertip right over a black key's marker, given the key's label: the finger
  is always above the key); of several such points the lowest.

Invalid samples become NaN for the keystroke detector; every kind is counted.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from workbench.model import Capture, standard_keyboard
from workbench.model.keyboard import KEY_DIP_MM

KEY_MARKER = re.compile(r"^KEY_(\d{1,3})$")


@dataclass
class KeyTrack:
    """One key marker's validated height track and what validation did to it."""

    midi: int
    column: int
    z: np.ndarray              # validated heights, NaN where missing or rejected
    rest: np.ndarray           # rest position (x, y, z), mm
    usable: bool = True        # False: the column as a whole is not on its key
    measured: int = 0          # samples present and not filled
    filled_ignored: int = 0    # samples the labeller filled (not measured): not used
    rejected: int = 0          # measured samples off the key / out of height range / spikes
    recovered: int = 0         # samples found under another column's label
    noise_mm: float = 0.0      # robust spread of the heights at rest
    tol_xy_mm: float = 0.0     # x/y distance from rest a sample may have (from its noise)
    foreign: np.ndarray | None = None  # frames: measured samples of the column rejected
    reason: str = ""

    @property
    def observed(self) -> np.ndarray:
        return np.isfinite(self.z)


@dataclass
class Validation:
    tracks: dict[int, KeyTrack]
    offset_mm: np.ndarray      # calibration offset of the take's keyboard (x, y, z)

    def counts(self) -> dict:
        t = list(self.tracks.values())
        return {"key_samples_measured": int(sum(k.measured for k in t)),
                "key_samples_rejected": int(sum(k.rejected for k in t)),
                "key_samples_filled_ignored": int(sum(k.filled_ignored for k in t)),
                "key_samples_recovered": int(sum(k.recovered for k in t)),
                "key_markers_off_key": sorted(k.midi for k in t if not k.usable),
                "calibration_offset_mm": [round(float(v), 2) for v in self.offset_mm]}


def key_markers(capture: Capture) -> dict[int, int]:
    """midi -> column of its key marker."""
    out = {}
    for j, name in enumerate(capture.names):
        m = KEY_MARKER.match(name)
        if m and 21 <= int(m.group(1)) <= 108:
            out[int(m.group(1))] = j
    return out


def rest_height(z: np.ndarray) -> float:
    """Rest height of a key marker: the upper mode of its heights (keys rest most of
    the time): the median of the heights near the 90th percentile, so noise does not
    bias it and long presses do not pull it down."""
    v = z[np.isfinite(z)]
    if not len(v):
        return np.nan
    top = np.percentile(v, 90)
    return float(np.median(v[v > top - 2.0]))


def _footprint(midi: int, offset: np.ndarray, pad: float) -> tuple[float, float, float, float]:
    k = standard_keyboard()[midi]
    return (k.x0 + offset[0] - pad, k.x1 + offset[0] + pad,
            k.y0 + offset[1] - pad, k.y1 + offset[1] + pad)


def _plausible(p: np.ndarray, rest: np.ndarray, box, tol_xy: float, dip: float,
               margin: float) -> np.ndarray:
    """frames(…) mask: points that could be this key marker."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    near = np.hypot(x - rest[0], y - rest[1]) <= tol_xy
    inside = (x >= box[0]) & (x <= box[1]) & (y >= box[2]) & (y <= box[3])
    height = (z <= rest[2] + margin) & (z >= rest[2] - dip - margin)
    return near & inside & height


def validate_key_markers(capture: Capture, tol_xy_mm: float = 3.0, margin_mm: float = 2.5,
                         dip_mm: float = KEY_DIP_MM, max_speed_mm_s: float = 1500.0,
                         recover: bool = True) -> Validation:
    """Validated height tracks of every key marker (see the module docstring)."""
    pos = capture.positions
    present = capture.present
    filled = capture.filled if capture.filled is not None else np.zeros_like(present)
    measured = present & ~filled
    kb = standard_keyboard()
    cols = key_markers(capture)
    tracks: dict[int, KeyTrack] = {}
    for midi, j in cols.items():
        m = measured[:, j]
        rest = np.full(3, np.nan)
        if m.sum() >= 3:
            xy = np.median(pos[m, j, :2], axis=0)
            near = m & (np.hypot(*(pos[:, j, :2] - xy).T) <= tol_xy_mm)
            rest = np.r_[xy, rest_height(pos[near, j, 2])]
        tracks[midi] = KeyTrack(midi, j, np.full(capture.n_frames, np.nan), rest,
                                measured=int(m.sum()),
                                filled_ignored=int((present[:, j] & filled[:, j]).sum()))
    # calibration offset: rest against the nominal keyboard, median over the keys
    rows = []
    for midi, t in tracks.items():
        if np.isfinite(t.rest).all():
            k = kb[midi]
            rows.append([t.rest[0] - k.centre_x, t.rest[1] - np.clip(t.rest[1], k.y0, k.y1),
                         t.rest[2] - k.top_z])
    offset = np.median(np.array(rows), axis=0) if rows else np.zeros(3)
    max_step = max_speed_mm_s / capture.rate
    for midi, t in tracks.items():
        j, k = t.column, kb[midi]
        if not np.isfinite(t.rest).all():
            t.usable, t.reason = False, "too few measured samples"
            continue
        box = _footprint(midi, offset, 1.0)
        on_key = (box[0] <= t.rest[0] <= box[1] and box[2] <= t.rest[1] <= box[3]
                  and abs(t.rest[2] - offset[2] - k.top_z) <= margin_mm + 1.0)
        if not on_key:
            t.usable = False
            t.reason = (f"rests at ({t.rest[0]:.0f}, {t.rest[1]:.0f}, {t.rest[2]:.0f}) mm, "
                        f"off its key")
            t.rejected = t.measured
            t.foreign = measured[:, j].copy()
            continue
        p = pos[:, j]
        # the x/y tolerance follows the marker's own noise (4 sigma), within [1, tol_xy_mm]:
        # a fingertip right over a black key's marker can sit 2 mm from it
        near = measured[:, j] & (np.hypot(*(p[:, :2] - t.rest[:2]).T) <= tol_xy_mm)
        if near.sum() >= 10:
            sd = 1.4826 * np.median(np.abs(p[near, :2] - t.rest[:2]), axis=0).mean()
            t.tol_xy_mm = float(np.clip(4.0 * sd, 1.0, tol_xy_mm))
        else:
            t.tol_xy_mm = tol_xy_mm
        tol = t.tol_xy_mm
        zr = p[near, 2] - t.rest[2]
        zr = zr[np.abs(zr) < 2.0]
        if len(zr) >= 10:
            t.noise_mm = float(1.4826 * np.median(np.abs(zr)))
        ok = measured[:, j] & _plausible(p, t.rest, box, tol, dip_mm, margin_mm)
        z = np.where(ok, p[:, 2], np.nan)
        if recover:
            # the key's point under another label: where the column is not valid, or
            # where it holds a point above one at the key (a fingertip right over the key
            # marker, given the key's label, while the key's point went to the finger's:
            # a finger is always above the key marker); of several, the lowest
            others = np.array([c for c in range(capture.n_markers) if c != j], dtype=int)
            cand = measured[:, others] & _plausible(pos[:, others], t.rest, box, tol,
                                                    dip_mm, margin_mm)
            rows = np.flatnonzero(cand.any(axis=1))
            if len(rows):
                oz = np.where(cand[rows], pos[rows][:, others, 2], np.inf)
                low = oz.min(axis=1)
                take = ~ok[rows] | (low < z[rows] - max(2.0, 4.0 * t.noise_mm))
                frames = rows[take]
                ok[frames] = False  # the column's own sample there is not the key's
                z[frames] = low[take]
                t.recovered = int(len(frames))
        own = measured[:, j] & ok
        # spikes: one sample off both its neighbours by more than a key can move
        dz_prev = z[1:-1] - z[:-2]
        dz_next = z[1:-1] - z[2:]
        spike = (np.abs(dz_prev) > max_step + 3 * 0.5) & (np.abs(dz_next) > max_step + 3 * 0.5) \
            & (np.sign(dz_prev) == np.sign(dz_next))
        spike = np.r_[False, np.nan_to_num(spike, nan=False).astype(bool), False]
        z[spike] = np.nan
        own &= ~spike
        t.foreign = measured[:, j] & ~own
        t.rejected = int(t.foreign.sum())
        t.z = z
    return Validation(tracks, offset)
