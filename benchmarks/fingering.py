"""Fingering benchmark: accuracy against human fingerings on a tuning set and a held-out
test set, against pianoplayer, speed, the paper's tempo/loudness claim, and the hard rules.

Inputs are the MusicXML files of `benchmarks/data/fingering/` (no fingering marks; made
by `fingering_refs.py`), references the `NAME.ref*.txt` PIG files beside them, and
`manifest.toml` says which pieces are *tuning* (weights may be chosen looking at them)
and which are held-out *test*. pianoplayer (PyPI, the `bench` extra) is run on the same
MusicXML files, so it sees correct key positions. Notes are matched by (hand, score
position, pitch), so a score's tempo does not matter.

"ours" is the built-in learned model (the default of `pianocg fingering`); "hand%" the
hand-set ergonomic model it replaced. At the end, `fingering_corpus.py` measures both on
the public-domain fingered editions, cross-validated.

Figures: per piece the match rate against the first reference (ours, pianoplayer), and
where a piece has several references the four measures of Nakamura et al. (2020); per set
the pooled match rate over all reference notes and the mean of per-piece M_gen.

Run: `.venv/bin/python benchmarks/fingering.py [--skip-pianoplayer] [--only NAME]
[--set tuning|test] [--pp-cache DIR] [--pp-cached-only]` (`--pp-cache` reuses pianoplayer outputs of an
earlier run for the accuracy table; the speed comparison always runs it afresh).
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from collections import defaultdict
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE / "data" / "fingering"
ROOT = HERE.parent
BIN = Path(sys.executable).parent
Q_S = 0.6  # seconds per quarter note of the reference files (fingering_refs.TEMPO = 100)
SOLVE_CPU_S = 0.05  # issue 21: the median solve of ~500 notes (CPU: the machine is shared)


def manifest() -> dict:
    return tomllib.loads((DATA / "manifest.toml").read_text(encoding="utf-8"))["piece"]


def key_of(hand: int, onset_s: float, pitch: int) -> tuple:
    return hand, int(round(onset_s * 1000)), pitch


def ref_notes(path: Path):
    from workbench.io import read_pig

    return [(n.channel, n.onset_s, n.pitch, n.finger or 0) for n in read_pig(path).notes]


def score_notes(score, fingers=None):
    """(hand, position time, pitch, signed finger) per note of a score in reader order;
    fingers from `fingers` (our output, same order) or the score's marks (pianoplayer)."""
    notes = sorted(score.notes, key=lambda n: n.id)
    p0 = min(n.position for n in notes)
    out = []
    for i, n in enumerate(notes):
        if fingers is not None:
            f = int(fingers[i])
        else:
            f = n.finger or 0
            f = -f if n.hand == 1 else f
        out.append((n.hand, (n.position - p0) * Q_S, n.pitch, f))
    return out


def align(est_notes, ref) -> tuple[np.ndarray, np.ndarray]:
    """Estimated finger per reference note (99 where the estimate has no such note)."""
    e = defaultdict(list)
    for hand, onset, pitch, f in est_notes:
        e[key_of(hand, onset, pitch)].append(f)
    est, hands = [], []
    for hand, onset, pitch, _ in ref:
        got = e.get(key_of(hand, onset, pitch))
        est.append(got.pop(0) if got else 99)
        hands.append(hand)
    return np.array(est), np.array(hands)


