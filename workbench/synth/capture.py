"""The optical capture simulator: true marker trajectories → what a Vicon / Qualisys /
OptiTrack system exports, with the faults such systems have, and the truth to grade by.

Why: every labelling, gap-filling and sync stage must be measured on captures whose
faults are known exactly. Faults here come from geometry first — a ring of cameras around
and above the keyboard sees a marker only where the sight line clears the bones of the
hands and arms (capsules), the player's torso and the piano (boxes) and no other marker
lies on it (two image blobs merge), and a point is reconstructed only where ≥ 2 cameras
see it — and then from the system: dropout bursts, bandwidth losses, a marker
falling off, ghost reflections, label swaps at fast motion, per-marker noise.

API
---
`simulate_capture(truth, capsules=None, params=SimParams(), keyboard=None, rig=None)
-> SimResult`

* `truth`: a `workbench.model.Capture` of TRUE marker positions (frames × markers × 3, mm,
  keyboard frame; names as in the common conventions, `KEY_<midi>` key markers sinking
  10 mm with their keys). NaN frames of a marker are simply never seen.
* `capsules`: the occluding bones per frame, `workbench.synth.cameras.Capsules(a, b,
  radius, names)` with the truth's frame count — `capsules_from_motion(motion)` makes
  them from a bone-solver `Motion` (`world_positions()`, `skeleton.parents`,
  `meta["radii_mm"]`). None: only the piano occludes.
* `params`: `SimParams` (every rate, size and the seed; see its fields).
* `rig`: a `CameraRig` (default: `ring_rig` of `params` around the take's markers).
  With `params.body`, the player's torso and head (`body_capsules`, from the shoulder
  markers) occlude too.

`SimResult` holds
* `raw` — Capture with slots `*0, *1, …`: per frame the measured points, ghosts and
  stray (fallen-off) markers, shuffled, NaN-padded; residuals per point;
* `system` — Capture with the marker names: the system labeller's output, with the
  gaps, its swaps, a stray marker still carrying its label until its trajectory breaks,
  and (if `system_fill_max_frames` > 0) the short gaps it filled itself (`filled`);
* `truth` — Capture of the true positions for every frame (`truth/labelled.c3d`);
* `raw_map` (frames × slots int32: index into `truth.names` of the marker a raw point
  measures, -1 for a ghost, a fallen-off stray or an empty slot) and `raw_source`
  (0 empty, 1 marker, 2 ghost, 3 stray) — `raw_map_arrays()` gives the dict for
  `numpy.savez(truth/raw_map.npz, **...)`;
* `faults` — JSON-able log: `{"kind": "occlusion"|"dropout"|"camera_loss"|"frame_drop"|
  "falloff"|"stray_labelled"|"ghost"|"swap"|"system_fill"|"noise", ...}` with frames
  (`start`, `end` inclusive) and marker names;
* `causes` — frames × markers masks of why a marker is missing (`occlusion`,
  `bandwidth`, `dropout`, `falloff`), `cameras_seeing` (frames × markers, by geometry),
  `sigma_mm` (per marker), `swaps` [(a, b, first, last frame)] (marker indices), `rig`,
  `params`; `faults_of(kind)`; `summary()` — the figures as a dict.

`simulate_from_motion(motion, markers, params)` does the same from the bone solver's
`Motion` + virtual-marker `Capture` (the stage's `animation` and `markers` outputs).

`write_capture_files(result, folder, raw_name, system_name)` writes the two C3D exports,
`truth/labelled.c3d`, `truth/raw_map.npz` and `truth/capture_faults.json`.

`build_markerset(truth, calibration_frames=(0, 30), ...) -> MarkerSet` — the studio's
marker-set model: markers with segments, links (pairs at a stable distance on one bone
or across a joint, with tolerances), the dorsum cluster, a reference pose from the
calibration frames (hands flat) and speed limits; write it with
`workbench.io.write_markerset`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from ..model.capture import Capture, raw_slot_names
from ..model.keyboard import Keyboard, standard_keyboard
from ..model.markerset import Link, Marker, MarkerSet
from ..model.motion import Motion
from . import faults as fl
from .cameras import Capsules, CameraRig, piano_boxes, ring_rig, visibility


# --------------------------------------------------------------------------- parameters
@dataclass
class SimParams:
    """Every knob of the simulated optical system. Counts asked for by a rate are
    round(rate × take duration); frames are capture frames."""

    seed: int = 0
    # camera rig (a ring or arc around the take's markers, two tiers of height)
    n_cameras: int = 12
    ring_radius_mm: float = 2400.0
    camera_heights_mm: tuple[float, ...] = (2200.0, 1700.0)
    arc_deg: float = 360.0
    arc_start_deg: float = -90.0
    fov_deg: float = 80.0
    min_cameras: int = 2              # a point is reconstructed when ≥ this many see it
    occlusion_margin_mm: float = 0.0  # sight lines must clear capsules by this much
    marker_blob_mm: float = 4.0       # two markers this close to one sight line merge
    piano: str = "grand"              # grand | upright | none
    music_desk: bool = False
    # measurement noise: per-marker σ (per axis) uniform in [min, max]
    noise_min_mm: float = 0.1
    noise_max_mm: float = 0.5
    camera_switch_jump_mm: float = 0.0  # offset jump when the seeing camera set changes
    # dropout bursts
    burst_marker_share: float = 0.2   # share of (body) markers that get bursts
    burst_frame_share: float = 0.04   # frames lost to bursts in each such marker
    burst_min_frames: int = 15
    burst_max_frames: int = 300
    # bandwidth
    camera_loss_per_s: float = 1.0    # one camera's frame lost …
    camera_loss_max_frames: int = 4   # … for 1..this many frames
    frame_drop_per_s: float = 0.05    # whole frames lost
    # fall-off
    falloff_count: int = 1
    falloff_mode: str = "mixed"       # gone | stray | mixed
    falloff_window: tuple[float, float] = (0.3, 0.8)
    falloff_markers: tuple[str, ...] = ()  # choose among these (default: any body marker)
    stray_keeps_label: bool = True    # the system keeps labelling the lying marker
    # ghosts
    ghost_per_s: float = 1.5
    ghost_min_mm: float = 3.0
    ghost_max_mm: float = 30.0
    ghost_max_frames: int = 12
    # swaps by the system labeller
    swap_per_min: float = 4.0
    swap_distance_mm: float = 30.0
    swap_min_speed_mm_s: float = 250.0
    swap_min_frames: int = 10
    swap_max_frames: int = 240
    swap_key_markers: bool = True     # key markers may be swapped (with fingers, neighbours)
    # the system's own gap filling (0 = none)
    system_fill_max_frames: int = 0
    # may bursts and fall-off hit key markers too?
    fault_key_markers: bool = False
    # the player's torso and head (from the shoulder markers, when both exist) occlude
    body: bool = True

    def check(self) -> None:
        """Raise ValueError for a parameter no optical system could have."""
        signed = ("seed", "arc_start_deg")
        bad = [k for k, v in asdict(self).items()
               if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in signed
               and (not np.isfinite(v) or v < 0)]
        if bad:
            raise ValueError(f"negative or non-finite simulation parameter(s): {', '.join(bad)}")
        if self.n_cameras < 2 or not 1 <= self.min_cameras <= self.n_cameras:
            raise ValueError("need ≥ 2 cameras and 1 ≤ min_cameras ≤ n_cameras")
        if self.noise_min_mm > self.noise_max_mm:
            raise ValueError("noise_min_mm exceeds noise_max_mm")
        if self.burst_min_frames > self.burst_max_frames or self.swap_min_frames > self.swap_max_frames:
            raise ValueError("a minimum length exceeds its maximum")
        if self.ghost_min_mm > self.ghost_max_mm:
            raise ValueError("ghost_min_mm exceeds ghost_max_mm")
        if self.falloff_mode not in ("gone", "stray", "mixed"):
            raise ValueError(f"falloff_mode '{self.falloff_mode}' is not gone, stray or mixed")
        lo, hi = self.falloff_window
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError("falloff_window must be fractions 0 ≤ start ≤ end ≤ 1")
        if self.burst_frame_share > 0.9:
            raise ValueError("burst_frame_share above 0.9 leaves nothing to capture")


@dataclass(eq=False)
class SimResult:
    raw: Capture
    system: Capture
    truth: Capture
    raw_map: np.ndarray
    raw_source: np.ndarray
    faults: list[dict]
    causes: dict[str, np.ndarray]
    cameras_seeing: np.ndarray
    sigma_mm: np.ndarray
    rig: CameraRig
    params: SimParams
    swaps: list[tuple[int, int, int, int]] = field(default_factory=list)

    def raw_map_arrays(self) -> dict[str, np.ndarray]:
        """What `truth/raw_map.npz` holds: `raw_map` (frames × slots, truth marker index,
        -1 none), `raw_source` (0 empty, 1 marker, 2 ghost, 3 stray), `names`."""
        return {"raw_map": self.raw_map.astype(np.int32),
                "raw_source": self.raw_source.astype(np.int8),
                "names": np.array(self.truth.names)}

    def faults_of(self, kind: str) -> list[dict]:
        return [f for f in self.faults if f["kind"] == kind]

    def summary(self) -> dict:
        n_f, n_m = self.truth.positions.shape[:2]
        pres = self.system.present & ~self.system.filled
        share = {k: round(float(v.mean()), 5) for k, v in self.causes.items()}
        gaps = [e - s + 1 for j in range(n_m) for s, e in fl.runs(~pres[:, j])]
        bursts = [f["frames"] for f in self.faults_of("dropout")]
        return {
            "frames": n_f, "markers": n_m, "rate_hz": self.truth.rate,
            "cameras": self.rig.n, "raw_slots": int(self.raw.n_markers),
            "measured_share": round(float(pres.mean()), 5),
            "missing_share_by_cause": share,
            "longest_gap_frames": int(max(gaps, default=0)),
            "dropout_bursts": len(bursts),
            "longest_dropout_burst_frames": int(max(bursts, default=0)),
            "camera_losses": len(self.faults_of("camera_loss")),
            "frame_drops": len(self.faults_of("frame_drop")),
            "falloffs": [{k: f[k] for k in ("marker", "start", "mode")}
                         for f in self.faults_of("falloff")],
            "ghosts": len(self.faults_of("ghost")),
            "swaps": len(self.faults_of("swap")),
            "system_fills": len(self.faults_of("system_fill")),
            "noise_sigma_mm": [round(float(self.sigma_mm.min()), 3),
                               round(float(self.sigma_mm.max()), 3)],
        }


def _is_key(name: str) -> bool:
    return name.upper().startswith("KEY_")


def _key_midi(name: str) -> int | None:
    try:
        return int(name.split("_", 1)[1])
    except (IndexError, ValueError):
        return None


# --------------------------------------------------------------------------- simulator
def simulate_capture(truth: Capture, capsules: Capsules | None = None,
                     params: SimParams | None = None, keyboard: Keyboard | None = None,
                     rig: CameraRig | None = None) -> SimResult:
    """Simulate the optical system on a true-marker capture (see the module docstring)."""
    p = params or SimParams()
    p.check()
    kb = keyboard or standard_keyboard()
    pos = np.asarray(truth.positions, dtype=float)
    n_f, n_m, _ = pos.shape
    names = list(truth.names)
    rate = float(truth.rate)
    if n_f == 0 or n_m == 0:
        raise ValueError("the true capture has no frames or no markers")
    if capsules is not None and capsules.n_frames != n_f:
        raise ValueError(f"capsules have {capsules.n_frames} frames, the capture {n_f}")
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(p.seed).spawn(10)]
    r_fall, r_bw, r_drop, r_burst, r_noise, r_ghost, r_swap, r_raw, r_res, _ = streams

    is_key = np.array([_is_key(n) for n in names])
    body_ok = np.ones(n_m, dtype=bool) if p.fault_key_markers else ~is_key
    key_idx = {m: j for j, n in enumerate(names) if is_key[j] and (m := _key_midi(n)) is not None}
    if rig is None:
        centre = np.nanmean(pos.reshape(-1, 3), axis=0)
        rig = ring_rig(centre, n=p.n_cameras, radius_mm=p.ring_radius_mm,
                       heights_mm=tuple(p.camera_heights_mm), arc_deg=p.arc_deg,
                       start_deg=p.arc_start_deg, fov_deg=p.fov_deg)

    log: list[dict] = []
    if p.body:
        capsules = join_capsules(capsules, body_capsules(truth))
    # -- a marker falls off (strays are real points: the cameras must see them too)
    fall_ok = body_ok & np.isin(names, list(p.falloff_markers)) if p.falloff_markers else body_ok
    off, stray, fall_log = fl.plan_falloffs(r_fall, pos, names, fall_ok, p.falloff_count,
                                            p.falloff_mode, tuple(p.falloff_window), key_idx, kb)
    log += fall_log
    n_s = stray.shape[1]
    # -- geometry: who sees what
    boxes = None if p.piano == "none" else piano_boxes(kb, p.piano, p.music_desk)
    seen = visibility(np.concatenate([pos, stray], axis=1), rig, capsules, boxes,
                      p.occlusion_margin_mm, p.marker_blob_mm)
    lost, bw_log = fl.camera_losses(r_bw, n_f, rig.n, rate, p.camera_loss_per_s,
                                    p.camera_loss_max_frames)
    drop, drop_log = fl.frame_drops(r_drop, n_f, rate, p.frame_drop_per_s)
    log += bw_log + drop_log
    n_geom = seen.sum(axis=2)
    n_eff = (seen & ~lost[:, None, :]).sum(axis=2)
    known = np.concatenate([np.isfinite(pos).all(axis=2), np.ones((n_f, n_s), bool)], axis=1)
    occl = (n_geom < p.min_cameras) & known  # a marker the truth lacks is simply absent
    bw = (~occl & (n_eff < p.min_cameras)) | drop[:, None]
    burst, burst_log = fl.burst_dropouts(r_burst, n_f, names, body_ok, p.burst_marker_share,
                                         p.burst_frame_share, p.burst_min_frames,
                                         p.burst_max_frames)
    log += burst_log
    present = ~occl[:, :n_m] & ~bw[:, :n_m] & ~burst & ~off & known[:, :n_m]
    stray_present = ~occl[:, n_m:] & ~bw[:, n_m:] & ~np.isnan(stray[..., 0])
    for j in range(n_m):
        for s, e in fl.runs(occl[:, j] & ~off[:, j]):
            log.append({"kind": "occlusion", "marker": names[j], "start": s, "end": e})

    # -- measurement noise (a stray keeps the σ of the marker it was)
    sigma, noise = fl.marker_noise(r_noise, n_f, n_m, p.noise_min_mm, p.noise_max_mm,
                                   seen[:, :n_m], p.camera_switch_jump_mm)
    meas = np.where(present[..., None], pos + noise, np.nan)
    stray_sigma = np.array([sigma[names.index(e["marker"])] for e in fall_log])  # stray order
    stray_meas = np.where(stray_present[..., None],
                          stray + r_noise.normal(size=stray.shape) * stray_sigma[None, :, None]
                          if n_s else stray, np.nan)
    for j in range(n_m):
        log.append({"kind": "noise", "marker": names[j], "sigma_mm": round(float(sigma[j]), 4)})
    resid = 2.0 * sigma[None, :] * np.sqrt(2.0 / np.maximum(n_eff[:, :n_m], 2))

    # -- ghosts near visible markers (not in dropped frames)
    ghosts, ghost_log = fl.make_ghosts(r_ghost, meas, present, names, rate, p.ghost_per_s,
                                       p.ghost_min_mm, p.ghost_max_mm, p.ghost_max_frames)
    log += ghost_log
    g_pos = np.full((n_f, len(ghosts), 3), np.nan)
    for g, (f0, pts) in enumerate(ghosts):
        g_pos[f0:f0 + len(pts), g] = pts
    g_pos[drop] = np.nan

    # -- raw export: all points of a frame, shuffled into slots
    allp = np.concatenate([meas, stray_meas, g_pos], axis=1)
    src_map = np.concatenate([np.arange(n_m), -np.ones(n_s + len(ghosts), dtype=int)])
    src_kind = np.concatenate([np.ones(n_m, int), np.full(n_s, 3), np.full(len(ghosts), 2)])
    all_res = np.concatenate([
        np.where(present, resid, np.nan),
        np.broadcast_to(2.0 * stray_sigma[None, :], (n_f, n_s)) if n_s else np.zeros((n_f, 0)),
        r_res.uniform(0.8, 2.5, size=(n_f, len(ghosts)))], axis=1)
    valid = ~np.isnan(allp[..., 0])
    n_slots = max(int(valid.sum(axis=1).max(initial=0)), 1)
    order = np.argsort(np.where(valid, r_raw.random(valid.shape), np.inf), axis=1,
                       kind="stable")[:, :n_slots]
    rows = np.arange(n_f)[:, None]
    slot_valid = valid[rows, order]
    raw_pos = np.where(slot_valid[..., None], allp[rows, order], np.nan)
    raw_map = np.where(slot_valid, src_map[order], -1).astype(np.int32)
    raw_source = np.where(slot_valid, src_kind[order], 0).astype(np.int8)
    raw_res = np.where(slot_valid, all_res[rows, order], np.nan)
    raw = Capture(raw_pos, raw_slot_names(n_slots), rate, residuals=raw_res,
                  first_frame=truth.first_frame, source="simulated raw capture",
                  meta={"simulated": True})

    # -- system-labelled export
    sys_pos = meas.copy()
    sys_res = np.where(present, resid, np.nan)
    for e in fall_log:
        if e.get("mode") != "stray" or not p.stray_keeps_label:
            continue
        j, s, f0 = names.index(e["marker"]), e["stray_index"], e["start"]
        seg = fl.runs(stray_present[f0:, s])
        if seg and seg[0][0] == 0:
            a, b = f0, f0 + seg[0][1]
            sys_pos[a:b + 1, j] = stray_meas[a:b + 1, s]
            sys_res[a:b + 1, j] = 2.0 * sigma[j]
            log.append({"kind": "stray_labelled", "marker": e["marker"], "start": a, "end": b})
    swap_ok = np.ones(n_m, bool) if p.swap_key_markers else ~is_key
    swaps, swap_log, _ = fl.plan_swaps(r_swap, pos, present, names, swap_ok, rate,
                                       p.swap_per_min, p.swap_distance_mm,
                                       p.swap_min_speed_mm_s, p.swap_min_frames,
                                       p.swap_max_frames)
    log += swap_log
    for a, b, s, e in swaps:
        sys_pos[s:e + 1, [a, b]] = sys_pos[s:e + 1, [b, a]]
        sys_res[s:e + 1, [a, b]] = sys_res[s:e + 1, [b, a]]
    filled = np.zeros((n_f, n_m), dtype=bool)
    if p.system_fill_max_frames > 0:
        log += _system_fill(sys_pos, sys_res, filled, names, p.system_fill_max_frames)
    system = Capture(sys_pos, names, rate, filled=filled, residuals=sys_res,
                     first_frame=truth.first_frame, source="simulated system-labelled capture",
                     meta={"simulated": True})
    truth_out = Capture(pos.copy(), names, rate, first_frame=truth.first_frame,
                        source="simulation truth", meta={"simulated": True})
    causes = {"occlusion": occl[:, :n_m] & ~off, "bandwidth": bw[:, :n_m] & ~occl[:, :n_m] & ~off,
              "dropout": burst & ~occl[:, :n_m] & ~bw[:, :n_m] & ~off, "falloff": off}
    log.sort(key=lambda e: (e.get("start", -1), e["kind"]))
    return SimResult(raw, system, truth_out, raw_map, raw_source, log, causes,
                     n_geom[:, :n_m].astype(np.int16), sigma, rig, p, swaps)


def simulate_from_motion(motion: Motion, markers: Capture, params: SimParams | None = None,
                         **kw) -> SimResult:
    """`simulate_capture` on the bone solver's outputs: its virtual `markers` (the true
    capture) occluded by the bones of its `motion` (same frames and rate)."""
    if motion.n_frames != markers.n_frames:
        raise ValueError(f"motion has {motion.n_frames} frames, markers {markers.n_frames}")
    if abs(motion.rate - markers.rate) > 1e-6:
        raise ValueError(f"motion at {motion.rate} Hz, markers at {markers.rate} Hz")
    return simulate_capture(markers, capsules_from_motion(motion), params, **kw)


def _system_fill(pos: np.ndarray, res: np.ndarray, filled: np.ndarray, names: list[str],
                 max_frames: int, context: int = 4) -> list[dict]:
    """Fill interior gaps of ≤ `max_frames` by a cubic spline through up to `context`
    measured frames each side, as optical systems' own pipelines do (flagged filled)."""
    n_f = pos.shape[0]
    log = []
    for j in range(pos.shape[1]):
        miss = np.isnan(pos[:, j, 0])
        for s, e in fl.runs(miss):
            if s == 0 or e == n_f - 1 or e - s + 1 > max_frames:
                continue
            before = np.arange(max(0, s - context), s)
            after = np.arange(e + 1, min(n_f, e + 1 + context))
            before = before[~miss[before]]
            after = after[~miss[after]]
            if len(before) < 2 or len(after) < 2:
                continue
            t = np.concatenate([before, after])
            gap = np.arange(s, e + 1)
            pos[gap, j] = CubicSpline(t, pos[t, j], axis=0)(gap)
            res[gap, j] = 0.0
            filled[gap, j] = True
            log.append({"kind": "system_fill", "marker": names[j], "start": int(s), "end": int(e)})
    return log


