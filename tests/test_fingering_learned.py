"""The learned fingering cost model: training from fingered PIG files, the table format and
its round trip, hard rules and tempo/loudness inputs under it, `pianocg fingering-train`."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.cli import main as cli_main
from workbench.errors import InputError
from workbench.io import read_score
from workbench.model import RIGHT, Note, Score, group_events
from workbench.model.keyboard import note_name

from pianocg_plugins.fingering.check import violations
from pianocg_plugins.fingering.dp import path_cost
from pianocg_plugins.fingering.learned import (MAX_INTERVAL, LearnedWeights, builtin_model,
                                               table_from_toml, write_table)
from pianocg_plugins.fingering.solver import FingeringSolver
from pianocg_plugins.fingering.training import (count_pairs, examples_of, fit, path_cells,
                                                refine, train)
from pianocg_plugins.fingering.dp import solve_terms

# a five-finger figure whose "edition" fingering is unusual: 1-2-4 on C-D-E (not 1-2-3)
FIGURE = [60, 62, 64, 62, 60, 62, 64, 62]
EDITION = [1, 2, 4, 2, 1, 2, 4, 2]


def write_pig_file(path, pitches, fingers, hand=0, step=0.25):
    lines = ["//Version: PianoFingering_v170101"]
    for i, (p, f) in enumerate(zip(pitches, fingers)):
        sf = f if hand == 0 else -f
        lines.append(f"{i}\t{i * step:.6f}\t{(i + 1) * step:.6f}\t{note_name(p)}\t64\t80\t{hand}\t{sf}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def mono(pitches, step=0.5, tempo=100):
    notes = [Note(pitch=p, hand=RIGHT, position=i * step, duration=step, id=i)
             for i, p in enumerate(pitches)]
    return Score(group_events(notes), tempo_bpm=tempo)


def test_counts_and_probabilities(tmp_path):
    """Counting sees each consecutive fingered pair once, finger 0 breaks the chain, and
    every context's probabilities sum to one."""
    pig = write_pig_file(tmp_path / "a.txt", [60, 62, 64, 65], [1, 2, 0, 4])
    c = count_pairs(read_score(pig))
    assert c.sum() == 1  # only C-D (1→2) has both fingers
    assert c[0, 1, MAX_INTERVAL + 2, 0] == 1
    m = fit(c, LearnedWeights(prior_strength=2.0))
    p = np.exp(-m.cost).sum(axis=1)
    assert np.allclose(p, 1.0, atol=1e-6)
    # the observed finger gains probability over the prior alone
    prior = fit(np.zeros_like(c), LearnedWeights(prior_strength=2.0))
    assert m.cost[0, 1, MAX_INTERVAL + 2, 0] < prior.cost[0, 1, MAX_INTERVAL + 2, 0]


def test_learned_model_follows_its_corpus_and_round_trips(tmp_path):
    """Trained on an edition that fingers the figure 1-2-4, the model plays it 1-2-4 where
    the ergonomic model alone does not; the table written and read back gives the same
    costs and the same fingerings."""
    pigs = [write_pig_file(tmp_path / f"e{k}.txt", FIGURE * 4, EDITION * 4) for k in range(3)]
    model = train([read_score(p) for p in pigs], LearnedWeights(prior_strength=1.0, ergonomic=0.5))
    score = mono(FIGURE * 2)
    ours = np.abs(FingeringSolver(score, learned=model).solve().fingering.fingers())
    erg = np.abs(FingeringSolver(score).solve().fingering.fingers())
    want = np.array(EDITION * 2)
    assert (ours == want).mean() > 0.85
    assert (erg == want).mean() < (ours == want).mean()
    write_table(tmp_path / "t.toml", model)
    back = table_from_toml(tmp_path / "t.toml")
    assert np.array_equal(back.cost, model.cost) and back.weights == model.weights
    again = np.abs(FingeringSolver(score, learned=back).solve().fingering.fingers())
    assert np.array_equal(again, ours)


