"""Keyframes: the instants fingers strike keys, and the pose of the arm at each one.

`strikes_from(score, fingering, ...)` pairs every score note with its finger (the
fingering must list the same notes) and gives it a time, a release, a velocity, a target
point on its key and a target fingertip speed. `group_keyframes` gathers a hand's strikes
that happen together (within 2 ms, or one chord of the score spread over up to
CHORD_SPREAD_S by a performer) into one keyframe and notes which earlier keys that hand
still holds. `solve_keyframes` then finds each keyframe's pose with a bounded L-BFGS
(`bounded_lbfgs`, compiled loops: the same pose on every CPU; bounds = joint ranges, the
finger flexions kept `finger_margin_deg` inside theirs so the fingers can still press and
lift from every keyframe), minimising change from the previous keyframe plus the load, with the striking and holding fingertips on their keys a
little way into the key travel (`contact`), the other fingertips above the keys (and
not hanging below them in front of the keyboard), and the DIP joint, distal segment middle
and PIP joint of fingers 2–5 `seg_margin_mm` above the key tops (`w_seg`, times `seg_stiff`
where the contact is stiffened: no claw whose DIP leads it into a key; `STRIKE_SEG` also
no flat finger whose DIP the key's travel takes into the key beside it). Each keyframe is
warm-started from the
previous one. When a keystroke lands more than `hold_retry_mm` off, the keys still held
are let go first (the new keystroke comes first; holds the new pose can keep stay), then
random restarts of the hand are tried, then the chord's strike points are moved back
along their keys (`_move_strike_points`: a white key still in front of the black keys, a
black key within its front half) with the flexion margin halved. A chord still more than
`refine_mm` off, or at the hand's stretch with a finger segment inside a key behind
(`_chord_search`), is tried from other pose classes (uniform hand starts, the best pose of
the same chord shape earlier in the piece) with its strike points in CHORD_LAYOUTS (the
white points a little closer together within their keys). A chord that still cannot
be played is reported
with its span against the hand's widest stretch between those fingers (`max_span`).
Last, a pose that leaves a striking finger's DIP below its fingertip, or beside its white
key low over the next one (`_arch_risk`: before the strike the DIP would lead the
finger into its own key, or the key's travel take it into the neighbour), or a striking
finger's PIP low over a black key not its own (`_segment_risk`: a finger curled back to
the front of its white key, its PIP at a black key's top), is solved again with that
finger arched and its DIP over its own key (`_arch_fix`, `_arch_terms`), and if a
segment is still low, with the segments held firmly above the key tops.

Loudness enters only through the target speed (`speed_from_velocity`), never here: a
new dynamic moves the approach, not the contact points.
"""

from __future__ import annotations

import weakref

from dataclasses import dataclass, field, replace

import numpy as np

from workbench.errors import InputError
from workbench.model import Fingering, Score, standard_keyboard
from workbench.model.keyboard import HIGHEST_MIDI, KEY_DIP_MM, LOWEST_MIDI

from .anatomy import FINGERS, ArmModel
from .kinematics import Kinematics, ik_gauss_newton, surface_z
from .bounded_lbfgs import PolishResult, keyframe_lbfgs
from .small_linalg import norm

CHORD_TOL_S = 0.002
# A chord as written (one score event) is one keyframe even when its notes are spread in
# time (a performed chord: melody first or rolled, up to ~30 ms), as long as its fingers
# differ and the spread stays under this: solved note by note, each note's pose knows
# nothing of the next one a few ms later, and the hand would jump between them.
CHORD_SPREAD_S = 0.08

# MIDI velocity -> fingertip speed at key contact, m/s (ours). Key-surface speeds of
# pianists span ~0.1 m/s (pp) to ~1.5 m/s (ff); MIDI velocity grows roughly with the
# logarithm of key/hammer speed (Goebl, Bresin & Galembo 2005, JASA 118(2)), so the map is
# log-linear between SPEED_MIN at velocity 1 and SPEED_MAX at velocity 127.
SPEED_MIN_M_S = 0.08
SPEED_MAX_M_S = 1.5


def speed_from_velocity(velocity: float, loudness_scale: float = 1.0) -> float:
    """Target fingertip speed (m/s) at contact for a MIDI velocity (scaled, clipped 1..127)."""
    v = float(np.clip(velocity * loudness_scale, 1.0, 127.0))
    return float(SPEED_MIN_M_S * (SPEED_MAX_M_S / SPEED_MIN_M_S) ** ((v - 1.0) / 126.0))


@dataclass
class Strike:
    """One keystroke: `finger` 1..5 of `hand` (0 right, 1 left) presses `midi` at `time_s`."""

    note: int            # index in the score's note list
    event: int
    hand: int
    finger: int
    midi: int
    time_s: float
    off_s: float         # the score's note end
    velocity: int
    speed_m_s: float
    target: np.ndarray   # (3,) mm, on the key's top surface
    release_s: float = 0.0   # when the finger lets the key up (set by `plan_releases`)
    unreachable: str = ""    # why the keystroke cannot be played, if so
    unison_of: int = -1      # the note whose keystroke plays this one's key (`merge_unisons`)


@dataclass
class Keyframe:
    time_s: float
    strikes: dict[int, Strike]          # finger index 0..4 -> strike
    holds: dict[int, Strike] = field(default_factory=dict)
    q: np.ndarray | None = None
    tips: np.ndarray | None = None      # (5, 3) fingertips at the solved pose
    error_mm: dict[int, float] = field(default_factory=dict)
    iterations: int = 0


def _note_velocity(v) -> int:
    return 64 if v is None else int(np.clip(v, 1, 127))


