"""Sync benchmark: keystroke detection against the truth and sync accuracy, on the
sample sessions (SPEC §3, issue 8).

For each session (a copy in a temp dir: the repository's sessions are never written):

1. Robustness table. The sync stage runs on three labelled captures —
   * `truth`: the true positions (`truth/labelled.c3d`),
   * `labeller`: the labeller's output on the session's capture (`pianocg label`),
   * `injected`: the labeller's output with faults put straight into the key markers
     over 8 % of the keystrokes each (swapped with the pressing finger's nail, ghost
     jumps of 3–30 mm, drop-outs; `pianocg_plugins.sync.faults`), so robustness is
     measured apart from the labeller's current quality, and `truth+inj`: the same
     faults in the true positions (the fingertips intact: the fallback's own test) —
   with the key-marker check and fingertip fallback (`checked`, the default) and,
   as the baseline in the same process, without them (`unchecked`: samples taken as
   they are, no fingertips). Against `truth/keystrokes.csv`: precision and recall of the
   per-event keystroke times at 10 ms; then, synced to the true onsets, the share of
   events within one capture frame of their onset — `landed`: the keystrokes detected
   again in the synced motion, `true`: the true keystroke times carried through the
   warp (what a viewer sees).
2. The warp schemes: smooth (default) and the paper's frame insert/remove, on the true
   positions and the labeller's output, with the true and the detected onsets.
"""

from __future__ import annotations

import csv
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pianocg_plugins.sync.align import align  # noqa: E402
from pianocg_plugins.sync.faults import Press, inject_key_faults  # noqa: E402
from pianocg_plugins.sync.keystrokes import find_keystrokes  # noqa: E402
from pianocg_plugins.sync.stage import Sync, SyncParams  # noqa: E402
from workbench.io import read_c3d, read_onsets  # noqa: E402
from workbench.session import Session  # noqa: E402
from workbench.stages import Progress, registry  # noqa: E402

TOL_S = 0.010
DETECTORS = {"checked": {}, "unchecked": {"validate_keys": False, "use_fingertips": False}}


