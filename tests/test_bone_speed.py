"""Bone solver speed work must not change the motion: the two hands solved in two threads
(from the main thread and from a worker thread, as the app calls it) or in two forked
processes give exactly the sequential result, progress still rises to the end and
cancels, a hand's error reaches the caller, and the keyframe polish (compiled bounded
L-BFGS) reaches scipy's L-BFGS-B minimum. (No test of wall time: the benchmark prints it.)"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from workbench.errors import Cancelled, InputError
from workbench.model import Fingering
from workbench.stages import Progress

from pianocg_plugins.bone_solver.anatomy import build_arm
from pianocg_plugins.bone_solver.exercises import scale_arpeggio_exercise
from pianocg_plugins.bone_solver.keyframes import KeyboardSurface
from pianocg_plugins.bone_solver.kinematics import Kinematics, ik_objective
from pianocg_plugins.bone_solver import pipeline
from pianocg_plugins.bone_solver.pipeline import animate, default_workers, fork_safe


def _short(n_events=12):
    score, fing = scale_arpeggio_exercise()
    s = score.truncated(n_events)
    return s, Fingering([fn for fn in fing.notes if fn.event < n_events], source="exercise")


def _same(a, b):
    for h in (0, 1):
        assert np.array_equal(a.q[h], b.q[h])
        assert np.array_equal(a.q_raw[h], b.q_raw[h])
    assert np.array_equal(a.keys_down, b.keys_down)
    assert np.array_equal(a.markers.positions, b.markers.positions, equal_nan=True)
    assert [s.release_s for s in a.strikes] == [s.release_s for s in b.strikes]
    assert [(s.note, s.unreachable) for s in a.unreachable] == \
        [(s.note, s.unreachable) for s in b.unreachable]


@pytest.fixture(scope="module")
def short_pair():
    score, fing = _short()
    return score, fing, animate(score, fing, workers=1)


def test_two_threads_give_the_sequential_motion(short_pair):
    score, fing, seq = short_pair
    par = animate(score, fing, workers=2)
    assert seq.workers == 1 and par.workers == 2
    _same(seq, par)
    # both hands were solved, each with its own CPU account
    assert set(par.hand_cpu_s) == {0, 1}
    assert all(v["keyframes"] > 0 and v["trajectory"] > 0 for v in par.hand_cpu_s.values())


def test_two_threads_from_a_worker_thread(short_pair):
    """The app runs stages in a worker thread: the hands' threads start from there."""
    score, fing, seq = short_pair
    out = {}

    def job():
        try:
            out["anim"] = animate(score, fing, workers=2)
        except BaseException as e:  # pragma: no cover  (reported below)
            out["error"] = e
    t = threading.Thread(target=job)
    t.start()
    t.join(120)
    assert "error" not in out and "anim" in out
    _same(seq, out["anim"])


def _need_fork():
    # pytest runs tests in its main thread; a test that left a thread running would make
    # fork unsafe, which is a fault of that test (a thread just ending gets a moment)
    import time

    for _ in range(50):
        if fork_safe():
            return
        time.sleep(0.1)
    assert fork_safe(), f"threads alive: {threading.enumerate()}"


def test_two_processes_give_the_sequential_motion(short_pair):
    _need_fork()
    score, fing, seq = short_pair
    par = animate(score, fing, workers=2, parallel="process")
    assert par.parallel == "process" and seq.parallel == "none"
    _same(seq, par)
    assert set(par.hand_cpu_s) == {0, 1}
    assert all(v["keyframes"] > 0 and v["trajectory"] > 0 for v in par.hand_cpu_s.values())
    # the solve refers to the strikes the animation lists (sent back as one), not copies
    ids = {id(s) for s in par.strikes}
    for hs in par.hands.values():
        for kf in hs.frames:
            assert all(id(s) in ids for s in kf.strikes.values())
        for es in hs.traj.engagements.values():
            assert all(id(e.strike) in ids for e in es)


