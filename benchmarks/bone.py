"""Bone solver benchmark (issue 5): plays Mozart K.545 mvt 1 exposition and Joplin's Maple
Leaf Rag (music21 corpus) and a fast scale-and-arpeggio exercise, and prints the figures
of the issue's "done when", with joint-space linear interpolation of the same keyframes as
the baseline (run in the same process on the same keyframes).

Both corpus pieces are also played *performed*: humanized by `workbench.synth.performance`
(chords spread over up to 30 ms, tempo and timing jitter) at the sample sessions' capture
tempo, as the sample sessions' capture takes are made. Besides the issue's figures, the
motion figures: the largest speed of the virtual markers (fingertips, hand, arm), the
largest marker acceleration, and the jump frames (≥ 5 markers leaving constant velocity by
> 15 mm in one frame), ours against linear interpolation.

Fingering: the registered `fingering` stage when it is installed, else the plugin's plain
fallback fingering (the exercise has its textbook fingering).

    .venv/bin/python benchmarks/bone.py [--quick] [--more] [--repeat N] [--whole]

`--whole` runs only the whole-piece runs of `bone_whole.py` (the whole Maple Leaf Rag and
a five-minute programme through `pianocg animate`, cold and warm, with peak memory and the
solve seconds per keystroke against the opening); `make bench` runs that file on its own.

`--repeat N` solves every piece N times (the motion must come out the same each time) and
prints the fastest, median and slowest solve: on a shared virtual machine the same solve
can take a third longer from one minute to the next. The machine's speed at the start
and at the end is printed too (a fixed pure-Python loop), to read the times by.

`--more` also plays Clara Schumann's four polonaises op. 1 (music21 corpus; not pieces of
the issue) and four more performed takes of the two corpus pieces (other tempi and seeds):
the same figures on music and takes the solver was not tuned on.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def fingering_for(score):
    from workbench.errors import StageUnavailable
    from workbench.stages import Progress, make_params, registry

    try:
        cls = registry().get("fingering")
        res = cls().run({"score": score}, make_params(cls.Params), Progress())
        return res.outputs["fingering"], "fingering stage"
    except StageUnavailable:
        from pianocg_plugins.bone_solver.simple_fingering import simple_fingering

        return simple_fingering(score), "fallback fingering"


# beyond the issue's pieces (`--more`): Clara Schumann's four polonaises op. 1 (music21's
# corpus), at score tempo with the fingering stage's fingering
MORE = [f"schumann_clara/polonaise_op1n{i}" for i in range(1, 5)]


# ... and the two corpus pieces performed at other tempi and with other seeds
MORE_TAKES = [("Mozart K.545 i (exposition)", "mozart/k545/movement1_exposition", 86.0, 7),
              ("Mozart K.545 i (exposition)", "mozart/k545/movement1_exposition", 96.0, 21),
              ("Joplin, Maple Leaf Rag", "joplin/maple_leaf_rag", 95.0, 11),
              ("Joplin, Maple Leaf Rag", "joplin/maple_leaf_rag", 85.0, 5)]


def more_pieces():
    from music21 import corpus

    from workbench.io import read_score
    from workbench.synth.performance import humanize
    from workbench.synth.session import take_score

    out = []
    for q in MORE:
        s = read_score(corpus.getWork(q))
        f, how = fingering_for(s)
        out.append((f"Clara Schumann, {q.split('/')[-1].replace('_op1n', ' op. 1 no. ')} "
                    f"(not an issue piece)", s, f, how))
    for name, q, bpm, seed in MORE_TAKES:
        s = read_score(corpus.getWork(q))
        f, how = fingering_for(s)
        out.append((f"{name}, performed at {bpm:.0f} bpm, seed {seed} (another take)",
                    take_score(s, humanize(s, seed=seed, tempo_bpm=bpm)), f, how))
    return out


def pieces(quick: bool):
    from music21 import corpus

    from pianocg_plugins.bone_solver.exercises import scale_arpeggio_exercise
    from workbench.io import read_score

    from workbench.synth.performance import humanize
    from workbench.synth.session import take_score

    out = []
    performed = []
    # (name, corpus work, the sample session's capture tempo (bpm) and seed)
    for name, q, bpm, seed in (("Mozart K.545 i (exposition)", "mozart/k545/movement1_exposition",
                                92.0 * 0.88, 545),
                               ("Joplin, Maple Leaf Rag", "joplin/maple_leaf_rag", 100.0 * 0.9, 1899)):
        s = read_score(corpus.getWork(q))
        if quick:
            s = s.truncated(120)
        f, how = fingering_for(s)
        out.append((name, s, f, how))
        timed = take_score(s, humanize(s, seed=seed, tempo_bpm=bpm))
        performed.append((f"{name}, performed at {bpm:.0f} bpm", timed, f, how))
    s, f = scale_arpeggio_exercise()
    out.append(("scale-and-arpeggio exercise (8 notes/s/hand)", s, f, "textbook fingering"))
    return out + performed


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (the hands' processes)."""
    import resource

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def _loop() -> None:
    s = 0
    for i in range(5_000_000):
        s += i


