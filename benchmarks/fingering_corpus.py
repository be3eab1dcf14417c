"""Fingering against the public-domain fingered editions (`fingering_pd`): the hand-set
ergonomic model, the learned model cross-validated by collection, and pianoplayer, in one
run, per collection.

Honesty of the cross-validation: a *collection* is a composer's works in the set (Clementi
Op. 42, Chopin, Hanon, …). For each collection in turn the model is trained on every
other collection's dense excerpts and sparse whole scores (the sparse scores are the same
sources as the dense excerpts, so they are split by the same collection); the test
collection's files, dense or sparse, are never seen. The mixing weights (prior strength,
ergonomic weight) are chosen *inside* the training collections by a second
leave-one-collection-out, so nothing of the test collection picks them. The shipped
model (trained on everything) is scored too, labelled in-sample: it is not a test figure.

Run: `.venv/bin/python benchmarks/fingering_corpus.py [--skip-pianoplayer]
[--pp-cache DIR]` (also run at the end of `benchmarks/fingering.py`). Skips cleanly
when the set is absent.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from shared_data import dataset  # noqa: E402

BIN = Path(sys.executable).parent
Q_S = 0.5  # the set's nominal time: a quarter note = 0.5 s
GRID = 12  # the MusicXML written for pianoplayer puts onsets on 1/12 of a quarter
# the mixing weights the inner cross-validation chooses among
GRID_PRIOR = (0.25, 1.0, 4.0)
GRID_ERGONOMIC = (0.4, 0.7, 1.0)


@dataclass
class Piece:
    name: str
    collection: str
    dense: bool
    score: object
    ref: np.ndarray             # signed PIG finger per note (0 = none written)
    counts: np.ndarray
    terms: list = field(default_factory=list)  # (hand sign, HandProblem, HandTerms)


def _collections(root: Path) -> dict[str, str]:
    out = {}
    for name in ("sources.csv", "sources_sparse.csv"):
        with open(root / name, newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                key = Path(row["file"]).name + ("" if name == "sources.csv" else "#sparse")
                out[key] = row["composer"]
    return out


def load(root: Path) -> list[Piece]:
    from workbench.io import read_pig, read_score
    from pianocg_plugins.fingering.costs import CostModel
    from pianocg_plugins.fingering.dp import hand_terms
    from pianocg_plugins.fingering.problem import prepare_problem
    from pianocg_plugins.fingering.training import count_pairs

    coll = _collections(root)
    model = CostModel()
    pieces = []
    for sub, dense in (("pig", True), ("pig_sparse", False)):
        for path in sorted((root / sub).glob("*.txt")):
            key = path.name + ("" if dense else "#sparse")
            score = read_score(path)
            ref = np.array([n.finger or 0 for n in read_pig(path).notes], dtype=int)
            p = Piece(path.stem, coll.get(key, "?"), dense, score, ref, count_pairs(score, model))
            if dense:
                prep = prepare_problem(score, model, use_given=False)
                for hand, hp in prep.hands.items():
                    t = hand_terms(hp, model)
                    if t is not None:
                        p.terms.append((1 if hand == 0 else -1, hp, t))
            pieces.append(p)
    return pieces


def decode(p: Piece, learned=None) -> np.ndarray:
    """Signed finger per note (input order) under the ergonomic model or a learned one."""
    from pianocg_plugins.fingering.dp import solve_terms

    out = np.zeros(len(p.ref), dtype=int)
    for sign, hp, t in p.terms:
        sol = solve_terms(t, learned)
        for ev, st, s in zip(hp.events, sol.states, sol.choice):
            for ids, f in zip(ev.keys, st[s]):
                out[ids] = sign * int(f)
    return out


def hits(est, ref) -> tuple[int, int]:
    m = ref != 0
    return int((est[m] == ref[m]).sum()), int(m.sum())


def cross_validate(pieces: list[Piece]):
    """Per dense piece, the learned model's fingering with its collection held out."""
    from pianocg_plugins.fingering.learned import LearnedWeights
    from pianocg_plugins.fingering.training import fit

    dense = [p for p in pieces if p.dense]
    colls = sorted({p.collection for p in dense})
    by_coll = defaultdict(lambda: 0)
    for p in pieces:
        by_coll[p.collection] = by_coll[p.collection] + p.counts
    total = sum(by_coll.values())
    grid = [LearnedWeights(prior_strength=k, ergonomic=w)
            for k in GRID_PRIOR for w in GRID_ERGONOMIC]
    def select(train, inner):
        """The grid's best weights by leave-one-collection-out over `inner`."""
        best, best_rate = None, -1.0
        for w in grid:
            h = n = 0
            for c in inner:
                m = fit(train - by_coll[c], w)
                for p in dense:
                    if p.collection == c:
                        a, b = hits(decode(p, m), p.ref)
                        h, n = h + a, n + b
            if h / max(n, 1) > best_rate:
                best, best_rate = w, h / max(n, 1)
        return best, best_rate

    est, chosen = {}, {}
    for test in colls:
        train = total - by_coll[test]
        best, best_rate = select(train, [c for c in colls if c != test])
        chosen[test] = (best, best_rate)
        m = fit(train, best)
        for p in dense:
            if p.collection == test:
                est[p.name] = decode(p, m)
        print(f"  fold {test:14s} trained on {int(train.sum()):6d} pairs; chosen on the other "
              f"collections: prior {best.prior_strength:g}, ergonomic {best.ergonomic:g} "
              f"(inner {100 * best_rate:.1f}%)", flush=True)
    best, best_rate = select(total, colls)
    chosen["shipped"] = (best, best_rate)
    print(f"  weights for the shipped model (leave-one-collection-out over all): prior "
          f"{best.prior_strength:g}, ergonomic {best.ergonomic:g} ({100 * best_rate:.1f}%)")
    return est, chosen


