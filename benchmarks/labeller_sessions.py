"""Labeller on the sample sessions' realistic captures (`sample_sessions/*`).

Each session holds what a studio's optical system exports — `capture_raw.c3d`
(unlabelled slots), `capture_system.c3d` (labelled by the system, with its swaps and
gaps) and the calibration's marker-set model `model.toml` — and the truth
(`truth/labelled.c3d`: true positions; `truth/raw_map.npz`: per raw frame and slot the
true marker, -1 for a ghost; `truth/capture_faults.json`: the faults the capture
simulator injected, swaps among them).

For each session and each model — the session's `model.toml`, and a model learned by
`model-from` from the session's own system-labelled capture (what a user without a
calibration model would do) — it prints:

* label accuracy of the raw and the system capture: share of the marker-frames the raw
  data held whose output is that marker's raw point within 2 mm (target ≥ 99.5 %);
* the system's swaps repaired (both markers right over the swap's frames);
* fill error on gaps of ≤ 100 frames against the true positions (mean ≤ 5 mm, p95 ≤ 15);
* frames per second.

    .venv/bin/python benchmarks/labeller_sessions.py [--root DIR] [--breakdown] [SESSION ...]

`--root DIR` reads the sessions from DIR (e.g. sessions made by
`tools/make_sample_sessions.py --out DIR`) instead of `sample_sessions/`;
`--breakdown` prints the errors by marker kind (key, fingertip, PIP, MCP, hand, wrist,
arm) and cause (wrong identity: another marker's point / a swap, where that marker took
ours too / a ghost taken / missing or filled while the raw data held the point).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from workbench.io import read_c3d, read_markerset
from workbench.model import Capture

from pianocg_plugins.labeller.evaluate import interior_gap_errors
from pianocg_plugins.labeller.learn import learn_model
from pianocg_plugins.labeller.pipeline import label_capture

ROOT = Path(__file__).resolve().parents[1]
SESSIONS = ("k545", "maple_leaf")


def load(name: str, root: Path | None = None) -> dict | None:
    d = (root or ROOT / "sample_sessions") / name
    need = [d / "capture_raw.c3d", d / "capture_system.c3d", d / "model.toml",
            d / "truth" / "labelled.c3d", d / "truth" / "raw_map.npz"]
    if not all(p.exists() for p in need):
        return None
    z = np.load(d / "truth" / "raw_map.npz")
    faults = json.loads((d / "truth" / "capture_faults.json").read_text()) \
        if (d / "truth" / "capture_faults.json").exists() else {"faults": []}
    return {"name": name, "raw": read_c3d(need[0]), "system": read_c3d(need[1]),
            "model": read_markerset(need[2]), "truth": read_c3d(need[3]),
            "raw_map": z["raw_map"].astype(np.int64), "map_names": [str(n) for n in z["names"]],
            "swaps": [f for f in faults["faults"] if f.get("kind") == "swap"]}


def measured_points(s: dict) -> np.ndarray:
    """frames × truth markers × 3: each marker's point in the raw data (NaN if not held)."""
    raw, rm = s["raw"], s["raw_map"]
    truth_names = s["truth"].names
    col = np.array([truth_names.index(n) for n in s["map_names"]])
    F, S = rm.shape
    out = np.full((F, len(truth_names), 3), np.nan)
    f, sl = np.nonzero(rm >= 0)
    out[f, col[rm[f, sl]]] = raw.positions[f, sl]
    return out


def score(out: Capture, s: dict, meas: np.ndarray) -> dict:
    tn = s["truth"].names
    ti = np.array([tn.index(n) for n in out.names])
    held = ~np.isnan(meas[:, ti]).any(axis=2)
    err = np.linalg.norm(out.positions - meas[:, ti], axis=2)
    ok = (err <= 2.0) & held
    fe = np.linalg.norm(out.positions - s["truth"].positions[:, ti], axis=2)
    ge = interior_gap_errors(fe, held)
    fin = np.isfinite(ge)
    wrong = held & ~ok & ~np.isnan(out.positions).any(axis=2)
    return {"accuracy": float(ok.sum() / max(held.sum(), 1)), "wrong": int(wrong.sum()),
            "missed": int((held & np.isnan(out.positions).any(axis=2)).sum()),
            "fill_mean": float(ge[fin].mean()) if fin.any() else float("nan"),
            "fill_p95": float(np.quantile(ge[fin], 0.95)) if fin.any() else float("nan"),
            "fill_share": float(fin.mean()) if len(ge) else float("nan")}


def swaps_repaired(out: Capture, s: dict, meas: np.ndarray) -> tuple[int, int]:
    tn = s["truth"].names
    good = 0
    for sw in s["swaps"]:
        a, b, f0, f1 = sw["a"], sw["b"], int(sw["start"]), int(sw["end"])
        ok = True
        for n in (a, b):
            j = tn.index(n)
            seen = ~np.isnan(meas[f0:f1 + 1, j]).any(axis=1)
            e = np.linalg.norm(out.marker(n)[f0:f1 + 1] - meas[f0:f1 + 1, j], axis=1)
            ok &= bool((e[seen] <= 2.0).all())
        good += ok
    return good, len(s["swaps"])


KINDS = ("key", "fingertip", "PIP", "MCP", "hand", "wrist", "arm")
CAUSES = ("wrong id", "swapped", "ghost", "missing", "filled")


