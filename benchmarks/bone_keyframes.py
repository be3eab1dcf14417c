"""Bone solver keyframe stage alone (issue 5): the keyframe poses of every piece of
`benchmarks/bone.py` (same scores, performed takes and fingerings), without the
trajectories — seconds instead of a minute, for work on `keyframes.py`. Prints per piece
and hand the keyframe stage's CPU time, the unreachable keystrokes, the largest and
median keyframe contact errors, and the chords whose pose leaves a finger segment inside
a key behind (`_seg_violation_mm` > 1 mm: the trajectory's hand IK then lifts that finger
off its key); then the worst keyframes.

    .venv/bin/python benchmarks/bone_keyframes.py [--quick]
"""

from __future__ import annotations

import sys
import time

import numpy as np


def main() -> int:
    from threadpoolctl import threadpool_limits

    from bone import pieces
    from pianocg_plugins.bone_solver import keyframes as K
    from pianocg_plugins.bone_solver.anatomy import build_arm, load_anatomy
    from pianocg_plugins.bone_solver.kinematics import Kinematics
    from pianocg_plugins.bone_solver.pipeline import LEAD_IN_S

    anatomy = load_anatomy()
    surf = K.KeyboardSurface()
    with threadpool_limits(1):
        # warm the compiled kernels (numba caches them on disk too)
        arm = build_arm("R", "medium", anatomy)
        s = K.Strike(0, 0, 0, 1, 60, 0.5, 0.7, 64, 0.5, K.standard_keyboard()[60].strike_point(),
                     0.7)
        K.solve_keyframes(arm, Kinematics(arm), K.group_keyframes([s], 0)[0])
        for name, score, fing, how in pieces("--quick" in sys.argv):
            strikes = K.strikes_from(score, fing)
            offset = max(0.0, LEAD_IN_S - min(x.time_s for x in strikes))
            for x in strikes:
                x.time_s += offset
                x.off_s += offset
            K.plan_releases(strikes)
            print(f"\n== {name}  ({how}; {len(strikes)} keystrokes)")
            for hand, side in ((0, "R"), (1, "L")):
                arm = build_arm(side, "medium", anatomy)
                kin = Kinematics(arm)
                frames, dropped = K.group_keyframes(strikes, hand)
                c0 = time.process_time()
                unr = K.solve_keyframes(arm, kin, frames, K.IKSettings())
                cpu = time.process_time() - c0
                rows = sorted(((e, kf.time_s - offset, kf.strikes[f].midi, f + 1, len(kf.strikes))
                               for kf in frames for f, e in kf.error_mm.items()), reverse=True)
                errs = np.array([r[0] for r in rows if r[0] <= K.IKSettings().tol_mm])
                viol = [kf for kf in frames if len(kf.strikes) > 1
                        and K._seg_violation_mm(arm, kin, kf, kf.q, surf) > 1.0 + 1e-6]
                print(f"  {side} keyframes  CPU {cpu:5.2f} s  {len(frames)} keyframes  unreachable "
                      f"{len(unr) + len(dropped)}  error max {errs.max():.3f} mm  median "
                      f"{np.median(errs):.4f} mm  chords with a segment > 1 mm inside a key "
                      f"{len(viol)}")
                for e, t, midi, f, n in rows[:3]:
                    print(f"      {e:5.2f} mm at {t:7.2f} s: finger {f} on MIDI {midi} "
                          f"({n}-note keyframe)")
                for u in unr:
                    print(f"      unreachable: {u.unreachable}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, __file__.rsplit("/", 1)[0])
    raise SystemExit(main())