def pianoplayer_fingers(p: Piece, tmp: Path, cache: Path | None) -> np.ndarray | None:
    """pianoplayer's finger per note, run on a MusicXML written from the piece's notes
    (fingers removed); notes matched by (hand, onset on the grid, pitch)."""
    from workbench.io import read_pig, read_score
    from pianocg_plugins.fingering.musicxml_out import write_musicxml
    from workbench.model.fingering import Fingering

    fing = read_pig(p.score.source)
    bare = Fingering([replace(n, finger=None, finger_text="") for n in fing.notes], source=p.score.source)
    src = tmp / f"{p.name}.musicxml"
    write_musicxml(src, bare, None, 60.0 / Q_S)
    digest = hashlib.sha1(src.read_bytes()).hexdigest()[:12]
    hit = cache / f"{p.name}.{digest}.pp.xml" if cache else None
    out = hit if hit is not None and hit.exists() else tmp / f"{p.name}.pp.xml"
    if not out.exists():
        r = subprocess.run([str(BIN / "pianoplayer"), str(src), "-o", str(out), "--quiet"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if r.returncode != 0 or not out.exists():
            return None
        if hit is not None:
            cache.mkdir(parents=True, exist_ok=True)
            shutil.copy(out, hit)
    sc = read_score(out)
    got = defaultdict(list)
    p0 = min(n.position for n in sc.notes)
    for n in sorted(sc.notes, key=lambda n: n.id):
        f = n.finger or 0
        got[(n.hand, round((n.position - p0) * GRID), n.pitch)].append(-f if n.hand == 1 else f)
    t0 = min(n.onset_s for n in fing.notes)
    est = []
    for n in fing.notes:
        k = (n.channel, round((n.onset_s - t0) / Q_S * GRID), n.pitch)
        est.append(got[k].pop(0) if got.get(k) else 99)
    return np.array(est)


def disagreements(dense: list[Piece], est: dict[str, np.ndarray]) -> None:
    """Which finger pairs and which intervals the learned model and the editions differ on."""
    pairs, kinds, kinds_n = Counter(), Counter(), Counter()
    for p in dense:
        e = est[p.name]
        notes = sorted(p.score.notes, key=lambda n: n.id)
        prev = {}
        onsets = defaultdict(int)
        for n in notes:
            onsets[(n.hand, round(n.time_s * 1000))] += 1
        for i, n in enumerate(notes):
            if p.ref[i] == 0:
                prev[n.hand] = n
                continue
            chord = onsets[(n.hand, round(n.time_s * 1000))] > 1
            q = prev.get(n.hand)
            iv = abs(n.pitch - q.pitch) if q is not None else None
            kind = ("chord note" if chord else "first note" if iv is None else
                    "repeated key" if iv == 0 else "step (1-2)" if iv <= 2 else
                    "skip (3-5)" if iv <= 5 else "within an octave (6-12)" if iv <= 12
                    else "leap (> octave)")
            kinds_n[kind] += 1
            if e[i] != p.ref[i]:
                kinds[kind] += 1
                pairs[(abs(int(p.ref[i])), abs(int(e[i])))] += 1
            prev[n.hand] = n
    print("  kinds of disagreement (learned, cross-validated): share of each kind's notes wrong")
    for k in sorted(kinds_n, key=lambda k: -kinds_n[k]):
        print(f"    {k:24s} {kinds[k]:5d} of {kinds_n[k]:5d} ({100 * kinds[k] / kinds_n[k]:.1f}%)")
    tot = sum(pairs.values())
    print("  most common (edition finger → ours) among the disagreements: " +
          ", ".join(f"{a}→{b} {100 * c / tot:.1f}%" for (a, b), c in pairs.most_common(8)))


def hard_rules_and_shipped(dense: list[Piece]) -> None:
    """The shipped model through the solver on every dense piece: hard-rule violations,
    solve time, and its (in-sample) agreement."""
    from pianocg_plugins.fingering.check import violations
    from pianocg_plugins.fingering.learned import builtin_model
    from pianocg_plugins.fingering.solver import FingeringSolver

    model = builtin_model()
    h = n = bad = 0
    times = []
    for p in dense:
        res = FingeringSolver(p.score, use_given=False, learned=model).solve()
        times.append(res.solve_s)
        bad += len(violations(res.fingering))
        a, b = hits(res.fingering.fingers(), p.ref)
        h, n = h + a, n + b
    print(f"  shipped learned model (trained on all of the set: in-sample, not a test figure): "
          f"{100 * h / n:.2f}% ({h}/{n}); hard-rule violations {bad} over {len(dense)} pieces; "
          f"median solve {1000 * statistics.median(times):.1f} ms")


def round_trip(root: Path, dense: list[Piece], tmp: Path) -> None:
    """`pianocg fingering-train` on the set, loaded with --cost-table, against the
    built-in learned model: the same fingerings."""
    from pianocg_plugins.fingering.learned import builtin_model, table_from_toml
    from pianocg_plugins.fingering.solver import FingeringSolver

    table = tmp / "trained.toml"
    files = sorted((root / "pig").glob("*.txt")) + sorted((root / "pig_sparse").glob("*.txt"))
    t0 = time.perf_counter()
    r = subprocess.run([str(BIN / "pianocg"), "fingering-train", *map(str, files), "-o", str(table)],
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        print(f"  round trip: fingering-train failed: {r.stderr.strip()}")
        return
    dt = time.perf_counter() - t0
    a, b = table_from_toml(table), builtin_model()
    same_cost = np.array_equal(a.cost, b.cost) and a.weights == b.weights
    same = total = 0
    for p in dense:
        fa = FingeringSolver(p.score, use_given=False, learned=a).solve().fingering.fingers()
        fb = FingeringSolver(p.score, use_given=False, learned=b).solve().fingering.fingers()
        same += int((fa == fb).sum())
        total += len(fa)
    print(f"  round trip: fingering-train on {len(files)} files ({dt:.1f} s) → table identical to "
          f"the built-in one: {same_cost}; same fingers on {same}/{total} notes")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-pianoplayer", action="store_true")
    ap.add_argument("--pp-cache", default="")
    ap.add_argument("--skip-round-trip", action="store_true")
    args = ap.parse_args(argv)
    root = dataset("fingering_pd")
    if root is None:
        return 0
    t0 = time.perf_counter()
    pieces = load(root)
    dense = [p for p in pieces if p.dense]
    print(f"\nfingering_pd: {len(dense)} dense excerpts, {len(pieces) - len(dense)} sparse scores "
          f"(read and costed in {time.perf_counter() - t0:.1f} s)")
    print("cross-validation by collection (weights chosen inside the training collections):")
    est, chosen = cross_validate(pieces)
    hand = {p.name: decode(p) for p in dense}
    pp = {}
    if not args.skip_pianoplayer:
        tmp = Path(tempfile.mkdtemp(prefix="fingering_pd_pp_"))
        cache = Path(args.pp_cache) if args.pp_cache else None
        for p in dense:
            f = pianoplayer_fingers(p, tmp, cache)
            if f is not None:
                pp[p.name] = f
    rows = defaultdict(lambda: np.zeros(6, dtype=int))  # hits/n for hand-set, learned, pp
    for p in dense:
        r = rows[p.collection]
        for j, e in enumerate((hand[p.name], est[p.name], pp.get(p.name))):
            if e is not None:
                a, b = hits(e, p.ref)
                r[2 * j] += a
                r[2 * j + 1] += b
    print(f"\n  {'collection':14s} {'pieces':>6s} {'fingered':>8s} {'hand-set%':>9s} "
          f"{'learned%':>8s} {'gain':>6s} {'pianoplayer%':>12s}")
    pct = lambda a, b: 100 * a / b if b else float("nan")
    for c in sorted(rows, key=lambda c: -rows[c][1]):
        r = rows[c]
        k = sum(p.collection == c for p in dense)
        print(f"  {c:14s} {k:6d} {r[1]:8d} {pct(r[0], r[1]):9.2f} {pct(r[2], r[3]):8.2f} "
              f"{pct(r[2], r[3]) - pct(r[0], r[1]):+6.2f} {pct(r[4], r[5]):12.2f}")
    for label, sel in (("all dense", lambda c: True),
                       ("outside Clementi", lambda c: not c.startswith("Clementi"))):
        r = sum((rows[c] for c in rows if sel(c)), np.zeros(6, dtype=int))
        print(f"  {label:14s} {'':6s} {r[1]:8d} {pct(r[0], r[1]):9.2f} {pct(r[2], r[3]):8.2f} "
              f"{pct(r[2], r[3]) - pct(r[0], r[1]):+6.2f} {pct(r[4], r[5]):12.2f}")
    per_file = [(hits(hand[p.name], p.ref), hits(est[p.name], p.ref)) for p in dense]
    print(f"  mean per piece (M_gen, one reference each): hand-set "
          f"{100 * np.mean([a / max(b, 1) for (a, b), _ in per_file]):.2f}%, learned "
          f"{100 * np.mean([a / max(b, 1) for _, (a, b) in per_file]):.2f}%")
    disagreements(dense, est)
    from pianocg_plugins.fingering.learned import BUILTIN_PATH

    if BUILTIN_PATH.exists():
        hard_rules_and_shipped(dense)
    if not args.skip_round_trip and BUILTIN_PATH.exists():
        round_trip(root, dense, Path(tempfile.mkdtemp(prefix="fingering_pd_rt_")))
    print(f"  corpus benchmark: {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
