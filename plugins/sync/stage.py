"""The `sync` stage: keystrokes from key markers, matched to score events, and the motion
time-warped so every keystroke lands on its audio onset."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from workbench.errors import InputError
from workbench.model import Capture, Onsets, Score
from workbench.stages import Param, Problem, Progress, Stage, StageResult

from .align import align, split_extras
from .keystrokes import find_keystrokes, key_markers
from .warp import monotone_anchors, robust_anchors, warp_capture


@dataclass
class SyncParams:
    threshold_mm: Annotated[float, Param("a key counts as down when it sinks more than this "
                                         "(of the 10 mm key dip; soft notes go 4 mm down)",
                                         unit="mm", min=0.5, max=9.5, main=True)] = 3.0
    min_down_s: Annotated[float, Param("and stays down at least this long", unit="s",
                                       min=0.0, max=0.5)] = 0.025
    method: Annotated[str, Param("time-warp: smooth = monotone C1 map (continuous speed); "
                                 "paper = insert/remove frames evenly per segment; "
                                 "linear = piecewise-linear map",
                                 choices=("smooth", "paper", "linear"), main=True)] = "smooth"
    chord_window_s: Annotated[float, Param("keys of one chord go down within this window",
                                           unit="s", min=0.005, max=0.5)] = 0.08
    validate_keys: Annotated[bool, Param("check key-marker samples against the keyboard "
                                         "(on the key, within its dip; filled points and "
                                         "spikes unused) and take the key's point back "
                                         "from a swapped label")] = True
    use_fingertips: Annotated[bool, Param("keys or presses the key marker does not show: "
                                          "detect from the fingertip nail markers", main=True)] = True
    nail_height_mm: Annotated[float, Param("nail marker height above the key top at contact "
                                           "when the take gives none to calibrate it",
                                           unit="mm", min=0.0, max=30.0)] = 8.0
    max_rate_ratio: Annotated[float, Param("drop a keystroke–onset pair that would make the "
                                           "warp run this many times faster or slower than "
                                           "its median rate (a mismatched keystroke)",
                                           min=1.5, max=20.0)] = 3.0


class Sync(Stage):
    """Find keystrokes in the labelled capture (key markers sinking), match them to the
    score's events by order and key, and resample the motion so each keystroke lands on
    its event's audio onset. Output at the capture's frame rate on the audio clock."""

    name = "sync"
    title = "Sync motion to audio"
    version = "4"
    inputs = ("labelled", "onsets", "score")
    optional_inputs = ("audio",)
    outputs = ("synced",)
    Params = SyncParams

    def run(self, inputs, params: SyncParams, progress: Progress) -> StageResult:
        t0 = time.perf_counter()
        capture: Capture = inputs["labelled"]
        onsets: Onsets = inputs["onsets"]
        score: Score = inputs["score"]
        src = capture.source or "capture"
        if capture.rate <= 0:
            raise InputError(src, f"frame rate {capture.rate} is not positive")
        if not np.isfinite(capture.positions).any():
            raise InputError(src, "capture holds no points (all NaN)")
        if len(onsets) != len(score.events):
            raise InputError(getattr(onsets, "source", None) or "onsets", f"onsets hold {len(onsets)} events, "
                                                    f"the score {len(score.events)}")
        keys = key_markers(capture)
        score_pitches = sorted({p for e in score.events for p in e.pitches})
        no_marker = [p for p in score_pitches if p not in keys]
        has_nails = any(n.endswith("_NAIL") for n in capture.names)
        if not keys and not (params.use_fingertips and has_nails):
            raise InputError(src, "capture has no key markers (KEY_<midi>) and no fingertip "
                                  "markers to find keystrokes from")
        progress(0.1, "keystrokes")
        detection = find_keystrokes(capture, params.threshold_mm, params.min_down_s,
                                    params.use_fingertips, params.nail_height_mm,
                                    params.validate_keys, no_marker)
        strokes = detection.strokes
        if not strokes:
            raise InputError(src, "no keystroke found in the capture (no key marker sinks "
                                  f"more than {params.threshold_mm} mm)")
        progress(0.3, "matching keystrokes to events")
        matches, extras = align(score, strokes, params.chord_window_s)
        extras, unconfirmed = split_extras(strokes, extras)
        c_ev = np.array([m.time_s for m in matches])
        a_ev = np.where(onsets.skipped, np.nan, onsets.times_s)
        c, a = robust_anchors(*monotone_anchors(c_ev, a_ev), params.max_rate_ratio)
        if len(c) < 2:
            raise InputError(src, f"only {len(c)} keystroke(s) match an onset: cannot sync")
        progress(0.5, "warping")
        duration = None
        if "audio" in inputs:
            duration = inputs["audio"].duration_s
        synced, src_frames = warp_capture(capture, c, a, params.method, duration)
        progress(0.85, "report")
        # where each event's keystroke lands in the synced motion
        tau = np.arange(synced.n_frames) / synced.rate
        ct = src_frames / capture.rate + capture.first_frame / capture.rate
        okm = np.isfinite(ct)
        synced_t = np.interp(c_ev, ct[okm], tau[okm], left=np.nan, right=np.nan)
        keystroke_rows = []
        problems = []
        if detection.validation is not None:
            for t in detection.validation.tracks.values():
                if not t.usable:
                    problems.append(Problem("sync", "error", f"key marker KEY_{t.midi} not used: "
                                            f"{t.reason}; its keystrokes come from the fingertips",
                                            clock="capture", marker=f"KEY_{t.midi}"))
        for m, st, on, sk in zip(matches, synced_t, onsets.times_s, onsets.skipped):
            row = {"event": m.event, "capture_time_s": _f(m.time_s), "synced_time_s": _f(st),
                   "onset_s": None if sk else _f(on)}
            if m.keystrokes:
                first = min((strokes[k] for k in m.keystrokes), key=lambda k: k.time_s)
                row["source"] = first.source  # key, key+tip, key+curve or a nail's name
                if first.uncertain_s > 0:
                    row["uncertain_s"] = first.uncertain_s
            if m.missing:
                row["missing_pitches"] = list(m.missing)
            keystroke_rows.append(row)
            if np.isnan(m.time_s):
                problems.append(Problem("sync", "unreachable", f"event {m.event}: no keystroke "
                                        f"found for {list(m.missing)}", clock="audio",
                                        time_s=None if sk else float(on), event=m.event))
        for k in extras:
            s = strokes[k]
            problems.append(Problem("sync", "error", f"extra keystroke of key {s.midi} "
                                    "matches no score event", clock="capture",
                                    time_s=s.time_s, frame=int(s.time_s * capture.rate),
                                    marker=f"KEY_{s.midi}", severity="info"))
        err = np.abs(synced_t - a_ev)
        speed = speed_change(capture, synced, src_frames)
        report = {
            "method": params.method,
            "frames_in": capture.n_frames, "frames_out": synced.n_frames, "rate": capture.rate,
            **detection.counts(),
            "events": len(matches),
            "events_matched": int(np.isfinite(c_ev).sum()),
            "events_missed": int(np.isnan(c_ev).sum()),
            "extra_keystrokes": len(extras),
            "fingertip_presses_unconfirmed": len(unconfirmed),
            "anchors": int(len(c)),
            "max_sync_error_s": _f(np.nanmax(err)) if np.isfinite(err).any() else None,
            "warp_rate_min": speed["rate_min"], "warp_rate_max": speed["rate_max"],
            "max_speed_before_mm_s": speed["before"], "max_speed_after_mm_s": speed["after"],
            "max_speed_change_mm_s": speed["change"],
            "keystrokes": keystroke_rows,
            "solve_s": time.perf_counter() - t0,
        }
        progress(1.0, "done")
        return StageResult({"synced": synced}, report, problems)


def _f(x) -> float | None:
    x = float(x)
    return None if np.isnan(x) else x


def speed_change(before: Capture, after: Capture, src_frames: np.ndarray) -> dict:
    """Marker speeds before and after the warp, the warp's rate range (capture seconds
    per audio second) and the largest speed change the warp introduced."""
    rate = before.rate
    v0 = np.linalg.norm(np.diff(before.positions, axis=0), axis=2) * rate  # F-1 × M
    v1 = np.linalg.norm(np.diff(after.positions, axis=0), axis=2) * rate
    r = np.diff(src_frames)  # source frames per output frame
    ok = np.isfinite(r)
    # the original speed at the source time of each output step
    mid = (src_frames[:-1] + src_frames[1:]) / 2 - before.first_frame
    idx = np.clip(np.floor(np.nan_to_num(mid, nan=-1)).astype(int), 0, len(v0) - 1)
    v0_at = np.where(ok[:, None], v0[idx], np.nan)
    change = np.abs(v1 - v0_at)
    def mx(a):
        return float(np.nanmax(a)) if np.isfinite(a).any() else None
    return {"rate_min": float(np.min(r[ok])) if ok.any() else None,
            "rate_max": mx(r[ok]) if ok.any() else None,
            "before": mx(v0), "after": mx(v1), "change": mx(change)}
