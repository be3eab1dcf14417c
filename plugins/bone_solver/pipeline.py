"""The whole bone-model solve: score + fingering -> keyframes -> trajectories -> Motion.

`animate()` runs both hands (each arm is independent: the torso is fixed) and returns an
`Animation` holding the per-hand trajectories, the strikes, the sampled `Motion` (one
skeleton: a fixed torso root, both arms) and the virtual markers `Capture`.

The two hands are solved at the same time (`workers=2`, the default when two cores are
free: `default_workers`). They share nothing but the strikes list, each hand reading and
changing only its own strikes, so the result is bit-identical to solving them one after
the other (`workers=1`, also used on a one-core or busy machine). How (`parallel`):

* "process" — each hand in a forked process (`_fork_hands`), its solve and its strikes
  sent back: no lock between the hands. Much of a hand's solve is short Python steps (the
  keyframes' restarts, the plans' set-up), which two threads can only take turns at:
  on Maple Leaf the two threads lost 1.5 s of 9 to that. Used when fork is safe: from the
  main thread of a process running no other thread (the command line, the benchmarks).
  Every kernel is made ready here before the forks (`warmup.warm_kernels`, once per
  process: compiled, or loaded from numba's cache), so neither hand compiles one; the
  compiled kernels a fork finds loaded here it inherits; those its children had to
  load from numba's cache are loaded here before the next fork (`_load_pending`), so a
  one-off solve (the command line) pays that once per child, in parallel.
* "thread" — one thread per hand: the long compiled kernels release the GIL. Used from
  the Qt app's worker thread, where fork is unsafe.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import sys
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from workbench.model import Fingering, Motion, Score, Skeleton

from .anatomy import ArmModel, build_arm, load_anatomy
from .keyframes import (IKSettings, Keyframe, Strike, follow_unisons, group_keyframes,
                        plan_releases, solve_keyframes, strikes_from)
from .kinematics import Kinematics
from .markers import arm_markers, markers_capture
from .trajectory import HandTrajectory, TrajectorySettings, build_hand_trajectory

LEAD_IN_S = 0.5
TAIL_S = 0.6


@dataclass
class HandSolve:
    arm: ArmModel
    kin: Kinematics
    frames: list[Keyframe]
    traj: HandTrajectory | None


@dataclass
class Animation:
    hands: dict[int, HandSolve]
    strikes: list[Strike]
    unreachable: list[Strike]
    rate: float
    times: np.ndarray                 # frame times in the motion clock
    time_offset_s: float              # motion clock = score clock + offset
    motion: Motion | None = None
    markers: object | None = None
    q: dict[int, np.ndarray] = field(default_factory=dict)   # sampled (clamped) q per hand
    q_raw: dict[int, np.ndarray] = field(default_factory=dict)
    keys_down: np.ndarray | None = None
    solve_s: float = 0.0
    # where the time went: per hand the thread's CPU seconds of its keyframes and its
    # trajectory, and the wall seconds of the stages ("hands", "sample")
    hand_cpu_s: dict[int, dict[str, float]] = field(default_factory=dict)
    stage_s: dict[str, float] = field(default_factory=dict)
    workers: int = 1
    parallel: str = "none"              # how the hands ran: "process", "thread" or "none"
    others_running: int | None = None   # other runnable threads when `workers` was chosen
    # seconds spent compiling (or loading from numba's cache) the kernels before the solve
    # (`warmup.warm_kernels`: once per process, before the hands fork); not in `solve_s`
    compile_s: float = 0.0


def _with_blas_limited(fn):
    try:
        import scipy.optimize  # noqa: F401  (load its BLAS before limiting it)
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover
        return fn()
    # One BLAS thread: the solver's own linear algebra is compiled loops, and what numpy
    # still hands to BLAS (small products) is slower with a thread pool.
    with threadpool_limits(1):
        return fn()


def _own_running() -> int:
    """Runnable threads of this process (Linux; this one included). After the hands'
    forks, BLAS's worker threads here are started afresh and spin a moment: ours, not
    another program's load."""
    n = 0
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                n += f.read().rsplit(")", 1)[1].split()[0] == "R"
        except (OSError, IndexError):  # (a thread that just ended)
            pass
    return max(n, 1)