def _reference_loop() -> float:
    """Seconds a fixed pure-Python loop takes here run on both cores at once (as the two
    hands' processes run): the machine's speed at the moment (NOTES.md gives it beside
    the figures it quotes)."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    t = time.perf_counter()
    ps = [ctx.Process(target=_loop) for _ in range(2)]
    for p in ps:
        p.start()
    for p in ps:
        p.join()
    return time.perf_counter() - t


def main() -> int:
    from pianocg_plugins.bone_solver.evaluate import summary
    from pianocg_plugins.bone_solver.pipeline import animate

    if "--whole" in sys.argv:
        import bone_whole
        return bone_whole.main()
    quick = "--quick" in sys.argv
    repeat = int(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 1
    ref0 = _reference_loop()
    # warm the compiled kernels once (numba caches them on disk too), in this process
    # (threads): the processes the hands are then solved in inherit them
    from pianocg_plugins.bone_solver.exercises import scale_arpeggio_exercise

    s, f = scale_arpeggio_exercise()
    animate(s.truncated(6), type(f)([n for n in f.notes if n.event < 6]), parallel="thread")
    all_ok = True
    todo = pieces(quick) + (more_pieces() if "--more" in sys.argv else [])
    for name, score, fing, how in todo:
        walls, cpus, anim, same = [], [], None, True
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), _cpu()
            a = animate(score, fing)
            walls.append(time.perf_counter() - t0)
            cpus.append(_cpu() - c0)
            if anim is None:
                anim = a
            else:
                same &= all(np.array_equal(anim.q[h], a.q[h]) for h in anim.q)
        wall, cpu = walls[0], cpus[0]
        rep = summary(anim, with_baseline=True)
        music = float(anim.times[-1])
        rows = rep["keystrokes"]
        ok_rows = [r for r in rows if not r.get("unreachable")]
        errs = np.array([r["error_mm"] for r in ok_rows])
        lin = rep["linear"]
        L, LL = rep["load"], lin["load"]
        print(f"\n== {name}  ({how}; {len(score.events)} events, {len(rows)} keystrokes, "
              f"{music:.1f} s of motion)")
        print(f"  solve time            {wall:7.2f} s   = {wall / music:.3f} x music time "
              f"(target <= 0.100; CPU {cpu:.2f} s, hands' processes included)")
        if repeat > 1:
            w = np.array(walls) / music
            print(f"  solve time x{repeat}         fastest {w.min():.3f}, median {np.median(w):.3f}, "
                  f"slowest {w.max():.3f} x music time (CPU {min(cpus):.2f}-{max(cpus):.2f} s); "
                  f"motion {'the same each time' if same else 'NOT the same each time'}")
        hc = anim.hand_cpu_s
        split = "; ".join(f"{'RL'[h]} keyframes {hc[h]['keyframes']:.2f} + trajectory "
                          f"{hc[h]['trajectory']:.2f}" for h in sorted(hc) if hc[h])
        how_par = {"process": "2 processes", "thread": "2 threads"}.get(anim.parallel, "1 thread")
        busy = ("" if anim.others_running is None else
                f" ({anim.others_running} other runnable threads on the machine at the start)")
        print(f"  solve split (CPU s)   {split}; hands {anim.stage_s['hands']:.2f} s wall with "
              f"{how_par}{busy}, sampling "
              f"{anim.stage_s['sample']:.2f} s")
        print(f"  unreachable           {len(rows) - len(ok_rows):7d}   "
              + "; ".join(sorted({r['unreachable'] for r in rows if r.get('unreachable')})[:3]))
        print(f"  tip error             max {errs.max():.3f} mm  median {np.median(errs):.4f} mm "
              f"(target max <= 2)")
        print(f"  targets on their key  {rep['targets_on_key']}/{len(rows)}")
        print(f"  joint-limit violations {rep['joint_limit_violations']}  (samples held at a "
              f"limit before sampling: {rep['joint_limit_held_at_limit_samples']})")
        pen, lpen = rep["penetration"], lin["penetration"]
        bp = ", ".join(f"{k} {v}" for k, v in pen["by_point"].items())
        print(f"  key penetration >1 mm  ours {pen['events']} events (max {pen['max_mm']:.1f} mm; "
              f"{bp})   linear {lpen['events']} events (max {lpen['max_mm']:.1f} mm)")
        print(f"  strikes within 15% of target speed  ours {rep['speed_within_15pct'] * 100:.1f} %"
              f"   linear {lin['speed_within_15pct'] * 100:.1f} %")
        print(f"  summed load           ours {L['load']:.1f} (gravity {L['gravity']:.1f}, posture "
              f"{L['posture']:.1f}, effort {L['effort']:.1f})   linear {LL['load']:.1f} (gravity "
              f"{LL['gravity']:.1f}, posture {LL['posture']:.1f}, effort {LL['effort']:.1f})")
        print(f"  summed squared jerk   ours {L['jerk']:.3e}   linear {LL['jerk']:.3e} rad²/s⁵ "
              f"(ratio {L['jerk'] / LL['jerk']:.3f})")
        mo, lmo = rep["motion"], lin["motion"]
        print("  marker speed max      ours " + ", ".join(
            f"{g} {mo[g + '_speed_max_m_s']:.2f}" for g in ("fingertip", "finger", "hand", "arm"))
            + " m/s   linear " + ", ".join(
            f"{g} {lmo[g + '_speed_max_m_s']:.2f}" for g in ("fingertip", "finger", "hand", "arm"))
            + " m/s")
        print(f"  marker accel max      ours {mo['accel_max_m_s2']:.0f} m/s² (p99.9 "
              f"{mo['accel_p999_m_s2']:.0f})   linear {lmo['accel_max_m_s2']:.0f} m/s² (p99.9 "
              f"{lmo['accel_p999_m_s2']:.0f})")
        print(f"  jump frames           ours {mo['jump_frames']}   linear {lmo['jump_frames']}  "
              f"(>= 5 markers off constant velocity by > 15 mm; largest {mo['max_dev_mm']:.1f} mm, "
              f"linear {lmo['max_dev_mm']:.1f} mm)")
        checks = {
            "error <= 2 mm": errs.max() <= 2.0,
            "targets on key": rep["targets_on_key"] == len(rows),
            "no limit violations": rep["joint_limit_violations"] == 0,
            "no penetration": pen["events"] == 0,
            ">= 95% speeds": rep["speed_within_15pct"] >= 0.95,
            # (repeated: the median solve)
            "<= 1/10 music time": float(np.median(walls)) <= 0.1 * music,
            "load < linear": L["load"] < LL["load"],
            "jerk < linear": L["jerk"] < LL["jerk"],
            "all reachable": len(ok_rows) == len(rows),
        }
        # the benchmark's own plausibility checks (not the figures): a fast leap the
        # score demands can pass these speeds; a jump frame is an artefact
        plausible = {
            "fingertips <= 3 m/s": mo["fingertip_speed_max_m_s"] <= 3.0,
            "hand <= 2 m/s": mo["hand_speed_max_m_s"] <= 2.0,
            "no jump frames": mo["jump_frames"] == 0,
        }
        bad = [k for k, v in checks.items() if not v]
        all_ok &= not bad
        print("  done-when (issue)     " + ("all met" if not bad else "NOT met: " + ", ".join(bad)))
        odd = [k for k, v in plausible.items() if not v]
        print("  plausibility (own)    " + ("all met" if not odd else "NOT met: " + ", ".join(odd)))
    print(f"\nmachine speed: a fixed 5M-step Python loop on both cores took {ref0:.2f} s at the start, "
          f"{_reference_loop():.2f} s at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