def test_refinement_makes_the_written_fingering_cheaper(tmp_path):
    """The perceptron moves the written fingering's cost below the free path's on what it
    was trained on, a table shift leaves every fingering as it was, and the learned cells
    of a path add up to its learned cost."""
    figure = [60, 64, 62, 65, 64, 67, 65, 69]
    edition = [1, 3, 2, 4, 3, 5, 4, 5]  # an unusual fingering to learn
    pig = write_pig_file(tmp_path / "e.txt", figure * 3, edition * 3)
    score = read_score(pig)
    w = LearnedWeights(prior_strength=1.0, ergonomic=1.0)
    start = fit(np.zeros_like(count_pairs(score)), w)  # the prior alone: no counts
    ex = examples_of(score)
    assert len(ex) == 1
    free, pinned = ex[0]
    margin = lambda m: (path_cost(solve_terms(pinned, m), solve_terms(pinned, m).choice)
                        - solve_terms(free, m).cost)
    done = refine(start, ex, epochs=10, rate=0.2)
    assert margin(start) > 1e-6        # before: the model prefers another fingering
    assert margin(done) <= 1e-6        # after: the written one is (one of) the cheapest
    got = solve_terms(free, done).choice
    fingers = [int(st[c][0]) for st, c in zip(free.states, got)]
    assert fingers == edition * 3
    shifted = type(done)(done.cost + 3.0, done.tri + 1.0, done.weights)
    assert np.array_equal(solve_terms(free, shifted).choice, got)
    cells, wts = path_cells(free, got)
    theta = np.concatenate([done.cost.ravel(), done.tri.ravel()])
    zero = type(done)(np.zeros_like(done.cost), np.zeros_like(done.tri), done.weights)
    learned_part = solve_terms(free, done).cost - path_cost(solve_terms(free, zero), got)
    assert np.isclose(float(np.dot(theta[cells], wts)), learned_part)


def test_loss_augmented_refinement_wins_by_a_margin(tmp_path):
    """With a margin the perceptron trains until the written fingering beats every rival
    by that margin per note the rival gets wrong: decoded with the margin's handicap the
    written fingering still wins, and without it (what the solver does) it is chosen."""
    figure = [60, 64, 62, 65, 64, 67, 65, 69]
    edition = [1, 3, 2, 4, 3, 5, 4, 5]
    score = read_score(write_pig_file(tmp_path / "e.txt", figure * 3, edition * 3))
    w = LearnedWeights(prior_strength=1.0, ergonomic=1.0)
    start = fit(np.zeros_like(count_pairs(score)), w)
    ex = examples_of(score)
    free, _ = ex[0]
    assert free.wrong is not None and len(free.wrong) == len(free.states)
    for st, k in zip(free.states, free.wrong):  # each state's count of contradicted fingers
        assert k.shape == (len(st),) and k.min() == 0
    done = refine(start, ex, epochs=30, rate=0.2, margin=0.5)
    for m in (0.5, 0.0):
        got = solve_terms(free, done, margin=m).choice
        assert [int(st[c][0]) for st, c in zip(free.states, got)] == edition * 3


def test_builtin_model_fingers_textbook_scales():
    """C major over two octaves, both hands, with the shipped model: the right hand
    exactly as the textbook; the left from 5 to 1 with the fewest crossings (3), the
    groups possibly placed 4321-321 (the model does not know where the tonic falls)."""
    up = [60, 62, 64, 65, 67, 69, 71, 72, 74, 76, 77, 79, 81, 83, 84]
    model = builtin_model()
    res = FingeringSolver(mono(up), learned=model).solve()
    right = np.abs(res.fingering.fingers())
    # "costly" is judged on the ergonomic strain, not on the learned log-probabilities
    assert not [p for p in res.problems if p.kind in ("costly_transition", "impossible")]
    assert right.tolist() == [1, 2, 3, 1, 2, 3, 4, 1, 2, 3, 1, 2, 3, 4, 5]
    notes = [Note(pitch=p - 24, hand=1, position=i * 0.5, duration=0.5, id=i)
             for i, p in enumerate(up)]
    left = np.abs(FingeringSolver(Score(group_events(notes), tempo_bpm=100),
                                  learned=model).solve().fingering.fingers())
    textbook = np.array([5, 4, 3, 2, 1, 3, 2, 1, 4, 3, 2, 1, 3, 2, 1])
    assert left[0] == 5 and left[-1] == 1
    assert int(np.sum((left[:-1] == 1) & (left[1:] > 1))) == 3
    assert int(np.sum(left == textbook)) >= 11