def kind_of(name: str) -> str:
    u = name.upper()
    if u.startswith("KEY_"):
        return "key"
    if u.endswith("_NAIL"):
        return "fingertip"
    if u.endswith(("_PIP", "_DIP", "_IP")):
        return "PIP"
    if u.endswith(("_MCP", "_CMC")):
        return "MCP"
    if "_HAND_" in u:
        return "hand"
    if "_WRIST_" in u:
        return "wrist"
    return "arm"


def breakdown(out: Capture, s: dict, meas: np.ndarray) -> dict:
    """Counts of wrong marker-frames (held, output not within 2 mm) by kind and cause."""
    tn = s["truth"].names
    ti = np.array([tn.index(n) for n in out.names])
    M = len(ti)
    m_meas = meas[:, ti]
    held = ~np.isnan(m_meas).any(axis=2)
    err = np.linalg.norm(out.positions - m_meas, axis=2)
    bad = held & ~(err <= 2.0)
    table = {k: dict.fromkeys(CAUSES, 0) for k in KINDS}
    kinds = [kind_of(n) for n in out.names]
    filled = out.filled if out.filled is not None else np.zeros(bad.shape, bool)
    for f, m in zip(*np.nonzero(bad)):
        p = out.positions[f, m]
        if np.isnan(p).any():
            c = "missing"
        elif filled[f, m]:
            c = "filled"
        else:
            d = np.linalg.norm(m_meas[f] - p, axis=1)
            j = int(np.nanargmin(np.where(np.isnan(d), np.inf, d)))
            if d[j] < 0.5:
                c = "swapped" if np.linalg.norm(out.positions[f, j] - m_meas[f, m]) < 0.5 else "wrong id"
            else:
                c = "ghost"
        table[kinds[m]][c] += 1
    per = {k: int(held[:, [i for i in range(M) if kinds[i] == k]].sum()) for k in KINDS}
    return {"table": table, "held": per}


def print_breakdown(b: dict, indent: str = "      ") -> None:
    print(indent + f"{'kind':10s} {'held':>7s} " + " ".join(f"{c:>9s}" for c in CAUSES) + "   error %")
    for k in KINDS:
        row = b["table"][k]
        tot = sum(row.values())
        if b["held"][k] == 0:
            continue
        print(indent + f"{k:10s} {b['held'][k]:7d} " + " ".join(f"{row[c]:9d}" for c in CAUSES)
              + f"   {100.0 * tot / max(b['held'][k], 1):6.2f}")


def run_session(s: dict, show_breakdown: bool = False) -> list[dict]:
    meas = measured_points(s)
    raw = s["raw"]
    held = (~np.isnan(meas).any(axis=2)).mean()
    print(f"session {s['name']}: {raw.n_frames} frames at {raw.rate:.0f} Hz, {len(s['truth'].names)} markers "
          f"({len(s['model'].key_markers)} on keys), raw slots {raw.n_markers}, held {held * 100:.1f}% of "
          f"marker-frames, {len(s['swaps'])} system swaps")
    models = [("session model.toml", s["model"])]
    t = time.perf_counter()
    learned = learn_model(s["system"], name="from system capture")
    models.append((f"model-from system capture ({time.perf_counter() - t:.1f} s)", learned))
    rows = []
    for label, ms in models:
        print(f"  model {label}: {len(ms.names)} markers, {len(ms.links)} links, {len(ms.clusters)} clusters")
        t = time.perf_counter()
        r = label_capture(raw, ms)
        t_raw = time.perf_counter() - t
        sr = score(r.capture, s, meas)
        t = time.perf_counter()
        y = label_capture(s["system"], ms)
        t_sys = time.perf_counter() - t
        sy = score(y.capture, s, meas)
        rep, tot = swaps_repaired(y.capture, s, meas)
        print(f"    raw   : accuracy {sr['accuracy'] * 100:7.3f}%  wrong {sr['wrong']:5d}  missed {sr['missed']:5d}  "
              f"fill ≤100 f: mean {sr['fill_mean']:.2f} mm, p95 {sr['fill_p95']:.2f} mm, filled "
              f"{sr['fill_share'] * 100:.1f}%   {raw.n_frames / t_raw:6.0f} frames/s")
        print(f"    system: accuracy {sy['accuracy'] * 100:7.3f}%  wrong {sy['wrong']:5d}  missed {sy['missed']:5d}  "
              f"swaps repaired {rep}/{tot}  fill mean {sy['fill_mean']:.2f} mm, p95 {sy['fill_p95']:.2f} mm   "
              f"{raw.n_frames / t_sys:6.0f} frames/s")
        if show_breakdown:
            print("      raw capture, errors by kind and cause:")
            print_breakdown(breakdown(r.capture, s, meas))
            print("      system capture:")
            print_breakdown(breakdown(y.capture, s, meas))
        rows.append({"session": s["name"], "model": label, "raw": sr["accuracy"], "system": sy["accuracy"]})
    return rows


def main(names: list[str] | None = None, root: Path | None = None,
         show_breakdown: bool = False) -> list[dict]:
    rows = []
    for n in names or SESSIONS:
        s = load(n, root)
        if s is None:
            print(f"session {n}: no capture files yet ({(root or ROOT / 'sample_sessions') / n}/capture_raw.c3d …), "
                  "skipped")
            continue
        rows += run_session(s, show_breakdown)
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sessions", nargs="*")
    ap.add_argument("--root", type=Path, default=None)
    ap.add_argument("--breakdown", action="store_true")
    a = ap.parse_args()
    main(a.sessions or None, a.root, a.breakdown)