def run_pianoplayer(src: Path, out: Path) -> tuple[float, bool]:
    t0 = time.perf_counter()
    r = subprocess.run([str(BIN / "pianoplayer"), str(src), "-o", str(out), "--quiet"],
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    return time.perf_counter() - t0, r.returncode == 0 and out.exists()


def pianoplayer_output(src: Path, tmp: Path, cache: Path | None,
                       cached_only: bool = False) -> tuple[Path | None, float]:
    digest = hashlib.sha1(src.read_bytes()).hexdigest()[:12]
    if cache is not None:
        hit = cache / f"{src.stem}.{digest}.pp.xml"
        if hit.exists():
            return hit, float("nan")
    if cached_only:
        return None, float("nan")
    out = tmp / f"{src.stem}.pp.xml"
    pp_s, ok = run_pianoplayer(src, out)
    if not ok:
        return None, pp_s
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        shutil.copy(out, cache / f"{src.stem}.{digest}.pp.xml")
    return out, pp_s


class Tally:
    """Pooled counts and per-piece measures of one program on one set."""

    def __init__(self):
        self.hit = 0
        self.n = 0
        self.gen: list[float] = []
        self.multi: list[dict] = []

    def add(self, est, refs, hands, measures) -> None:
        m = refs[0] != 0
        self.hit += int((est[m] == refs[0][m]).sum())
        self.n += int(m.sum())
        self.gen.append(measures["M_gen"])
        if len(refs) > 1:
            self.multi.append(measures)

    @property
    def rate(self) -> float:
        return self.hit / max(self.n, 1)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-pianoplayer", action="store_true")
    ap.add_argument("--only", default="")
    ap.add_argument("--set", choices=("tuning", "test", "all"), default="all")
    ap.add_argument("--pp-cache", default="")
    ap.add_argument("--pp-cached-only", action="store_true",
                    help="score pianoplayer only where --pp-cache holds its output (it takes "
                         "~10 s of CPU per piece), and leave out the speed comparison's run")
    args = ap.parse_args()
    from workbench.io import read_score
    from pianocg_plugins.fingering.check import violations
    from pianocg_plugins.fingering.metrics import match_rate, nakamura_measures
    from pianocg_plugins.fingering.learned import builtin_model
    from pianocg_plugins.fingering.solver import FingeringSolver

    learned = builtin_model()
    man = manifest()
    cache = Path(args.pp_cache) if args.pp_cache else None
    tmp = Path(tempfile.mkdtemp(prefix="fingering_bench_"))
    tallies = {(s, p): Tally() for s in ("tuning", "test") for p in ("ours", "pp")}
    print(f"{'piece':28s} {'set':6s} {'notes':>5s} {'refd':>5s} {'refs':>4s} {'ours%':>6s} "
          f"{'hand%':>6s} {'pp%':>6s} {'solve_ms':>8s} {'pp_s':>7s} {'viol':>4s}")
    for name in sorted(man):
        info = man[name]
        if args.only not in name or args.set not in ("all", info["set"]):
            continue
        src = DATA / f"{name}.musicxml"
        refs_notes = [ref_notes(DATA / r) for r in info["refs"]]
        ref = refs_notes[0]
        refs = np.array([[f for *_, f in r] for r in refs_notes])
        score = read_score(src)
        solver = FingeringSolver(score, learned=learned)
        times = []
        for _ in range(3):
            res = solver.solve()
            times.append(res.solve_s)
        est, hands = align(score_notes(score, res.fingering.fingers()), ref)
        viol = len(violations(res.fingering, solver.model))
        meas = nakamura_measures(est, refs, hands)
        hest, _ = align(score_notes(score, FingeringSolver(score).solve().fingering.fingers()), ref)
        tallies[(info["set"], "ours")].add(est, refs, hands, meas)
        pp, pp_s = float("nan"), float("nan")
        if not args.skip_pianoplayer:
            out, pp_s = pianoplayer_output(src, tmp, cache, args.pp_cached_only)
            if out is not None:
                pest, _ = align(score_notes(read_score(out)), ref)
                pp = match_rate(pest, refs[0])
                tallies[(info["set"], "pp")].add(pest, refs, hands,
                                                 nakamura_measures(pest, refs, hands))
        print(f"{name:28s} {info['set']:6s} {len(res.fingering):5d} {int((refs[0] != 0).sum()):5d} "
              f"{len(refs):4d} {100 * match_rate(est, refs[0]):6.1f} "
              f"{100 * match_rate(hest, refs[0]):6.1f} {100 * pp:6.1f} "
              f"{1000 * statistics.median(times):8.2f} {pp_s:7.2f} {viol:4d}", flush=True)

    for s in ("tuning", "test"):
        o, p = tallies[(s, "ours")], tallies[(s, "pp")]
        if not o.n:
            continue
        label = "TUNING set (weights chosen on it)" if s == "tuning" else \
            "TEST set (held out: never looked at while tuning this pass)"
        print(f"\n{label}: {len(o.gen)} pieces")
        line = f"  all reference notes (first reference): ours {100 * o.rate:.1f}% ({o.hit}/{o.n})"
        if p.n:
            line += (f", pianoplayer {100 * p.rate:.1f}% ({p.hit}/{p.n}); "
                     f"difference {100 * (o.rate - p.rate):+.1f} points")
        print(line)
        line = f"  mean of per-piece M_gen: ours {100 * np.nanmean(o.gen):.1f}%"
        if p.n:
            line += f", pianoplayer {100 * np.nanmean(p.gen):.1f}%"
        print(line)
        if o.multi:
            for who, t in (("ours", o), ("pianoplayer", p)):
                if not t.multi:
                    continue
                ms = {k: 100 * np.mean([m[k] for m in t.multi])
                      for k in ("M_gen", "M_high", "M_soft", "M_rec")}
                print(f"  pieces with several references ({len(t.multi)}), {who}: " +
                      ", ".join(f"{k} {v:.1f}%" for k, v in ms.items()))

    if not args.only and args.set == "all":
        speed(tmp, read_score, FingeringSolver, args.skip_pianoplayer or args.pp_cached_only)
        tempo_claim()
        import fingering_corpus

        corpus_args = ["--skip-pianoplayer"] if args.skip_pianoplayer else []
        if args.pp_cache:
            corpus_args += ["--pp-cache", args.pp_cache]
        if args.pp_cached_only:
            corpus_args += ["--pp-cached-only"]
        fingering_corpus.main(corpus_args)
    return 0


def speed(tmp: Path, read_score, FingeringSolver, skip_pp: bool) -> None:
    from pianocg_plugins.fingering.learned import builtin_model

    rows = []
    for name in ("hanon_01", "schumann_polonaise_op1n2", "schumann_polonaise_op1n3"):
        src = DATA / f"{name}.musicxml"
        score = read_score(src)
        solver = FingeringSolver(score, learned=builtin_model())
        ts, cpu = [], []
        for _ in range(9):
            c0 = time.process_time()
            ts.append(solver.solve().solve_s)
            cpu.append(time.process_time() - c0)
        rows.append((src, len(score.notes), ts))
        print(f"\nspeed: {src.name}, {len(score.notes)} notes: median solve "
              f"{1000 * statistics.median(ts):.1f} ms (min {1000 * min(ts):.1f}, "
              f"max {1000 * max(ts):.1f}); CPU median {1000 * statistics.median(cpu):.1f} ms"
              + (f" (≤ 50 for ~500 notes: {statistics.median(cpu) <= SOLVE_CPU_S})"
                 if abs(len(score.notes) - 500) <= 100 else ""), end="")
    print()
    src = rows[0][0]
    t0 = time.perf_counter()
    subprocess.run([str(BIN / "pianocg"), "fingering", str(src), "-o", str(tmp / "ours.musicxml")],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ours_cmd = time.perf_counter() - t0
    if skip_pp:
        print(f"whole command (pianocg fingering {src.name}, new process): {ours_cmd:.2f} s")
        return
    pp_s, ok = run_pianoplayer(src, tmp / "pp_speed.xml")
    print(f"whole command on {src.name} (new process each): pianocg fingering {ours_cmd:.2f} s, "
          f"pianoplayer default {pp_s:.2f} s -> {pp_s / ours_cmd:.1f}x faster")
    many = sorted(DATA.glob("scale_*.musicxml"))
    t0 = time.perf_counter()
    subprocess.run([str(BIN / "pianocg"), "fingering", *map(str, many), "-o", str(tmp / "many")],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    print(f"{len(many)} scores in one command: {time.perf_counter() - t0:.2f} s (start-up paid once)")


def tempo_claim() -> None:
    """The paper's claim: the same passage, a different plausible fingering fast-forte
    than slow-piano."""
    from workbench.model import Note, Score, group_events
    from pianocg_plugins.fingering.check import violations
    from pianocg_plugins.fingering.learned import builtin_model
    from pianocg_plugins.fingering.solver import FingeringSolver

    # a repeated-note figure (Czerny-style), then a five-note run
    pitches = [67, 67, 67, 67, 69, 69, 69, 69, 71, 71, 71, 71, 72, 71, 69, 67, 65, 64, 62, 60]
    notes = [Note(pitch=p, position=0.25 * i, duration=0.25, id=i) for i, p in enumerate(pitches)]
    score = Score(group_events(notes), tempo_bpm=60)
    print("\npaper's claim (same passage, tempo and loudness change the fingering; learned model):")
    print("  pitches      ", " ".join(f"{p:3d}" for p in pitches))
    out = {}
    for label, tempo, dyn in (("slow pp (60)", 60, "pp"), ("fast ff (176)", 176, "ff")):
        res = FingeringSolver(score, tempo_bpm=tempo, dynamic=dyn, learned=builtin_model()).solve()
        out[label] = res.fingering.fingers()
        print(f"  {label:13s}", " ".join(f"{f:3d}" for f in out[label]),
              f"  hard-rule violations {len(violations(res.fingering))}")
    a, b = out.values()
    print(f"  notes fingered differently: {int((a != b).sum())} of {len(a)}")


if __name__ == "__main__":
    sys.exit(main())