def test_builtin_model_keeps_hard_rules_and_tempo_loudness():
    """The shipped learned model: valid outputs on scales and chords, and the same
    repeated-note passage fingered differently slow-piano and fast-forte."""
    model = builtin_model()
    assert model.pairs > 1000
    up = [60, 62, 64, 65, 67, 69, 71, 72, 74, 76, 77, 79, 81, 83, 84]
    res = FingeringSolver(mono(up + up[::-1][1:]), learned=model).solve()
    assert violations(res.fingering) == []
    f = np.abs(res.fingering.fingers())
    assert f[0] == 1 and f[len(up) - 1] == 5
    notes = [Note(pitch=p, hand=RIGHT, position=0.0 + k, duration=1.0, id=3 * k + j)
             for k, ch in enumerate([(60, 64, 67), (62, 65, 69), (60, 64, 67), (55, 60, 64, 67)])
             for j, p in enumerate(ch[:3])]
    res = FingeringSolver(Score(group_events(notes), tempo_bpm=100), learned=model).solve()
    assert violations(res.fingering) == []
    pitches = [67, 67, 67, 67, 69, 69, 69, 69, 71, 71, 71, 71, 72, 71, 69, 67, 65, 64, 62, 60]
    score = mono(pitches, step=0.25, tempo=60)
    slow = FingeringSolver(score, tempo_bpm=60, dynamic="pp", learned=model).solve().fingering
    fast = FingeringSolver(score, tempo_bpm=176, dynamic="ff", learned=model).solve().fingering
    assert violations(slow) == [] and violations(fast) == []
    assert (slow.fingers() != fast.fingers()).sum() >= 2


def test_malformed_learned_tables_are_bad_input(tmp_path):
    model = fit(np.zeros((5, 5, 2 * MAX_INTERVAL + 1, 4)))
    good = tmp_path / "good.toml"
    write_table(good, model)
    text = good.read_text(encoding="utf-8")
    cut = tmp_path / "cut.toml"
    cut.write_text(text[: text.rindex("[[cost]]")], encoding="utf-8")
    with pytest.raises(InputError, match="missing"):
        table_from_toml(cut)
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('keys = "ww"', 'keys = "xx"', 1), encoding="utf-8")
    with pytest.raises(InputError, match="keys"):
        table_from_toml(bad)
    tri = tmp_path / "tri.toml"
    tri.write_text(text[: text.rindex("[[triple]]")], encoding="utf-8")
    with pytest.raises(InputError, match="three-note"):
        table_from_toml(tri)
    neg = tmp_path / "neg.toml"
    neg.write_text(text.replace("ergonomic = ", "ergonomic = -", 1), encoding="utf-8")
    with pytest.raises(InputError, match="non-negative"):
        table_from_toml(neg)