def strikes_from(score: Score, fingering: Fingering, tempo_bpm: float | None = None,
                 loudness_scale: float = 1.0, fingering_path: str | None = None) -> list[Strike]:
    """Every note of the score as a strike, its finger taken from the fingering.

    Times: each note's `time_s` when the score carries one for every note (a
    performance), else its score position at the tempo. Notes are matched to the
    fingering in score order (events in order, pitches upward within an event); a
    fingering with other notes raises `InputError`."""
    kb = standard_keyboard()
    notes = []
    for e in score.events:
        for n in sorted(e.notes, key=lambda n: (n.pitch, n.hand)):
            notes.append((e.index, n))
    fnotes = list(fingering.notes)
    src = fingering_path or fingering.source or None
    if len(fnotes) != len(notes):
        raise InputError(src, f"fingering has {len(fnotes)} notes but the score has {len(notes)}")
    if all(fn.event >= 0 for fn in fnotes):
        order = sorted(range(len(fnotes)), key=lambda i: (fnotes[i].event, fnotes[i].pitch, i))
    else:
        order = sorted(range(len(fnotes)), key=lambda i: (round(fnotes[i].onset_s, 4),
                                                          fnotes[i].pitch, i))
    fsorted = [fnotes[i] for i in order]
    performed = all(n.time_s is not None for _, n in notes) and tempo_bpm is None
    q_bpm = tempo_bpm or score.tempo_bpm or 100.0
    pos0 = min(n.position for _, n in notes) if notes else 0.0
    out: list[Strike] = []
    for k, ((ev, n), fn) in enumerate(zip(notes, fsorted)):
        if fn.pitch != n.pitch:
            raise InputError(src, f"fingering note {k + 1} is {fn.spelled or fn.pitch} but the "
                                  f"score's note {k + 1} (event {ev}) is MIDI {n.pitch}")
        if fn.finger is None or not 1 <= abs(fn.finger) <= 5:
            raise InputError(src, f"fingering note {k + 1} ({fn.spelled or fn.pitch}) has no finger")
        hand = 1 if (fn.finger < 0 or fn.channel == 1) else 0
        if performed:
            t = float(n.time_s)
            dur = float(n.duration_s) if n.duration_s is not None else n.duration * 60.0 / q_bpm
        else:
            t = (n.position - pos0) * 60.0 / q_bpm
            dur = n.duration * 60.0 / q_bpm
        vel = _note_velocity(n.velocity if n.velocity is not None else fn.onset_velocity)
        why = ""
        if not LOWEST_MIDI <= n.pitch <= HIGHEST_MIDI:
            target = np.full(3, np.nan)
            why = f"MIDI {n.pitch} is outside the 88-key keyboard"
        else:
            target = kb[n.pitch].strike_point()
        out.append(Strike(note=k, event=ev, hand=hand, finger=abs(fn.finger), midi=n.pitch,
                          time_s=t, off_s=t + max(dur, 0.02), velocity=vel,
                          speed_m_s=speed_from_velocity(vel, loudness_scale), target=target,
                          unreachable=why))
    merge_unisons(out)
    return out


def merge_unisons(strikes: list[Strike]) -> None:
    """Notes of one score event on one key — two voices in unison, or both hands' staves
    on the same note — are one keystroke: a key is struck once. The first of them (the
    right hand first, then score order) plays it, as loud as the loudest and held as long
    as the longest; each other one gets `unison_of` (that note's index) and is left out of
    the solve, then takes its keystroke's hand, finger, time and target (`follow_unisons`).
    (Solved as two strikes, the second was a finger asked to press its key twice at once.)"""
    first: dict[tuple[int, int], Strike] = {}
    for s in sorted(strikes, key=lambda s: (s.event, s.midi, s.hand, s.note)):
        if s.unreachable:
            continue
        p = first.setdefault((s.event, s.midi), s)
        if p is s:
            continue
        s.unison_of = p.note
        p.off_s = max(p.off_s, s.off_s)
        if s.speed_m_s > p.speed_m_s:
            p.velocity, p.speed_m_s = s.velocity, s.speed_m_s


def follow_unisons(strikes: list[Strike]) -> None:
    """Each note merged into another's keystroke (`merge_unisons`) takes that keystroke's
    hand, finger, time, target, release and (un)reachability."""
    by_note = {s.note: s for s in strikes}
    for s in strikes:
        if s.unison_of >= 0:
            p = by_note[s.unison_of]
            s.hand, s.finger, s.time_s, s.release_s = p.hand, p.finger, p.time_s, p.release_s
            s.target, s.unreachable = p.target.copy(), p.unreachable


# Depth of the key at which the keyframe pose is solved (a quarter of the key dip), so that
# both the strike instant (this much higher) and the key bed (the rest lower) are within
# the fingers' own reach from the keyframe pose: the fingers follow their planned fingertip
# paths by inverse kinematics (trajectory.py). Measured: 0 left some holds unreachable,
# 10 mm some strikes; 2.5 mm gave the fewest penetrations on K.545.
CONTACT_DEPTH_MM = 0.25 * KEY_DIP_MM

# The keyframe polish (`bounded_lbfgs.keyframe_lbfgs`) stops when a step lowers the
# objective by less than LBFGS_FTOL (relative) or the projected gradient is below LBFGS_GTOL.
LBFGS_FTOL = 1e-9
LBFGS_GTOL = 1e-6
# A candidate pose (another start, restart, strike layout) replaces the one in hand only
# when its keystroke error is lower by more than BETTER_MM or BETTER_REL of it: two starts
# that reach the same pose differ in their last bits, and the one kept must not rest on
# them (a tie keeps the earlier candidate; the candidates' order is fixed).
BETTER_MM = 0.005
BETTER_REL = 0.01


def better(new: float, old: float) -> bool:
    """Whether an error `new` beats `old` by the margin (BETTER_MM, BETTER_REL)."""
    return new < old - max(BETTER_MM, BETTER_REL * abs(old))


def contact(s: Strike) -> np.ndarray:
    """Where the keyframe puts the fingertip of a strike or hold: on the strike point,
    CONTACT_DEPTH_MM into the key's travel. Independent of loudness."""
    return s.target - np.array([0.0, 0.0, CONTACT_DEPTH_MM])


def plan_releases(strikes: list[Strike], min_approach_s: float = 0.10) -> None:
    """Release of every strike: at the note's end, but early enough that the same finger
    can lift and approach its next key (at most half the free time goes to the hold), and
    that the key is up before it is struck again."""
    strikes = [s for s in strikes if s.unison_of < 0]   # (a unison: its keystroke's)
    by_finger: dict[tuple[int, int], list[Strike]] = {}
    for s in sorted(strikes, key=lambda s: s.time_s):
        by_finger.setdefault((s.hand, s.finger), []).append(s)
    for seq in by_finger.values():
        for i, s in enumerate(seq):
            dip = 2.0 * KEY_DIP_MM / (s.speed_m_s * 1000.0)
            rel = s.off_s
            if i + 1 < len(seq):
                gap = seq[i + 1].time_s - s.time_s
                dip = min(dip, 0.35 * gap)
                rel = min(rel, seq[i + 1].time_s - min(min_approach_s, 0.55 * gap))
            s.release_s = max(rel, s.time_s + dip + 0.002)
    # a key struck again (by another finger: a substitution, or the other hand) comes up
    # first: the holding finger lets go as it would for its own next keystroke
    by_key: dict[int, list[Strike]] = {}
    for s in sorted(strikes, key=lambda s: s.time_s):
        by_key.setdefault(s.midi, []).append(s)
    for seq in by_key.values():
        for a, b in zip(seq, seq[1:]):
            gap = b.time_s - a.time_s
            if gap > CHORD_TOL_S and a.release_s > b.time_s - min(min_approach_s, 0.55 * gap):
                dip = min(2.0 * KEY_DIP_MM / (a.speed_m_s * 1000.0), 0.35 * gap)
                a.release_s = max(b.time_s - min(min_approach_s, 0.55 * gap),
                                  a.time_s + dip + 0.002)