# --------------------------------------------------------------------------- occluders
def capsules_from_motion(motion: Motion, radii: dict | np.ndarray | None = None,
                         min_radius_mm: float = 0.5) -> Capsules:
    """One capsule per bone of a bone-solver `Motion`: from each joint's parent to the
    joint, with `meta["radii_mm"]` (per joint — a list/array in joint order or a dict by
    joint name — the radius of the bone from its parent). Bones without a radius, or of
    zero length, occlude nothing."""
    sk = motion.skeleton
    world = motion.world_positions()
    r = motion.meta.get("radii_mm") if radii is None else radii
    if r is None:
        raise ValueError("the motion has no meta['radii_mm'] and no radii were given")
    if isinstance(r, dict):
        rad = np.array([float(r.get(n, 0.0)) for n in sk.names])
    else:
        rad = np.asarray(r, dtype=float).ravel()
        if len(rad) != len(sk.names):
            raise ValueError(f"{len(rad)} radii for {len(sk.names)} joints")
    keep = [j for j, par in enumerate(sk.parents) if par >= 0 and rad[j] >= min_radius_mm
            and np.linalg.norm(sk.offsets[j]) > 1e-6]
    par = sk.parents[keep]
    return Capsules(world[:, par], world[:, keep], rad[keep], [sk.names[j] for j in keep])


