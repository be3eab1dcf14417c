"""A fingering cost model learned from fingered editions: a Markov model over finger pairs
× interval × key colours, per hand in the mirrored frame, with the ergonomic model as its
prior and as a weighted term that keeps the hard rules and the tempo/loudness inputs.

For a transition from key a (finger fa) to key b (finger fb) of one hand the learned cost
is −log P(fb | fa, interval, colours), where the interval is in semitones in the hand's
mirrored frame (positive = away from the thumb side), clipped to ±`MAX_INTERVAL`, and the
colours are those of the two keys (white/black). The probabilities are counts from the
corpus smoothed towards the ergonomic prior (a Dirichlet prior of strength κ):

    P(fb | ctx) = (N(fa, fb, ctx) + κ · Q(fb | fa, ctx)) / (N(fa, ctx) + κ),
    Q(fb | fa, ctx) ∝ exp(−c_erg(fa, fb; ctx) / T)

with c_erg the default ergonomic cost (`costs.pair_costs`) at the reference condition, so
what the corpus never shows is costed as the ergonomic model would. The DP adds

    cost = −log P + ergonomic · c_erg(tempo, loudness)

on every transition (chord transitions: the mean over the note pairs, as the default
model does), and `ergonomic` × the ergonomic per-note, within-chord and three-note costs,
plus a learned cost of every three single notes in a row (fingers × the two moves, each
a leap, step or repeat, `MOVES`) and of every two neighbouring keys of a chord (their
fingers × interval × colours, `CHORD_SHAPE`: how a chord is held, which the pair table
does not see). The counts give the table a start; the averaged
structured perceptron (`training.refine`) then corrects the tables where the exact
Viterbi still disagrees with the editions, decoding loss-augmented (a rival fingering is
favoured by `refine_margin` points per note it gets wrong, so the edition's must win by a
margin: a structured hinge loss rather than the bare perceptron's). The ergonomic term
carries the tempo and loudness dependence of the paper and every impossible transition
stays impossible (`costs.BIG`): the hard rules are untouched.

This module holds the model and its table format; `training.py` fits it.
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from workbench.errors import InputError

MAX_INTERVAL = 16          # semitones; wider intervals share the end bins
N_BINS = 2 * MAX_INTERVAL + 1
COLOURS = ("ww", "wb", "bw", "bb")  # colour of key a, then key b
TABLE_KIND = "learned finger-pair Markov model"
# three-note context: each of the two moves (semitones, mirrored frame) as one of
# MOVES: a leap down (≤ −5), a step or skip down, a repeat, up, a leap up (≥ 5)
MOVES = ("leap_down", "down", "repeat", "up", "leap_up")
MOVE_LEAP = 5
TRI_SHAPE = (5, 5, 5, len(MOVES), len(MOVES))
# within a chord: each two neighbouring keys (ascending in the mirrored frame) as their
# fingers × the interval between them (semitones, 0..MAX_CHORD_INTERVAL, wider shares the
# end bin) × their colours
MAX_CHORD_INTERVAL = 16
CHORD_SHAPE = (5, 5, MAX_CHORD_INTERVAL + 1, len(COLOURS))
BUILTIN_PATH = Path(__file__).resolve().parent / "learned_table.toml"


@dataclass(frozen=True)
class LearnedWeights:
    """How the table is trained and mixed with the ergonomic model. The shipped values
    were chosen by cross-validation inside training folds only
    (`benchmarks/fingering_corpus.py`)."""

    prior_strength: float = 1.0      # κ: pseudo-counts of the ergonomic prior per context
    prior_temperature: float = 3.0   # T: points of ergonomic cost per e-fold of probability
    ergonomic: float = 4.0           # weight of the ergonomic costs beside the learned ones
    refine_epochs: float = 8.0       # passes of the perceptron over the dense scores
    refine_rate: float = 0.05        # its step, in cost points
    refine_margin: float = 1.5       # cost points per wrong note the perceptron's free
    # path is favoured by (loss-augmented decoding: the written fingering must win by a
    # margin that grows with how many notes a rival gets wrong); 0 = the plain perceptron


def interval_bin(interval) -> np.ndarray:
    """Index of the interval bin (semitones, mirrored frame) in the table's third axis."""
    return np.clip(np.asarray(interval, int), -MAX_INTERVAL, MAX_INTERVAL) + MAX_INTERVAL