def _others_running(samples: int = 3, gap_s: float = 0.001) -> int | None:
    """Runnable threads of the whole machine other than this process's (Linux), or None:
    the least of a few looks a millisecond apart (a busy process is runnable in every look,
    a passing one in few)."""
    seen = []
    try:
        for i in range(samples):
            if i:
                time.sleep(gap_s)
            with open("/proc/loadavg") as f:
                running = int(f.read().split()[3].split("/")[0])
            seen.append(max(running - _own_running(), 0))
    except (OSError, ValueError, IndexError):  # pragma: no cover  (not Linux)
        return None
    return min(seen)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover  (not Linux)
        return os.cpu_count() or 1


def default_workers(others: int | None = None, processes: bool = False) -> int:
    """Workers for the two hands: with `processes` (the hands forked), 2 wherever there
    are two cores; with threads, 2 only when two cores are free for this process, else 1
    (`others`: the other runnable threads, looked up when not given).

    On a machine whose cores are busy with other work, a second thread brings nothing
    (the process gets its share of the CPU however many threads it runs) and costs the
    hand-overs of the GIL, so threads then solve the hands one after the other. Two
    processes share no lock: on a core another program holds for a moment, they still
    finish sooner than one (a kernel thread runnable at the look once made the exercise
    solve one hand after the other, 0.100 x music instead of 0.055)."""
    n = _cores()
    if processes:
        return 2 if n >= 2 else 1
    busy = _others_running() if others is None else others
    free = n - (busy or 0)
    return 2 if n >= 2 and free >= 2 else 1


def animate(score: Score, fingering: Fingering, *, rate: float = 120.0, preset: str = "medium",
            loudness_scale: float = 1.0, multistart: int = 4, iterations: int = 6,
            seed: int = 0, tempo_bpm: float | None = None, anatomy: dict | None = None,
            fingering_path: str | None = None, progress=None,
            workers: int | None = None, parallel: str | None = None,
            compile_first: bool = True) -> Animation:
    """Solve both hands and sample the motion. `workers`: 1 solves the hands one after
    the other, 2 at the same time (same result); None: `default_workers()`. `parallel`
    (with two workers): "process" or "thread" (see the module's docstring); None: processes
    where `fork_safe()`, else threads. `compile_first`: make every kernel ready here
    first (`warmup.warm_kernels`, once per process; its seconds in `compile_s`), so that
    neither hand compiles one."""
    if parallel not in (None, "process", "thread"):
        raise ValueError(f"parallel: {parallel!r} (process, thread or None)")
    can_fork = parallel != "thread" and fork_safe()
    others = _others_running() if workers is None else None
    workers = (default_workers(others, can_fork) if workers is None
               else max(1, min(int(workers), 2)))
    if workers >= 2 and parallel == "process" and not can_fork:
        raise RuntimeError("parallel='process': fork is unsafe here (not the main thread "
                           "of a single-threaded process, or no fork)")
    mode = "none" if workers < 2 else "process" if can_fork else "thread"
    compile_s = 0.0
    if compile_first:
        from .warmup import warm_kernels
        compile_s = warm_kernels()
    anim = _with_blas_limited(lambda: _animate(
        score, fingering, rate, preset, loudness_scale, multistart, iterations, seed,
        tempo_bpm, anatomy, fingering_path, progress, workers, mode))
    anim.others_running = others
    anim.compile_s = compile_s
    return anim


# kernels the last hands' processes loaded from numba's cache that this process has not
# ((module, name), signature): loaded here before the next fork
_PENDING: list[tuple] = []


def fork_safe() -> bool:
    """Whether the hands may be solved in forked processes: on Linux (macOS's system
    libraries are not safe across fork), from the main thread of a process with no other
    Python thread and no numba thread pool started (a fork copies only the calling thread;
    a lock another thread held would stay locked in the child)."""
    return (sys.platform.startswith("linux")
            and "fork" in multiprocessing.get_all_start_methods()
            and threading.current_thread() is threading.main_thread()
            and threading.active_count() == 1
            and not _numba_pool_started())


def _numba_pool_started() -> bool:
    """Whether numba's thread pool for parallel kernels runs in this process (the capture
    simulator's cameras use one)."""
    try:
        from numba.np.ufunc import parallel
    except ImportError:  # pragma: no cover  (another numba)
        return False
    return bool(getattr(parallel, "_is_initialized", False))


class _Aborted(Exception):
    """Raised in a hand's thread once the other hand failed (the error is the other's)."""