def test_cli_fingering_train_and_cost_table(tmp_path, capsys):
    pig = write_pig_file(tmp_path / "e.txt", FIGURE * 4, EDITION * 4)
    table = tmp_path / "t.toml"
    assert cli_main(["fingering-train", str(pig), "-o", str(table)]) == 0
    out = tmp_path / "out.txt"
    assert cli_main(["fingering", str(pig), "-o", str(out), "--cost-table", str(table)]) == 0
    got = [abs(int(line.split("\t")[-1])) for line in out.read_text().splitlines()[1:]]
    assert len(got) == len(FIGURE) * 4 and all(1 <= g <= 5 for g in got)
    # the command trains what `train` does: the same table, bit for bit
    direct = train([read_score(pig)], builtin_model().weights)
    back = table_from_toml(table)
    assert np.array_equal(back.cost, direct.cost) and np.array_equal(back.tri, direct.tri)
    assert back.weights == direct.weights
    capsys.readouterr()
    # bad inputs: one line naming the file, exit 2
    bare = write_pig_file(tmp_path / "bare.txt", FIGURE, [0] * len(FIGURE))
    for argv, name in ((["fingering-train", str(tmp_path / "none.txt"), "-o", str(table)], "none.txt"),
                       (["fingering-train", str(bare), "-o", str(table)], "bare.txt"),
                       (["fingering-train", str(pig), "-o", str(tmp_path / "t.csv")], "t.csv")):
        assert cli_main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and name in err
    broken = tmp_path / "broken.toml"
    broken.write_text("[learned]\nkind = 'x'\n[[cost]]\nfinger_a = 9\n", encoding="utf-8")
    assert cli_main(["fingering", str(pig), "-o", str(out), "--cost-table", str(broken)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "broken.toml" in err


def test_cli_default_is_the_learned_model_and_ergonomic_on_request(tmp_path):
    """`pianocg fingering` uses the shipped learned model unless `--model ergonomic`."""
    pitches = [60, 62, 64, 65, 67, 65, 64, 62, 60, 64, 67, 72, 67, 64, 60, 59, 60]
    pig = write_pig_file(tmp_path / "in.txt", pitches, [0] * len(pitches))
    score = read_score(pig)
    want = {"learned": FingeringSolver(score, use_given=False, learned=builtin_model()),
            "ergonomic": FingeringSolver(score, use_given=False)}
    a, b = (want[k].solve().fingering.fingers() for k in ("learned", "ergonomic"))
    assert (a != b).any()  # the passage tells the two models apart
    for name, extra in (("learned", []), ("ergonomic", ["--model", "ergonomic"])):
        out = tmp_path / f"{name}.txt"
        assert cli_main(["fingering", str(pig), "-o", str(out), *extra]) == 0
        got = [int(line.split("\t")[-1]) for line in out.read_text().splitlines()[1:]]
        assert got == want[name].solve().fingering.fingers().tolist()
        assert violations(want[name].last.fingering) == []


def write_chord_pig(path, chords, fingers, step=0.5):
    """A right-hand PIG file of chords (each a list of pitches, fingers bottom to top)."""
    lines = ["//Version: PianoFingering_v170101"]
    k = 0
    for i, (ch, fs) in enumerate(zip(chords, fingers)):
        for p, f in zip(ch, fs):
            lines.append(f"{k}\t{i * step:.6f}\t{(i + 1) * step:.6f}\t{note_name(p)}\t64\t80\t0\t{f}")
            k += 1
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_within_chord_table_learns_how_a_chord_is_held(tmp_path):
    """Trained on an edition that holds C-E-G as 1-2-4 (the ergonomic model: 1-3-5), the
    within-chord table makes the model hold it so, and survives the table's round trip."""
    chords = [[60, 64, 67], [62, 65, 69]] * 6
    held = [[1, 2, 4], [1, 2, 4]] * 6
    pig = write_chord_pig(tmp_path / "c.txt", chords, held)
    model = train([read_score(pig)], LearnedWeights(prior_strength=1.0, ergonomic=1.0,
                                                    refine_rate=0.2))
    assert np.ptp(model.chord) > 0  # the perceptron moved the chord table
    score = read_score(pig)
    erg = np.abs(FingeringSolver(score, use_given=False).solve().fingering.fingers())
    ours = np.abs(FingeringSolver(score, use_given=False, learned=model).solve().fingering.fingers())
    want = np.array([f for fs in held for f in fs])
    assert (erg == want).mean() < 0.8
    assert (ours == want).mean() > 0.9
    write_table(tmp_path / "t.toml", model)
    back = table_from_toml(tmp_path / "t.toml")
    assert np.array_equal(back.chord, model.chord)
    again = np.abs(FingeringSolver(score, use_given=False, learned=back).solve().fingering.fingers())
    assert np.array_equal(again, ours)