def group_keyframes(strikes: list[Strike], hand: int) -> tuple[list[Keyframe], list[Strike]]:
    """The hand's keyframes in time order, and the strikes that cannot be placed (a
    finger asked to press two keys at once)."""
    hs = sorted((s for s in strikes if s.hand == hand and not s.unreachable
                 and s.unison_of < 0),
                key=lambda s: (s.time_s, s.midi))
    frames: list[Keyframe] = []
    dropped: list[Strike] = []
    first: list[float] = []
    for s in hs:
        last = frames[-1] if frames else None
        together = last is not None and (
            s.time_s - last.time_s <= CHORD_TOL_S
            or (s.time_s - first[-1] <= CHORD_SPREAD_S and s.finger - 1 not in last.strikes
                and any(o.event == s.event for o in last.strikes.values())))
        if together:
            kf = last
        else:
            first.append(s.time_s)
            kf = Keyframe(time_s=s.time_s, strikes={})
            frames.append(kf)
        f = s.finger - 1
        if f in kf.strikes:
            s.unreachable = (f"finger {s.finger} already presses MIDI {kf.strikes[f].midi} "
                             f"at the same time")
            dropped.append(s)
        else:
            kf.strikes[f] = s
    for kf in frames:
        kf.time_s = float(np.mean([s.time_s for s in kf.strikes.values()]))
    # holds: earlier strikes of this hand whose key is still down at the keyframe
    active: dict[int, Strike] = {}
    for kf in frames:
        for f in list(active):
            # still pressed at (or released only at) this keyframe: the pose must keep it on its key
            if active[f].release_s < kf.time_s - 0.002:
                del active[f]
        kf.holds = {f: s for f, s in active.items() if f not in kf.strikes}
        for f, s in kf.strikes.items():
            active[f] = s
    return frames, dropped


@dataclass
class IKSettings:
    w_tip: float = 1.0          # per mm² of contact error
    w_hold: float = 1.0         # per mm² for a holding fingertip
    w_clear: float = 1.0        # per mm² below the clearance height
    clear_margin_mm: float = 3.0
    w_seg: float = 1.0          # per mm² of a DIP / distal middle / PIP below the key tops
    seg_margin_mm: float = 0.0  # ... plus this (the hand IK keeps them SEG_CLEAR_MM above)
    seg_stiff: float = 1.0      # ... times this where the contact is stiffened (`_solve_one`;
                                #     `STRIKE_SEG`: why not more by default)
    w_prev_arm: float = 20.0    # per rad² change of an arm DOF from the previous keyframe
    w_prev_finger: float = 1.0  # per rad² change of a finger DOF
    w_post: float = 1.0
    w_grav: float = 30.0
    tol_mm: float = 2.0         # beyond this a keystroke is unreachable
    restarts: int = 6           # random restarts of the hand for a keystroke still out of reach
    refine_mm: float = 1.0      # a keystroke still further off than this: refine_restarts more
    refine_restarts: int = 12   # ... starts around the best pose (twice as many if out of reach)
    hold_retry_mm: float = 0.5  # a keystroke further than this off: try letting the held keys go
    maxiter: int = 40           # quasi-Newton iterations of a keyframe's polish (after GN)
    gn_iters: int = 30
    finger_margin_deg: float = 8.0   # keyframes keep the finger joints this far inside their ranges
    stretch_margin_deg: float = 4.0  # ... a chord out of reach: this far (moved strike points, refine)
    move_ok_mm: float = 2.0          # moving strike points stops once a chord is this close
    chord_starts: int = 8            # a chord still > refine_mm off: starts per strike layout
    chord_ok_mm: float = 0.5         # ... the search stops once the chord is this close
    chord_margin_deg: float = 4.0    # ... with the finger flexions this far inside their ranges
    chord_w_seg: float = 1.0         # ... and the segments' clearance weighing this
    chord_viol_mm: float = 2.0       # ... also a chord leaving a segment this far under its
                                     # clearance (`_seg_violation_mm`; 1 mm: at a key top)
    chord_viol_err_mm: float = 0.5   # ... and a keystroke this far off (at the hand's stretch)
    # the striking fingers' arch and DIP over their own keys (`_arch_terms`), on every
    # keyframe (off: changing poses where nothing is at risk moves the whole warm-started
    # chain; the exercise's left hand then leaps faster than 2.5 m/s) ...
    w_arch: float = 0.0         # per mm² of a striking (holding) finger's DIP below its tip
    arch_mm: float = 1.0        # ... plus this
    arch_holds: bool = True     # ... a holding finger too
    w_lat: float = 0.0          # per mm² of a striking finger's DIP / distal middle beside its
    lat_margin_mm: float = 1.0  # ... white key, nearer its edge than this
    # ... and only on a strike pose at risk (`_strike_risk`, `_arch_fix`): solved again
    fix_w_arch: float = 100.0   # ... with these w_arch, w_lat (as stiff as the contact;
    fix_w_lat: float = 100.0    #     0, 0: not), arch_mm and lat_margin_mm as above
    fix_arch_mm: float = 0.0    # at risk: a striking DIP less than this above its fingertip,
    fix_out_mm: float = 0.5     # ... or more than this beyond its white key's edge and
    fix_sink_mm: float = 3.0    #     lower than this above the key tops
    fix_ok_mm: float = 0.5      # the stiff contact alone first; a keystroke further off than
                                # this: also soft then stiff, the nearer kept
    fix_err_mm: float = 1.0     # the new pose kept if its keystrokes are within this (or as
                                # close as before) and it is no longer at risk
    fix_seg_mm: float = 1.0     # at risk too: a striking finger's PIP over a black key not
                                # its own less than this above that key's top
    fix_seg_margin_mm: float = 2.0  # ... solved again with the segments this far above the key
    fix_seg_stiff: float = 100.0    #     tops, this much stiffer (as the contact; `STRIKE_SEG`)


# Segment settings that hold the DIP and distal middle of every finger 2-5 2 mm above the
# key tops, as firmly as the stiffened contact: `IKSettings(**STRIKE_SEG)`. Without them
# a strike pose may leave the striking finger flat, its DIP below its own key's top or at
# the edge of the next (the hand IK, its segment floor then weighing SEG_W_CONTACT = 1
# against the contact's IK_CONTACT = 3, lifted the DIP only part of the way, and the key's
# travel took it into the key beside). Measured with benchmarks/bone.py (session 4):
# penetration events over its five pieces 28 -> 4, but Maple Leaf's solve time 0.103 x
# music (the keyframes' CPU doubles: `_refine` runs 39 times instead of 11), its jerk ratio
# 0.86-0.94, the performed take's tip error 1.99 mm, and the exercise's left-hand leap
# faster than `test_exercise_motion_is_plausible` allows (2.78 m/s at the hand). So not
# the default. (Session 5 instead solves again only the strike poses at risk, the
# striking finger arched and its DIP over its own key: `_arch_fix`.)
STRIKE_SEG = {"seg_margin_mm": 2.0, "seg_stiff": 100.0}