def join_capsules(*parts: Capsules | None) -> Capsules | None:
    """All capsules of several sets (same frames) as one set; None parts are skipped."""
    parts = [c for c in parts if c is not None and c.n]
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    return Capsules(np.concatenate([c.a for c in parts], 1), np.concatenate([c.b for c in parts], 1),
                    np.concatenate([c.radius for c in parts]), sum((c.names for c in parts), []))


def body_capsules(truth: Capture, torso_radius_mm: float | None = None,
                  head_radius_mm: float = 100.0) -> Capsules | None:
    """The player's torso and head from the `R_SHOULDER` and `L_SHOULDER` markers: a
    capsule from between the shoulders down 480 mm (radius 0.75 × half the shoulder
    width unless given) and a head sphere 230 mm above it. None without both markers."""
    if "R_SHOULDER" not in truth.names or "L_SHOULDER" not in truth.names:
        return None
    r, l = truth.marker("R_SHOULDER"), truth.marker("L_SHOULDER")
    mid = 0.5 * (r + l)
    half = 0.5 * np.nanmedian(np.linalg.norm(r - l, axis=1))
    rad = torso_radius_mm or 0.75 * half
    top = mid + np.array([0.0, -0.25 * rad, -rad])  # below the acromia, behind their line
    hip = top + np.array([0.0, -40.0, -480.0 + rad])
    head = mid + np.array([0.0, 0.0, 230.0])
    return Capsules(np.stack([hip, head], 1), np.stack([top, head], 1),
                    np.array([rad, head_radius_mm]), ["TORSO", "HEAD"])


