"""Unlabelled points and picking one up: the data side of manual relabelling (no Qt).

A labeller leaves some measured points without a name — a marker it could not identify,
a point it took for a ghost. Like Vicon Nexus's unlabelled trajectories, these are the
points of the capture the labeller read (the raw capture, else the system-labelled one)
that no labelled marker holds at that frame. A user picks one and names it: the point
is followed through the neighbouring frames (nearest unlabelled point to its linear
prediction, within a gate, stopping where the choice is ambiguous or the point is gone),
and the run of positions becomes an `assign_points` edit of the labelled capture.
"""

from __future__ import annotations

import numpy as np

from .model import Capture


def _labelled_row(labelled: Capture, source: Capture, frame: int) -> int | None:
    """Row of `labelled` at the source capture's frame index (both may start elsewhere)."""
    r = frame + source.first_frame - labelled.first_frame
    return r if 0 <= r < labelled.n_frames else None


def unlabelled_points(source: Capture, labelled: Capture, frame: int,
                      tol_mm: float = 0.5) -> np.ndarray:
    """k × 3: the source capture's points at `frame` that no labelled marker holds
    (measured, not filled, within `tol_mm`)."""
    if not 0 <= frame < source.n_frames:
        return np.zeros((0, 3))
    pts = source.positions[frame]
    pts = pts[np.isfinite(pts).all(axis=1)]
    r = _labelled_row(labelled, source, frame)
    if r is None or len(pts) == 0:
        return pts
    lab = labelled.positions[r][~labelled.filled[r] & np.isfinite(labelled.positions[r]).all(axis=1)]
    if len(lab) == 0:
        return pts
    d = np.linalg.norm(pts[:, None, :] - lab[None, :, :], axis=2).min(axis=1)
    return pts[d > tol_mm]


def trace_point(source: Capture, labelled: Capture, frame: int, point, first: int, last: int,
                gate_mm: float = 12.0, tol_mm: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Follow the unlabelled point nearest to `point` at `frame` forward and back within
    frames `first..last` (source frame indices, inclusive). Returns (frames, positions):
    the frames in increasing order and the point's position at each. A step stops at a
    frame without a candidate inside `gate_mm` of the prediction, or where the second
    nearest candidate is nearly as close as the nearest (an ambiguous pick)."""
    first, last = max(int(first), 0), min(int(last), source.n_frames - 1)
    frame = int(frame)
    if not first <= frame <= last:
        return np.zeros(0, dtype=int), np.zeros((0, 3))
    now = unlabelled_points(source, labelled, frame, tol_mm)
    if len(now) == 0:
        return np.zeros(0, dtype=int), np.zeros((0, 3))
    p0 = now[np.argmin(np.linalg.norm(now - np.asarray(point, dtype=float), axis=1))]
    runs: dict[int, np.ndarray] = {frame: p0}
    for step, stop in ((1, last), (-1, first)):
        prev, cur, f = None, p0, frame
        while f != stop:
            f += step
            cand = unlabelled_points(source, labelled, f, tol_mm)
            if len(cand) == 0:
                break
            pred = cur if prev is None else 2 * cur - prev
            d = np.linalg.norm(cand - pred, axis=1)
            order = np.argsort(d)
            if d[order[0]] > gate_mm:
                break
            if len(d) > 1 and d[order[1]] < max(2.0 * d[order[0]], 2.0):
                break  # two candidates about as near: not this point's to guess
            prev, cur = cur, cand[order[0]]
            runs[f] = cur
    frames = np.array(sorted(runs), dtype=int)
    return frames, np.array([runs[f] for f in frames])


def assign_points_edit(target: str, source: Capture, labelled: Capture,
                       frames: np.ndarray, positions: np.ndarray) -> dict:
    """The `assign_points` edit giving `target` these positions at these source frames
    (stored as labelled-capture rows, so the edit replays without the source capture)."""
    rows = [int(f) + source.first_frame - labelled.first_frame for f in frames]
    return {"op": "assign_points", "target": target, "frames": rows,
            "positions": np.round(np.asarray(positions, dtype=float), 4).tolist()}