def test_processes_by_default_threads_from_a_worker_thread(short_pair):
    """Two workers fork where fork is safe; from a worker thread (the app) they are
    threads, and asking for processes there is refused."""
    _need_fork()
    score, fing, seq = short_pair
    assert animate(score, fing, workers=2).parallel == "process"
    out = {}
    t = threading.Thread(target=lambda: out.setdefault("a", animate(score, fing, workers=2)))
    t.start()
    t.join(120)
    assert out["a"].parallel == "thread"
    _same(seq, out["a"])
    out2 = {}

    def job():
        try:
            animate(score, fing, workers=2, parallel="process")
        except RuntimeError as e:
            out2["e"] = e
    t = threading.Thread(target=job)
    t.start()
    t.join(120)
    assert "fork is unsafe" in str(out2.get("e"))


def test_kernels_the_children_loaded_are_loaded_here_before_the_next_fork(monkeypatch):
    """A kernel a hand's process had to load is loaded in this process before the next
    fork (so the forks inherit it), once."""

    class Fake:
        def __init__(self):
            self.signatures, self.calls = [], []

        def compile(self, sig):
            self.calls.append(sig)
            self.signatures.append(sig)
    fake = Fake()
    monkeypatch.setattr(pipeline, "_kernels", lambda: {("mod", "kern"): fake})
    monkeypatch.setattr(pipeline, "_PENDING", [(("mod", "kern"), ("float64",)),
                                               (("mod", "gone"), ("int64",))])
    pipeline._load_pending()
    assert fake.calls == [("float64",)] and pipeline._PENDING == []
    pipeline._PENDING.append((("mod", "kern"), ("float64",)))
    pipeline._load_pending()                  # already loaded: not again
    assert fake.calls == [("float64",)]


def test_the_hands_compile_nothing_after_the_warm_up():
    """`warm_kernels` (run once per process before the hands fork) leaves the hands'
    processes no kernel to compile or load (each kernel is compiled once, here, not once
    per hand); a later solve in the same process spends no compile time."""
    _need_fork()
    from pianocg_plugins.bone_solver.warmup import ready, warm_kernels

    warm_kernels()
    assert ready() >= 20
    pipeline._PENDING.clear()
    score, fing = _short(16)            # (not the warm-up's passage)
    anim = animate(score, fing, workers=2, parallel="process")
    assert anim.parallel == "process" and pipeline._PENDING == []
    assert anim.compile_s == 0.0 and anim.solve_s > 0.0


def test_no_fork_once_numbas_thread_pool_runs(monkeypatch):
    """A process whose numba thread pool runs (the capture simulator's parallel kernels)
    solves the hands in threads: the pool's threads would not survive a fork."""
    _need_fork()
    from numba.np.ufunc import parallel

    monkeypatch.setattr(parallel, "_is_initialized", True)
    assert not fork_safe()
    score, fing = _short(6)
    assert animate(score, fing, workers=2).parallel == "thread"


def test_a_hands_error_in_its_process_reaches_the_caller(monkeypatch):
    """The child's exception is raised in the caller (bad input keeps its one line), and a
    child that dies without a word is reported, not waited for."""
    _need_fork()
    score, fing = _short(6)
    real = pipeline.build_hand_trajectory

    def bad(arm, *a, **k):
        if arm.side == "L":
            raise InputError("take.txt", "the left hand cannot be played")
        return real(arm, *a, **k)
    monkeypatch.setattr(pipeline, "build_hand_trajectory", bad)
    with pytest.raises(InputError, match="^take.txt: the left hand cannot be played$"):
        animate(score, fing, workers=2, parallel="process")

    def dies(arm, *a, **k):
        import os
        os._exit(3)
    monkeypatch.setattr(pipeline, "build_hand_trajectory", dies)
    with pytest.raises(RuntimeError, match="ended without a result"):
        animate(score, fing, workers=2, parallel="process")