class _HandProgress:
    """Progress of the hands solved at the same time, as one rising fraction: the mean
    of the hands' own fractions (a lock keeps the reports in order)."""

    def __init__(self, prog, lo: float, hi: float) -> None:
        self.prog, self.lo, self.hi = prog, lo, hi
        self.frac = {0: 0.0, 1: 0.0}
        self.lock = threading.Lock()
        self.failed = threading.Event()

    def hand(self, h: int):
        def report(f, m=""):
            if self.failed.is_set():
                raise _Aborted()
            with self.lock:
                self.frac[h] = max(self.frac[h], float(f))
                self.prog(self.lo + (self.hi - self.lo) * 0.5 * (self.frac[0] + self.frac[1]), m)
        return report


def _solve_hand(hand: int, side: str, preset: str, anatomy: dict, strikes: list[Strike],
                tset: TrajectorySettings, prog) -> tuple[HandSolve, list[Strike], dict]:
    """One hand: its keyframes and their poses, then its trajectory. Touches only the
    strikes of this hand. Returns the solve, its unreachable strikes (those that cannot be
    placed, then those out of reach) and the thread's CPU seconds per part."""
    c0 = time.thread_time()
    arm = build_arm(side, preset, anatomy)
    kin = Kinematics(arm)
    frames, unreachable = group_keyframes(strikes, hand)
    if not frames:
        return HandSolve(arm, kin, [], None), unreachable, {}
    unreachable += solve_keyframes(arm, kin, frames, IKSettings(),
                                   lambda f, m="": prog(0.5 * f, m))
    c1 = time.thread_time()
    # unreachable strikes keep their keyframe pose but are not required to sound
    traj = build_hand_trajectory(arm, kin, frames, tset, lambda f, m="": prog(0.5 + 0.5 * f, m))
    cpu = {"keyframes": c1 - c0, "trajectory": time.thread_time() - c1}
    return HandSolve(arm, kin, frames, traj), unreachable, cpu


def _kernels() -> dict:
    """This plugin's compiled kernels (numba dispatchers), by (module, name)."""
    from numba.core.dispatcher import Dispatcher

    pkg = __name__.rsplit(".", 1)[0] + "."
    return {(m, n): o for m, mod in list(sys.modules.items()) if m.startswith(pkg)
            for n, o in vars(mod).items() if isinstance(o, Dispatcher)}


def _hand_child(conn, hand: int, side: str, preset: str, anatomy: dict,
                strikes: list[Strike], tset: TrajectorySettings) -> None:
    """One hand's solve in a forked process: sends progress ("progress", f, m), then either
    ("done", solve, indices and objects of the hand's strikes, kernels compiled here) —
    one pickle, so the solve refers to those very strike objects — or ("error", exc)."""
    try:
        before = {k: set(d.signatures) for k, d in _kernels().items()}
        last = [-1.0, 0.0]

        def prog(f, m=""):
            now = time.perf_counter()
            if f >= 1.0 or f - last[0] >= 0.01 or now - last[1] >= 0.05:
                last[:] = [f, now]
                conn.send(("progress", float(f), m))
        res = _solve_hand(hand, side, preset, anatomy, strikes, tset, prog)
        own = [i for i, s in enumerate(strikes) if s.hand == hand]
        new = [(k, sig) for k, d in _kernels().items() for sig in d.signatures
               if sig not in before.get(k, ())]
        conn.send(("done", res, own, [strikes[i] for i in own], new))
    except BaseException as e:  # (sent to the parent, which raises it)
        tb = traceback.format_exc()
        try:
            pickle.loads(pickle.dumps(e))
        except Exception:
            e = RuntimeError(f"{type(e).__name__}: {e}")
        if hasattr(e, "add_note"):
            e.add_note(f"(in the {side} hand's solve process)\n{tb}")
        for err in (e, RuntimeError(f"{type(e).__name__}: {e}")):
            try:
                conn.send(("error", err))
                break
            except Exception:  # (unpicklable, or the parent gone: it cancelled)
                pass
    finally:
        conn.close()


