"""Fingering against the public-domain fingered editions (`fingering_pd`): the hand-set
ergonomic model, the learned model cross-validated, and pianoplayer, in one run, per
collection.

Honesty of the cross-validation. A *piece* is one Mutopia source: its dense excerpts
(several bar ranges of one score) and its sparse whole score are the same music, so they
always share a fold. The pieces are dealt round-robin (sorted by source) into `FOLDS`
folds; for each fold the model is trained on the other folds' dense and sparse files and
tested on the fold's dense excerpts. The one mixing weight searched (the ergonomic
weight, `GRID_ERGONOMIC`) is chosen *inside* the training folds: trained on three of them,
scored on the fourth (the next fold), so nothing of the test fold picks it. The issue also
asks for the stricter split by collection (a composer's works, Clementi's Op. 42 being
73% of the set): printed after, with the shipped weights. The shipped model (trained on
everything, with the weight most folds chose) is scored too, labelled in-sample: it is not
a test figure.

Run: `.venv/bin/python benchmarks/fingering_corpus.py [--skip-pianoplayer]
[--pp-cache DIR] [--skip-round-trip] [--skip-collections]` (also run at the end of
`benchmarks/fingering.py`). Skips cleanly when the set is absent.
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
FOLDS = 5
GRID_ERGONOMIC = (1.0, 2.0, 4.0)  # the inner cross-validation chooses among these


@dataclass
class Piece:
    name: str
    collection: str
    dense: bool
    score: object
    ref: np.ndarray             # signed PIG finger per note (0 = none written)
    counts: np.ndarray
    terms: list = field(default_factory=list)  # (hand sign, HandProblem, HandTerms)
    source: str = ""            # the Mutopia source: the unit of the folds
    examples: list = field(default_factory=list)  # (free, pinned) hands for the perceptron


def _sources(root: Path) -> dict[str, tuple[str, str]]:
    """File key → (collection, Mutopia source) from the set's sources files."""
    out = {}
    for name in ("sources.csv", "sources_sparse.csv"):
        with open(root / name, newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                key = Path(row["file"]).name + ("" if name == "sources.csv" else "#sparse")
                out[key] = (row["composer"], row["mutopia_path"])
    return out


def load(root: Path) -> list[Piece]:
    from workbench.io import read_pig, read_score
    from pianocg_plugins.fingering.costs import CostModel
    from pianocg_plugins.fingering.dp import hand_terms
    from pianocg_plugins.fingering.problem import prepare_problem
    from pianocg_plugins.fingering.training import (REFINE_MIN_SHARE, count_pairs, examples_of,
                                                    fingered_share)

    src = _sources(root)
    model = CostModel()
    pieces = []
    for sub, dense in (("pig", True), ("pig_sparse", False)):
        for path in sorted((root / sub).glob("*.txt")):
            key = path.name + ("" if dense else "#sparse")
            coll, source = src.get(key, ("?", key))
            score = read_score(path)
            ref = np.array([n.finger or 0 for n in read_pig(path).notes], dtype=int)
            p = Piece(path.stem, coll, dense, score, ref, count_pairs(score, model),
                      source=source)
            if fingered_share(score) >= REFINE_MIN_SHARE:
                p.examples = examples_of(score, model)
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


def train_on(pieces: list[Piece], weights):
    """The learned model trained on these pieces (counts of all, perceptron on the dense)."""
    from pianocg_plugins.fingering.learned import N_BINS
    from pianocg_plugins.fingering.training import train_from

    counts = sum((p.counts for p in pieces), np.zeros((5, 5, N_BINS, 4)))
    return train_from(counts, [e for p in pieces for e in p.examples], weights)


def score_on(pieces: list[Piece], model) -> float:
    h = n = 0
    for p in pieces:
        if p.dense:
            a, b = hits(decode(p, model), p.ref)
            h, n = h + a, n + b
    return h / max(n, 1)


def folds_of(pieces: list[Piece]) -> dict[str, int]:
    """Source → fold, round-robin over the dense sources in sorted order; a sparse score
    whose source has no dense excerpt is never tested (fold −1: always trained on)."""
    srcs = sorted({p.source for p in pieces if p.dense})
    return {s: i % FOLDS for i, s in enumerate(srcs)}


def cross_validate(pieces: list[Piece]):
    """Per dense piece, the learned model's fingering with its fold held out; the
    ergonomic weight each fold chose inside its training folds."""
    from pianocg_plugins.fingering.learned import LearnedWeights

    fold = folds_of(pieces)
    f_of = lambda p: fold.get(p.source, -1)
    est, chosen = {}, {}
    for k in range(FOLDS):
        train = [p for p in pieces if f_of(p) != k]
        inner = (k + 1) % FOLDS
        fit_on = [p for p in train if f_of(p) != inner]
        check = [p for p in train if f_of(p) == inner]
        rates = {w: score_on(check, train_on(fit_on, replace(LearnedWeights(), ergonomic=w)))
                 for w in GRID_ERGONOMIC}
        best = max(GRID_ERGONOMIC, key=lambda w: (rates[w], -abs(w - 2.0)))
        chosen[k] = best
        model = train_on(train, replace(LearnedWeights(), ergonomic=best))
        test = [p for p in pieces if p.dense and f_of(p) == k]
        for p in test:
            est[p.name] = decode(p, model)
        a = sum(hits(est[p.name], p.ref)[0] for p in test)
        b = sum(hits(est[p.name], p.ref)[1] for p in test)
        print(f"  fold {k}: {len(test):3d} dense excerpts, {b:5d} fingered notes; ergonomic "
              f"weight chosen inside the training folds: {best:g} (inner: " +
              ", ".join(f"{w:g} → {100 * r:.2f}%" for w, r in rates.items()) +
              f"); test {100 * a / max(b, 1):.2f}%", flush=True)
    return est, chosen


def by_collection(pieces: list[Piece]) -> dict[str, np.ndarray]:
    """The stricter split: each collection tested with every other collection trained on
    (the shipped weights; not chosen inside these folds)."""
    from pianocg_plugins.fingering.learned import LearnedWeights

    est = {}
    for c in sorted({p.collection for p in pieces if p.dense}):
        model = train_on([p for p in pieces if p.collection != c], LearnedWeights())
        for p in pieces:
            if p.dense and p.collection == c:
                est[p.name] = decode(p, model)
    return est


def pianoplayer_fingers(p: Piece, tmp: Path, cache: Path | None,
                        cached_only: bool = False) -> np.ndarray | None:
    """pianoplayer's finger per note, run on a MusicXML written from the piece's notes
    (fingers removed); notes matched by (hand, onset on the grid, pitch)."""
    from workbench.io import read_pig, read_score
    from pianocg_plugins.fingering.musicxml_out import write_musicxml
    from workbench.model.fingering import Fingering

    fing = read_pig(p.score.source)
    bare = Fingering([replace(n, finger=None, finger_text="") for n in fing.notes], source=p.score.source)
    src = tmp / f"{p.name}.musicxml"
    write_musicxml(src, bare, None, 60.0 / Q_S)
    # keyed by the excerpt's own bytes: the MusicXML written carries music21's random ids
    digest = hashlib.sha1(Path(p.score.source).read_bytes()).hexdigest()[:12]
    hit = cache / f"{p.name}.{digest}.pp.xml" if cache else None
    out = hit if hit is not None and hit.exists() else tmp / f"{p.name}.pp.xml"
    if not out.exists() and cached_only:
        return None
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
    ap.add_argument("--pp-cached-only", action="store_true",
                    help="score pianoplayer only where --pp-cache holds its output")
    ap.add_argument("--skip-round-trip", action="store_true")
    ap.add_argument("--skip-collections", action="store_true",
                    help="leave out the split by collection")
    args = ap.parse_args(argv)
    root = dataset("fingering_pd")
    if root is None:
        return 0
    t0 = time.perf_counter()
    pieces = load(root)
    dense = [p for p in pieces if p.dense]
    print(f"\nfingering_pd: {len(dense)} dense excerpts, {len(pieces) - len(dense)} sparse scores "
          f"(read and costed in {time.perf_counter() - t0:.1f} s)")
    print(f"cross-validation by piece ({FOLDS} folds; a piece's excerpts and whole score in "
          f"one fold; weight chosen inside the training folds):")
    est, chosen = cross_validate(pieces)
    loco = {} if args.skip_collections else by_collection(pieces)
    hand = {p.name: decode(p) for p in dense}
    pp = {}
    if not args.skip_pianoplayer:
        tmp = Path(tempfile.mkdtemp(prefix="fingering_pd_pp_"))
        cache = Path(args.pp_cache) if args.pp_cache else None
        for p in dense:
            f = pianoplayer_fingers(p, tmp, cache, args.pp_cached_only)
            if f is not None:
                pp[p.name] = f
    progs = (hand, est, loco, pp)
    rows = defaultdict(lambda: np.zeros(2 * len(progs), dtype=int))
    for p in dense:
        r = rows[p.collection]
        for j, e in enumerate(progs):
            if p.name in e:
                a, b = hits(e[p.name], p.ref)
                r[2 * j] += a
                r[2 * j + 1] += b
    pct = lambda a, b: 100 * a / b if b else float("nan")
    print(f"\n  {'collection':16s} {'pieces':>6s} {'fingered':>8s} {'hand-set%':>9s} "
          f"{'learned%':>8s} {'gain':>6s} {'by-coll%':>8s} {'pianoplayer%':>12s}")
    line = lambda label, k, r: (
        f"  {label:16s} {k:>6} {r[1]:8d} {pct(r[0], r[1]):9.2f} {pct(r[2], r[3]):8.2f} "
        f"{pct(r[2], r[3]) - pct(r[0], r[1]):+6.2f} {pct(r[4], r[5]):8.2f} {pct(r[6], r[7]):12.2f}")
    for c in sorted(rows, key=lambda c: -rows[c][1]):
        print(line(c, sum(p.collection == c for p in dense), rows[c]))
    total = {}
    for label, sel in (("all dense", lambda c: True),
                       ("outside Clementi", lambda c: not c.startswith("Clementi"))):
        total[label] = r = sum((rows[c] for c in rows if sel(c)), np.zeros(2 * len(progs), int))
        print(line(label, sum(sel(p.collection) for p in dense), r))
    print("  (learned% = cross-validated by piece; by-coll% = trained without the whole "
          "collection; pianoplayer on a MusicXML of the same notes)")
    rate = lambda e, sel: [hits(e[p.name], p.ref) for p in dense if sel(p) and p.name in e]
    mean = lambda hs: 100 * np.mean([a / max(b, 1) for a, b in hs]) if hs else float("nan")
    print(f"  mean per excerpt (M_gen, one reference each): hand-set "
          f"{mean(rate(hand, lambda p: True)):.2f}%, learned {mean(rate(est, lambda p: True)):.2f}%"
          + (f", pianoplayer {mean(rate(pp, lambda p: True)):.2f}%" if pp else ""))
    pp_gain = None
    if pp:
        on = [p for p in dense if p.name in pp]
        sums = [np.sum([hits(e[p.name], p.ref) for p in on], axis=0) for e in (hand, est, pp)]
        (h0, n0), (h1, n1), (h2, n2) = sums
        pp_gain = pct(h1, n1) - pct(h2, n2)
        print(f"  on the {len(on)} excerpts pianoplayer was scored on ({n0} fingered notes): "
              f"hand-set {pct(h0, n0):.2f}%, learned {pct(h1, n1):.2f}%, pianoplayer "
              f"{pct(h2, n2):.2f}% (learned {pp_gain:+.2f} points)")
    disagreements(dense, est)
    from pianocg_plugins.fingering.learned import BUILTIN_PATH

    if BUILTIN_PATH.exists():
        hard_rules_and_shipped(dense)
    if not args.skip_round_trip and BUILTIN_PATH.exists():
        round_trip(root, dense, Path(tempfile.mkdtemp(prefix="fingering_pd_rt_")))
    a, o = total["all dense"], total["outside Clementi"]
    print("  done-when: cross-validated {:.2f}% (≥ 68: {}); outside Clementi {:+.2f} points over "
          "the hand-set model (≥ 5: {}); over pianoplayer {} (≥ 10: {})".format(
              pct(a[2], a[3]), pct(a[2], a[3]) >= 68,
              pct(o[2], o[3]) - pct(o[0], o[1]), pct(o[2], o[3]) - pct(o[0], o[1]) >= 5,
              f"{pp_gain:+.2f} points on its excerpts" if pp else "not run",
              (pp_gain >= 10) if pp else "not run"))
    print(f"  ergonomic weight chosen per fold: {dict(chosen)}")
    print(f"  corpus benchmark: {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