# --------------------------------------------------------------------------- marker set
_FINGER_SEG = {"NAIL": "DISTAL", "DIP": "MIDDLE", "PIP": "PROXIMAL"}
_THUMB_SEG = {"NAIL": "DISTAL", "IP": "PROXIMAL", "MCP": "METACARPAL"}


def default_segment(name: str) -> str:
    """The segment a marker of the common naming sits on, e.g. `R_INDEX_NAIL` →
    `R_INDEX_DISTAL`, `R_INDEX_MCP` → `R_HAND`, `L_WRIST_RAD` → `L_FOREARM`,
    `KEY_60` → `KEY_60`; '' for a name outside the convention."""
    parts = name.upper().split("_")
    if parts[0] == "KEY":
        return name
    if len(parts) < 2 or parts[0] not in ("R", "L"):
        return ""
    side, rest = parts[0], parts[1:]
    if rest[0] in ("INDEX", "MIDDLE", "RING", "LITTLE") and len(rest) > 1:
        return f"{side}_HAND" if rest[1] == "MCP" else (
            f"{side}_{rest[0]}_{_FINGER_SEG[rest[1]]}" if rest[1] in _FINGER_SEG else "")
    if rest[0] == "THUMB" and len(rest) > 1:
        return f"{side}_HAND" if rest[1] == "CMC" else (
            f"{side}_THUMB_{_THUMB_SEG[rest[1]]}" if rest[1] in _THUMB_SEG else "")
    if rest[0] in ("WRIST", "FOREARM"):
        return f"{side}_FOREARM"
    if rest[0] == "HAND":
        return f"{side}_HAND"
    if rest[0] in ("ELBOW", "SHOULDER"):
        return f"{side}_UPPERARM"
    return ""


