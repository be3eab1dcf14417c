"""Fitting the learned cost model (`learned.py`) to fingered scores.

Counts come from the same hand events the DP solves (`problem.prepare_problem` with the
given fingers as pins), so a pair counted in training is exactly a transition the solver
costs: one hand's consecutive single notes that both carry a finger. A note without a
finger (PIG finger 0, "none written in the source") breaks the chain; chords are not
counted (their transitions use the same table, averaged over note pairs).
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from workbench.model import Score

from .costs import BIG, CostModel, key_black, key_x_mm, note_costs, pair_costs
from .learned import (CHORD_SHAPE, MAX_INTERVAL, N_BINS, TRI_SHAPE, LearnedModel, LearnedWeights,
                      colour_index, interval_bin)
from .problem import prepare_problem

if TYPE_CHECKING:
    from .dp import HandTerms

PRIOR_DT_S = 0.25      # the prior's condition: eighths at 120 bpm, mezzo-forte
PRIOR_LOUD = 0.5
PRIOR_OCTAVE = range(60, 72)  # key a of the representative pairs: C4..B4
N_PAIR = 5 * 5 * N_BINS * 4  # cells of the pair table
N_TRI = int(np.prod(TRI_SHAPE))  # cells of the three-note table
REFINE_MIN_SHARE = 0.8  # scores at least this fingered refine the table
MIN_P = 1e-9           # floor of a probability (a cost of at most ~20.7)


def count_pairs(score: Score, model: CostModel | None = None) -> np.ndarray:
    """N[fa-1, fb-1, interval_bin, colour] over both hands of one fingered score."""
    model = model or CostModel()
    counts = np.zeros((5, 5, N_BINS, 4))
    prep = prepare_problem(score, model, use_given=True)
    for hp in prep.hands.values():
        ev = hp.events
        for a, b in zip(ev[:-1], ev[1:]):
            if len(a.pins) != 1 or len(b.pins) != 1 or not a.pins[0] or not b.pins[0]:
                continue
            iv = int(b.semi[0] - a.semi[0])
            counts[a.pins[0] - 1, b.pins[0] - 1, interval_bin(iv),
                   colour_index(a.black[0], b.black[0])] += 1
    return counts


@lru_cache(maxsize=8)
def _prior_costs(model: CostModel) -> np.ndarray:
    """Ergonomic cost of each finger pair × interval bin × colours at the prior's
    condition: the mean over the representative key pairs of that context (NaN where no
    key pair has those colours at that interval)."""
    out = np.full((5, 5, N_BINS, 4), np.nan)
    fa, fb = (g.ravel() + 1 for g in np.indices((5, 5)))
    for ib in range(N_BINS):
        iv = ib - MAX_INTERVAL
        pa = np.array(list(PRIOR_OCTAVE))
        pb = pa + iv
        ci = colour_index(key_black(pa), key_black(pb))
        for c in range(4):
            sel = ci == c
            if not sel.any():
                continue
            A, B = np.meshgrid(pa[sel], np.arange(25), indexing="ij")
            qa, qb = A.ravel(), (A + iv).ravel()
            f1, f2 = fa[B.ravel()], fb[B.ravel()]
            xa, xb = key_x_mm(qa), key_x_mm(qb)
            ba, bb = key_black(qa), key_black(qb)
            n = len(qa)
            c_pair = sum(pair_costs(xa, ba, f1, xb, bb, f2, np.full(n, PRIOR_DT_S),
                                    np.full(n, PRIOR_LOUD), model, sa=qa, sb=qb).values())
            c_note = note_costs(xb, bb, f2, PRIOR_LOUD, model)
            tot = np.minimum(c_pair + c_note, BIG).reshape(sel.sum(), 25).mean(axis=0)
            out[:, :, ib, c] = tot.reshape(5, 5)
    return out


def ergonomic_prior(model: CostModel, temperature: float) -> np.ndarray:
    """Q[fa-1, fb-1, bin, colour] ∝ exp(−c_erg / T), normalised over fb (uniform where
    the context cannot occur or every finger is impossible)."""
    c = _prior_costs(model)
    z = -np.nan_to_num(c, nan=0.0) / max(temperature, 1e-6)
    z = z - z.max(axis=1, keepdims=True)
    q = np.exp(z)
    q = np.where(np.isnan(c), 1.0, q)
    return q / q.sum(axis=1, keepdims=True)


def fit(counts: np.ndarray, weights: LearnedWeights | None = None,
        model: CostModel | None = None, source: str = "") -> LearnedModel:
    """The learned model from pair counts: −log of the counts smoothed towards the
    ergonomic prior."""
    weights = weights or LearnedWeights()
    q = ergonomic_prior(model or CostModel(), weights.prior_temperature)
    k = weights.prior_strength
    den = counts.sum(axis=1, keepdims=True) + k
    p = np.where(den > 0, (counts + k * q) / np.maximum(den, 1e-12), q)
    cost = -np.log(np.maximum(p, MIN_P))
    return LearnedModel(cost, weights=weights, pairs=int(counts.sum()), source=source)


def fingered_share(score: Score) -> float:
    """Share of a score's notes that carry a written finger."""
    notes = score.notes
    return sum(1 for n in notes if n.finger) / max(len(notes), 1)


