"""Measures of a solved animation (the report's figures, the benchmark's checks).

* keystrokes: fingertip at each strike time on the continuous trajectory vs its target
  (error, mm), and the tip's downward speed there (central difference over ±0.5 ms, m/s);
  whether the target lies on the right key's top surface;
* joint-limit violations in the sampled motion (and how many samples the trajectory had to
  be held at a limit before sampling);
* key penetration: on a grid 4× the frame rate, every fingertip, distal segment middle,
  DIP and PIP joint against the key surface under it (keys down where they are pressed),
  except the key that finger is playing;
* marker motion: the largest speed of the virtual markers (fingertips, hand, arm) and the
  largest acceleration, and the frames where several markers leave constant velocity at
  once (a jump: what a real hand does not do and what breaks the labeller);
* summed load (the documented load of `load.py`) and summed squared jerk, at frame rate.

`linear_baseline()` measures joint-space linear interpolation of the same keyframes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from workbench.model import standard_keyboard
from workbench.model.keyboard import KEY_DIP_MM

from .keyframes import KeyboardSurface
from .load import load_terms
from .small_linalg import norm
from .pipeline import Animation
from .trajectory import SEGMENT_POINTS, finger_points, linear_trajectory


@njit(cache=True)
def _depths(tips, bx0, bx1, by0, btop, bmidi, wx0, wtop, wmidi, down):
    """Depth of each point below the key surface under it (n,) and that key (n,)."""
    n = tips.shape[0]
    depth = np.full(n, -1e9)
    key = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        x, y, z = tips[i, 0], tips[i, 1], tips[i, 2]
        if y < 0.0 or y > 150.0:
            continue
        hit = False
        for b in range(bx0.shape[0]):
            if bx0[b] <= x <= bx1[b] and y >= by0[b]:
                m = bmidi[b]
                depth[i] = btop[b] - down[i, m - 21] - z
                key[i] = m
                hit = True
                break
        if not hit:
            w = int((x - wx0[0]) / 23.5)
            if 0 <= w < wx0.shape[0]:
                m = wmidi[w]
                depth[i] = wtop[w] - down[i, m - 21] - z
                key[i] = m
    return depth, key


def _engaged(anim: Animation, hand: int, f: int, t: np.ndarray) -> np.ndarray:
    """The key finger f is playing at each time (-1 when none): from its strike until the
    tip is back above the key after its release."""
    traj = anim.hands[hand].traj
    if traj is None:
        return np.full(len(t), -1)
    return traj.engaged(f, t)


def penetration(anim: Animation, qfun=None, oversample: int = 4, tol_mm: float = 1.0) -> dict:
    """Fingers inside keys they do not play: on a grid `oversample` times the frame rate,
    the fingertip, the middle of the distal segment and the DIP and PIP joints (thumb: IP
    and MCP) of every finger against the key surface under each (keys down where they are
    pressed), except the key that finger is playing. An *event* is a run of samples with a
    point more than `tol_mm` inside a key, counted per finger point. `qfun(hand, t)` gives
    the joint trajectory to test (default: the solved one)."""
    surf = KeyboardSurface()
    t = np.arange(int(len(anim.times) * oversample)) / (anim.rate * oversample)
    down = _keys_down_at(anim, t)
    events = 0
    worst = 0.0
    bad_samples = 0
    by_point = {k: 0 for k in SEGMENT_POINTS}
    for hand, hs in anim.hands.items():
        if hs.traj is None:
            continue
        q = qfun(hand, t) if qfun else hs.traj.q(t)
        P, _, _ = hs.kin.fk(q)
        pts = finger_points(hs.arm, P)
        del P
        for f in range(5):
            own = _engaged(anim, hand, f, t)
            for name in SEGMENT_POINTS:
                d, key = _depths(np.ascontiguousarray(pts[name][:, f]), surf.bx0, surf.bx1,
                                 surf.by0, surf.btop, surf.bmidi, surf.wx0, surf.wtop,
                                 surf.wmidi, down)
                d = np.where(key == own, -1e9, d)
                inside = d > tol_mm
                if inside.any():
                    bad_samples += int(inside.sum())
                    n_ev = int(np.sum(np.diff(np.concatenate([[0], inside.astype(int)])) == 1))
                    events += n_ev
                    by_point[name] += n_ev
                    worst = max(worst, float(d[inside].max()))
    return {"events": events, "samples": bad_samples, "max_mm": worst, "by_point": by_point}


def _keys_down_at(anim: Animation, t: np.ndarray) -> np.ndarray:
    down = np.zeros((len(t), 88))
    for hs in anim.hands.values():
        if hs.traj is None:
            continue
        for midi, depth in hs.traj.keys_down(t).items():
            down[:, midi - 21] = np.maximum(down[:, midi - 21], depth)
    return np.ascontiguousarray(down)


def keystrokes(anim: Animation, qfun=None) -> list[dict]:
    kb = standard_keyboard()
    out = []
    for s in sorted(anim.strikes, key=lambda s: (s.time_s, s.midi)):
        row = {"note": s.note, "time_s": s.time_s - anim.time_offset_s, "midi": s.midi,
               "finger": s.finger,
               "hand": "right" if s.hand == 0 else "left",
               "target_mm": [float(x) for x in s.target],
               "target_speed_m_s": s.speed_m_s, "velocity": s.velocity,
               "on_key": bool(np.all(np.isfinite(s.target)) and
                              kb.key_at(s.target[0], s.target[1]) is not None and
                              kb.key_at(s.target[0], s.target[1]).midi == s.midi)}
        if s.unison_of >= 0:         # played by another note's keystroke (a unison)
            row["unison_of_note"] = s.unison_of
        hs = anim.hands[s.hand]
        if hs.traj is None or not np.all(np.isfinite(s.target)):
            row.update(tip_mm=None, error_mm=None, speed_m_s=None, unreachable=s.unreachable)
            out.append(row)
            continue
        dt = 5e-4
        tt = np.array([s.time_s - dt, s.time_s, s.time_s + dt])
        q = qfun(s.hand, tt) if qfun else hs.traj.q(tt)
        tips = hs.kin.tips_of(q)[:, s.finger - 1]
        row["tip_mm"] = [float(x) for x in tips[1]]
        row["error_mm"] = norm(tips[1] - s.target)
        row["speed_m_s"] = float(-(tips[2, 2] - tips[0, 2]) / (2 * dt) / 1000.0)
        if s.unreachable:
            row["unreachable"] = s.unreachable
        out.append(row)
    return out


def limit_violations(anim: Animation, tol_rad: float = 1e-6) -> dict:
    bad = 0
    held = 0
    for h, hs in anim.hands.items():
        q = anim.q[h]
        bad += int(np.sum((q < hs.arm.lo - tol_rad) | (q > hs.arm.hi + tol_rad)))
        qr = anim.q_raw[h]
        held += int(np.sum((qr < hs.arm.lo - np.radians(0.5)) | (qr > hs.arm.hi + np.radians(0.5))))
    return {"violations": bad, "held_at_limit_samples": held}


def load_and_jerk(anim: Animation, qfun=None) -> dict:
    dt = 1.0 / anim.rate
    total = {"gravity": 0.0, "posture": 0.0, "effort": 0.0, "load": 0.0, "jerk": 0.0}
    for h, hs in anim.hands.items():
        if hs.traj is None:
            continue
        q = qfun(h, anim.times) if qfun else anim.q[h]
        terms = load_terms(hs.arm, hs.kin, q, dt)
        for k in ("gravity", "posture", "effort", "load"):
            total[k] += terms[k]
        j = np.diff(q, 3, axis=0) / dt ** 3
        total["jerk"] += float(np.sum(j ** 2) * dt)
    return total


def linear_baseline(anim: Animation):
    """qfun of the baseline: joint-space linear interpolation of the same keyframes — the
    strike poses, and for every keystroke its key-bottom and release poses (the same press
    depth along the same finger direction), with straight lines in between."""
    from .trajectory import dip_profile

    def qfun(hand, t):
        t = np.asarray(t, float)
        traj = anim.hands[hand].traj
        q = linear_trajectory(traj, t)
        for f, strikes in traj.finger_strikes.items():
            if not strikes:
                continue
            kt, kv = [], []
            for s in strikes:
                tau, depth = dip_profile(s)
                up = s.release_s + tau
                kt += [s.time_s, s.time_s + tau, max(s.release_s, s.time_s + tau + 1e-4), up + 1e-4]
                kv += [0.0, -depth, -depth, 0.0]
            order = np.argsort(kt, kind="stable")
            h = np.interp(t, np.array(kt)[order], np.array(kv)[order], left=0.0, right=0.0)
            st = np.array([s.time_s for s in strikes])
            i = np.clip(np.searchsorted(st, t, side="right") - 1, 0, len(strikes) - 1)
            q += h[:, None] * traj.deltas[f][i]
        return np.clip(q, traj.arm.lo, traj.arm.hi)
    return qfun


MARKER_GROUPS = {"fingertip": ("_NAIL",), "finger": ("_DIP", "_PIP", "_IP", "_MCP"),
                 "hand": ("_WRIST_RAD", "_WRIST_ULN", "_HAND_D"),
                 "arm": ("_FOREARM", "_ELBOW")}
JUMP_MM = 15.0      # a marker leaving constant velocity by more than this in one frame ...
JUMP_MARKERS = 5    # ... and at least this many at once: a jump frame


def marker_motion(anim: Animation, qfun=None) -> dict:
    """How fast the virtual markers move, at the frame rate: per group (fingertip nails,
    other finger markers, hand = wrist styloids and dorsum, arm = forearm and elbow) the
    largest speed (m/s) and its 99.9th percentile; the largest acceleration of any marker
    (m/s², second difference); and the jump frames, where at least JUMP_MARKERS markers
    leave constant velocity by more than JUMP_MM (|x[i+1] − 2x[i] + x[i−1]|)."""
    from .markers import arm_markers

    dt = 1.0 / anim.rate
    speeds: dict[str, list[np.ndarray]] = {g: [] for g in MARKER_GROUPS}
    dev_all = []
    for h, hs in anim.hands.items():
        q = qfun(h, anim.times) if qfun else anim.q[h]
        P, Rw, _ = hs.kin.fk(q)
        names, pos = arm_markers(hs.arm, P, Rw)
        del P, Rw
        v = np.linalg.norm(np.diff(pos, axis=0), axis=2) / dt / 1000.0
        for g, ends in MARKER_GROUPS.items():
            idx = [i for i, n in enumerate(names) if any(e in n for e in ends)]
            if idx:
                speeds[g].append(v[:, idx].ravel())
        dev_all.append(np.linalg.norm(pos[2:] - 2 * pos[1:-1] + pos[:-2], axis=2))
    dev = np.concatenate(dev_all, axis=1) if dev_all else np.zeros((0, 0))
    out = {}
    for g, arrs in speeds.items():
        a = np.concatenate(arrs) if arrs else np.zeros(1)
        out[f"{g}_speed_max_m_s"] = float(a.max())
        out[f"{g}_speed_p999_m_s"] = float(np.percentile(a, 99.9))
    out["accel_max_m_s2"] = float(dev.max() / dt ** 2 / 1000.0) if dev.size else 0.0
    out["accel_p999_m_s2"] = float(np.percentile(dev, 99.9) / dt ** 2 / 1000.0) if dev.size else 0.0
    out["jump_frames"] = int(np.sum((dev > JUMP_MM).sum(axis=1) >= JUMP_MARKERS)) if dev.size else 0
    out["max_dev_mm"] = float(dev.max()) if dev.size else 0.0
    return out


def speed_share(rows: list[dict], tol: float = 0.15) -> float:
    ok = [abs(r["speed_m_s"] - r["target_speed_m_s"]) <= tol * r["target_speed_m_s"]
          for r in rows if r.get("speed_m_s") is not None and not r.get("unreachable")]
    return float(np.mean(ok)) if ok else float("nan")


def summary(anim: Animation, with_baseline: bool = False) -> dict:
    rows = keystrokes(anim)
    errs = np.array([r["error_mm"] for r in rows if r.get("error_mm") is not None
                     and not r.get("unreachable")])
    out = {
        "keystrokes": rows,
        "error_max_mm": float(errs.max()) if len(errs) else None,
        "error_median_mm": float(np.median(errs)) if len(errs) else None,
        "targets_on_key": int(sum(r["on_key"] for r in rows)),
        "speed_within_15pct": speed_share(rows),
        "penetration": penetration(anim),
        **{f"joint_limit_{k}": v for k, v in limit_violations(anim).items()},
        "load": load_and_jerk(anim),
        "motion": marker_motion(anim),
    }
    out["joint_limit_violations"] = out.pop("joint_limit_violations")
    if with_baseline:
        qf = linear_baseline(anim)
        lrows = keystrokes(anim, qf)
        out["linear"] = {"penetration": penetration(anim, qf), "load": load_and_jerk(anim, qf),
                         "speed_within_15pct": speed_share(lrows),
                         "motion": marker_motion(anim, qf)}
    return out
