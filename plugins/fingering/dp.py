"""Exact Viterbi over per-event states (SPEC §4, after Hart et al. 2000 and Al Kasimi et
al. 2007), one hand at a time.

A state of an event is an assignment of distinct fingers to its keys in pitch order
(ascending fingers in the hand's mirrored frame): C(5, k) states for k keys. The cost of a
path is the sum of per-state costs (weak fingers, thumb on black, within-chord spans), of
transition costs between consecutive events (the mean over the two events' note pairs
of c(p, p'; q, q'), `costs.pair_costs`) and, over every three consecutive single notes,
of Parncutt's three-note rules (position changes, 3-4-5; `costs.triple_costs`). The
three-note term makes the DP second order: its state is the pair (previous state,
current state), still exact and linear in the number of events (25 pair states and 125
moves per step for single notes). Pinned fingers restrict the states. All costs of a
hand are computed in a few vectorised calls.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .costs import (BIG, RULES, TRIPLE_RULES, CostModel, chord_costs, note_costs, pair_costs,
                    triple_costs)
from .learned import (MOVE_LEAP, TRI_SHAPE, LearnedModel, cell_index, chord_index, move_class,
                      tri_index)
from .measured import MeasuredTable
from .problem import STATES, HandEvent, HandProblem, chord_table

CHORD_DT_S = 0.05  # Δt used between the parts of a rolled chord when times coincide


@dataclass
class HandSolution:
    states: list[np.ndarray]      # per event: (S, k) candidate finger assignments
    unary: list[np.ndarray]       # per event: (S,)
    trans: list[np.ndarray]       # per transition: (S_a, S_b)
    choice: np.ndarray            # chosen state per event
    cost: float
    tri: list[np.ndarray | None] | None = None  # per event i: (S_{i-1}, S_i, S_{i+1}) or None
    ergonomic: np.ndarray | None = None  # with a learned model: the chosen path's ergonomic
    # cost per transition (pair + three-note, unweighted), what "costly" is judged on


def path_cost(sol: HandSolution, path) -> float:
    """Total cost of a path of state indices (what the DP minimises)."""
    path = np.asarray(path, int)
    c = sum(float(u[s]) for u, s in zip(sol.unary, path))
    c += sum(float(t[path[i], path[i + 1]]) for i, t in enumerate(sol.trans))
    for i, g in enumerate(sol.tri or []):
        if g is not None:
            c += float(g[path[i - 1], path[i], path[i + 1]])
    return c


def event_states(ev: HandEvent, model: CostModel) -> tuple[np.ndarray, np.ndarray]:
    """Candidate states of one event and their per-state cost, honouring pins.

    Chord-infeasible states are dropped; if pins leave none, the pinned infeasible ones are
    kept at cost BIG (so a user's pin is always obeyed)."""
    k = len(ev.x)
    st = STATES[k]
    xs = np.broadcast_to(ev.x, st.shape)
    vc, ok = chord_table(ev.x, model)
    nc = note_costs(xs, np.broadcast_to(ev.black, st.shape), st, ev.loud, model).sum(-1)
    unary = vc + nc
    pinned = np.all((ev.pins == 0) | (st == ev.pins), axis=1)
    keep = ok & pinned
    if not keep.any():
        keep = pinned if pinned.any() else ok
        unary = unary + np.where(ok, 0.0, BIG)
    return st[keep], unary[keep]


@lru_cache(maxsize=256)
def _grid(sa: int, ka: int, sb: int, kb: int):
    g = np.indices((sa, sb, ka, kb)).reshape(4, -1)
    return g[0], g[1], g[2], g[3]


def transition_inputs(a: HandEvent, sa: np.ndarray, b: HandEvent, sb: np.ndarray):
    """Flat arrays of all (state_a, state_b, note_a, note_b) combinations."""
    i_sa, i_sb, i_na, i_nb = _grid(len(sa), sa.shape[1], len(sb), sb.shape[1])
    dt = b.time_s - a.time_s
    if dt <= 1e-6:
        dt = CHORD_DT_S
    chord = (sa.shape[1] > 1) or (sb.shape[1] > 1)
    leap = float(np.max(np.abs(b.x[:, None] - a.x[None, :])))
    return dict(xa=a.x[i_na], ba=a.black[i_na], fa=sa[i_sa, i_na],
                xb=b.x[i_nb], bb=b.black[i_nb], fb=sb[i_sb, i_nb],
                pa=a.pitches[i_na], pb=b.pitches[i_nb], sa=a.semi[i_na], sb=b.semi[i_nb],
                dt=np.full(len(i_sa), dt), loud=np.full(len(i_sa), b.loud),
                chord=np.full(len(i_sa), chord), leap=np.full(len(i_sa), leap))


def _measured_override(total: np.ndarray, inp: dict, hand: int, table: MeasuredTable | None,
                       tempo_bpm: float) -> np.ndarray:
    if table is None:
        return total
    sign = 1 if hand == 0 else -1
    interval = sign * (inp["pb"] - inp["pa"])
    loud = float(np.mean(inp["loud"])) if len(inp["loud"]) else 0.5
    m = table.lookup(inp["fa"], inp["fb"], interval, tempo_bpm, loud)
    return np.where(np.isnan(m) | (total >= BIG), total, m)


def _cached_states(hp: HandProblem, model: CostModel):
    """States and per-state costs of every event; identical events are computed once."""
    cache: dict = {}
    states, unary = [], []
    for e in hp.events:
        key = (e.pitches.tobytes(), e.pins.tobytes(), round(e.loud, 4))
        hit = cache.get(key)
        if hit is None:
            hit = cache[key] = event_states(e, model)
        states.append(hit[0])
        unary.append(hit[1])
    return states, unary


_F5 = np.arange(1, 6)
_MONO_FA = np.repeat(_F5, 5)
_MONO_FB = np.tile(_F5, 5)


def _mono_inputs(hp: HandProblem, idx: np.ndarray) -> dict:
    """Flat inputs of free single-note → free single-note transitions, vectorised."""
    ev = hp.events
    xa = np.array([ev[i].x[0] for i in idx]); xb = np.array([ev[i + 1].x[0] for i in idx])
    ba = np.array([ev[i].black[0] for i in idx]); bb = np.array([ev[i + 1].black[0] for i in idx])
    pa = np.array([ev[i].pitches[0] for i in idx]); pb = np.array([ev[i + 1].pitches[0] for i in idx])
    sa = np.array([ev[i].semi[0] for i in idx]); sb = np.array([ev[i + 1].semi[0] for i in idx])
    ta = np.array([ev[i].time_s for i in idx]); tb = np.array([ev[i + 1].time_s for i in idx])
    loud = np.array([ev[i + 1].loud for i in idx])
    dt = tb - ta
    dt = np.where(dt <= 1e-6, CHORD_DT_S, dt)
    r = lambda v: np.repeat(v, 25)
    n = len(idx)
    return dict(xa=r(xa), ba=r(ba), fa=np.tile(_MONO_FA, n), xb=r(xb), bb=r(bb),
                fb=np.tile(_MONO_FB, n), pa=r(pa), pb=r(pb), sa=r(sa), sb=r(sb), dt=r(dt),
                loud=r(loud),
                chord=np.zeros(25 * n, bool), leap=r(np.abs(xb - xa)))


@dataclass
class HandTerms:
    """The ergonomic costs of one hand's problem, before any learned table is mixed in:
    per-event states and costs, every transition's flat (state_a, state_b, note_a,
    note_b) inputs and costs, and the three-note tensors. Solving with several learned
    tables (cross-validation) reuses them."""

    states: list[np.ndarray]
    unary: list[np.ndarray]
    flat: dict
    total: np.ndarray             # ergonomic cost per flat entry (measured table applied)
    order: list[int]              # transition index of each flat segment
    sizes: list[int]
    tri: list[np.ndarray | None]
    hand: int
    cells: np.ndarray | None = None  # learned-table cell of every flat entry (`learned.cell_index`)
    tri_cells: list[np.ndarray | None] | None = None  # per event: three-note cells (`learned.tri_index`)
    chord_cells: list[np.ndarray | None] | None = None  # per event: (S, k-1) within-chord
    # cells of its neighbouring keys (`learned.chord_index`), None for a single note
    wrong: list[np.ndarray] | None = None  # training only: per event, each state's count
    # of notes whose written finger it contradicts (`training.examples_of`)


def hand_terms(hp: HandProblem, model: CostModel, table: MeasuredTable | None = None,
               tempo_bpm: float = 100.0) -> HandTerms | None:
    """Every cost of one hand's problem under the ergonomic (or measured) model."""
    if not hp.events:
        return None
    states, unary = _cached_states(hp, model)
    n_tr = len(hp.events) - 1
    mono = np.array([states[i].shape == (5, 1) and states[i + 1].shape == (5, 1)
                     for i in range(n_tr)], dtype=bool)
    mono_idx = np.flatnonzero(mono)
    other_idx = np.flatnonzero(~mono)
    # all transitions of the hand in one vectorised cost call: free single notes first
    chunks = []
    if len(mono_idx):
        chunks.append(_mono_inputs(hp, mono_idx))
    chunks += [transition_inputs(hp.events[i], states[i], hp.events[i + 1], states[i + 1])
               for i in other_idx]
    order = list(mono_idx) + list(other_idx)
    sizes = [25] * len(mono_idx) + [
        len(states[i]) * len(states[i + 1]) * states[i].shape[1] * states[i + 1].shape[1]
        for i in other_idx]
    flat, total = {}, np.zeros(0)
    if chunks:
        keys = chunks[0].keys()
        flat = {k: np.concatenate([c[k] for c in chunks]) for k in keys}
        parts = pair_costs(flat["xa"], flat["ba"], flat["fa"], flat["xb"], flat["bb"],
                           flat["fb"], flat["dt"], flat["loud"], model, chord=flat["chord"],
                           leap=flat["leap"], sa=flat["sa"], sb=flat["sb"])
        total = sum(parts.values())
        total = _measured_override(total, flat, hp.hand, table, tempo_bpm)
    tri = triple_tensors(hp, states, model)
    cells = (cell_index(flat["fa"], flat["fb"], flat["sb"] - flat["sa"], flat["ba"], flat["bb"])
             if len(total) else np.zeros(0, int))  # semitones in the mirrored frame
    return HandTerms(list(states), list(unary), flat, total, order, sizes, tri, hp.hand, cells,
                     triple_cells(hp, states), chord_cells(hp, states))


def chord_cells(hp: HandProblem, states: list[np.ndarray]) -> list[np.ndarray | None]:
    """Per event of k ≥ 2 keys: the within-chord cell (`learned.chord_index`) of each
    state's k − 1 neighbouring key pairs, (S, k − 1); None for a single note. Chords
    repeat, so each distinct one (intervals, colours, states) is indexed once."""
    out: list[np.ndarray | None] = []
    seen: dict = {}
    for e, st in zip(hp.events, states):
        if st.shape[1] < 2:
            out.append(None)
            continue
        iv = np.diff(e.semi)  # ascending in the mirrored frame
        key = (iv.tobytes(), e.black.tobytes(), st.tobytes())
        hit = seen.get(key)
        if hit is None:
            hit = seen[key] = chord_index(st[:, :-1], st[:, 1:], iv[None, :], e.black[None, :-1],
                                          e.black[None, 1:])
        out.append(hit)
    return out


_TRI_FULL = tri_index(*(np.indices((5, 5, 5)) + 1), -MOVE_LEAP, -MOVE_LEAP)  # both moves class 0
_N_MOVES = TRI_SHAPE[-1]


def triple_cells(hp: HandProblem, states: list[np.ndarray]) -> list[np.ndarray | None]:
    """Per event i with single notes at i-1, i, i+1: the learned three-note table's cell
    of every (S_{i-1}, S_i, S_{i+1}) (`learned.tri_index`); None elsewhere. The moves of
    all the hand's figures are classed in one call (the solve's speed)."""
    n = len(hp.events)
    out: list[np.ndarray | None] = [None] * n
    if n < 3:
        return out
    single = np.array([st.shape[1] == 1 for st in states], dtype=bool)
    mids = np.flatnonzero(single[:-2] & single[1:-1] & single[2:]) + 1
    if not len(mids):
        return out
    semi = np.array([e.semi[0] if s else 0 for e, s in zip(hp.events, single)])
    moves = move_class(np.diff(semi))  # moves[i]: from event i to i + 1
    offset = moves[mids - 1] * _N_MOVES + moves[mids]  # the moves are the last two axes
    for i, off in zip(mids.tolist(), offset.tolist()):
        full = _TRI_FULL + off
        sa, sb, sc = states[i - 1], states[i], states[i + 1]
        if len(sa) == 5 and len(sb) == 5 and len(sc) == 5:
            out[i] = full
        else:
            out[i] = full[np.ix_(sa[:, 0] - 1, sb[:, 0] - 1, sc[:, 0] - 1)]
    return out


def _scaled(c: np.ndarray, w: float) -> np.ndarray:
    """w × an ergonomic cost, an impossible one (≥ BIG) left impossible."""
    return np.where(c >= BIG, c, w * c)


def solve_terms(terms: HandTerms, learned: LearnedModel | None = None,
                margin: float = 0.0) -> HandSolution:
    """The exact Viterbi over a hand's costs; with a learned model, its −log P on every
    transition plus its ergonomic weight × the ergonomic costs (`learned.py`). In
    training, `margin` > 0 makes each state cheaper by that many points per written
    finger it contradicts (`terms.wrong`): the loss-augmented decoding of the perceptron."""
    states, unary, total, tri = terms.states, terms.unary, terms.total, terms.tri
    if learned is not None:
        w = learned.weights.ergonomic
        ch = learned.chord.ravel()
        unary = [_scaled(u, w) + (0.0 if c is None else ch[c].sum(-1))
                 for u, c in zip(unary, terms.chord_cells or [None] * len(unary))]
        t3 = learned.tri.ravel()
        tri = [None if c is None else (0.0 if g is None else w * g) + t3[c]
               for g, c in zip(tri, terms.tri_cells)]
        if len(total):
            lc = learned.cost.ravel()[terms.cells]
            total = np.where(total >= BIG, BIG, w * total + lc)
    if margin and terms.wrong is not None:
        unary = [u - margin * k for u, k in zip(unary, terms.wrong)]
    n_tr = len(states) - 1
    trans: list[np.ndarray] = [None] * n_tr
    start = 0
    for i, n in zip(terms.order, terms.sizes):
        sa, sb = states[i], states[i + 1]
        m = total[start:start + n].reshape(len(sa), len(sb), -1)
        trans[i] = m[..., 0] if m.shape[-1] == 1 else np.where(m.max(-1) >= BIG, BIG, m.mean(-1))
        start += n
    choice, cost = viterbi2(list(unary), trans, tri)
    erg = None if learned is None else chosen_ergonomic(terms, choice)
    return HandSolution(list(states), list(unary), trans, choice, cost, tri, erg)


def chosen_ergonomic(terms: HandTerms, choice: np.ndarray) -> np.ndarray:
    """The ergonomic cost (unweighted) of each transition of a path: the learned costs
    are log-probabilities, not strain, so a transition is reported as costly on this."""
    out = np.zeros(max(len(terms.states) - 1, 0))
    start = 0
    for i, n in zip(terms.order, terms.sizes):
        na, nb = len(terms.states[i]), len(terms.states[i + 1])
        if n == na * nb:  # single notes: one entry per pair of states
            out[i] = terms.total[start + choice[i] * nb + choice[i + 1]]
        else:
            m = terms.total[start:start + n].reshape(na, nb, -1)[choice[i], choice[i + 1]]
            out[i] = BIG if m.max() >= BIG else m.mean()
        start += n
    for i, g in enumerate(terms.tri):  # three-note rules count with transition i, as the
        if g is not None and i < len(out):  # solver's report does
            out[i] += float(g[choice[i - 1], choice[i], choice[i + 1]])
    return out


def solve_hand(hp: HandProblem, model: CostModel, table: MeasuredTable | None = None,
               tempo_bpm: float = 100.0, learned: LearnedModel | None = None
               ) -> HandSolution | None:
    terms = hand_terms(hp, model, table, tempo_bpm)
    return None if terms is None else solve_terms(terms, learned)


_F3 = np.indices((5, 5, 5)).reshape(3, -1) + 1  # every (f1, f2, f3)


def _single(states: list[np.ndarray], i: int) -> bool:
    return states[i].shape[1] == 1


def triple_tensors(hp: HandProblem, states: list[np.ndarray], model: CostModel
                   ) -> list[np.ndarray | None]:
    """Per event i with single notes at i-1, i, i+1: the three-note costs over the
    states (S_{i-1}, S_i, S_{i+1}); None elsewhere (chords have no three-note rules).
    Music repeats, so each distinct shape of three notes is costed once."""
    n = len(hp.events)
    tri: list[np.ndarray | None] = [None] * n
    single = np.array([st.shape[1] == 1 for st in states], dtype=bool)
    mids = np.flatnonzero(single[:-2] & single[1:-1] & single[2:]) + 1 if n >= 3 else []
    if not len(mids):
        return tri
    ev = hp.events
    x = np.array([e.x[0] if s else 0.0 for e, s in zip(ev, single)])
    sm = np.array([e.semi[0] if s else 0 for e, s in zip(ev, single)], dtype=float)
    t = np.array([e.time_s for e in ev])
    dt = np.maximum((t[mids + 1] - t[mids - 1]) / 2.0, CHORD_DT_S)
    # the costs depend on the shape only: offsets from the first note, and the time step
    geo = np.stack([x[mids] - x[mids - 1], x[mids + 1] - x[mids - 1],
                    sm[mids + 1] - sm[mids - 1], dt], axis=1)
    uniq, inv = np.unique(np.round(geo, 4), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    u = len(uniq)
    r = lambda v: np.repeat(v, 125)
    z = np.zeros(u)
    parts = triple_costs(r(z), r(z), np.tile(_F3[0], u), r(uniq[:, 0]), None,
                         np.tile(_F3[1], u), r(uniq[:, 1]), r(uniq[:, 2]),
                         np.tile(_F3[2], u), r(uniq[:, 3]), model)
    full = sum(parts.values()).reshape(u, 5, 5, 5)
    for j, i in enumerate(mids):
        g = full[inv[j]]
        sa, sb, sc = states[i - 1], states[i], states[i + 1]
        if len(sa) == 5 and len(sb) == 5 and len(sc) == 5:
            tri[i] = g
        else:
            tri[i] = g[np.ix_(sa[:, 0] - 1, sb[:, 0] - 1, sc[:, 0] - 1)]
    return tri


def viterbi2(unary: list[np.ndarray], trans: list[np.ndarray],
             tri: list[np.ndarray | None]) -> tuple[np.ndarray, float]:
    """argmin over paths of Σ unary[i][s_i] + Σ trans[i][s_i, s_{i+1}]
    + Σ tri[i][s_{i-1}, s_i, s_{i+1}] (exact, second order: the DP's state is the pair
    (s_{i-1}, s_i))."""
    n = len(unary)
    if n == 1 or not any(t is not None for t in tri):
        return viterbi(unary, trans)
    V = unary[0][:, None] + trans[0] + unary[1][None, :]  # (S_0, S_1)
    backs = []
    for i in range(1, n - 1):
        g = tri[i]
        tu = trans[i] + unary[i + 1]
        if g is None:
            b = V.argmin(axis=0)  # best previous state per current state
            V = V.min(axis=0)[:, None] + tu
            backs.append(b[:, None].repeat(tu.shape[1], axis=1))
        else:
            M = V[:, :, None] + g
            backs.append(M.argmin(axis=0))
            V = M.min(axis=0) + tu
    path = np.empty(n, dtype=int)
    a, b = np.unravel_index(int(np.argmin(V)), V.shape)
    path[n - 2], path[n - 1] = a, b
    for k in range(n - 3, -1, -1):
        path[k] = backs[k][path[k + 1], path[k + 2]]
    return path, float(V[a, b])


def viterbi(unary: list[np.ndarray], trans: list[np.ndarray]) -> tuple[np.ndarray, float]:
    """argmin over paths of Σ unary[i][s_i] + Σ trans[i][s_i, s_{i+1}] (exact)."""
    n = len(unary)
    v = unary[0].astype(float)
    back = []
    for i in range(n - 1):
        m = v[:, None] + trans[i]
        b = np.argmin(m, axis=0)
        back.append(b)
        v = m[b, np.arange(m.shape[1])] + unary[i + 1]
    path = np.empty(n, dtype=int)
    path[-1] = int(np.argmin(v))
    for i in range(n - 2, -1, -1):
        path[i] = back[i][path[i + 1]]
    return path, float(v[path[-1]])


def transition_breakdown(hp: HandProblem, sol: HandSolution, i: int, model: CostModel,
                         learned: LearnedModel | None = None) -> dict:
    """Cost of the chosen transition from hand event i to i+1, split by rule, plus the
    per-state costs of event i+1 (for the app's cost-breakdown popup). With a learned
    model the rules are scaled by its ergonomic weight and "learned" is its −log P."""
    a, b = hp.events[i], hp.events[i + 1]
    sa = sol.states[i][sol.choice[i]][None, :]
    sb = sol.states[i + 1][sol.choice[i + 1]][None, :]
    inp = transition_inputs(a, sa, b, sb)
    parts = pair_costs(inp["xa"], inp["ba"], inp["fa"], inp["xb"], inp["bb"], inp["fb"],
                       inp["dt"], inp["loud"], model, chord=inp["chord"],
                       leap=inp["leap"], sa=inp["sa"], sb=inp["sb"])
    out = {r: float(np.mean(parts[r])) for r in RULES}
    g = sol.tri[i] if sol.tri else None
    tri_total = 0.0
    if g is not None:  # the three-note rules over events i-1, i, i+1
        c = [hp.events[k] for k in (i - 1, i, i + 1)]
        f = [int(sol.states[k][sol.choice[k]][0]) for k in (i - 1, i, i + 1)]
        dt = max((c[2].time_s - c[0].time_s) / 2.0, CHORD_DT_S)
        tp = triple_costs(c[0].x[0], c[0].semi[0], f[0], c[1].x[0], c[1].semi[0], f[1],
                          c[2].x[0], c[2].semi[0], f[2], dt, model)
        out.update({r: float(tp[r]) for r in TRIPLE_RULES})
        tri_total = float(g[sol.choice[i - 1], sol.choice[i], sol.choice[i + 1]])
    else:
        out.update({r: 0.0 for r in TRIPLE_RULES})
    xs = b.x[None, :]
    vc, _ = chord_costs(xs, sb, b.loud, model)
    out["chord_span"] = float(vc[0])
    out["note"] = float(note_costs(xs, b.black[None, :], sb, b.loud, model).sum())
    if learned is not None:
        w = learned.weights.ergonomic
        out = {k: (v if v >= BIG else w * v) for k, v in out.items()}
        out["learned"] = float(np.mean(learned.lookup(inp["fa"], inp["fb"], inp["sb"] - inp["sa"],
                                                      inp["ba"], inp["bb"])))
    out["total"] = float(sol.trans[i][sol.choice[i], sol.choice[i + 1]]
                         + sol.unary[i + 1][sol.choice[i + 1]] + tri_total)
    return out