def train(scores: list[Score], weights: LearnedWeights | None = None) -> LearnedModel:
    """Count every score's finger pairs, fit, and refine on the densely fingered ones
    (≥ `REFINE_MIN_SHARE` of their notes fingered: a sparse score's free path is mostly
    the model's own guess, so it teaches the perceptron little and costs much)."""
    weights = weights or LearnedWeights()
    counts = sum((count_pairs(s) for s in scores), np.zeros((5, 5, N_BINS, 4)))
    examples = [e for s in scores if fingered_share(s) >= REFINE_MIN_SHARE
                for e in examples_of(s)]
    return train_from(counts, examples, weights)


def train_from(counts: np.ndarray, examples: list, weights: LearnedWeights,
               source: str = "") -> LearnedModel:
    """`fit` then `refine`: what `train` does, from counts and examples made beforehand
    (cross-validation makes them once per score)."""
    start = fit(counts, weights, source=source)
    return refine(start, examples, int(weights.refine_epochs), weights.refine_rate,
                  weights.refine_margin)


def path_cells(terms: HandTerms, choice: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The learned cells a path of states uses and their weights, as indices into the
    pair table followed by the three-note table (`N_PAIR` + `tri_index`) and the
    within-chord table (`N_PAIR` + `N_TRI` + `chord_index`). A chord
    transition costs the mean over its note pairs, so each pair weighs 1/pairs; the
    learned part of the path's cost is Σ weight × table[cell]."""
    cells, wts = [], []
    start = 0
    for i, n in zip(terms.order, terms.sizes):
        na, nb = len(terms.states[i]), len(terms.states[i + 1])
        seg = terms.cells[start:start + n].reshape(na, nb, -1)[choice[i], choice[i + 1]]
        cells.append(seg)
        wts.append(np.full(len(seg), 1.0 / len(seg)))
        start += n
    t3 = [N_PAIR + int(c[choice[i - 1], choice[i], choice[i + 1]])
          for i, c in enumerate(terms.tri_cells or []) if c is not None]
    cells.append(np.array(t3, dtype=int))
    wts.append(np.ones(len(t3)))
    ch = [N_PAIR + N_TRI + c[choice[i]] for i, c in enumerate(terms.chord_cells or [])
          if c is not None]
    if ch:
        ch = np.concatenate(ch)
        cells.append(ch)
        wts.append(np.ones(len(ch)))
    return np.concatenate(cells).astype(int), np.concatenate(wts)


def refine(start: LearnedModel, examples: list[tuple[HandTerms, HandTerms]],
           epochs: int, rate: float, margin: float = 0.0) -> LearnedModel:
    """Discriminative refinement of a table by the averaged structured perceptron.

    Each example is one hand of a fingered score twice: its free problem and the same
    problem with the written fingers as pins. Per example the exact Viterbi is run on
    both under the current tables; where the free path differs from the pinned one, the
    cells the pinned path uses (finger pairs, three-note figures, neighbouring keys of
    chords) get cheaper and
    those the free path uses dearer, by `rate`. Unfingered notes are left to the model
    in both (they cancel where the paths agree). Each pass takes the examples in a fixed
    shuffled order. The result is the average of the tables
    over every step (the usual remedy for the perceptron's noise), each shifted so its
    least cost is 0: every path of a hand has the same number of transitions, of
    three-note figures and of neighbouring chord keys, and each transition's learned part is a mean, so the shift
    changes no fingering. With `margin` > 0 the free path is decoded loss-augmented
    (each note it fingers against the edition makes it `margin` points cheaper), so the
    tables move until the written fingering wins by a margin (a structured hinge loss:
    fewer updates that only fit one excerpt's ties, a table that generalises better)."""
    from .dp import solve_terms  # dp imports learned; training is imported on demand

    theta = np.concatenate([start.cost.ravel(), start.tri.ravel(), start.chord.ravel()])
    size = theta.size
    acc = np.zeros(size)
    steps = 0
    split = lambda v: (v[:N_PAIR].reshape(start.cost.shape),
                       v[N_PAIR:N_PAIR + N_TRI].reshape(TRI_SHAPE),
                       v[N_PAIR + N_TRI:].reshape(CHORD_SHAPE))
    for epoch in range(int(epochs)):
        # a fixed shuffle per pass: no collection comes all at once, and a given list of
        # examples always trains the same table
        for j in np.random.default_rng(epoch).permutation(len(examples)):
            free, pinned = examples[j]
            pair, tri, chord = split(theta)
            m = LearnedModel(pair, tri, start.weights, chord=chord)
            got = solve_terms(free, m, margin).choice
            want = solve_terms(pinned, m).choice
            g = (np.bincount(*path_cells(pinned, want), minlength=size)
                 - np.bincount(*path_cells(free, got), minlength=size))
            if np.any(g):
                theta = theta - rate * g
            acc += theta
            steps += 1
    pair, tri, chord = split(acc / steps if steps else theta)
    return LearnedModel(pair - pair.min(), tri - tri.min(), start.weights, start.pairs,
                        start.source, chord - chord.min())


def examples_of(score: Score, model: CostModel | None = None) -> list[tuple[HandTerms, HandTerms]]:
    """(free, pinned) hand problems of one fingered score, for `refine`."""
    from .dp import hand_terms

    model = model or CostModel()
    free = prepare_problem(score, model, use_given=False)
    pinned = prepare_problem(score, model, use_given=True)
    out = []
    for hand in free.hands:
        a, b = hand_terms(free.hands[hand], model), hand_terms(pinned.hands[hand], model)
        if a is not None and b is not None and any(np.any(e.pins) for e in pinned.hands[hand].events):
            a.wrong = [((e.pins != 0) & (st != e.pins)).sum(axis=1).astype(float)
                       for e, st in zip(pinned.hands[hand].events, a.states)]
            out.append((a, b))
    return out