def colour_index(black_a, black_b) -> np.ndarray:
    """0 ww, 1 wb, 2 bw, 3 bb (`COLOURS`)."""
    return 2 * np.asarray(black_a, int) + np.asarray(black_b, int)


def move_class(interval) -> np.ndarray:
    """Index in `MOVES` of each move (semitones, mirrored frame)."""
    iv = np.asarray(interval, int)
    return np.select([iv <= -MOVE_LEAP, iv < 0, iv == 0, iv < MOVE_LEAP], [0, 1, 2, 3], 4)


def tri_index(f1, f2, f3, move_12, move_23) -> np.ndarray:
    """Flat index into the three-note table (`TRI_SHAPE`) of fingers f1 f2 f3 (1..5)
    playing two moves (semitones, mirrored frame)."""
    return np.ravel_multi_index((np.asarray(f1, int) - 1, np.asarray(f2, int) - 1,
                                 np.asarray(f3, int) - 1, move_class(move_12),
                                 move_class(move_23)), TRI_SHAPE)


def chord_index(f_low, f_high, interval, black_low, black_high) -> np.ndarray:
    """Flat index into the within-chord table (`CHORD_SHAPE`) of neighbouring keys of a
    chord: fingers 1..5 (lower, higher in the mirrored frame), their interval in
    semitones and their colours."""
    return np.ravel_multi_index((np.asarray(f_low, int) - 1, np.asarray(f_high, int) - 1,
                                 np.clip(np.asarray(interval, int), 0, MAX_CHORD_INTERVAL),
                                 colour_index(black_low, black_high)), CHORD_SHAPE)


def cell_index(fa, fb, interval, black_a, black_b) -> np.ndarray:
    """Flat index into a (5, 5, N_BINS, 4) table of each transition (fingers 1..5,
    semitones in the mirrored frame, key colours): what the DP and the training share."""
    return np.ravel_multi_index((np.asarray(fa, int) - 1, np.asarray(fb, int) - 1,
                                 interval_bin(interval), colour_index(black_a, black_b)),
                                (5, 5, N_BINS, 4))


@dataclass
class LearnedModel:
    """`cost[fa-1, fb-1, interval_bin, colour]`: the cost of a transition (−log P(fb | fa,
    interval, colours), refined); `tri[f1-1, f2-1, f3-1, move, move]`: the cost of three
    single notes in a row (zero unless refined, `training.refine`); `chord[f_low-1,
    f_high-1, interval, colours]`: the cost of two neighbouring keys of a chord held by
    those fingers (zero unless refined)."""

    cost: np.ndarray
    tri: np.ndarray = field(default_factory=lambda: np.zeros(TRI_SHAPE))
    weights: LearnedWeights = field(default_factory=LearnedWeights)
    pairs: int = 0            # finger pairs counted in training
    source: str = ""
    chord: np.ndarray = field(default_factory=lambda: np.zeros(CHORD_SHAPE))

    def lookup(self, fa, fb, interval, black_a, black_b) -> np.ndarray:
        """Learned cost of arrays of transitions (fingers 1..5, mirrored semitones)."""
        return self.cost[np.asarray(fa, int) - 1, np.asarray(fb, int) - 1,
                         interval_bin(interval), colour_index(black_a, black_b)]


