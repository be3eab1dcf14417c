"""Whole pieces through `pianocg animate` (issue 16), run by `benchmarks/bone.py --whole`:
the whole Maple Leaf Rag and a five-minute programme (several corpus pieces in a row),
each

* *cold*: numba's cache empty (`NUMBA_CACHE_DIR` a new folder), the kernels compiled in
  the run;
* *after set-up*: `pianocg warmup` (what `make` runs) into a new cache, then the first
  `animate` (the done-when: solve ≤ 0.20 × music time);
* *warm*: `animate` again (≤ 0.10 × music time),

with compile and solve seconds apart, peak memory (the main process and the larger hand
process), and the bone solver's done-when figures on the warm run. Then, in this
process with its kernels warm, the solve seconds per keystroke of the whole Maple Leaf Rag
against its opening (flat: ≤ 1.3×). Every run is a separate process, as a user's is.

    .venv/bin/python benchmarks/bone.py --whole
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

MAPLE = "joplin/maple_leaf_rag"
# the five-minute programme: these corpus pieces played one after the other, GAP_S apart
PROGRAMME = ("mozart/k545/movement1_exposition", "joplin/maple_leaf_rag",
             "schumann_clara/polonaise_op1n1", "schumann_clara/polonaise_op1n2",
             "schumann_clara/polonaise_op1n4")
GAP_S = 2.0
OPENING_EVENTS = 120          # "the opening" of the per-keystroke comparison

# a `pianocg` run with its peak memory (this process and its largest child) on stdout
_RUNNER = """
import json, resource, sys
from workbench.cli import main
rc = main(sys.argv[1:])
me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
print("PEAK " + json.dumps({"rc": rc, "main_mb": me, "child_mb": kids}))
"""


def _fingered(query: str):
    from music21 import corpus

    from workbench.io import read_score

    from bone import fingering_for

    score = read_score(corpus.getWork(query))
    fing, how = fingering_for(score)
    return score, fing, how


def _programme_pig(queries, path: Path) -> tuple[float, str]:
    """The pieces' fingerings one after the other (times shifted, ids and events renumbered)
    written as one PIG file (a PIG file is also a score): returns (its music seconds, how
    it was fingered)."""
    from workbench.io import write_pig
    from workbench.model import Fingering

    notes, t0, ev0, hows = [], 0.0, 0, set()
    for q in queries:
        _, fing, how = _fingered(q)
        hows.add(how)
        first = min(n.onset_s for n in fing.notes)
        for n in fing.notes:
            notes.append(replace(n, id=len(notes), onset_s=n.onset_s - first + t0,
                                 offset_s=n.offset_s - first + t0, event=n.event + ev0))
        t0 = max(n.offset_s for n in notes) + GAP_S
        ev0 = max(n.event for n in notes) + 1
    write_pig(path, Fingering(notes, source=str(path)))
    return t0 - GAP_S, ", ".join(sorted(hows))


def _run(args: list[str], cache: Path) -> tuple[dict, float]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", _RUNNER, *args], env=env, capture_output=True,
                       text=True)
    wall = time.perf_counter() - t
    peak = next((json.loads(line[5:]) for line in r.stdout.splitlines()
                 if line.startswith("PEAK ")), None)
    if r.returncode != 0 or peak is None or peak["rc"] != 0:
        raise RuntimeError(f"pianocg {' '.join(args[:1])} failed: {r.stderr.strip()[-400:]}")
    return peak, wall


def _animate(pig: Path, tmp: Path, cache: Path, tag: str) -> dict:
    rep_path = tmp / f"{tag}.json"
    peak, wall = _run(["animate", str(pig), "--fingering", str(pig), "-o",
                       str(tmp / f"{tag}.bvh"), "--report", str(rep_path)], cache)
    rep = json.loads(rep_path.read_text())
    rep["peak"], rep["wall_s"] = peak, wall
    return rep


def _line(label: str, rep: dict, music: float) -> str:
    p = rep["peak"]
    return (f"  {label:<22} compile {rep['compile_s']:6.2f} s   solve {rep['solve_s']:6.2f} s "
            f"= {rep['solve_s'] / music:.3f} x music   (process wall {rep['wall_s']:.1f} s; "
            f"peak memory main {p['main_mb']:.0f} MB, largest hand process {p['child_mb']:.0f} MB;"
            f" load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; hands' CPU "
            + ", ".join(f"{h} {v.get('keyframes', 0) + v.get('trajectory', 0):.1f} s"
                        for h, v in rep.get("hand_cpu_s", {}).items()) + ")")


def _done_when(rep: dict) -> str:
    rows = [r for r in rep["keystrokes"] if not r.get("unreachable")]
    err = max(r["error_mm"] for r in rows)
    pen = rep["penetration"]["events"]
    lim = rep["joint_limit_violations"]
    sp = rep["speed_within_15pct"]
    bad = [k for k, ok in (("tip <= 2 mm", err <= 2.0), ("0 penetration > 1 mm", pen == 0),
                           ("0 joint-limit violations", lim == 0),
                           (">= 95% speeds", sp >= 0.95)) if not ok]
    return (f"  bone done-when (warm)  tip error max {err:.3f} mm, penetration events > 1 mm "
            f"{pen}, joint-limit violations {lim}, strikes within 15% of speed {sp * 100:.1f} %, "
            f"unreachable {len(rep['keystrokes']) - len(rows)}: "
            + ("all met" if not bad else "NOT met: " + ", ".join(bad)))


def piece(name: str, pig: Path, music: float, how: str, tmp: Path) -> dict:
    """Cold, after set-up and warm runs of one PIG file; prints and returns the reports."""
    print(f"\n== {name} ({how}; {music:.1f} s of music)")
    tmp = tmp / pig.stem               # (each piece its own caches: the cold run is cold)
    tmp.mkdir()
    cold = _animate(pig, tmp, tmp / "cache-cold", "cold")
    print(_line("cold (empty cache)", cold, music))
    setup = tmp / "cache-setup"
    peak, wall = _run(["warmup"], setup)
    print(f"  pianocg warmup         {wall:.1f} s (peak memory {peak['main_mb']:.0f} MB)")
    first = _animate(pig, tmp, setup, "first")
    print(_line("first after set-up", first, music)
          + ("   (target <= 0.20: met)" if first["solve_s"] <= 0.2 * music
             else "   (target <= 0.20: NOT met)"))
    warm = _animate(pig, tmp, setup, "warm")
    print(_line("warm", warm, music)
          + ("   (target <= 0.10: met)" if warm["solve_s"] <= 0.1 * music
             else "   (target <= 0.10: NOT met)"))
    print(f"  keystrokes {len(warm['keystrokes'])}, frames {warm['frames']}")
    print(_done_when(warm))
    return {"cold": cold, "first": first, "warm": warm}


def per_keystroke() -> None:
    """Solve seconds per keystroke: the whole Maple Leaf Rag against its opening, in this
    process (kernels warm: `warm_kernels`), each the fastest of two."""
    from workbench.model import Fingering

    from pianocg_plugins.bone_solver.pipeline import animate
    from pianocg_plugins.bone_solver.warmup import warm_kernels

    warm_kernels()
    score, fing, _ = _fingered(MAPLE)
    head = score.truncated(OPENING_EVENTS)
    hfing = Fingering([n for n in fing.notes if n.event < OPENING_EVENTS], source="opening")
    out = {}
    for label, s, f in (("opening", head, hfing), ("whole", score, fing)):
        best = None
        for _ in range(2):
            a = animate(s, f)
            per = a.solve_s / max(len(a.strikes), 1)
            best = per if best is None else min(best, per)
        out[label] = (best, len(a.strikes), float(a.times[-1]))
    r = out["whole"][0] / out["opening"][0]
    print(f"\n== solve seconds per keystroke, Maple Leaf Rag (warm, fastest of 2)\n"
          f"  opening ({OPENING_EVENTS} events, {out['opening'][1]} keystrokes, "
          f"{out['opening'][2]:.1f} s) {out['opening'][0] * 1000:.2f} ms   whole "
          f"({out['whole'][1]} keystrokes, {out['whole'][2]:.1f} s) {out['whole'][0] * 1000:.2f} ms"
          f"   ratio {r:.2f} (target <= 1.3: {'met' if r <= 1.3 else 'NOT met'})")


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="bone-whole-") as d:
        tmp = Path(d)
        maple = tmp / "maple_leaf.txt"
        music, how = _programme_pig([MAPLE], maple)
        piece("Joplin, Maple Leaf Rag (whole)", maple, music, how, tmp)
        prog = tmp / "programme.txt"
        music, how = _programme_pig(PROGRAMME, prog)
        piece("five-minute programme: " + ", ".join(q.split("/", 1)[1] for q in PROGRAMME),
              prog, music, how, tmp)
    per_keystroke()
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