_FINGER_CHAIN = ("NAIL", "DIP", "PIP", "MCP")
_THUMB_CHAIN = ("NAIL", "IP", "MCP", "CMC")
_ARM_CHAIN = ("FOREARM", "ELBOW", "SHOULDER")


def _pair_stats(pos: np.ndarray, a: int, b: int) -> tuple[float, float, float, float] | None:
    """(min, max, median, std) of the distance of markers a and b over the frames."""
    d = np.linalg.norm(pos[:, a] - pos[:, b], axis=1)
    d = d[np.isfinite(d)]
    if len(d) < 2:
        return None
    return float(d.min()), float(d.max()), float(np.median(d)), float(d.std())


def _chain_pairs(names: list[str]) -> list[tuple[str, str]]:
    """Pairs a calibration links by anatomy, for the common naming: along each finger
    (NAIL–DIP–PIP–MCP, thumb NAIL–IP–MCP–CMC) one and two joints apart; each PIP (IP) to
    the neighbouring fingers' MCPs (which finger a PIP belongs to); each wrist styloid to
    the other, to the forearm marker and to the thumb CMC and the index and little MCPs;
    forearm–elbow–shoulder."""
    have = set(names)
    out: list[tuple[str, str]] = []

    def add(a: str, b: str) -> None:
        if a in have and b in have and a != b:
            out.append((a, b))

    fingers = ("INDEX", "MIDDLE", "RING", "LITTLE")
    for side in ("R_", "L_"):
        for f in fingers + ("THUMB",):
            chain = [f"{side}{f}_{j}" for j in (_THUMB_CHAIN if f == "THUMB" else _FINGER_CHAIN)]
            chain = [n for n in chain if n in have]
            for i in range(len(chain) - 1):
                add(chain[i], chain[i + 1])
                if i + 2 < len(chain):
                    add(chain[i], chain[i + 2])
        for i, f in enumerate(fingers):
            for j in (i - 1, i + 1):
                if 0 <= j < len(fingers):
                    add(f"{side}{f}_PIP", f"{side}{fingers[j]}_MCP")
        add(f"{side}THUMB_IP", f"{side}INDEX_MCP")
        rad, uln = f"{side}WRIST_RAD", f"{side}WRIST_ULN"
        add(rad, uln)
        for w in (rad, uln):
            for h in ("THUMB_CMC", "INDEX_MCP", "LITTLE_MCP", "FOREARM"):
                add(w, side + h)
        arm = [side + n for n in _ARM_CHAIN if side + n in have]
        for i in range(len(arm) - 1):
            add(arm[i], arm[i + 1])
    return out