def _fork_hands(sides, preset: str, anatomy: dict, strikes: list[Strike],
                tset: TrajectorySettings, hp: _HandProgress):
    """Both hands at once, each in a forked process (see the module's docstring). The
    hands' strikes in `strikes` are replaced by the solved ones (changed in place);
    returns the hands' results in `sides` order and {id(old strike): new strike}."""
    from multiprocessing.connection import wait

    _load_pending()
    ctx = multiprocessing.get_context("fork")
    kids = []
    finished = False
    try:
        for hand, side in sides:
            rd, wr = ctx.Pipe(duplex=False)
            p = ctx.Process(target=_hand_child, args=(wr, hand, side, preset, anatomy, strikes,
                                                      tset), daemon=True,
                            name=f"bone-hand-{side}")
            p.start()
            wr.close()
            kids.append((hand, p, rd))
        reports = {hand: hp.hand(hand) for hand, _, _ in kids}
        done: dict[int, tuple] = {}
        open_ = {rd: (hand, p) for hand, p, rd in kids}
        while open_:
            for rd in wait(list(open_)):
                hand, p = open_[rd]
                try:
                    msg = rd.recv()
                except EOFError:
                    p.join()
                    raise RuntimeError(f"the {'RL'[hand]} hand's solve process ended without "
                                       f"a result (exit code {p.exitcode})") from None
                if msg[0] == "progress":
                    reports[hand](msg[1], msg[2])
                    continue
                del open_[rd]
                if msg[0] == "error":
                    raise msg[1]
                done[hand] = msg[1:]
        finished = True
    finally:
        for _, p, rd in kids:
            p.join(timeout=2.0 if finished else 0.0)   # (done: let it exit on its own)
            if p.is_alive():
                p.terminate()
                p.join()
            rd.close()
    swapped: dict[int, Strike] = {}
    out = []
    for hand, _ in sides:
        res, own, mine, new = done[hand]
        for i, s in zip(own, mine):
            swapped[id(strikes[i])] = s
            strikes[i] = s
        _PENDING.extend(x for x in new if x not in _PENDING)
        out.append(res)
    return out, swapped


def _load_pending() -> None:
    """Load here the kernels the last hands' processes had to load (`_PENDING`), so that
    the next forks inherit them instead of each loading them again."""
    if not _PENDING:
        return
    compiled = _kernels()
    for k, sig in _PENDING:
        d = compiled.get(k)
        if d is not None and sig not in d.signatures:
            try:
                d.compile(sig)
            except Exception:  # pragma: no cover  (only a head start, never needed)
                pass
    _PENDING.clear()


def _animate(score, fingering, rate, preset, loudness_scale, multistart, iterations, seed,
             tempo_bpm, anatomy, fingering_path, progress, workers=1, mode="none") -> Animation:
    t0 = time.perf_counter()
    prog = progress or (lambda f, m="": None)
    anatomy = anatomy or load_anatomy()
    strikes = strikes_from(score, fingering, tempo_bpm=tempo_bpm, loudness_scale=loudness_scale,
                           fingering_path=fingering_path)
    first = min((s.time_s for s in strikes), default=0.0)
    offset = max(0.0, LEAD_IN_S - first)
    for s in strikes:
        s.time_s += offset
        s.off_s += offset
    plan_releases(strikes)
    unreachable = [s for s in strikes if s.unreachable]
    hands: dict[int, HandSolve] = {}
    tset = TrajectorySettings(multistart=multistart, iterations=iterations, seed=seed)
    sides = ((0, "R"), (1, "L"))
    th = time.perf_counter()
    if mode == "process":
        solved, swapped = _fork_hands(sides, preset, anatomy, strikes, tset,
                                      _HandProgress(prog, 0.0, 0.98))
        unreachable = [swapped.get(id(s), s) for s in unreachable]
    elif mode == "thread":
        hp = _HandProgress(prog, 0.0, 0.98)

        def run(hand, side):
            try:
                return _solve_hand(hand, side, preset, anatomy, strikes, tset, hp.hand(hand))
            except BaseException:
                hp.failed.set()
                raise
        with ThreadPoolExecutor(max_workers=2, thread_name_prefix="bone-hand") as ex:
            futs = [ex.submit(run, hand, side) for hand, side in sides]
        # the first real error, not the other hand's abort
        errs = [f.exception() for f in futs]
        for e in errs:
            if e is not None and not isinstance(e, _Aborted):
                raise e
        solved = [f.result() for f in futs]
    else:
        solved = [_solve_hand(hand, side, preset, anatomy, strikes, tset,
                              (lambda lo: lambda f, m="": prog(lo + 0.5 * f, m))(0.5 * hand))
                  for hand, side in sides]
    hand_cpu = {}
    for (hand, _), (hs, unr, cpu) in zip(sides, solved):
        hands[hand] = hs
        unreachable += unr
        hand_cpu[hand] = cpu
    follow_unisons(strikes)
    unreachable += [s for s in strikes if s.unison_of >= 0 and s.unreachable]
    t_hands = time.perf_counter() - th
    end = max((s.release_s for s in strikes), default=0.0) + TAIL_S
    n = int(np.ceil(end * rate)) + 1
    times = np.arange(n) / rate
    anim = Animation(hands, strikes, unreachable, rate, times, offset)
    ts = time.perf_counter()
    _sample(anim, workers)
    anim.solve_s = time.perf_counter() - t0
    anim.hand_cpu_s, anim.workers, anim.parallel = hand_cpu, workers, mode
    anim.stage_s = {"hands": t_hands, "sample": time.perf_counter() - ts}
    prog(1.0, "done")
    return anim


