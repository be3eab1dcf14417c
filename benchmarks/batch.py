"""Batch benchmark (issue 19): `pianocg batch` on a 2-worker LocalCluster against a
sequential loop of `pianocg run`, in the same run, on the same sessions.

Eight session copies (the bundled sample sessions, 4 × k545 and 4 × maple_leaf, in a
temp dir: the repository's sessions are never written) go through labeller → onset_dp →
sync twice, each time from nothing:

1. `sequential`: `pianocg run COPY --stage labeller --stage onset_dp --stage sync`, one
   copy after the other (the loop a user writes today) — half of the copies before the
   batch and half after it, so a drifting machine load weighs on both sides;
2. `batch`: one `pianocg batch COPIES... --workers 2` over a second set of copies;
3. `resumed`: the same `pianocg batch` again — every stage served from its record.

Both runs are whole commands (interpreter start, imports, numba cache loads included).
Printed: each wall time, the speed-up sequential / batch (target ≥ 1.7× on 2 workers),
the resumed run's time (target ≤ 5 s), whether every batch output is byte-identical to
the sequential run's, the CPU seconds each used and the share of the machine that was,
and the load average around the runs (the machine may be shared with other work).

Usage: `python benchmarks/batch.py [--copies N] [--workers N]`
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PIANOCG = Path(sys.executable).with_name("pianocg")
STAGES = ["labeller", "onset_dp", "sync"]
OUTPUTS = ["out/labelled.c3d", "out/onsets.csv", "out/synced.c3d"]
SAMPLES = ["k545", "maple_leaf"]


def copies(dest: Path, n: int) -> list[Path]:
    """`n` copies of the sample sessions, alternating k545 and maple_leaf, inputs only."""
    out = []
    for i in range(n):
        src = ROOT / "sample_sessions" / SAMPLES[i % len(SAMPLES)]
        d = dest / f"{src.name}_{i // len(SAMPLES)}"
        shutil.copytree(src, d, ignore=shutil.ignore_patterns("out"))
        out.append(d)
    return out


def children_cpu() -> float:
    """CPU seconds (user + system) of every finished child process so far, their own
    children included (a batch's worker processes are reaped by it)."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def stage_args() -> list[str]:
    return [a for s in STAGES for a in ("--stage", s)]


def timed(cmd: list[str]) -> tuple[float, str]:
    """Wall seconds of a command, and the last line it wrote to stderr."""
    t0 = time.perf_counter()
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    took = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"{' '.join(map(str, cmd[:3]))} … failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    lines = proc.stderr.strip().splitlines()
    return took, lines[-1] if lines else ""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="pianocg-batch-bench-") as tmp:
        seq_roots = copies(Path(tmp) / "sequential", args.copies)
        batch_roots = copies(Path(tmp) / "batch", args.copies)
        loads = [os.getloadavg()[0]]
        half = len(seq_roots) // 2
        per, cpu = [], {}
        # half the sequential loop before the batch and half after: a machine whose load
        # drifts over the run weighs on both sides alike
        c0 = children_cpu()
        for r in seq_roots[:half]:
            per.append(timed([PIANOCG, "run", r, *stage_args()])[0])
        cpu["sequential"] = children_cpu() - c0
        loads.append(os.getloadavg()[0])
        summary = Path(tmp) / "summary.csv"
        c0 = children_cpu()
        bat, bat_line = timed([PIANOCG, "batch", *batch_roots, *stage_args(), "--workers", args.workers,
                               "--summary", summary])
        cpu["batch"] = children_cpu() - c0
        loads.append(os.getloadavg()[0])
        c0 = children_cpu()
        for r in seq_roots[half:]:
            per.append(timed([PIANOCG, "run", r, *stage_args()])[0])
        cpu["sequential"] += children_cpu() - c0
        loads.append(os.getloadavg()[0])
        seq = sum(per)
        resumed, resumed_line = timed([PIANOCG, "batch", *batch_roots, *stage_args(),
                                       "--workers", args.workers])
        same = all((a / rel).read_bytes() == (b / rel).read_bytes()
                   for a, b in zip(seq_roots, batch_roots) for rel in OUTPUTS)
        print(f"sessions: {args.copies} copies ({', '.join(SAMPLES)}), stages: {' → '.join(STAGES)}, "
              f"cores: {len(os.sched_getaffinity(0))}")
        print(f"{'run':<28} {'wall s':>8}")
        print(f"{'sequential pianocg run':<28} {seq:8.1f}   (per session {min(per):.1f}–{max(per):.1f} s; "
              f"CPU {cpu['sequential']:.0f} s)")
        print(f"{'batch, ' + str(args.workers) + ' workers':<28} {bat:8.1f}   (CPU {cpu['batch']:.0f} s)")
        print(f"{'batch resumed':<28} {resumed:8.1f}")
        print(f"batch: {bat_line}")
        print(f"resumed: {resumed_line}")
        print(f"speed-up sequential / batch: {seq / bat:.2f}× (target ≥ 1.7×)")
        print(f"resumed run: {resumed:.1f} s (target ≤ 5 s)")
        print(f"batch outputs byte-identical to the sequential run's: {'yes' if same else 'NO'}")
        print("load average (1 min) at start / after sequential half 1 / after batch / after half 2: "
              + " / ".join(f"{v:.1f}" for v in loads))
        print(f"CPU share we got (CPU s / wall s): sequential {cpu['sequential'] / seq:.2f}, "
              f"batch {cpu['batch'] / bat:.2f} (of {len(os.sched_getaffinity(0))} cores)")
        print(summary.read_text().rstrip())
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