def test_processes_report_progress_and_cancel():
    _need_fork()
    score, fing = _short(8)
    seen = []
    animate(score, fing, workers=2, parallel="process",
            progress=Progress(lambda f, m: seen.append(f)))
    assert len(seen) > 3 and seen[-1] == 1.0
    assert all(b >= a for a, b in zip(seen, seen[1:]))
    p = Progress(lambda f, m: p.cancel())
    with pytest.raises(Cancelled):
        animate(score, fing, workers=2, parallel="process", progress=p)
    assert fork_safe()          # no child left behind as a thread of ours


def test_progress_rises_and_cancel_stops_both_hands():
    score, fing = _short(8)
    seen = []
    animate(score, fing, workers=2, progress=Progress(lambda f, m: seen.append(f)))
    assert seen and seen[-1] == 1.0
    assert all(b >= a for a, b in zip(seen, seen[1:]))
    p = Progress(lambda f, m: p.cancel())     # cancelled at its first report
    with pytest.raises(Cancelled):
        animate(score, fing, workers=2, progress=p)


def test_own_busy_threads_are_not_other_load():
    """The machine's load seen by `default_workers` leaves out this process's own threads
    (BLAS's, started afresh and spinning after the hands' forks, once made every other
    solve run on one thread)."""
    import hashlib
    import time

    stop = threading.Event()

    def spin():                      # hashing a large buffer runs without the GIL
        data = b"x" * (32 << 20)
        while not stop.is_set():
            hashlib.sha256(data)
    ts = [threading.Thread(target=spin) for _ in range(2)]
    for t in ts:
        t.start()
    try:
        time.sleep(0.2)
        # (the most of a few looks: a thread between two hashes waits for the GIL, asleep)
        assert max(pipeline._own_running() for _ in range(5)) >= 3
    finally:
        stop.set()
        for t in ts:
            t.join()
    assert pipeline._own_running() >= 1


def test_default_workers_need_two_free_cores_for_threads():
    import os
    assert default_workers() in (1, 2)
    two = len(os.sched_getaffinity(0)) >= 2
    assert default_workers(0) == (2 if two else 1)
    assert default_workers(64) == 1          # a busy machine: one after the other
    # ... with threads; forked hands share no lock: two wherever there are two cores
    assert default_workers(1, processes=True) == default_workers(64, processes=True) \
        == (2 if two else 1)


def _problem():
    """A keyframe objective of the left arm (contact, clearance, posture, gravity)."""
    arm = build_arm("L")
    kin = Kinematics(arm)
    surf = KeyboardSurface()
    rng = np.random.default_rng(1)
    targets = np.array([400.0, 30.0, 0.0]) + rng.normal(0, 20, (5, 3))
    extra = (targets, np.array([1.0, 0, 1, 0, 0]), np.array([0, 1.0, 0, 1, 1]), 3.0,
             *surf.args(), arm.relaxed * 0.9, np.full(arm.n_q, 5.0), arm.relaxed,
             arm.posture_scale, 1.0, 30.0, 1.0, 0.0)

    args = (*kin.objective_args(), *extra)

    def fg(q):
        return ik_objective(q, *args)
    return fg, arm, args


@pytest.mark.parametrize("start", [0.3, -0.4])
def test_keyframe_polish_reaches_scipys_minimum(start):
    """The compiled bounded L-BFGS of the keyframe polish (`keyframe_lbfgs`) stays within
    the bounds, lowers the objective at every cap of its iterations, and in 400 iterations
    comes within 0.1 % of the minimum scipy's L-BFGS-B finds from the same start."""
    from scipy.optimize import minimize

    from pianocg_plugins.bone_solver.bounded_lbfgs import keyframe_lbfgs

    fg, arm, args = _problem()
    x0 = np.clip(arm.relaxed + start, arm.lo, arm.hi)
    f0 = fg(x0)[0]
    last = f0
    for maxiter in (1, 5, 20, 400):
        x, f, nit, nfev = keyframe_lbfgs(x0, arm.lo, arm.hi, maxiter, 1e-12, 1e-8, False,
                                         args, (np.zeros(5), 0.0, np.zeros(5), np.zeros(5), 0.0))
        assert np.all(x >= arm.lo) and np.all(x <= arm.hi) and 1 <= nit <= maxiter
        assert f == pytest.approx(fg(x)[0]) and f <= last
        last = f
    ref = minimize(fg, x0, jac=True, method="L-BFGS-B", bounds=list(zip(arm.lo, arm.hi)),
                   options={"maxiter": 2000, "ftol": 1e-14, "gtol": 1e-10})
    # (an ill-conditioned objective: scipy takes ~1000 evaluations to its minimum)
    assert last <= ref.fun + 1e-3 * abs(ref.fun)
    assert last < 0.5 * f0


