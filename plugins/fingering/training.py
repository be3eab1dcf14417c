"""Fitting the learned cost model (`learned.py`) to fingered scores.

Counts come from the same hand events the DP solves (`problem.prepare_problem` with the
given fingers as pins), so a pair counted in training is exactly a transition the solver
costs: one hand's consecutive single notes that both carry a finger. A note without a
finger (PIG finger 0, "none written in the source") breaks the chain; chords are not
counted (their transitions use the same table, averaged over note pairs).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from workbench.model import Score

from .costs import BIG, CostModel, key_black, key_x_mm, note_costs, pair_costs
from .learned import MAX_INTERVAL, N_BINS, LearnedModel, LearnedWeights, colour_index, interval_bin
from .problem import prepare_problem

PRIOR_DT_S = 0.25      # the prior's condition: eighths at 120 bpm, mezzo-forte
PRIOR_LOUD = 0.5
PRIOR_OCTAVE = range(60, 72)  # key a of the representative pairs: C4..B4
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
    return LearnedModel(cost, weights, int(counts.sum()), source)


def train(scores: list[Score], weights: LearnedWeights | None = None) -> LearnedModel:
    """Count every score's finger pairs and fit."""
    counts = sum((count_pairs(s) for s in scores), np.zeros((5, 5, N_BINS, 4)))
    return fit(counts, weights)