def true_presses(path: Path) -> list[Press]:
    out = []
    with open(path / "truth" / "capture_take.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            if r.get("pressed", "1") == "1":
                out.append(Press(int(r["pitch"]), float(r["time_s"]), int(r["finger"])))
    return out


def run_sync(score, capture, onsets, method="smooth", **params):
    return Sync().run({"labelled": capture, "onsets": onsets, "score": score},
                      SyncParams(method=method, **params), Progress())


def scores(res, score, capture, truth_k, onsets) -> dict:
    """Precision / recall of the per-event keystroke times, and within-a-frame shares."""
    rows = res.report["keystrokes"]
    det = np.array([np.nan if r["capture_time_s"] is None else r["capture_time_s"] for r in rows])
    tt = truth_k.times_s
    found = np.isfinite(det)
    correct = found & (np.abs(det - tt) <= TOL_S)
    n_extra = res.report["extra_keystrokes"]
    out = {"precision": correct.sum() / max(1, found.sum() + n_extra),
           "recall": correct.sum() / max(1, np.isfinite(tt).sum()),
           "err_ms": np.abs(det - tt)[found] * 1000}
    # where the true keystrokes land: the warp's own (capture -> synced) pairs, interpolated
    syn = np.array([np.nan if r["synced_time_s"] is None else r["synced_time_s"] for r in rows])
    ok = np.isfinite(det) & np.isfinite(syn)
    c, a = det[ok], syn[ok]
    order = np.argsort(c)
    c, a = c[order], a[order]
    mono = np.r_[True, np.diff(a) > 0] & np.r_[True, np.diff(c) > 0]
    on = np.where(onsets.skipped, np.nan, onsets.times_s)
    c, a = c[mono], a[mono]
    mapped = np.interp(tt, c, a)
    if len(c) >= 2:  # beyond the first / last pair: the end segments' rate
        lo, hi = tt < c[0], tt > c[-1]
        mapped[lo] = a[0] + (tt[lo] - c[0]) * (a[1] - a[0]) / (c[1] - c[0])
        mapped[hi] = a[-1] + (tt[hi] - c[-1]) * (a[-1] - a[-2]) / (c[-1] - c[-2])
    e_true = np.abs(mapped - on) * capture.rate
    # the keystrokes detected again in the synced motion
    again = find_keystrokes(res.outputs["synced"]).strokes
    matches, _ = align(score, again)
    landed = np.array([m.time_s for m in matches])
    e_landed = np.abs(landed - on) * capture.rate
    out["within_true"] = np.mean(np.nan_to_num(e_true, nan=np.inf) <= 1.0)
    out["within_landed"] = np.mean(np.nan_to_num(e_landed, nan=np.inf) <= 1.0)
    out["max_true"] = np.nanmax(e_true) if np.isfinite(e_true).any() else np.nan
    return out


def main() -> int:
    sessions = [p for p in sorted((ROOT / "sample_sessions").iterdir())
                if (p / "truth" / "keystrokes.csv").exists()]
    if not sessions:
        print("no sample session with a capture and truth/keystrokes.csv")
        return 1
    tmp = Path(tempfile.mkdtemp(prefix="pianocg-sync-bench-"))
    try:
        for src in sessions:
            bench_session(src, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


def bench_session(src: Path, tmp: Path) -> None:
    path = tmp / src.name  # never write into the repository's sample sessions
    shutil.copytree(src, path, ignore=shutil.ignore_patterns("out"))
    s = Session(path)
    score = s.load("score")
    truth_k = read_onsets(path / "truth" / "keystrokes.csv")
    truth_o = read_onsets(path / "truth" / "onsets.csv")
    true_cap = read_c3d(path / "truth" / "labelled.c3d")
    print(f"== {path.name}: {len(score.events)} events, capture {true_cap.n_frames} frames "
          f"at {true_cap.rate:g} Hz")
    caps = {"truth": true_cap}
    try:
        registry().get("labeller")
        t0 = time.perf_counter()
        rec = s.run_stage("labeller")
        caps["labeller"] = s.load("labelled")
        print(f"   labeller: {time.perf_counter() - t0:.1f} s ({'cached' if rec.cached else 'ran'})")
    except Exception as exc:  # the benchmark still measures sync on the truth
        print(f"   labeller unavailable: {exc}")
    presses = true_presses(path)
    for label, base in (("injected", caps.get("labeller")), ("truth+inj", true_cap)):
        if base is None:
            continue
        caps[label], faults = inject_key_faults(base, presses, share=0.08, seed=8)
        kinds = {k: sum(1 for f in faults if f["kind"] == k) for k in ("swap", "ghost", "dropout")}
        print(f"   {label}: the {'labeller output' if base is not true_cap else 'true positions'} "
              "with " + ", ".join(f"{v} {k}s" for k, v in kinds.items())
              + " put into the key markers over keystroke onsets")
    print("   capture   detector   precision  recall   within 1 frame (true / landed)  "
          "median err  rejected recovered tips")
    for clabel, cap in caps.items():
        for dlabel, extra in DETECTORS.items():
            try:
                res = run_sync(score, cap, truth_o, **extra)
                sc = scores(res, score, cap, truth_k, truth_o)
            except Exception as exc:
                print(f"   {clabel:9s} {dlabel:9s}  failed: {exc}")
                continue
            rep = res.report
            med = f"{np.median(sc['err_ms']):.2f} ms" if len(sc["err_ms"]) else "-"
            print(f"   {clabel:9s} {dlabel:9s}  {sc['precision'] * 100:7.2f} %  "
                  f"{sc['recall'] * 100:6.2f} %   {sc['within_true'] * 100:6.2f} % / "
                  f"{sc['within_landed'] * 100:6.2f} %  (max {sc['max_true']:.2f})   {med:>8s}  "
                  f"{rep.get('key_samples_rejected', 0):7d} {rep.get('key_samples_recovered', 0):8d} "
                  f"{rep.get('keystrokes_from_fingertips', 0) + rep.get('keystrokes_descent_from_fingertip', 0):4d}")
    onsets = {"true onsets": truth_o}
    try:
        s.run_stage("onset_dp")
        onsets["detected onsets"] = s.load("onsets")
    except Exception as exc:
        print(f"   onset_dp unavailable: {exc}")
    for clabel in ("truth", "labeller"):
        if clabel not in caps:
            continue
        for olabel, ons in onsets.items():
            for method in ("smooth", "paper"):
                t0 = time.perf_counter()
                try:
                    res = run_sync(score, caps[clabel], ons, method)
                    sc = scores(res, score, caps[clabel], truth_k, ons)
                except Exception as exc:
                    print(f"   sync [{clabel}, {olabel}, {method}]: failed: {exc}")
                    continue
                dt = time.perf_counter() - t0
                rep = res.report
                rows = rep["keystrokes"]
                rep_err = max(abs(r["synced_time_s"] - r["onset_s"]) for r in rows
                              if r["synced_time_s"] is not None and r["onset_s"] is not None)
                print(f"   sync [{clabel}, {olabel}, {method:6s}]: within 1 frame of onset "
                      f"{sc['within_true'] * 100:.2f} % true / {sc['within_landed'] * 100:.2f} % landed "
                      f"(report max {rep_err * caps[clabel].rate:.2f} frames); warp rate "
                      f"{rep['warp_rate_min']:.2f}–{rep['warp_rate_max']:.2f}; max speed "
                      f"{rep['max_speed_before_mm_s']:.0f} → {rep['max_speed_after_mm_s']:.0f} mm/s "
                      f"(allowed by tempo {rep['max_speed_before_mm_s'] * rep['warp_rate_max']:.0f}); "
                      f"{dt:.2f} s")


if __name__ == "__main__":
    sys.exit(main())
