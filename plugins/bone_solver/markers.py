"""Virtual markers of the bone model: a realistic optical piano marker set.

Per side (`R_`/`L_`): on each finger NAIL, DIP, PIP, MCP (thumb: NAIL, IP, MCP, CMC) —
skin markers a few millimetres dorsal of the joint over which they sit, carried by the
segment proximal to that joint; WRIST_RAD and WRIST_ULN on the styloids (distal forearm);
HAND_D1..D3, a rigid cluster on the dorsum; FOREARM (dorsal, proximal third); ELBOW
(lateral epicondyle); SHOULDER (acromion, on the fixed torso). Plus `KEY_<midi>` on the top
surface near the front end of every played key, sinking with the key.
"""

from __future__ import annotations

import numpy as np

from workbench.model import Capture, standard_keyboard

from .anatomy import FINGERS, ArmModel
from .small_linalg import norm

FINGER_JOINTS = ("NAIL", "DIP", "PIP", "MCP")
THUMB_JOINTS = ("NAIL", "IP", "MCP", "CMC")


def marker_specs(arm: ArmModel) -> list[tuple[str, int, np.ndarray]]:
    """(name, joint whose frame carries it (-1: the torso), offset in that frame at zero pose)."""
    sx = -1.0 if arm.side == "L" else 1.0
    dorsal = np.array([sx, 0.0, 0.0])
    S = arm.side
    ix = arm.index
    specs: list[tuple[str, int, np.ndarray]] = []
    # thumb: its dorsal side is opposite to the way its flexion moves it
    cmc, mcp, ip, tip = (ix(f"{S}_Thumb_{n}") for n in ("CMC", "MCP", "IP", "Tip"))
    d = arm.offsets[mcp] / norm(arm.offsets[mcp])
    ax = arm.dof_axis[arm.dof_start[mcp]]
    th_dorsal = -np.cross(ax, d)
    th_dorsal /= norm(th_dorsal)
    specs += [
        (f"{S}_THUMB_NAIL", ip, 0.75 * arm.offsets[tip] + 5.0 * th_dorsal),
        (f"{S}_THUMB_IP", mcp, arm.offsets[ip] + 7.0 * th_dorsal),
        (f"{S}_THUMB_MCP", cmc, arm.offsets[mcp] + 8.0 * th_dorsal),
        (f"{S}_THUMB_CMC", ix(f"{S}_Wrist"), arm.offsets[cmc] + 8.0 * th_dorsal),
    ]
    for f in range(1, 5):
        t = FINGERS[f].capitalize()
        m, p, dj, tp = (ix(f"{S}_{t}_{n}") for n in ("MCP", "PIP", "DIP", "Tip"))
        specs += [
            (f"{S}_{FINGERS[f]}_NAIL", dj, 0.7 * arm.offsets[tp] + 5.0 * dorsal),
            (f"{S}_{FINGERS[f]}_DIP", p, arm.offsets[dj] + 6.0 * dorsal),
            (f"{S}_{FINGERS[f]}_PIP", m, arm.offsets[p] + 7.0 * dorsal),
            (f"{S}_{FINGERS[f]}_MCP", ix(f"{S}_Wrist"), arm.offsets[m] + 9.0 * dorsal),
        ]
    HL, HB = arm.hand_length, arm.hand_breadth
    wr, fa, el, sh = (ix(f"{S}_{n}") for n in ("Wrist", "Forearm", "Elbow", "Shoulder"))
    specs += [
        (f"{S}_WRIST_RAD", fa, arm.offsets[wr] + np.array([0.0, 0.30 * HB, 0.0])),
        (f"{S}_WRIST_ULN", fa, arm.offsets[wr] + np.array([0.0, -0.30 * HB, 0.0])),
        (f"{S}_HAND_D1", wr, np.array([14.0 * sx, 0.18 * HB, -0.50 * HL])),
        (f"{S}_HAND_D2", wr, np.array([14.0 * sx, -0.22 * HB, -0.46 * HL])),
        (f"{S}_HAND_D3", wr, np.array([16.0 * sx, 0.0, -0.25 * HL])),
        (f"{S}_FOREARM", el, np.array([30.0 * sx, 0.0, -0.30 * arm.meta["forearm_mm"]])),
        (f"{S}_ELBOW", sh, arm.offsets[el] + np.array([32.0 * sx, 0.0, 0.0])),
        (f"{S}_SHOULDER", -1, np.array([0.0, 0.0, 45.0])),
    ]
    return specs


def arm_markers(arm: ArmModel, P: np.ndarray, Rw: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Marker names and positions (frames × markers × 3) from joint positions P and world
    rotations Rw of one arm (frames × joints × …)."""
    specs = marker_specs(arm)
    out = np.empty((P.shape[0], len(specs), 3))
    for i, (name, j, off) in enumerate(specs):
        if j < 0:
            out[:, i] = arm.shoulder + off
        else:
            out[:, i] = P[:, j] + np.einsum("fab,b->fa", Rw[:, j], off)
    return [s[0] for s in specs], out


def key_marker_position(midi: int) -> np.ndarray:
    k = standard_keyboard()[midi]
    y = k.y0 + 8.0 if k.black else 10.0
    return np.array([k.centre_x, y, k.top_z])


def markers_capture(names: list[str], positions: np.ndarray, keys_down: np.ndarray,
                    played: list[int], rate: float, meta: dict | None = None) -> Capture:
    """The full virtual marker Capture: body markers then one KEY_<midi> per played key."""
    kn = [f"KEY_{m}" for m in played]
    kp = np.empty((positions.shape[0], len(played), 3))
    for i, m in enumerate(played):
        kp[:, i] = key_marker_position(m)
        kp[:, i, 2] -= keys_down[:, m - 21]
    pos = np.concatenate([positions, kp], axis=1)
    m = dict(meta or {})
    m["key_markers"] = kn
    return Capture(pos, list(names) + kn, rate, source="bone_solver", meta=m)