def working_range(arm: ArmModel, margin_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint bounds of the keyframe solve: the full ranges for the arm and the finger
    spreads, and for the finger flexions the ranges shrunk by `margin_deg` (at most a
    quarter of the range) at both ends, so that from every keyframe pose the fingers can
    still press and lift their keys."""
    lo, hi = arm.lo.copy(), arm.hi.copy()
    fq = np.array([i for i, n in enumerate(arm.q_names)
                   if i not in set(arm.arm_q.tolist()) and "Spread" not in n
                   and "Abduction" not in n], dtype=int)
    m = np.minimum(np.radians(margin_deg), 0.25 * (hi[fq] - lo[fq]))
    lo[fq] += m
    hi[fq] -= m
    return lo, hi


class KeyboardSurface:
    """Key tops as arrays for the compiled surface test (keys at rest)."""

    def __init__(self) -> None:
        kb = standard_keyboard()
        bl = [k for k in kb if k.black]
        wh = [k for k in kb if not k.black]
        self.bx0 = np.array([k.x0 for k in bl])
        self.bx1 = np.array([k.x1 for k in bl])
        self.by0 = np.array([k.y0 for k in bl])
        self.btop = np.array([k.z1 for k in bl])
        self.bmidi = np.array([k.midi for k in bl])
        self.wx0 = np.array([k.x0 for k in wh])
        self.wtop = np.array([k.z1 for k in wh])
        self.wmidi = np.array([k.midi for k in wh])

    def args(self):
        return (self.bx0, self.bx1, self.by0, self.btop, self.wx0, self.wtop)


_SPAN_CACHE: "weakref.WeakKeyDictionary[ArmModel, dict]" = weakref.WeakKeyDictionary()


def max_span(arm: ArmModel, a: int, b: int) -> float:
    """The widest stretch (mm) between the fingertips of fingers a and b (0 thumb .. 4
    little) across the hand: over a grid of each finger's joint ranges (DIP coupled) at
    the zero wrist, the largest distance between the two tips along the knuckle line."""
    cache = _SPAN_CACHE.setdefault(arm, {})   # (per arm object: an id could be reused)
    key = (min(a, b), max(a, b))
    if key in cache:
        return cache[key]
    import itertools

    from .kinematics import Kinematics
    kin = Kinematics(arm)
    q0 = arm.relaxed.copy()
    q0[arm.arm_q] = 0.0
    across = np.array([0.0, 1.0, 0.0])   # radial direction of the hand in its zero pose
    P0, Rw0, _ = kin.fk(q0)
    wrist = arm.index(f"{arm.side}_Wrist")
    axis = np.sum(Rw0[0, wrist] * across[None, :], axis=1)
    ext = {}
    for f in (a, b):
        idx = arm.finger_all_q[f]
        grids = [np.linspace(arm.lo[i], arm.hi[i], 7) for i in idx]
        qs = np.repeat(q0[None], 7 ** len(idx), axis=0)
        qs[:, idx] = np.array(list(itertools.product(*grids)))
        x = np.sum(kin.tips_of(qs)[:, f] * axis[None, :], axis=1)
        ext[f] = (float(x.min()), float(x.max()))
    span = max(ext[a][1] - ext[b][0], ext[b][1] - ext[a][0])
    cache[key] = span
    return span


def _classify(arm: ArmModel, kf: Keyframe, f: int, err: float) -> str:
    s = kf.strikes[f]
    d = float(norm(s.target - arm.shoulder))
    if d > arm.reach_mm * 0.97:
        return (f"{arm.side} hand finger {s.finger} on MIDI {s.midi}: the key is {d:.0f} mm from "
                f"the shoulder, beyond the arm's reach of {arm.reach_mm:.0f} mm")
    others = [o for g, o in kf.strikes.items() if g != f]
    if others:
        o = max(others, key=lambda o: abs(o.target[0] - s.target[0]))
        span = abs(o.target[0] - s.target[0])
        most = max_span(arm, s.finger - 1, o.finger - 1)
        why = ("wider than this hand can stretch" if span > most else
               "within the hand's stretch, but no pose within the joint ranges was found")
        return (f"{arm.side} hand finger {s.finger} on MIDI {s.midi}: {err:.1f} mm short; the "
                f"chord spans {span:.0f} mm from finger {o.finger} (MIDI {o.midi}), and this "
                f"hand ({arm.meta.get('preset', '?')}) stretches at most {most:.0f} mm between "
                f"fingers {min(s.finger, o.finger)} and {max(s.finger, o.finger)}: {why}")
    return (f"{arm.side} hand finger {s.finger} on MIDI {s.midi}: {err:.1f} mm short of the key "
            f"within the joint ranges")


def solve_keyframes(arm: ArmModel, kin: Kinematics, frames: list[Keyframe],
                    settings: IKSettings | None = None, progress=None) -> list[Strike]:
    """Solve every keyframe's pose in place (warm-started from the previous one).
    Returns the strikes found unreachable (their keyframe is still solved as well as it
    can be)."""
    st = settings or IKSettings()
    surf = KeyboardSurface()
    args = kin.objective_args()
    Q = arm.n_q
    w_prev = np.full(Q, st.w_prev_finger)
    w_prev[arm.arm_q] = st.w_prev_arm
    bounds = list(zip(*working_range(arm, st.finger_margin_deg)))
    q_prev = arm.relaxed.copy()
    unreachable: list[Strike] = []
    templates: dict = {}    # chord shape -> the hand of its best pose so far (`_chord_search`)
    for n, kf in enumerate(frames):
        # a hold given up at an earlier keyframe no longer binds this one
        kf.holds = {f: s for f, s in kf.holds.items() if s.release_s >= kf.time_s - 0.002}
        # a key beyond the arm's reach cannot be played: say why, solve the rest
        for f, s in list(kf.strikes.items()):
            if norm(s.target - arm.shoulder) > arm.reach_mm * 0.97 and len(kf.strikes) > 1:
                s.unreachable = _classify(arm, kf, f, np.inf)
                unreachable.append(s)
                del kf.strikes[f]
        wp_n = w_prev if n > 0 else w_prev * 0.0
        q, tips, errs, its = _solve_one(arm, kin, kf, st, surf, args, bounds, q_prev, wp_n)
        if kf.holds and errs and max(errs.values()) > st.hold_retry_mm:
            # a key still held may be what keeps the new keystrokes out of reach (or
            # barely in reach, the hand contorted): the keystrokes come first, and a hold
            # the hand cannot keep as well is let go before
            holds = kf.holds
            kf.holds = {}
            q2, tips2, errs2, its2 = _solve_one(arm, kin, kf, st, surf, args, bounds, q_prev,
                                                wp_n)
            its += its2
            if max(errs2.values()) < 0.5 * max(errs.values()):
                keep = {f: s for f, s in holds.items()
                        if norm(tips2[f] - contact(s)) <= st.tol_mm}
                if keep:
                    kf.holds = keep
                    q3, tips3, errs3, its3 = _solve_one(arm, kin, kf, st, surf, args, bounds,
                                                        q_prev, wp_n)
                    its += its3
                    if max(errs3.values()) <= max(st.hold_retry_mm, max(errs2.values())):
                        q2, tips2, errs2 = q3, tips3, errs3
                    else:
                        kf.holds = {}
                for f, s in holds.items():
                    if f not in kf.holds:
                        s.release_s = max(s.time_s + 0.02, kf.time_s - 0.04)
                q, tips, errs = q2, tips2, errs2
            else:
                kf.holds = holds
        if len(errs) > 1 and max(errs.values()) > st.tol_mm:
            q, tips, errs, its2 = _move_strike_points(arm, kin, kf, st, surf, args, bounds,
                                                      q_prev, wp_n, q, tips, errs)
            its += its2
        if errs and max(errs.values()) > st.refine_mm:
            q, tips, errs, its2 = _refine(arm, kin, kf, st, surf, args, bounds, q_prev, wp_n,
                                          q, tips, errs)
            its += its2
        if len(errs) > 1 and (max(errs.values()) > st.refine_mm
                              or (max(errs.values()) > st.chord_viol_err_mm
                                  and _seg_violation_mm(arm, kin, kf, q, surf) > st.chord_viol_mm)):
            # a chord still off (or a finger of it inside a key behind: the hand IK would
            # lift it off its key): its pose class matters more than a local polish
            q, tips, errs, its2 = _chord_search(arm, kin, kf, st, surf, args, q_prev, wp_n,
                                                q, tips, errs, templates)
            its += its2
        while len(errs) > 1 and max(errs.values()) > st.tol_mm:
            # the chord cannot be played as fingered: drop its worst keystroke, keep the rest
            f = max(errs, key=errs.get)
            s = kf.strikes.pop(f)
            s.unreachable = _classify(arm, replace(kf, strikes={**kf.strikes, f: s}), f, errs[f])
            unreachable.append(s)
            q, tips, errs, its2 = _solve_one(arm, kin, kf, st, surf, args, bounds, q_prev,
                                             w_prev if n > 0 else w_prev * 0.0)
            its += its2
        dropped_hold = False
        for f, s in list(kf.holds.items()):
            if norm(tips[f] - contact(s)) > st.tol_mm:
                # the hand cannot keep this key down here: let it go just before
                s.release_s = max(s.time_s + 0.02, kf.time_s - 0.04)
                del kf.holds[f]
                dropped_hold = True
        if dropped_hold:
            q, tips, errs, its2 = _solve_one(arm, kin, kf, st, surf, args, bounds, q_prev,
                                             w_prev if n > 0 else w_prev * 0.0)
            its += its2
        if st.fix_w_arch > 0.0 or st.fix_w_lat > 0.0:
            q, tips, errs, its2 = _arch_fix(arm, kin, kf, st, surf, args, bounds, q_prev,
                                            w_prev if n > 0 else w_prev * 0.0, q, tips, errs)
            its += its2
        kf.q, kf.tips, kf.error_mm, kf.iterations = q, tips, errs, its
        for f, e in errs.items():
            if e > st.tol_mm:
                s = kf.strikes[f]
                s.unreachable = _classify(arm, kf, f, e)
                unreachable.append(s)
        q_prev = q
        if progress is not None and (n % 25 == 0 or n == len(frames) - 1):
            progress((n + 1) / max(len(frames), 1), f"{arm.side} keyframe {n + 1}/{len(frames)}")
    return unreachable


# A chord out of reach with the standard strike points may be played with its keys struck
# further back along the key (a white key still in front of the black keys, a black key
# within its front half): these offsets (mm, away from the player) are tried in turn, for
# the white keys and then for all the keys of the chord, with the finger flexions' margin
# (`finger_margin_deg`) halved.
STRIKE_BACK_MM = (8.0, 16.0, 24.0)
WHITE_BACK_LIMIT_MM = 54.0    # a white key's strike point stays in front of this (black keys at 58)


def _move_strike_points(arm, kin, kf, st, surf, args, bounds, q_prev, wp, q, tips, errs):
    """Retry an unreachable chord with its strike points moved back along their keys and
    the flexion margin halved; the strikes' targets move with the best pose found (still
    on their keys' top surfaces). Returns the best (q, tips, errs, iterations)."""
    kb = standard_keyboard()
    orig = {f: s.target.copy() for f, s in kf.strikes.items()}
    best = (max(errs.values()), q, tips, errs, dict(orig))
    its = 0
    relaxed_bounds = list(zip(*working_range(arm, st.stretch_margin_deg)))
    for which in ("white", "all"):
        for dy in STRIKE_BACK_MM:
            for f, s in kf.strikes.items():
                k = kb[s.midi]
                t = orig[f].copy()
                if not k.black:
                    t[1] = min(t[1] + dy, WHITE_BACK_LIMIT_MM)
                elif which == "all":
                    t[1] = min(t[1] + dy, k.y0 + 0.5 * (k.y1 - k.y0))
                s.target = t
            q2, tips2, errs2, its2 = _solve_one(arm, kin, kf, st, surf, args, relaxed_bounds,
                                                q_prev, wp)
            its += its2
            if better(max(errs2.values()), best[0]):
                best = (max(errs2.values()), q2, tips2, errs2,
                        {f: s.target.copy() for f, s in kf.strikes.items()})
            if best[0] <= st.move_ok_mm:
                break
        if best[0] <= st.move_ok_mm:
            break
    for f, s in kf.strikes.items():
        s.target = best[4][f]
    return best[1], best[2], best[3], its


def _arch_risk(arm, kin, kf, q, st) -> bool:
    """Whether the pose q leaves a striking finger 2-5 on a white key with its DIP less
    than `fix_arch_mm` above its fingertip (before the strike the DIP leads the finger
    into its own key), or with its DIP beside its key over the next white key (more than
    `fix_out_mm` beyond the edge) and less than `fix_sink_mm` above the key tops (the
    key's travel takes the DIP, sinking with the tip, into that neighbour)."""
    kb = standard_keyboard()
    P = kin.points(q[None])[0]
    for f, s in kf.strikes.items():
        k = kb[s.midi]
        if f == 0 or k.black:
            continue
        tip = arm.tips[f]
        dip = arm.parents[tip]
        x, z = float(P[dip, 0]), float(P[dip, 2])
        if z < float(P[tip, 2]) + st.fix_arch_mm:
            return True
        if z < k.z1 + st.fix_sink_mm and not (k.x0 - st.fix_out_mm <= x
                                              <= k.x1 + st.fix_out_mm):
            return True
    return False


def _segment_sink_mm(arm, kin, kf, q, st) -> float:
    """How far (mm) the pose q leaves the lowest PIP of a striking finger 2-5 below
    `fix_seg_mm` above the top of a black key under it that is not its own (0: none): a
    finger curled back to the front of its white key with the hand over the black keys
    (a chord with a black key further in) has its PIP at a black key's top, and on its
    way down to the strike the PIP enters that key; the trajectory's hand IK cannot lift
    it without taking the tip off its target. (The DIP and distal middle beside a white
    key: `_arch_risk`. Only the PIP over a black key: every test more changes more poses,
    and through the warm starts the whole chain after them.)"""
    P = kin.points(q[None])[0]
    worst = 0.0
    for f, s in kf.strikes.items():
        if f == 0:
            continue
        p = P[arm.parents[arm.parents[arm.tips[f]]]]
        k = _key_under(float(p[0]), float(p[1]), SEG_RISK_GROW_MM)
        if k is not None and k.black and k.midi != s.midi:
            worst = max(worst, k.z1 + st.fix_seg_mm - float(p[2]))
    return worst


def _segment_risk(arm, kin, kf, q, st) -> bool:
    """Whether the pose q leaves a striking finger's PIP low over a black key not its own
    (`_segment_sink_mm` > 0)."""
    return _segment_sink_mm(arm, kin, kf, q, st) > 0.0


# `_segment_risk` looks at the black keys grown by this (mm) on every side: a PIP at a
# black key's edge in the keyframe pose is inside it a few ms before the strike, the
# finger swinging in from the side
SEG_RISK_GROW_MM = 2.0


def _key_under(x: float, y: float, grow: float):
    """The key whose top is under (x, y), the black keys' boxes grown by `grow` (they
    come first), or None."""
    kb = standard_keyboard()
    for k in kb:
        if k.black and k.x0 - grow <= x <= k.x1 + grow and k.y0 - grow <= y <= k.y1:
            return k
    return kb.key_at(x, y)


def _strike_risk(arm, kin, kf, q, st) -> bool:
    """Whether the pose q leaves a striking finger at risk of entering a key before or
    as it strikes: `_arch_risk` or `_segment_risk`."""
    return _arch_risk(arm, kin, kf, q, st) or _segment_risk(arm, kin, kf, q, st)


def _arch_fix(arm, kin, kf, st, surf, args, bounds, q_prev, wp, q, tips, errs):
    """A keyframe whose pose leaves a striking finger at risk (`_strike_risk`): solved
    again from that pose with the striking fingers arched (their DIP `arch_mm` above the
    tip, weight `fix_w_arch`) and their DIP and distal middle over their own white keys
    (`fix_w_lat`), then — if a PIP is still low over a black key beside (`_segment_risk`)
    — with every finger's segments also held `fix_seg_margin_mm` above the key tops,
    `fix_seg_stiff` times as firmly. A new pose is a candidate if its keystrokes are
    within `fix_err_mm` (or no further off than before), it is not at `_arch_risk` and
    its segments sink no deeper (`_segment_sink_mm`) than before; one clear of both beats
    one that is not, then the nearer (`better`); the search stops at a clear candidate
    within `fix_ok_mm`. Only such keyframes: the arch and the lateral terms on every
    keyframe change the poses (and through the warm starts the whole chain) where
    nothing was at risk. Returns (q, tips, errs, iterations)."""
    if not errs or not _strike_risk(arm, kin, kf, q, st):
        return q, tips, errs, 0
    sink0 = _segment_sink_mm(arm, kin, kf, q, st)
    fst = replace(st, w_arch=st.fix_w_arch, w_lat=st.fix_w_lat, arch_holds=False)
    tries = [fst, replace(fst, seg_margin_mm=st.fix_seg_margin_mm, seg_stiff=st.fix_seg_stiff)]
    best = None            # ((not clear, error), q, tips, errs)
    its = 0
    for k, fst in enumerate(tries):
        if k > 0 and (best is not None and not best[0][0] or sink0 <= 0.0):
            break          # (the stiff segments only for a segment still at risk)
        for stiff_only in (True, False):
            q2, tips2, errs2, its2 = _solve_one(arm, kin, kf, fst, surf, args, bounds, q_prev,
                                                wp, [q], stiff_only=stiff_only)
            its += its2
            e2 = max(errs2.values())
            if e2 > max(st.fix_err_mm, max(errs.values())) or _arch_risk(arm, kin, kf, q2, st):
                continue
            sink = _segment_sink_mm(arm, kin, kf, q2, st)
            if sink > sink0:
                continue
            score = (sink > 0.0, e2)
            if best is None or score[0] < best[0][0] or (score[0] == best[0][0]
                                                         and better(e2, best[0][1])):
                best = (score, q2, tips2, errs2)
            if not best[0][0] and best[0][1] <= st.fix_ok_mm:
                break
        if best is not None and not best[0][0] and best[0][1] <= st.fix_ok_mm:
            break
    if best is not None:
        return best[1], best[2], best[3], its
    return q, tips, errs, its


REFINE_SD = (0.25, 0.5)   # spread (rad) of the refine starts around the best pose


def _refine(arm, kin, kf, st, surf, args, bounds, q_prev, wp, q, tips, errs):
    """A keystroke still more than `refine_mm` off (a wide chord at the hand's full
    stretch, or one about to be dropped as unreachable): `refine_restarts` more starts,
    the wrist, fingers and forearm rotation (out of reach: twice as many, the elbow too)
    perturbed around the best pose so far, the nearest kept. Returns (q, tips, errs, iterations)."""
    rng = np.random.default_rng((int(kf.time_s * 1000) * 7919 + 17) % (2 ** 31))
    out_of_reach = max(errs.values()) > st.tol_mm
    if out_of_reach:    # (as `_move_strike_points`: the flexions' margin halved)
        bounds = list(zip(*working_range(arm, st.stretch_margin_deg)))
    # (out of reach: the elbow may move too, the starts spread wider; the shoulder stays,
    # else the arm swings to a far pose and back)
    free = np.setdiff1d(np.arange(arm.n_q), arm.arm_q[:3] if out_of_reach else arm.arm_q[:-3])
    n = st.refine_restarts * (2 if out_of_reach else 1)
    lo, hi = (np.array(b) for b in zip(*bounds))
    starts = []
    for i in range(n):
        x0 = q.copy()
        sd = REFINE_SD[i % len(REFINE_SD)] if out_of_reach else REFINE_SD[0]
        x0[free] = np.clip(q[free] + rng.normal(0.0, sd, len(free)), lo[free], hi[free])
        starts.append(x0)
    q2, tips2, errs2, its = _solve_one(arm, kin, kf, st, surf, args, bounds, q_prev, wp, starts)
    if better(max(errs2.values()), max(errs.values())):
        return q2, tips2, errs2, its
    return q, tips, errs, its


# Strike layouts of `_chord_search`: (white keys back, black keys forward, white keys
# toward the chord's middle) in mm from their standard strike points. A white key's point
# stays in front of the black keys (WHITE_BACK_LIMIT_MM) and at most WHITE_SQUEEZE_MM off
# its centre line (a 23.5 mm key: the fingertip still well inside it); a black key's point
# may come forward to BLACK_FRONT_MM behind its front end (still near its front end: with
# the thumb on a black key the hand then sits further back, the other fingers less
# curled). Measured on the stretched B-flat chords (1-2-3-5) of the Maple Leaf Rag: with
# the white points 4 mm closer together the fingers reach their keys with the DIPs clear
# of the black keys behind them, in this order of success.
CHORD_LAYOUTS = ((8.0, 8.0, 4.0), (0.0, 8.0, 4.0), (8.0, 0.0, 4.0), (0.0, 0.0, 4.0),
                 (16.0, 8.0, 4.0))
BLACK_FRONT_MM = 7.0
WHITE_SQUEEZE_MM = 4.0


def _chord_shape(kf) -> tuple:
    """A chord's shape: its fingers with their pitches relative to the lowest, and which
    keys are black (the same shape anywhere on the keyboard has the same hand pose)."""
    kb = standard_keyboard()
    low = min(s.midi for s in kf.strikes.values())
    return tuple(sorted((f, s.midi - low, kb[s.midi].black) for f, s in kf.strikes.items()))


def _layout_targets(kf, back: float, fwd: float, squeeze: float) -> dict[int, np.ndarray]:
    """The chord's strike points in one layout of CHORD_LAYOUTS (see there)."""
    kb = standard_keyboard()
    xs = [kb[s.midi].centre_x for s in kf.strikes.values()]
    mid = 0.5 * (min(xs) + max(xs))
    squeeze = min(squeeze, WHITE_SQUEEZE_MM)
    out = {}
    for f, s in kf.strikes.items():
        k = kb[s.midi]
        t = k.strike_point()
        if k.black:
            t[1] = max(t[1] - fwd, k.y0 + BLACK_FRONT_MM)
        else:
            t[1] = min(t[1] + back, WHITE_BACK_LIMIT_MM)
            t[0] += float(np.clip(mid - t[0], -squeeze, squeeze))
        out[f] = t
    return out


# What the hand IK of the trajectory holds a finger's DIP, distal middle and PIP (and a
# free fingertip) above: the top of the key under it (a black key's box grown by 1 mm)
# plus this. A chord pose that leaves one lower has the IK lift that finger off its key.
SEG_CLEAR_MM = 1.0


def _seg_violation_mm(arm, kin, kf, q, surf) -> float:
    """How far (mm) the pose q leaves the deepest DIP / distal middle / PIP of fingers 2-5,
    or free fingertip, below SEG_CLEAR_MM above the key top under it (`surface_z`, the
    black keys grown by 1 mm; a finger's own keys excepted: it presses them)."""
    kb = standard_keyboard()
    P = kin.points(q[None])[0]
    sargs = surf.args()
    worst = 0.0
    for f in range(1, 5):
        own = [kb[s.midi] for s in (kf.strikes.get(f), kf.holds.get(f)) if s is not None]
        tip = arm.tips[f]
        dip = arm.parents[tip]
        pts = [0.5 * (P[tip] + P[dip]), P[dip], P[arm.parents[dip]]]
        if not own:
            pts.append(P[tip])
        for p in pts:
            x, y, z = float(p[0]), float(p[1]), float(p[2])
            top = surface_z(x, y, *sargs, 1.0)
            if top < -20.0 or y < 0.0:
                continue
            if any(k.x0 - 1.0 <= x <= k.x1 + 1.0 and (k.black or top < k.z1 + 1.0)
                   for k in own):
                continue     # over its own key (a white key: not over a black one)
            worst = max(worst, top + SEG_CLEAR_MM - z)
    return worst


def _chord_search(arm, kin, kf, st, surf, args, q_prev, wp, q, tips, errs, templates):
    """A chord still more than `refine_mm` off after the warm solves (a stretched chord in
    a rugged landscape: which pose class the start falls in decides). First the best pose
    found for the same chord shape earlier in the piece (`templates`: its hand, with its
    strike layout), then for each strike layout of CHORD_LAYOUTS (white points moved back,
    black points forward, within their keys' allowed parts) the best pose so far and
    `chord_starts` starts with the hand (forearm rotation, wrist, fingers) drawn uniformly
    in its working range, shoulder and elbow those of the best pose; the flexion margin
    at `chord_margin_deg`. A pose scores its largest keystroke error or, if larger, how far
    it leaves a finger segment inside a key (`_seg_violation_mm`: the trajectory's hand IK
    would lift that finger off its key). Stops once a pose scores within `chord_ok_mm`.
    The best pose is kept with its strike points (and becomes the shape's template when
    within `refine_mm`). Returns (q, tips, errs, iterations)."""
    shape = _chord_shape(kf)
    bounds = list(zip(*working_range(arm, st.chord_margin_deg)))
    lo, hi = (np.array(b) for b in zip(*bounds))
    hand = np.setdiff1d(np.arange(arm.n_q), arm.arm_q[:4])
    rng = np.random.default_rng((int(kf.time_s * 1000) * 104729 + 3) % (2 ** 31))
    sst = replace(st, w_seg=st.chord_w_seg, seg_margin_mm=SEG_CLEAR_MM)

    def score(q_, errs_):
        e = max(errs_.values())
        return (e > st.tol_mm, max(e, _seg_violation_mm(arm, kin, kf, q_, surf)))

    best = (score(q, errs), q, tips, errs, {f: s.target.copy() for f, s in kf.strikes.items()},
            None)
    its = 0
    tpl = templates.get(shape)
    tries = []
    if tpl is not None:
        x0 = q.copy()
        x0[hand] = tpl[0][hand]
        tries.append((tpl[2], [x0]))
    for layout in CHORD_LAYOUTS:
        tries.append((layout, None))
    for layout, starts in tries:
        for f, t in _layout_targets(kf, *layout).items():
            kf.strikes[f].target = t
        if starts is None:
            starts = [best[1].copy()]
            for _ in range(st.chord_starts):
                x0 = best[1].copy()
                x0[hand] = lo[hand] + rng.random(len(hand)) * (hi[hand] - lo[hand])
                starts.append(x0)
        for x0 in starts:
            q2, tips2, errs2, its2 = _solve_one(arm, kin, kf, sst, surf, args, bounds, q_prev,
                                                wp, [x0])
            its += its2
            sc = score(q2, errs2)
            if sc[0] < best[0][0] or (sc[0] == best[0][0] and better(sc[1], best[0][1])):
                best = (sc, q2, tips2, errs2,
                        {f: s.target.copy() for f, s in kf.strikes.items()}, layout)
            if best[0][1] <= st.chord_ok_mm:
                break
        if best[0][1] <= st.chord_ok_mm:
            break
    for f, s in kf.strikes.items():
        s.target = best[4][f]
    if best[5] is not None and best[0][1] <= st.refine_mm and (
            shape not in templates or best[0] < templates[shape][1]):
        templates[shape] = (best[1].copy(), best[0], best[5])
    return best[1], best[2], best[3], its


def _solve_one(arm, kin, kf, st, surf, args, bounds, q_prev, wp, starts=None,
               stiff_only=False):
    """One keyframe: Gauss-Newton warm start, bounded L-BFGS polish, stiffer contact if needed.
    With `starts`: only from each of these poses (soft, then stiff contact; `stiff_only`:
    the stiff contact alone), the best."""
    targets = np.zeros((5, 3))
    w_tip = np.zeros(5)
    w_clear = np.zeros(5)
    for f in range(5):
        if f in kf.strikes:
            targets[f] = contact(kf.strikes[f])
            w_tip[f] = st.w_tip
        elif f in kf.holds:
            targets[f] = contact(kf.holds[f])
            w_tip[f] = st.w_hold
        else:
            w_clear[f] = st.w_clear
    lo, hi = (np.array(b) for b in zip(*bounds))
    w_arch = np.zeros(5)
    for f in range(1, 5):
        if f in kf.strikes or (st.arch_holds and f in kf.holds):
            w_arch[f] = st.w_arch
    # a striking finger on a white key: its DIP and distal middle over its own key, not
    # beside the tip over the next white key (the same height)
    xlo = np.zeros(5)
    xhi = np.zeros(5)
    kb = standard_keyboard()
    for f, s in kf.strikes.items():
        k = kb[s.midi]
        if f > 0 and not k.black and st.w_lat > 0.0:
            xlo[f], xhi[f] = k.x0 + st.lat_margin_mm, k.x1 - st.lat_margin_mm
    use_arch = bool(w_arch.any()) or bool((xhi > xlo).any())
    arch_args = (w_arch, st.arch_mm, xlo, xhi, st.w_lat)

    def err_of(x):
        t_ = kin.tips_of(x)[0]
        return t_, {f: float(norm(t_[f] - contact(kf.strikes[f]))) for f in kf.strikes}

    def solve(x0, w_tip_, w_clear=w_clear, wp=wp, stiff=False):
        extra = (targets, w_tip_, w_clear, st.clear_margin_mm, *surf.args(), q_prev, wp,
                 arm.relaxed, arm.posture_scale, st.w_post, st.w_grav,
                 st.w_seg * (st.seg_stiff if stiff else 1.0), st.seg_margin_mm)
        xg, _ = ik_gauss_newton(x0, lo, hi, st.gn_iters, *args, *extra, *arch_args)
        # the quasi-Newton polish in compiled loops (`bounded_lbfgs`: the same bits on
        # every CPU, where scipy's L-BFGS-B ran on the machine's BLAS kernels)
        x, f, nit, nfev = keyframe_lbfgs(xg, lo, hi, st.maxiter, LBFGS_FTOL, LBFGS_GTOL,
                                         use_arch, (*args, *extra), arch_args)
        return PolishResult(x, f, nit, nfev)

    def from_start(x0, w_clear=w_clear, wp=wp):
        """Soft then stiff contact from x0: (q, tips, errs, iterations of the stiff solve)."""
        res = solve(x0, w_tip, w_clear, wp) if not stiff_only else None
        res = solve(x0 if res is None else res.x, w_tip * 100.0, w_clear, wp, True)
        return (res.x, *err_of(res.x), res.nit)

    if starts is not None:
        best = None
        its = 0
        for x0 in starts:
            q2, tips2, errs2, n2 = from_start(x0)
            its += n2
            if best is None or better(max(errs2.values()), max(best[2].values())):
                best = (q2, tips2, errs2)
        return (*best, its)
    res = solve(q_prev.copy(), w_tip)
    q = res.x
    its = res.nit
    tips, errs = err_of(q)
    if errs and max(errs.values()) > 0.25 * st.tol_mm:
        # tighten the contact (a stiffer penalty from where we are)
        res = solve(q, w_tip * 100.0, stiff=True)
        q = res.x
        its += res.nit
        tips, errs = err_of(q)

    def keep_better(cand):
        nonlocal q, tips, errs, its
        q2, tips2, errs2, n2 = cand
        its += n2
        if better(max(errs2.values()), max(errs.values())):
            q, tips, errs = q2, tips2, errs2

    if errs and max(errs.values()) > st.tol_mm:
        # stuck in a local minimum near the previous pose: restart from the relaxed pose
        keep_better(from_start(arm.relaxed.copy()))
    if errs and max(errs.values()) > st.tol_mm:
        # the other fingers' clearance may be what blocks a wide chord: soften it
        keep_better(from_start(arm.relaxed.copy(), w_clear * 0.0, wp * 0.0))
    if errs and max(errs.values()) > st.tol_mm:
        # random restarts of the hand (wrist and fingers) around the best pose so far,
        # the arm kept: another local minimum of a wide or awkward chord
        rng = np.random.default_rng(int(kf.time_s * 1000) % (2 ** 31))
        hand = np.setdiff1d(np.arange(arm.n_q), arm.arm_q[:-2])
        for _ in range(st.restarts):
            x0 = q.copy()
            x0[hand] = np.clip(arm.relaxed[hand] + rng.normal(0.0, 0.4, len(hand)),
                               lo[hand], hi[hand])
            keep_better(from_start(x0))
            if max(errs.values()) <= st.tol_mm:
                break
    return q, tips, errs, its


def finger_name(arm: ArmModel, f: int) -> str:
    return f"{arm.side}_{FINGERS[f]}"