def write_table(path: str | Path, model: LearnedModel, credits: list[str] | None = None) -> None:
    """The model as TOML: a `[learned]` header (kind, weights, counts) and one `[[cost]]`
    row per finger pair × interval × colours, costs written exactly (float repr), so a
    table read back gives bit-identical costs."""
    lines = ["# A fingering cost table learned by `pianocg fingering-train`.",
             "# cost = -log P(finger_b | finger_a, interval, keys); interval in semitones,",
             "# positive away from the thumb side (up for the right hand, down for the left);",
             "# keys = colours of the two keys (w white, b black); |interval| >= "
             f"{MAX_INTERVAL} shares the end rows."]
    for c in credits or []:
        lines.append(f"# {c}")
    w = asdict(model.weights)
    lines += ["", "[learned]", f'kind = "{TABLE_KIND}"', f"pairs = {int(model.pairs)}",
              f"max_interval = {MAX_INTERVAL}"]
    lines += [f"{k} = {float(v)!r}" for k, v in w.items()]
    for fa in range(5):
        for fb in range(5):
            for ib in range(N_BINS):
                for ci, col in enumerate(COLOURS):
                    lines += ["", "[[cost]]",
                              f"finger_a = {fa + 1}", f"finger_b = {fb + 1}",
                              f"interval = {ib - MAX_INTERVAL}", f'keys = "{col}"',
                              f"cost = {float(model.cost[fa, fb, ib, ci])!r}"]
    for idx in np.ndindex(*TRI_SHAPE):
        f1, f2, f3, m1, m2 = idx
        lines += ["", "[[triple]]", f"fingers = [{f1 + 1}, {f2 + 1}, {f3 + 1}]",
                  f'moves = ["{MOVES[m1]}", "{MOVES[m2]}"]',
                  f"cost = {float(model.tri[idx])!r}"]
    for idx in np.ndindex(*CHORD_SHAPE):
        fl, fh, iv, ci = idx
        lines += ["", "[[chord]]", f"fingers = [{fl + 1}, {fh + 1}]", f"interval = {iv}",
                  f'keys = "{COLOURS[ci]}"', f"cost = {float(model.chord[idx])!r}"]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def is_learned_table(data: dict) -> bool:
    return isinstance(data.get("learned"), dict)


def table_from_toml(path: str | Path, data: dict | None = None) -> LearnedModel:
    """Read a learned table (see `write_table`); every context must be complete."""
    path = Path(path)
    if data is None:
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise InputError(path, f"not a readable TOML cost table ({exc})") from None
    head = data.get("learned")
    if not isinstance(head, dict):
        raise InputError(path, "a learned cost table needs a [learned] header")
    if int(head.get("max_interval", MAX_INTERVAL)) != MAX_INTERVAL:
        raise InputError(path, f"max_interval must be {MAX_INTERVAL}")
    known = {f.name for f in fields(LearnedWeights)}
    try:
        weights = LearnedWeights(**{k: float(v) for k, v in head.items() if k in known})
    except (TypeError, ValueError):
        raise InputError(path, "[learned] weights must be numbers") from None
    if not all(np.isfinite(v) and v >= 0 for v in asdict(weights).values()):
        raise InputError(path, "[learned] weights must be non-negative numbers")
    rows = data.get("cost")
    if not isinstance(rows, list) or not rows:
        raise InputError(path, "a learned cost table needs [[cost]] rows")
    cost = np.full((5, 5, N_BINS, 4), np.nan)
    for i, r in enumerate(rows, start=1):
        try:
            fa, fb, iv = int(r["finger_a"]), int(r["finger_b"]), int(r["interval"])
            ci = COLOURS.index(str(r["keys"]))
            c = float(r["cost"])
        except (KeyError, ValueError, TypeError):
            raise InputError(path, f"row {i}: needs finger_a, finger_b, interval, "
                                   f"keys (ww/wb/bw/bb) and cost") from None
        if not (1 <= fa <= 5 and 1 <= fb <= 5):
            raise InputError(path, f"row {i}: fingers must be 1..5")
        if abs(iv) > MAX_INTERVAL:
            raise InputError(path, f"row {i}: interval {iv} beyond ±{MAX_INTERVAL}")
        if not np.isfinite(c) or c < 0:
            raise InputError(path, f"row {i}: cost must be a non-negative number")
        cost[fa - 1, fb - 1, iv + MAX_INTERVAL, ci] = c
    missing = int(np.isnan(cost).sum())
    if missing:
        raise InputError(path, f"{missing} of {cost.size} finger pair × interval × keys "
                               f"rows are missing")
    return LearnedModel(cost, _triples(path, data.get("triple")), weights,
                        int(head.get("pairs", 0)), str(path), _chords(path, data.get("chord")))