def _rest_q(hs: HandSolve, n: int) -> np.ndarray:
    return np.repeat(hs.arm.relaxed[None], n, axis=0)


def _sample_hand(anim: Animation, h: int):
    """One hand at the frame times: its raw and clamped joints, its keys' depressions,
    its joints' local rotations and its virtual markers."""
    hs = anim.hands[h]
    times = anim.times
    if hs.traj is not None:
        q_raw = hs.traj.q(times, clamp=False)
        down = hs.traj.keys_down(times)
    else:
        q_raw, down = _rest_q(hs, len(times)), {}
    q = np.clip(q_raw, hs.arm.lo, hs.arm.hi)
    P, Rw, Loc = hs.kin.fk(q)
    mn, mp = arm_markers(hs.arm, P, Rw)
    return q_raw, q, down, Loc, mn, mp


def _sample(anim: Animation, workers: int = 1) -> None:
    """Sample both hands at the frame times (with two workers, the hands at the same
    time): Motion (one skeleton), keys, markers."""
    times = anim.times
    n = len(times)
    if workers >= 2:
        with ThreadPoolExecutor(max_workers=2, thread_name_prefix="bone-sample") as ex:
            parts = list(ex.map(lambda h: _sample_hand(anim, h), (0, 1)))
    else:
        parts = [_sample_hand(anim, h) for h in (0, 1)]
    names = ["Pianist"]
    parents = [-1]
    arms = [anim.hands[h].arm for h in (0, 1)]
    torso = 0.5 * (arms[0].shoulder + arms[1].shoulder)
    offsets = [np.zeros(3)]
    rot_blocks = [np.repeat(np.eye(3)[None, None], n, axis=0)]
    radii = [0.0]
    kinds = ["root"]
    keys_down = np.zeros((n, 88))
    marker_names: list[str] = []
    marker_pos = []
    for h in (0, 1):
        hs = anim.hands[h]
        arm = hs.arm
        q_raw, q, down, Loc, mn, mp = parts[h]
        for midi, depth in down.items():
            keys_down[:, midi - 21] = np.maximum(keys_down[:, midi - 21], depth)
        anim.q[h], anim.q_raw[h] = q, q_raw
        base = len(names)
        names += arm.names
        parents += [0 if p < 0 else p + base for p in arm.parents]
        off = arm.offsets.copy()
        off[0] = arm.shoulder - torso
        offsets += list(off)
        rot_blocks.append(Loc)
        radii += list(arm.radius)
        kinds += arm.kind
        marker_names += mn
        marker_pos.append(mp)
    skel = Skeleton(names, np.array(parents), np.array(offsets))
    rotations = np.concatenate(rot_blocks, axis=1)
    played = sorted({s.midi for s in anim.strikes if 21 <= s.midi <= 108})
    meta = {"radii_mm": radii, "joint_kind": kinds, "units": "mm",
            "frame": "keyboard (x right, y away from the player, z up)",
            "time_offset_s": anim.time_offset_s, "played_keys": played,
            "preset": arms[0].meta.get("preset"), "source": "bone_solver"}
    anim.motion = Motion(skel, rotations, np.repeat(torso[None], n, axis=0), anim.rate,
                         keys_down=keys_down, meta=meta)
    anim.keys_down = keys_down
    anim.markers = markers_capture(marker_names, np.concatenate(marker_pos, axis=1), keys_down,
                                   played, anim.rate,
                                   meta={"time_offset_s": anim.time_offset_s})
