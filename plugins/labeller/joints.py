"""Joints between two rigid segments, fitted from the segments' motion.

Two marker clusters joined by a joint move so that one point — the joint centre —
stays put in both clusters' frames. Given each cluster's pose per frame (R_a, t_a and
R_b, t_b, reference → world), the centre's local coordinates c_a, c_b minimise

    Σ_f | R_a,f c_a + t_a,f − (R_b,f c_b + t_b,f) |²,

a linear least-squares problem (the "symmetrical centre of rotation estimation",
Ehrig et al. 2006). A hinge leaves the centre free along its axis: the relative
rotations R_a⁻¹ R_b then share one axis, found as the direction the relative rotation
vectors line up with (their principal direction); the fit reports the joint as a hinge
when the rotation vectors' spread across that axis is small. The labelling model can
then say where a segment may be relative to its parent: its markers' places follow
from the joint angle, whatever angle calibration frames saw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .graph import kabsch_batch

# a hinge: the relative rotation vectors' spread off their main axis at most this share
# of the spread along it
HINGE_RATIO = 0.2


@dataclass
class Joint:
    centre_a: np.ndarray     # joint centre in segment a's reference frame (mm)
    centre_b: np.ndarray     # … in segment b's
    rms_mm: float            # rms distance between the two placed centres over the frames
    kind: str                # "hinge" or "ball"
    axis_a: np.ndarray | None  # a hinge's axis in segment a's frame (unit), else None
    range_deg: tuple[float, float]  # the angle range seen about the axis (hinge) or of the turn (ball)


def segment_poses(pos: np.ndarray, members: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses (R F×3×3, t F×3, ok F) of a rigid segment from its markers' positions
    (frames × markers × 3, NaN unseen), relative to their first complete frame."""
    P = pos[:, members]
    valid = ~np.isnan(P).any(axis=2)
    full = np.flatnonzero(valid.all(axis=1))
    if len(full) == 0:
        raise ValueError("the segment's markers are never all seen together")
    ref = P[full[0]]
    return kabsch_batch(ref, P, valid)


def fit_joint(Ra: np.ndarray, ta: np.ndarray, Rb: np.ndarray, tb: np.ndarray,
              ok: np.ndarray | None = None, hinge_ratio: float = HINGE_RATIO) -> Joint:
    """The joint between segments a and b from their poses (module docstring)."""
    if ok is None:
        ok = np.ones(len(Ra), dtype=bool)
    Ra, ta, Rb, tb = Ra[ok], ta[ok], Rb[ok], tb[ok]
    if len(Ra) < 3:
        raise ValueError("a joint needs at least 3 frames with both segments seen")
    A = np.concatenate([Ra, -Rb], axis=2).reshape(-1, 6)
    y = (tb - ta).reshape(-1)
    # relative rotations and their rotation vectors (axis × angle, in a's frame)
    Rrel = np.einsum("fji,fjk->fik", Ra, Rb)
    ang = np.arccos(np.clip((np.trace(Rrel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    w = np.stack([Rrel[:, 2, 1] - Rrel[:, 1, 2], Rrel[:, 0, 2] - Rrel[:, 2, 0], Rrel[:, 1, 0] - Rrel[:, 0, 1]], axis=1)
    s = np.sin(ang)
    rv = np.where(s[:, None] > 1e-9, w * (ang / np.maximum(2 * s, 1e-12))[:, None], 0.0)
    c = rv - rv.mean(axis=0)
    _, sv, vt = np.linalg.svd(c, full_matrices=False)
    hinge = len(sv) >= 2 and sv[0] > 0 and sv[1] <= hinge_ratio * sv[0]
    if hinge:
        # the centre is free along the axis: take the least-norm solution (the point on
        # the axis nearest segment a's origin)
        sol, *_ = np.linalg.lstsq(A, y, rcond=None)
    else:
        sol, *_ = np.linalg.lstsq(A, y, rcond=None)
    ca, cb = sol[:3], sol[3:]
    d = np.einsum("fij,j->fi", Ra, ca) + ta - np.einsum("fij,j->fi", Rb, cb) - tb
    rms = float(np.sqrt((d ** 2).sum(axis=1).mean()))
    axis = vt[0] / np.linalg.norm(vt[0]) if hinge else None
    if hinge:
        a = rv @ axis
        rng = (float(np.degrees(a.min())), float(np.degrees(a.max())))
    else:
        rng = (float(np.degrees(ang.min())), float(np.degrees(ang.max())))
    return Joint(ca, cb, rms, "hinge" if hinge else "ball", axis, rng)