def _rigid_clusters(pos: np.ndarray, names: list[str], segs: list[str], body: list[int],
                    rigid_std_mm: float) -> list[list[int]]:
    """Markers of one segment (≥ 3) whose distances stay within `rigid_std_mm` (std) of
    constant — the dorsum with the MCP heads, the forearm's styloids — trimmed of any
    member that is not, then joined by any other marker of the side rigid to all of them."""
    groups: dict[str, list[int]] = {}
    for j in body:
        if segs[j]:
            groups.setdefault(segs[j], []).append(j)
    std: dict[tuple[int, int], float] = {}

    def sd(a: int, b: int) -> float:
        k = (min(a, b), max(a, b))
        if k not in std:
            st = _pair_stats(pos, a, b)
            std[k] = st[3] if st else np.inf
        return std[k]

    out: list[list[int]] = []
    taken: set[int] = set()
    for seg, mem in groups.items():
        mem = [j for j in mem if j not in taken]   # none in two clusters
        while len(mem) >= 3:
            worst = max(mem, key=lambda a: max(sd(a, b) for b in mem if b != a))
            if max(sd(worst, b) for b in mem if b != worst) <= rigid_std_mm:
                break
            mem.remove(worst)
        if len(mem) < 3:
            continue
        side = names[mem[0]][:2]
        for j in body:
            if j not in mem and j not in taken and names[j][:2] == side and segs[j] != seg \
                    and all(sd(j, b) <= rigid_std_mm for b in mem):
                mem.append(j)
        taken |= set(mem)
        out.append(sorted(mem))
    return out