@pytest.mark.parametrize("with_wrist", [True, False])
def test_arrow_solve_is_the_dense_solve(with_wrist):
    """The hand IK's block (arrow) Cholesky solve gives the dense solution, with some
    coordinates held at a bound (not free) and fingers in any column order."""
    from pianocg_plugins.bone_solver.trajectory import _arrow_solve

    rng = np.random.default_rng(7)
    blocks = [4, 3, 3, 3, 3]
    nw = 2 if with_wrist else 0
    m = nw + sum(blocks)
    owner = np.concatenate([np.full(nw, -1)] + [np.full(b, f) for f, b in enumerate(blocks)])
    order = rng.permutation(m)          # columns of fingers and wrist interleaved
    owner = owner[order]
    J = rng.normal(size=(40, m))
    for r in range(40):                 # a row moves one finger (and the wrist) only
        f = r % 5
        J[r, (owner != f) & (owner != -1)] = 0.0
    H = J.T @ J + 0.1 * np.eye(m)
    g = rng.normal(size=m)
    free = np.ones(m, bool)
    free[[1, 6]] = False
    mu = 1e-3
    perm = np.concatenate([np.flatnonzero(owner == f) for f in range(5)]
                          + [np.flatnonzero(owner == -1)]).astype(np.int64)
    bs, be = np.empty(m, np.int64), np.empty(m, np.int64)
    for r, c in enumerate(perm):
        f = owner[c]
        blk = np.flatnonzero(owner[perm] == f)
        bs[r], be[r] = (blk[0], blk[-1] + 1) if f >= 0 else (0, m)
    x = np.zeros(m)
    _arrow_solve(H, g, mu, free, np.zeros((m, m)), x, np.zeros(m), perm, bs, be)
    Hf = (H + mu * np.diag(np.diag(H) + 1.0))[np.ix_(free, free)]
    want = np.zeros(m)
    want[free] = np.linalg.solve(Hf, g[free])
    assert np.allclose(x, want, rtol=1e-10, atol=1e-12)
    assert np.all(x[~free] == 0.0)


@pytest.mark.parametrize("side", ["R", "L"])
def test_coordinate_axis_rotation_step_is_the_general_one(side):
    """A rotation about ±x, ±y or ±z (every joint axis but the thumb's) mixes two columns
    in place (`_axis_step`): the poses it gives are bit for bit those of the general
    axis–angle product (the local-rotation path, which always takes the general one)."""
    from pianocg_plugins.bone_solver.kinematics import fk_batch_kernel, points_batch_kernel

    arm = build_arm(side)
    kin = Kinematics(arm)
    axes = np.abs(arm.dof_axis)
    assert (np.isclose(axes.max(axis=1), 1.0)).sum() >= 20      # most axes take the fast step
    rng = np.random.default_rng(11)
    q = arm.lo + (arm.hi - arm.lo) * rng.random((300, arm.n_q))
    th = kin.thetas(q)
    fast = points_batch_kernel(th, *kin._geom)        # rotations not kept: the fast step
    general, _, _ = fk_batch_kernel(th, *kin._geom)   # local rotations kept: the general one
    assert np.array_equal(fast, general)
    # and a pose is the one its joint angles say: the elbow is the upper arm's length away
    # from the shoulder whatever the angles
    d = np.linalg.norm(fast[:, 1] - fast[:, 0], axis=1)
    assert np.allclose(d, d[0])