def _triples(path: Path, rows) -> np.ndarray:
    """The three-note table of a learned table file: absent = zeros (a table of finger
    pairs only), otherwise complete."""
    tri = np.full(TRI_SHAPE, np.nan)
    if rows is None:
        return np.zeros(TRI_SHAPE)
    if not isinstance(rows, list):
        raise InputError(path, "[[triple]] must be a list of rows")
    for i, r in enumerate(rows, start=1):
        try:
            f = [int(v) for v in r["fingers"]]
            m = [MOVES.index(str(v)) for v in r["moves"]]
            c = float(r["cost"])
        except (KeyError, ValueError, TypeError):
            raise InputError(path, f"triple row {i}: needs fingers [f1, f2, f3], moves "
                                   f"[two of {', '.join(MOVES)}] and cost") from None
        if len(f) != 3 or len(m) != 2 or not all(1 <= v <= 5 for v in f):
            raise InputError(path, f"triple row {i}: three fingers 1..5 and two moves")
        if not np.isfinite(c) or c < 0:
            raise InputError(path, f"triple row {i}: cost must be a non-negative number")
        tri[f[0] - 1, f[1] - 1, f[2] - 1, m[0], m[1]] = c
    missing = int(np.isnan(tri).sum())
    if missing:
        raise InputError(path, f"{missing} of {tri.size} three-note rows are missing")
    return tri


def _chords(path: Path, rows) -> np.ndarray:
    """The within-chord table of a learned table file: absent = zeros (a table written
    before it existed), otherwise complete."""
    if rows is None:
        return np.zeros(CHORD_SHAPE)
    if not isinstance(rows, list):
        raise InputError(path, "[[chord]] must be a list of rows")
    table = np.full(CHORD_SHAPE, np.nan)
    for i, r in enumerate(rows, start=1):
        try:
            fl, fh = (int(v) for v in r["fingers"])
            iv, ci, c = int(r["interval"]), COLOURS.index(str(r["keys"])), float(r["cost"])
        except (KeyError, ValueError, TypeError):
            raise InputError(path, f"chord row {i}: needs fingers [lower, higher], interval, "
                                   f"keys (ww/wb/bw/bb) and cost") from None
        if not (1 <= fl <= 5 and 1 <= fh <= 5):
            raise InputError(path, f"chord row {i}: fingers must be 1..5")
        if not 0 <= iv <= MAX_CHORD_INTERVAL:
            raise InputError(path, f"chord row {i}: interval {iv} beyond 0..{MAX_CHORD_INTERVAL}")
        if not np.isfinite(c) or c < 0:
            raise InputError(path, f"chord row {i}: cost must be a non-negative number")
        table[fl - 1, fh - 1, iv, ci] = c
    missing = int(np.isnan(table).sum())
    if missing:
        raise InputError(path, f"{missing} of {table.size} chord rows are missing")
    return table


_BUILTIN: LearnedModel | None = None


def builtin_model() -> LearnedModel:
    """The learned model that ships with the project (trained on the public-domain
    fingered editions of the Mutopia Project; see the table's header for credits)."""
    global _BUILTIN
    if _BUILTIN is None:
        _BUILTIN = table_from_toml(BUILTIN_PATH)
    return _BUILTIN