def build_markerset(truth: Capture, calibration_frames: tuple[int, int] = (0, 30),
                    segments: dict[str, str] | None = None, name: str = "hands",
                    link_max_mm: float = 130.0, link_max_std_mm: float = 2.0,
                    calibration_noise_mm: float = 0.3, speed_margin: float = 1.5,
                    max_links_per_marker: int = 6, seed: int = 0, rigid_std_mm: float = 0.5,
                    noise_margin_mm: float = 1.5, key_travel_mm: float = 10.0) -> MarkerSet:
    """The marker-set model a studio's calibration (a static trial and a range-of-motion
    trial, here the take itself) gives for this marker set.

    * markers with their segments (`segments`, else `default_segment`);
    * rigid clusters: the markers of one segment that keep their distances (std ≤
      `rigid_std_mm`) — each hand's dorsum markers with the MCP heads and the thumb CMC,
      each forearm's styloids and forearm marker — joined by any marker rigid to all of
      them (e.g. the elbow marker on the forearm's end);
    * links, each with its real tolerance — half the range of the distance over the
      take plus `noise_margin_mm` for measurement noise, centred on the range: every
      pair within a cluster; along each finger chain one and two joints apart, each
      PIP to the neighbouring MCPs, wrist to hand and forearm, forearm–elbow–shoulder
      (`_chain_pairs`); a marker outside the common naming is linked, as before, to
      partners at a stable distance (std ≤ `link_max_std_mm`, mean ≤ `link_max_mm`,
      at most `max_links_per_marker`), else to its steadiest partner;
    * key markers (`KEY_<midi>`): fixed to the piano — no links; their reference is the
      key at rest (the frames where the marker is within 1 mm of its highest), and
      `key_travel_mm` (the 10 mm dip) is the only motion they have;
    * reference pose: the mean of the calibration frames (hands flat) as a calibration
      trial measures it (σ `calibration_noise_mm` per frame);
    * speed limits: `speed_margin` × each marker's top speed (and the same for `*`)."""
    pos = truth.positions
    names = list(truth.names)
    idx = {n: j for j, n in enumerate(names)}
    n_f = pos.shape[0]
    segs_map = segments or {}
    segs = [segs_map.get(n, default_segment(n)) for n in names]
    markers = [Marker(n, s) for n, s in zip(names, segs)]
    keys = [n for n in names if _is_key(n)]
    body = [j for j, n in enumerate(names) if not _is_key(n)]
    links: list[Link] = []
    have: set[tuple[int, int]] = set()
    count = dict.fromkeys(body, 0)

    def link(a: int, b: int, st=None) -> bool:
        k = (min(a, b), max(a, b))
        if a == b or k in have:
            return False
        st = st or _pair_stats(pos, a, b)
        if st is None:
            return False
        lo, hi = st[0], st[1]
        links.append(Link(names[k[0]], names[k[1]], round(0.5 * (lo + hi), 3),
                          round(0.5 * (hi - lo) + noise_margin_mm, 3)))
        have.add(k)
        count[a] += 1
        count[b] += 1
        return True

    cl = _rigid_clusters(pos, names, segs, body, rigid_std_mm)
    for c in cl:
        for i, a in enumerate(c):
            for b in c[i + 1:]:
                link(a, b)
    for a, b in _chain_pairs([names[j] for j in body]):
        link(idx[a], idx[b])
    # markers outside the common naming: pairs at a stable distance
    conventional = {j for j in body if segs[j]}
    stable: list[tuple[float, float, int, int]] = []
    best: dict[int, tuple[float, int, tuple]] = {}
    for ii, a in enumerate(body):
        for b in body[ii + 1:]:
            if names[a][:2] != names[b][:2] or (a in conventional and b in conventional):
                continue
            st = _pair_stats(pos, a, b)
            if st is None:
                continue
            for u, v in ((a, b), (b, a)):
                if u not in best or st[3] < best[u][0]:
                    best[u] = (st[3], v, st)
            if st[2] <= link_max_mm and st[3] <= link_max_std_mm:
                stable.append((st[3], st[2], a, b))
    for std, mean, a, b in sorted(stable, key=lambda x: (round(x[0], 1), x[1])):
        if count[a] < max_links_per_marker and count[b] < max_links_per_marker:
            link(a, b)
    for a in body:
        if count[a] == 0 and a in best:
            link(a, best[a][1], best[a][2])
    clusters = [[names[j] for j in c] for c in cl]
    a, b = calibration_frames
    a, b = max(0, a), min(n_f, max(b, a + 1))
    rng = np.random.default_rng(seed)
    cal = pos[a:b] + rng.normal(scale=calibration_noise_mm, size=pos[a:b].shape)
    with np.errstate(invalid="ignore"):
        ref_arr = np.nanmean(np.where(np.isfinite(cal), cal, np.nan), axis=0) if b > a else None
    reference = {n: ref_arr[j] for j, n in enumerate(names)
                 if ref_arr is not None and np.all(np.isfinite(ref_arr[j]))}
    for n in keys:
        p = pos[:, idx[n]]
        p = p[np.isfinite(p).all(axis=1)]
        if len(p):
            rest = p[p[:, 2] >= p[:, 2].max() - 1.0]
            reference[n] = rest.mean(axis=0) + rng.normal(scale=calibration_noise_mm / np.sqrt(len(rest)), size=3)
    speeds: dict[str, float] = {}
    if n_f > 2:
        sp = np.linalg.norm(np.gradient(pos, axis=0), axis=2) * truth.rate
        top = np.nanmax(np.where(np.isfinite(sp), sp, np.nan), axis=0)
        for j, n in enumerate(names):
            if np.isfinite(top[j]):
                speeds[n] = float(np.ceil(speed_margin * max(top[j], 100.0) / 100.0) * 100.0)
        if speeds:
            speeds["*"] = max(speeds.values())
    ms = MarkerSet(markers, links, reference, clusters, speeds, keys, name)
    if keys:
        ms.key_travel_mm = float(key_travel_mm)
    return ms


