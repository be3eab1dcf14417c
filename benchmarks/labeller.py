"""Labeller benchmark: accuracy, swaps, fills and speed against a naive tracker.

Inputs are clean captures made by `labeller_data.py` (hand–arm playing at 240 Hz; a
walking full body at 120 Hz) with faults injected (noise 0.1–0.5 mm, dropout bursts up
to hundreds of frames, finger occlusions, a marker falling off, ghosts, system swaps).
The model is learned (`learn_model`, as `pianocg model-from` does) from a separate take.

Figures printed:
* label accuracy = share of the marker-frames the raw data held whose output position
  is the true point within 2 mm (target ≥ 99.5 %);
* injected system swaps repaired (target: all);
* fill error on gaps of ≤ 100 frames against the clean truth (targets: mean ≤ 5 mm,
  95th percentile ≤ 15 mm) and the share of those frames filled;
* the naive nearest-neighbour tracker (constant-velocity prediction, fixed 15 mm gate,
  each marker takes its nearest point, given the TRUE labels of the first frame) on
  the same inputs, same process: accuracy and frames per second;
* a 5-minute 240 Hz capture of 50 markers: seconds and frames per second (target ≤ 30 s);
* the sample sessions' realistic captures (`labeller_sessions.py`): accuracy of the raw
  and the system capture against the truth, the system's swaps repaired, fill error.

    .venv/bin/python benchmarks/labeller.py [SESSIONS_ROOT]
    .venv/bin/python benchmarks/labeller.py --long     # only the 5-minute speed section
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from labeller_data import full_body_capture, hand_arm_capture, inject_faults  # noqa: E402
import labeller_sessions  # noqa: E402

from workbench.model import Capture  # noqa: E402

from pianocg_plugins.labeller.evaluate import interior_gap_errors  # noqa: E402
from pianocg_plugins.labeller.learn import learn_model  # noqa: E402
from pianocg_plugins.labeller.pipeline import label_capture  # noqa: E402
from pianocg_plugins.labeller.track import compact_points  # noqa: E402


def naive_track(raw: Capture, names: list[str], first: np.ndarray, gate: float = 15.0) -> np.ndarray:
    """Nearest-neighbour tracker: returns frames × markers × 3 (NaN unlabelled).
    `first` is the true markers × 3 of frame 0 (an oracle start, generous to it)."""
    F = raw.n_frames
    M = len(names)
    out = np.full((F, M, 3), np.nan)
    out[0] = first
    x1 = first.copy()
    x2 = first.copy()
    pos = raw.positions
    for f in range(1, F):
        P = pos[f]
        P = P[~np.isnan(P[:, 0])]
        if len(P) == 0:
            continue
        known = ~np.isnan(x1[:, 0])
        v = np.where(np.isnan(x2), 0.0, x1 - x2)
        pred = x1 + v
        d = np.linalg.norm(pred[:, None] - P[None], axis=2)
        d[~known] = np.inf
        j = np.argmin(d, axis=1)
        ok = d[np.arange(M), j] < gate
        out[f, ok] = P[j[ok]]
        x2 = np.where(ok[:, None], x1, x1)
        x1 = np.where(ok[:, None], P[j], x1)
        x2[~ok] = x1[~ok]
    return out


def score(out: np.ndarray, out_names: list[str], clean: Capture, fx, filled=None) -> dict:
    ti = np.array([clean.names.index(n) for n in out_names])
    held = fx.held[:, ti]
    err = np.linalg.norm(out - fx.measured[:, ti], axis=2)
    ok = (err <= 2.0) & held
    res = {"accuracy": ok.sum() / held.sum()}
    if filled is not None:
        fe = np.linalg.norm(out - clean.positions[:, ti], axis=2)
        ge = interior_gap_errors(fe, held)
        fin = np.isfinite(ge)
        res.update(fill_mean=float(np.mean(ge[fin])) if fin.any() else float("nan"),
                   fill_p95=float(np.quantile(ge[fin], 0.95)) if fin.any() else float("nan"),
                   fill_share=float(fin.mean()) if len(ge) else float("nan"),
                   wrong=int((held & ~ok & ~np.isnan(out).any(axis=2)).sum()))
    return res


def swaps_repaired(out: Capture, clean: Capture, fx) -> tuple[int, int]:
    good = 0
    for a, b, s, e in fx.swaps:
        ok = True
        for name in (a, b):
            j = clean.names.index(name)
            seen = fx.held[s:e + 1, j]
            err = np.linalg.norm(out.marker(name)[s:e + 1] - fx.measured[s:e + 1, j], axis=1)
            ok &= bool((err[seen] <= 2.0).all())
        good += ok
    return good, len(fx.swaps)


def run_case(label: str, clean: Capture, model, seed: int) -> dict:
    fx = inject_faults(clean, seed=seed)
    held = fx.held.mean()
    t = time.perf_counter()
    res = label_capture(fx.raw, model)
    t_ours = time.perf_counter() - t
    s = score(res.capture.positions, res.capture.names, clean, fx, res.capture.filled)
    t = time.perf_counter()
    sysres = label_capture(fx.system, model)
    t_sys = time.perf_counter() - t
    ssys = score(sysres.capture.positions, sysres.capture.names, clean, fx, sysres.capture.filled)
    rep, tot = swaps_repaired(sysres.capture, clean, fx)
    ti = [clean.names.index(n) for n in model.names]
    t = time.perf_counter()
    nv = naive_track(fx.raw, model.names, fx.measured[0, ti])
    t_naive = time.perf_counter() - t
    sn = score(nv, model.names, clean, fx)
    F = clean.n_frames
    print(f"{label}: {F} frames × {clean.n_markers} markers at {clean.rate:.0f} Hz; raw held "
          f"{held * 100:.1f}% of marker-frames, ghosts {fx.ghost_share * 100:.1f}% of points, "
          f"{len(fx.swaps)} system swaps, fell off {fx.fell_off[0] if fx.fell_off else '-'}")
    print(f"  ours  raw   : accuracy {s['accuracy'] * 100:7.3f}%  wrong labels {s['wrong']:5d}  "
          f"fill ≤100 f: mean {s['fill_mean']:.2f} mm, p95 {s['fill_p95']:.2f} mm, filled "
          f"{s['fill_share'] * 100:.1f}%   {F / t_ours:7.0f} frames/s")
    print(f"  ours  system: accuracy {ssys['accuracy'] * 100:7.3f}%  swaps repaired {rep}/{tot}  "
          f"fill mean {ssys['fill_mean']:.2f} mm, p95 {ssys['fill_p95']:.2f} mm   {F / t_sys:7.0f} frames/s")
    print(f"  naive raw   : accuracy {sn['accuracy'] * 100:7.3f}%  (oracle first frame)            "
          f"{F / t_naive:7.0f} frames/s")
    return {"acc": s["accuracy"], "naive": sn["accuracy"], "fps": F / t_ours, "fps_naive": F / t_naive}


def main() -> None:
    t0 = time.perf_counter()
    warm = hand_arm_capture(2.0, seed=99)
    train = hand_arm_capture(30.0, seed=11)
    ms = learn_model(Capture(inject_faults(train, seed=12, dropout=0.3, ghosts=0, swaps=0,
                                           fall_off=False).measured, train.names, train.rate))
    label_capture(inject_faults(warm, seed=98).raw, ms)   # numba compile, not timed
    print(f"model (learned from a 30 s take): {len(ms.markers)} markers, {len(ms.links)} links, "
          f"{len(ms.clusters)} clusters")
    args = [a for a in sys.argv[1:] if a != "--long"]
    if "--long" in sys.argv[1:]:
        long_section(ms, runs=3)
        print(f"benchmark wall time {time.perf_counter() - t0:.0f} s")
        return
    rows = []
    for i, (seed, tempo, leaps) in enumerate([(5, 4.0, 0.4), (7, 7.0, 0.8), (9, 5.0, 1.2)]):
        clean = hand_arm_capture(60.0, seed=seed, tempo=tempo, leaps_per_s=leaps)
        rows.append(run_case(f"hand-arm take {i + 1} (tempo {tempo}/s, leaps {leaps}/s)", clean, ms, seed + 100))
    btrain = full_body_capture(30.0, seed=11)
    bms = learn_model(Capture(inject_faults(btrain, seed=12, dropout=0.3, ghosts=0, swaps=0,
                                            fall_off=False).measured, btrain.names, btrain.rate))
    body = full_body_capture(60.0, seed=5)
    rows.append(run_case("full body (another marker set)", body, bms, 105))
    acc = np.array([r["acc"] for r in rows[:3]])
    print(f"hand-arm accuracy over takes: min {acc.min() * 100:.3f}%  (target ≥ 99.5%)")
    long_section(ms)
    labeller_sessions.main(root=Path(args[0]) if args else None)
    print(f"benchmark wall time {time.perf_counter() - t0:.0f} s")


def long_capture(ms):
    """The 5-minute 240 Hz 50-marker case: (clean capture, its model, injected faults):
    both hands and wrists, no upper arms."""
    long = hand_arm_capture(300.0, seed=13)
    keep = [n for n in long.names if not n.endswith(("SHOULDER", "ELBOW", "_FOREARM"))]
    long = long.select(keep)
    lms = ms.__class__([m for m in ms.markers if m.name in keep],
                       [l for l in ms.links if l.a in keep and l.b in keep],
                       {k: v for k, v in ms.reference.items() if k in keep},
                       [[n for n in c if n in keep] for c in ms.clusters], ms.max_speed_mm_s)
    fx = inject_faults(long, seed=14)
    return long, lms, fx


def long_section(ms, runs: int = 2) -> None:
    long, lms, fx = long_capture(ms)
    ti = [long.names.index(n) for n in lms.names]
    # both `runs` times, interleaved, the better time of each (the machine is shared:
    # one run of either can be slowed by other work)
    t_long = t_nv = np.inf
    for _ in range(runs):
        t = time.perf_counter()
        nv = naive_track(fx.raw, lms.names, fx.measured[0, ti])
        t_nv = min(t_nv, time.perf_counter() - t)
        t = time.perf_counter()
        res = label_capture(fx.raw, lms)
        t_long = min(t_long, time.perf_counter() - t)
    s = score(res.capture.positions, res.capture.names, long, fx, res.capture.filled)
    sn = score(nv, lms.names, long, fx)
    rep = res.report
    print(f"5-minute capture: {long.n_frames} frames × {long.n_markers} markers at 240 Hz: labelled in "
          f"{t_long:.1f} s = {long.n_frames / t_long:.0f} frames/s (target ≤ 30 s), accuracy "
          f"{s['accuracy'] * 100:.3f}%; track {rep['track_s']:.1f} s, segments {rep['relabel_s']:.1f} s, "
          f"swaps + fill {rep['solve_s'] - rep['track_s'] - rep['relabel_s']:.1f} s")
    print(f"  naive on the same: {t_nv:.1f} s = {long.n_frames / t_nv:.0f} frames/s, accuracy "
          f"{sn['accuracy'] * 100:.3f}%; speed ratio ours/naive = {t_nv / t_long:.2f}× as fast "
          f"(target ≥ 1; best of {runs} runs each)")


if __name__ == "__main__":
    main()
