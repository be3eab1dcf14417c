"""Fingering against the public-domain fingered editions (`fingering_pd`): the hand-set
ergonomic model, the learned model cross-validated, and pianoplayer, in one run, per
collection.

Honesty of the cross-validation. A *piece* is one Mutopia source: its dense excerpts
(several bar ranges of one score) and its sparse whole score are the same music, so they
always share a fold. The pieces are dealt round-robin (sorted by source) into `FOLDS`
folds; for each fold the model is trained on the other folds' dense and sparse files and
tested on the fold's dense excerpts. The two hyper-parameters searched, the ergonomic
weight (`GRID_ERGONOMIC`) and the perceptron's loss-augmented margin (`GRID_MARGIN`), are
chosen jointly *inside* the training folds: trained on three of them, scored on the fourth
(the next fold), so nothing of the test fold picks either. The stricter
split by collection (a composer's works, Clementi's Op. 42 being 73% of the set) is run
the same way: each large collection is a fold (`collection_folds`), the small ones share
one, a test piece's whole collection is absent from its training and inner folds; it is
printed per fold too. Each excerpt has one reference (one edition), so of the four
measures of Nakamura et al. (2020) only M_gen applies here; the shipped references of
`fingering.py` carry the others. The shipped model (trained on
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
GRID_ERGONOMIC = (1.0, 2.0, 3.0, 4.0)  # the inner cross-validation chooses among these
GRID_MARGIN = (0.0, 0.8, 1.5, 3.0)  # × these perceptron margins (`refine_margin`): 16 fits
OWN_FOLD_NOTES = 400  # a collection this large (fingered dense notes) is a fold of its own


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


def collection_folds(pieces: list[Piece]) -> dict[str, int]:
    """Collection → fold for the split by collection: each collection of at least
    `OWN_FOLD_NOTES` fingered dense notes is a fold of its own, the smaller ones share the
    last fold (each is then tested with none of them trained on: stricter still)."""
    size = Counter()
    for p in pieces:
        if p.dense:
            size[p.collection] += int((p.ref != 0).sum())
    big = sorted((c for c in size if size[c] >= OWN_FOLD_NOTES), key=lambda c: -size[c])
    out = {c: i for i, c in enumerate(big)}
    out.update({c: len(big) for c in size if c not in out})
    return out


def cross_validate(pieces: list[Piece], fold_of, n_folds: int, names: list[str] | None = None):
    """Per dense piece, the learned model's fingering with its fold held out (`fold_of`:
    piece → fold, −1 = always trained on); the (ergonomic weight, margin) each fold chose
    inside its training folds (trained on all but the next fold, scored on that one)."""
    from pianocg_plugins.fingering.learned import LearnedWeights

    est, chosen = {}, {}
    for k in range(n_folds):
        train = [p for p in pieces if fold_of(p) != k]
        inner = next(j for j in ((k + d) % n_folds for d in range(1, n_folds)) if j != k)
        fit_on = [p for p in train if fold_of(p) != inner]
        check = [p for p in train if fold_of(p) == inner]
        grid = [(w, m) for m in GRID_MARGIN for w in GRID_ERGONOMIC]
        weights = lambda wm: replace(LearnedWeights(), ergonomic=wm[0], refine_margin=wm[1])
        rates = {wm: score_on(check, train_on(fit_on, weights(wm))) for wm in grid}
        best = max(grid, key=lambda wm: (rates[wm], -abs(wm[0] - 2.0), -wm[1]))
        chosen[k] = best
        model = train_on(train, weights(best))
        test = [p for p in pieces if p.dense and fold_of(p) == k]
        for p in test:
            est[p.name] = decode(p, model)
        a = sum(hits(est[p.name], p.ref)[0] for p in test)
        b = sum(hits(est[p.name], p.ref)[1] for p in test)
        h = sum(hits(decode(p), p.ref)[0] for p in test)
        gen = 100 * np.mean([np.divide(*hits(est[p.name], p.ref)) for p in test])
        label = f"fold {k}" + (f" ({names[k]})" if names else "")
        print(f"  {label}: {len(test):3d} dense excerpts, {b:5d} fingered notes; chosen "
              f"inside the training folds: ergonomic weight {best[0]:g}, margin {best[1]:g}; "
              f"test {100 * a / max(b, 1):.2f}% (hand-set {100 * h / max(b, 1):.2f}%; "
              f"mean M_gen {gen:.2f}%)", flush=True)
        print("    inner (margin: % per ergonomic weight " +
              "/".join(f"{w:g}" for w in GRID_ERGONOMIC) + "): " + "; ".join(
                  f"{m:g}: " + " / ".join(f"{100 * rates[(w, m)]:.2f}" for w in GRID_ERGONOMIC)
                  for m in GRID_MARGIN), flush=True)
    return est, chosen


def by_piece(pieces: list[Piece]):
    """Cross-validation by piece (`folds_of`)."""
    fold = folds_of(pieces)
    return cross_validate(pieces, lambda p: fold.get(p.source, -1), FOLDS)


def by_collection(pieces: list[Piece]):
    """The stricter split: a test piece's whole collection (dense and sparse files) is
    left out of its training folds and of the inner choice of the weight and margin."""
    fold = collection_folds(pieces)
    n = max(fold.values()) + 1
    names = [", ".join(sorted(c for c in fold if fold[c] == k)) for k in range(n)]
    names = [x if len(x) <= 40 else f"{sum(fold[c] == k for c in fold)} small collections"
             for k, x in enumerate(names)]
    return cross_validate(pieces, lambda p: fold.get(p.collection, n), n, names)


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
          f"one fold; weight and margin chosen inside the training folds):")
    est, chosen = by_piece(pieces)
    loco, chosen_c = {}, {}
    if not args.skip_collections:
        print("cross-validation by collection (a test piece's whole collection never in its "
              "training folds, nor in the inner choice of the weight and margin):")
        loco, chosen_c = by_collection(pieces)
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
    print("  (learned% = cross-validated by piece; by-coll% = cross-validated by collection, "
          "trained without the whole collection; pianoplayer on a MusicXML of the same notes)")
    rate = lambda e, sel: [hits(e[p.name], p.ref) for p in dense if sel(p) and p.name in e]
    mean = lambda hs: 100 * np.mean([a / max(b, 1) for a, b in hs]) if hs else float("nan")
    print(f"  mean per excerpt (M_gen; one reference each, so M_high, M_soft, M_rec do not "
          f"apply): hand-set {mean(rate(hand, lambda p: True)):.2f}%, learned "
          f"{mean(rate(est, lambda p: True)):.2f}%"
          + (f", by collection {mean(rate(loco, lambda p: True)):.2f}%" if loco else "")
          + (f", pianoplayer {mean(rate(pp, lambda p: True)):.2f}%" if pp else ""))
    pp_gain = None
    if pp:
        on = [p for p in dense if p.name in pp]
        sums = [np.sum([hits(e[p.name], p.ref) for p in on], axis=0) for e in (hand, est, pp)]
        (h0, n0), (h1, n1), (h2, n2) = sums
        pp_gain = pct(h1, n1) - pct(h2, n2)
        line = (f"  on the {len(on)} excerpts pianoplayer was scored on ({n0} fingered notes): "
                f"hand-set {pct(h0, n0):.2f}%, learned {pct(h1, n1):.2f}%, pianoplayer "
                f"{pct(h2, n2):.2f}% (learned {pp_gain:+.2f} points")
        if loco:
            h3, n3 = np.sum([hits(loco[p.name], p.ref) for p in on], axis=0)
            line += f"; by collection {pct(h3, n3):.2f}%, {pct(h3, n3) - pct(h2, n2):+.2f}"
        print(line + ")")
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
    if loco:
        print("  by collection: {:.2f}% of all dense; outside Clementi {:+.2f} points over the "
              "hand-set model".format(pct(a[4], a[5]), pct(o[4], o[5]) - pct(o[0], o[1])))
    fmt = lambda ch: "{" + ", ".join(f"{k}: w {w:g} m {m:g}" for k, (w, m) in ch.items()) + "}"
    print(f"  (ergonomic weight, margin) chosen per fold: by piece {fmt(chosen)}"
          + (f", by collection {fmt(chosen_c)}" if loco else ""))
    print(f"  corpus benchmark: {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