# --------------------------------------------------------------------------- files
def write_capture_files(result: SimResult, folder: str | Path,
                        raw_name: str = "capture_raw.c3d",
                        system_name: str = "capture_system.c3d") -> dict[str, Path]:
    """Write the raw and system-labelled exports into `folder`, and the truth under
    `folder/truth/`: `labelled.c3d`, `raw_map.npz`, `capture_faults.json` (the fault log
    and the summary). Returns the paths by role."""
    from ..io import write_c3d
    from ..io.atomic import atomic_write, atomic_write_text

    folder = Path(folder)
    (folder / "truth").mkdir(parents=True, exist_ok=True)
    paths = {"raw_capture": folder / raw_name, "system_capture": folder / system_name,
             "truth_labelled": folder / "truth" / "labelled.c3d",
             "truth_raw_map": folder / "truth" / "raw_map.npz",
             "truth_faults": folder / "truth" / "capture_faults.json"}
    write_c3d(paths["raw_capture"], result.raw)
    write_c3d(paths["system_capture"], result.system)
    write_c3d(paths["truth_labelled"], result.truth)
    arrays = result.raw_map_arrays()

    def save_npz(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    atomic_write(paths["truth_raw_map"], save_npz)
    doc = {"summary": result.summary(), "params": asdict(result.params),
           "rig": result.rig.as_dict(), "faults": result.faults}
    atomic_write_text(paths["truth_faults"], json.dumps(doc, indent=1))
    return paths
