"""Motion between keyframes: fingertip paths planned in the keyboard frame, followed by
the hand (wrist and fingers) through whole-hand inverse kinematics, over a C2 arm motion.

1. **Base** (all joints; the shoulder-to-forearm part is final): quintic Hermite blends in
   joint space through the keyframe poses (zero acceleration at every knot, so C2), with
   knot velocities from monotone (PCHIP-like) slope estimates, projected so that every
   fingertip that strikes or holds at the knot has zero velocity there. (The per-interval
   arm lift `A·64 s³(1−s)³` takes, per interval, only the part of the free fingertips'
   clearance deficit beyond `finger_reach_mm`: `arm_lifts`.) The base's fingertips are the *hand-carried*
   positions b_f(t).
2. **Fingertip plans** p_f(t), one per finger, piece by piece (all pieces C2):

   * *hold* (strike → release): pinned where the tip struck; the height follows the key,
     a monotone C2 quintic from the strike speed v to rest at the key bed (10 mm in
     2·10 mm / v), then rests there, whatever the arm does;
   * *short gap* (release → the same finger's next strike): an absolute rise out of the key
     (the horizontal position handed over from the key to the hand in XY_HANDOVER_S),
     handing over to a lift H above the hand-carried tip, and a descent arriving at −v at
     the strike height; the via-point (H, φ) of every approach is found by random
     multi-start pattern search (compiled, as the paper does) minimising the finger's
     posture load through its linearised IK at the hand-carried pose, range excess and the
     tip's vertical acceleration;
   * *long gap*: rise out of the key, blend into the free path, then an approach from it;
   * *free*: the hand-carried tip.

   Clearance: along every planned path (except holds) the deficit below the *key floor*
   (`key_floor`: white tops + C_WHITE_MM, the black-key band + C_BLACK_MM, falling away
   inside the finger's own keys) is turned into a time-smoothed lift (`clearance_lifts`:
   running maximum, then a C2 kernel — provably never below the deficit), so a fingertip
   is raised over the keys ahead of time rather than by the instantaneous floor under it.
3. **Hand IK** (`hand_ik`, per sample): the wrist's two DOFs and every finger joint by
   bounded Levenberg-Marquardt (active set at the joint limits), all five fingertips on
   their targets (a tip on its key weighted IK_CONTACT), regularised toward the base
   (ik_lambda; the wrist IK_WRIST times stiffer, the spreads IK_STIFF, the thumb CMC IK_CMC times),
   tracked sample to sample; every finger's DIP, distal middle, PIP and tip kept above the
   key under it (`seg_floor`, one-sided residuals of weight SEG_W, SEG_W_CONTACT = IK_CONTACT
   while the finger is on its key; its own key open only
   from its strike: a rising curled finger lifts or uncurls before passing over the black
   keys; `seg_floor_ik`: near the edge of a higher neighbouring key the floor rises toward
   its top rather than stepping there, so the IK meets no wall it could only jump over and
   a point deep in its own key keeps off the next one's edge). Joint ranges are bounds, so
   the motion never leaves them.
   *Free fingers relax*: where a finger's plan follows the hand (RISE_S + BLEND_S after a
   release to LEAD_APPROACH_S before its next strike) it is solved again with the wrist
   the playing fingers placed held, drawn toward the relaxed posture (the load's posture
   term), its tip target loosened (IK_FREE across, IK_FREE_Z in height) and its clearance
   floor stiffer (SEG_W_FREE): a finger not playing rests over the keys instead of being
   carried in whatever pose the keyframes left it.
   Tip weights are per axis. A sample whose tracked solution leaves a striking or holding
   tip more than IK_RETRY_MM off its target (stuck on another branch) is solved again from
   the base and the nearer solution kept: in the tracked pass itself (the base's kept where
   its objective is lower by IK_RETRY_GAIN), so the samples after it are tracked from there.
   A hold the hand cannot keep (IK residual > hold_tol_mm, or the hand-carried tip carried
   more than hold_drift_mm away) is released just before (`_shorten_holds`). The finger
   flexions meet a soft bound IK_BOUND_MARGIN inside their ranges (no kink at a limit).
4. **Smoothing** (`smooth_hand`): the hand IK on a dense grid, its deviation from the base
   smoothed in time (a weighted third-difference smoother: stiff where a fingertip is on,
   about to strike, or coming out of its key; free flight smoothed and drawn toward the
   relaxed posture with weight SMOOTH_RELAX_W), stored as a C2 spline;
   where the smoothed motion puts a finger point into a key the IK kept it out of, the
   smoother is held to the IK there and run again (SMOOTH_ROUNDS). Then *verify and
   repair* (REPAIR_ROUNDS, `_Repair`): where a finger point is still inside a key (the
   measure's test, also between grid samples) and the IK put it there, that finger's
   segment clearance weight is raised (×REPAIR_STEP a round, at most REPAIR_MAX; C2 ramps;
   never at a strike) with a margin (black keys grown, tops raised), the IK solved again
   over the window and smoothed again. Last (`_nudge_out`), a point still inside a key
   (at a grid sample or between two) is lifted out by its finger's joints in a C2 bump:
   the smallest (linearised) change that clears it at every moment of the bump (at a
   black key the distance to the box's nearest face, `_Repair.face_depths`), a joint at
   its limit left out and none stepped past its range (`_nudge_step`; at the hand's
   strikes a held finger only with its tip kept) — not a pull onto the per-sample IK,
   whose kinks the smoothing removed. All these checks see the motion `q` plays: the
   base's joints outside the IK clamped to their ranges (`_clamp_base`).
   The per-sample IK now and then changes branch or meets a limit: without this, a kink
   (a large jerk) in the joints and a jump in the markers.

A finger's own keys are open to it (excluded from the key floor) only while it comes out
of one and goes into the next (EX_AFTER_S, EX_BEFORE_S): mid-gap it must not press them.

Loudness changes only v, hence only the approaches and dips, never the keyframes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from workbench.model import standard_keyboard
from workbench.model.keyboard import KEY_DIP_MM

from .anatomy import ArmModel
from .keyframes import CONTACT_DEPTH_MM, SEG_CLEAR_MM, Keyframe, Strike
from .kinematics import Kinematics, _fk, _rot
from .small_linalg import banded_spd_solve, damped_pinv_stack, dot, matvec, remove_rows_motion

REST_LIFT_MM = 5.0
LEAD_APPROACH_S = 0.25   # a finger's approach from its free path takes at most this long
RISE_S = 0.12            # after a release: rise out of the key (at most this long) ...
BLEND_S = 0.10           # ... then (long gap) blend into the free path
XY_HANDOVER_S = 0.08     # ... handing its horizontal position over to the hand in this time
C_UP_MM = 2.0            # the tip is this far above its key top before it moves sideways
C_WHITE_MM = 2.0         # a free fingertip stays this far above the white key tops
C_BLACK_MM = 2.0         # every non-holding fingertip stays this far above black keys
SMOOTH_MM = 1.0          # width of the smooth maximum
FRONT_RAMP_MM = 10.0     # the key floor fades out in front of the keyboard over this distance
BAND_RAMP_MM = 8.0       # ... and rises to the black tops in front of the black keys over this
KEY_RAMP_MM = 3.0        # ... and falls away inside a finger's own key over this
BLACK_Y0 = 58.0          # where the black keys start (mm from the front edge)
BLACK_HEIGHT = 12.0
WARM_START = True        # hand IK from the base pose at every sample (the branch nearest the hand)
ARM_LIFT_T_S = 0.25       # an arm via-point over a shorter interval is capped (∝ T^2.5)
LIFT_SAT_MM = 40.0       # the clearance lift saturates (C-infinity) near this
RELAX_ALPHA = 1.0        # a free finger (its plan following the hand) is drawn this much toward
RELAX_GUARD_S = 0.05     # ... the relaxed posture (ramps of this inside its free stretch), its
IK_FREE = 0.05           # ... tip target weighing IK_FREE across and IK_FREE_Z in height, its
IK_FREE_Z = 0.3          # ... clearance floor SEG_W_FREE times as stiff, the wrist held where
SEG_W_FREE = 4.0         # ... the playing fingers put it
RELAX_STRIDE = 2         # ... on every RELAX_STRIDE-th sample (interpolated between: a free finger moves slowly)
RELAX_ITERS = 8          # ... solved with this many Levenberg-Marquardt iterations
IK_RETRY_MM = 1.5        # a contact tip further than this off its target: the hand IK run again from the base
IK_RETRY_W = 2.5         # ... (a tip weighing more than this: on its key or about to strike)
IK_RETRY_ITERS = 5       # ... with this many Levenberg-Marquardt iterations
IK_RETRY_GAIN = 1e-3     # ... (in `hand_ik`: the base's solution kept where its objective is lower by this fraction)
IK_FTOL = 1e-4           # the hand IK stops when a step gains less than this (mm², weighted: 1e-6 gave the same figures with a third more iterations)
IK_CONTACT = 3.0 # weight of a fingertip on its key against a free one in the hand IK
IK_WRIST = 200.0         # wrist regularisation, times ik_lambda (moves where fingers cannot reach)
IK_STIFF = 20.0          # MCP spread regularisation, times ik_lambda
SMOOTH_RATE_HZ = 240.0   # the dense grid of smooth_hand ...
SMOOTH_LAMBDA = 2.0e5    # ... its jerk weight at 240 Hz (scaled by rate⁶): free joints smoothed over ~8 samples
SMOOTH_CONTACT_W = 1.0e5 # ... and the weight of a fingertip on (or about to strike) its key against a free one
SMOOTH_RELAX_RAMP_S = 0.05 # ... ramped in and out over this (no step where the smoother is held)
SMOOTH_RELAX_W = 1.0      # ... free flight drawn toward the relaxed posture with this weight
SMOOTH_FINGER_LAMBDA = (3.0, 1.0, 1.0, 1.0, 3.0)  # ... times this for each finger (thumb and little: their joints carried most of the jerk)
SMOOTH_ROUNDS = 4         # ... re-run where the smoothed motion enters a key the IK avoided,
SMOOTH_HOLD_W = 1.0e4     # ... held to the IK there with this weight
SMOOTH_HOLD_N = 6         # ... over this many samples either side
SMOOTH_NUDGE_TOL_MM = 0.5  # ... and last, a finger point still deeper than this in a key ...
SMOOTH_NUDGE_MARGIN_MM = 0.5  # ... is lifted this far out by that finger's joints (`_nudge_out`) ...
SMOOTH_NUDGE_RAD = 0.5    # ... at most this much a joint a round (a joint at its limit left out) ...
SMOOTH_NUDGE_S = 0.05     # ... in a C2 bump with ramps this long ...
SMOOTH_NUDGE_ROUNDS = 6   # ... checked again this many times (the little finger's fast leaps need them)
SMOOTH_NUDGE_HELD = 1.0   # ... for a finger on its key, allowed away from strikes this much (0: only as it leaves the key)
SMOOTH_NUDGE_FD = 1e-3    # ... (the finite-difference step of its depth gradient, rad)
SMOOTH_NUDGE_NEAR_MM = 2.0  # ... every moment of the bump (grid samples, midpoints) nearer a key's face than this ...
SMOOTH_NUDGE_ROW_MIN = 0.2  # ... where the bump lifts at least this much (of its full step) is lifted out by it
SMOOTH_NUDGE_ITERS = 50   # ... (the step under those linearised rows: this many Hildreth sweeps at most)
SMOOTH_NUDGE_KEEP_TIP = True  # ... a held finger inside a key at a strike: nudged with its tip kept (linearised)
SMOOTH_NUDGE_TIP_MM = 0.05    # ... within this (its linearised move at the deepest moment and the strikes) ...
SMOOTH_NUDGE_TIP_DROP_MM = 1.0  # ... a step that moves it more than this there dropped (the rows cannot all be met)
REPAIR_ROUNDS = 3        # verify and repair (after the smoothing): rounds ...
REPAIR_TOL_MM = 0.9      # ... where a finger point is deeper than this in a key (at a grid
                         #     sample, where the IK put it too, or between two samples)
REPAIR_STEP = 5.0        # ... its finger's segment clearance weight is multiplied by this ...
REPAIR_MAX = 25.0        # ... up to this, ...
REPAIR_PAD_S = 0.03      # ... over the window widened by this either side (C2 ramps as wide)
REPAIR_LEAD_S = 0.05     # ... the IK solved again from this far before (its warm start)
REPAIR_STRIKE_S = 0.012  # ... except this close to the finger's strikes (ramped over as long)
REPAIR_GROW_MM = 3.0     # ... the IK's black key boxes grown by this there ...
REPAIR_LIFT_MM = 3.0     # ... and all key tops raised by this (a margin for the smoothing)
REPAIR_CONTACT_W = 1.0e3 # ... and the smoother's weight of a held finger there (not at strikes)
SMOOTH_PRE_S = 0.012     # the strike's window opens this long before it ...
SMOOTH_POST_S = 0.020    # ... closes this long after the tip is out of its key ...
SMOOTH_RAMP_S = 0.040    # ... with C2 ramps this long
IK_BOUND_MARGIN = np.radians(6.0)   # the hand IK's joints meet a soft bound this far inside their ranges ...
IK_BOUND_W = 500.0      # ... of this stiffness (mm²/rad²): joints reach a limit smoothly, not with a kink
IK_CMC = 1.5            # thumb CMC regularisation, times ik_lambda
CLEAR_WINDOW_S = 0.05    # the clearance lift looks this far ahead and behind
HOLD_GUARD_S = 0.10      # a fingertip on its key weighs IK_CONTACT in the hand IK from this close to a hold
HOLD_CHECK_S = 0.02      # a hold is checked (`_shorten_holds`) at this spacing
LIFT_GUARD_S = 0.04      # the clearance lift fades out this close to a hold (strike to release)
EX_AFTER_S = 0.02         # a finger's own key stays open to it this long after it is out ...
EX_BEFORE_S = 0.04        # ... and opens this long before its strike
DIP_RATIO = 2.0          # dip duration = DIP_RATIO * depth / speed (monotone C2 quintic)


# ------------------------------------------------------------------ polynomials
def quintic(p0, v0, a0, p1, v1, a1, T):
    """Coefficients (ascending powers of local time) of the quintic with the given end states."""
    T = max(T, 1e-6)
    c3 = (20 * (p1 - p0) - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T ** 2) / (2 * T ** 3)
    c4 = (30 * (p0 - p1) + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T ** 2) / (2 * T ** 4)
    c5 = (12 * (p1 - p0) - 6 * (v1 + v0) * T - (a0 - a1) * T ** 2) / (2 * T ** 5)
    return np.array([p0, v0, a0 / 2.0, c3, c4, c5])


@njit(cache=True)
def _quintic_nb(p0, v0, p1, v1, T, out):
    if T < 1e-6:
        T = 1e-6
    out[0] = p0
    out[1] = v0
    out[2] = 0.0
    out[3] = (20 * (p1 - p0) - (8 * v1 + 12 * v0) * T) / (2 * T ** 3)
    out[4] = (30 * (p0 - p1) + (14 * v1 + 16 * v0) * T) / (2 * T ** 4)
    out[5] = (12 * (p1 - p0) - 6 * (v1 + v0) * T) / (2 * T ** 5)


def _minjerk(s):
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s ** 2)


@njit(cache=True)
def _mj(s):
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return 1.0
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


@njit(cache=True)
def _pv(c, u):
    return ((((c[5] * u + c[4]) * u + c[3]) * u + c[2]) * u + c[1]) * u + c[0]


@njit(cache=True)
def _pa(c, u):
    return ((20 * c[5] * u + 12 * c[4]) * u + 6 * c[3]) * u + 2 * c[2]


@njit(cache=True)
def _smax(z, floor, k):
    """C2 smooth max(z, floor): exact when |z − floor| ≥ k."""
    u = (floor - z) / k
    if u <= -1.0:
        return z
    if u >= 1.0:
        return floor
    return z + k * (u + 1.0) ** 3 * (3.0 - u) / 16.0


@njit(cache=True)
def key_floor(x, y, kx0, kx1, ky0, ktop, kblack, ex_a, ex_b):
    """Lowest height (mm) a fingertip may have at (x, y) without entering a key other than
    ex_a / ex_b (MIDI; −1 none), C2-smooth: C_WHITE_MM above the white tops over the keys
    (fading out over FRONT_RAMP_MM in front of the keyboard), and C_BLACK_MM above the black
    tops over the whole band where black keys stand (y ≥ 58 mm, ramped over BAND_RAMP_MM;
    independent of x, so a fast sideways motion meets no steps); inside an excluded key the
    floor falls away (inward ramp of KEY_RAMP_MM) to −1e3. −40 far from the keys."""
    if y < -FRONT_RAMP_MM or y > 150.0 + FRONT_RAMP_MM:
        return -40.0
    sy = min(_mj((y + FRONT_RAMP_MM) / FRONT_RAMP_MM),
             _mj((150.0 + FRONT_RAMP_MM - y) / FRONT_RAMP_MM))
    w = (C_WHITE_MM + 40.0) * sy - 40.0
    band = (BLACK_HEIGHT + C_BLACK_MM + 40.0) * _mj((y - BLACK_Y0 + BAND_RAMP_MM) / BAND_RAMP_MM) \
        * sy - 40.0
    r = KEY_RAMP_MM
    for m in (ex_a, ex_b):   # an excluded white key: its own floor falls away
        if 21 <= m <= 108 and not kblack[m - 21]:
            k = m - 21
            inside = min(_mj((x - kx0[k]) / r), _mj((kx1[k] - x) / r))
            w = w - (w + 1e3) * inside
    fl = max(w, band)        # (the black band over a white key's back stays)
    for m in (ex_a, ex_b):   # an excluded black key: no floor inside it
        if 21 <= m <= 108 and kblack[m - 21]:
            k = m - 21
            inside = min(_mj((x - kx0[k]) / r), _mj((kx1[k] - x) / r), _mj((y - ky0[k]) / r))
            fl = fl - (fl + 1e3) * inside
    return fl


# ---------------------------------------------------------------- fingertip plan
# A plan is a list of pieces. Float columns of F:
T0, T1, WZA, WZB, ZS, ZE, WXA, WXB, WS, WE, AX, AY, XA1, XB0 = range(14)
NF = 14
# XA1: the key EXA (the key being left) is excluded from the floor until this time; XB0:
# the key EXB (the key being approached) from this time on. A finger's own keys are thus
# open to it only while it comes out of one (until EX_AFTER_S after it is back above it)
# and goes into the next (from EX_BEFORE_S before the strike): mid-gap they are keys
# like the others, which it must not press.
# int columns of I: height mode, the two excluded keys, whether floors apply
MODE, EXA, EXB, CLEAR = range(4)
# C: the absolute height quintic (0:6) and the relative lift quintic (6:12), local time
# Height of a piece, with b the hand-carried tip, w_z the min-jerk ramp WZA→WZB over [ZS, ZE]:
#   mode 0: (1 − w_z)·za + w_z·(b_z + hc)     (an absolute rise handing over to a lift)
#   mode 1: (1 − w_z)·za + w_z·b_z            (an absolute piece handing over to the hand)
#   mode 2: b_z + w_z·hc                      (a lift relative to the hand)
# Horizontal: (1 − w_x)·anchor + w_x·b_xy, w_x ramping WXA→WXB over [WS, WE]. Then, if
# CLEAR, the height is raised C2-smoothly to the key floor (keys EXA/EXB excluded).


@dataclass
class FingerPlan:
    F: np.ndarray     # (P, NF)
    C: np.ndarray     # (P, 12)
    I: np.ndarray     # (P, 4) int64

    def arrays(self):
        return (self.F, self.C, self.I)


class _PlanBuilder:
    def __init__(self):
        self.F: list[np.ndarray] = []
        self.C: list[np.ndarray] = []
        self.I: list[np.ndarray] = []

    def add(self, F, C, I):
        self.F.append(np.asarray(F, float))
        self.C.append(np.asarray(C, float))
        self.I.append(np.asarray(I, np.int64))

    def piece(self, t0, t1, za=(0.0,), hc=(0.0,), mode=1, wz=(0.0, 0.0), zwin=None,
              wx=(1.0, 1.0), xwin=None, anchor=(0.0, 0.0), ex=(-1, -1), clear=1,
              exwin=(np.inf, -np.inf)):
        F = np.zeros(NF)
        F[XA1], F[XB0] = exwin
        F[T0], F[T1] = t0, t1
        F[WZA], F[WZB] = wz
        F[ZS], F[ZE] = zwin if zwin is not None else (t0, t1)
        F[WXA], F[WXB] = wx
        F[WS], F[WE] = xwin if xwin is not None else (t0, t1)
        F[AX], F[AY] = anchor
        C = np.zeros(12)
        C[:len(za)] = za
        C[6:6 + len(hc)] = hc
        self.add(F[None], C[None], np.array([[mode, ex[0], ex[1], clear]]))

    def free(self, t0, t1=np.inf):
        self.piece(t0, t1, mode=1, wz=(1.0, 1.0))

    def build(self) -> FingerPlan:
        if not self.F:
            self.free(-np.inf)
        return FingerPlan(np.ascontiguousarray(np.concatenate(self.F)),
                          np.ascontiguousarray(np.concatenate(self.C)),
                          np.ascontiguousarray(np.concatenate(self.I)))


@njit(cache=True)
def _ramp(t, a, b, t0, t1):
    den = t1 - t0
    if not (den > 0.0) or not np.isfinite(den):
        return b if t >= t1 else a
    return a + (b - a) * _mj((t - t0) / den)


@njit(cache=True)
def _target_piece(t, k, F, C, I, bx, by, bz, kx0, kx1, ky0, ktop, kblack, out,
                  use_floor=True):
    """Target of the fingertip at time t on piece k, given the hand-carried tip (bx,by,bz)."""
    u = t - F[k, T0]
    wz = _ramp(t, F[k, WZA], F[k, WZB], F[k, ZS], F[k, ZE])
    wx = _ramp(t, F[k, WXA], F[k, WXB], F[k, WS], F[k, WE])
    x = (1.0 - wx) * F[k, AX] + wx * bx
    y = (1.0 - wx) * F[k, AY] + wx * by
    mode = I[k, MODE]
    if mode == 2:
        hc = ((((C[k, 11] * u + C[k, 10]) * u + C[k, 9]) * u + C[k, 8]) * u + C[k, 7]) * u \
            + C[k, 6]
        z = bz + wz * hc
    else:
        za = 0.0
        if wz < 1.0:
            za = ((((C[k, 5] * u + C[k, 4]) * u + C[k, 3]) * u + C[k, 2]) * u + C[k, 1]) * u \
                + C[k, 0]
        zr = bz
        if mode == 0 and wz > 0.0:
            zr += ((((C[k, 11] * u + C[k, 10]) * u + C[k, 9]) * u + C[k, 8]) * u
                   + C[k, 7]) * u + C[k, 6]
        z = (1.0 - wz) * za + wz * zr
    if use_floor and I[k, CLEAR] != 0:
        fl = key_floor(x, y, kx0, kx1, ky0, ktop, kblack, I[k, EXA] if t <= F[k, XA1] else -1,
                       I[k, EXB] if t >= F[k, XB0] else -1)
        if fl > -100.0:
            z = _smax(z, fl, SMOOTH_MM)
    out[0] = x
    out[1] = y
    out[2] = z


@njit(cache=True, nogil=True)
def plan_targets(t, b, F, C, I, kx0, kx1, ky0, ktop, kblack, use_floor=False):
    """Fingertip targets (n, 3) at times t given the hand-carried tips b (n, 3); with
    `use_floor` each raised pointwise to the key floor (the search's approximation; the
    trajectory raises by the time-smoothed `clearance_lift` instead)."""
    n = t.shape[0]
    out = np.empty((n, 3))
    tmp = np.empty(3)
    P = F.shape[0]
    t0 = np.ascontiguousarray(F[:, T0])
    for i in range(n):
        k = np.searchsorted(t0, t[i], side="right") - 1
        if k < 0:
            k = 0
        if k >= P:
            k = P - 1
        _target_piece(t[i], k, F, C, I, b[i, 0], b[i, 1], b[i, 2], kx0, kx1, ky0, ktop, kblack,
                      tmp, use_floor)
        out[i] = tmp
    return out


@njit(cache=True, nogil=True)
def plan_deficit(t, p, F, I, kx0, kx1, ky0, ktop, kblack):
    """How far (mm) each planned target p (n, 3) is below the key floor of its piece."""
    n = t.shape[0]
    out = np.zeros(n)
    P = F.shape[0]
    t0 = np.ascontiguousarray(F[:, T0])
    for i in range(n):
        k = min(max(np.searchsorted(t0, t[i], side="right") - 1, 0), P - 1)
        if I[k, CLEAR] != 0:
            fl = key_floor(p[i, 0], p[i, 1], kx0, kx1, ky0, ktop, kblack,
                           I[k, EXA] if t[i] <= F[k, XA1] else -1,
                           I[k, EXB] if t[i] >= F[k, XB0] else -1)
            if fl - p[i, 2] > 0.0:
                out[i] = fl - p[i, 2]
    return out


@njit(cache=True)
def _set_piece(F, C, I, k, t0, t1, mode, wza, wzb, zs, ze, wxa, wxb, ws, we, ax, ay, exa, exb,
               clear):
    F[k, T0] = t0
    F[k, T1] = t1
    F[k, WZA] = wza
    F[k, WZB] = wzb
    F[k, ZS] = zs
    F[k, ZE] = ze
    F[k, WXA] = wxa
    F[k, WXB] = wxb
    F[k, WS] = ws
    F[k, WE] = we
    F[k, AX] = ax
    F[k, AY] = ay
    F[k, XA1] = np.inf
    F[k, XB0] = -np.inf
    I[k, MODE] = mode
    I[k, EXA] = exa
    I[k, EXB] = exb
    I[k, CLEAR] = clear
    for j in range(12):
        C[k, j] = 0.0


@njit(cache=True)
def gap_pieces(kind, H, phi, t_from, t_to, bed, top_prev, v, ax, ay, exa, exb, h_end):
    """The pieces (F, C, I) of one approach with lift H (mm above the strike height) and
    via-point fraction phi; h_end is the strike height above the hand-carried tip at the
    strike (the key dip: the keyframe holds the key at its bed).
    kind 0: after a release of the same finger (rise out of the old key, anchored, then hand
    over to the lift); kind 1: from the free path. Returns also the time the tip is back
    above the old key (kind 0)."""
    F = np.zeros((3, NF))
    C = np.zeros((3, 12))
    I = np.zeros((3, 4), dtype=np.int64)
    c = np.empty(6)
    tm = t_from + phi * (t_to - t_from)
    if kind == 0:
        # the rise takes a fixed share of the gap; phi places the via-point after it
        rise = min(RISE_S, 0.45 * (t_to - t_from))
        tm = t_from + rise + phi * (t_to - t_from - rise)
        z_hi = top_prev + C_UP_MM + 2.0
        _quintic_nb(bed, 0.0, z_hi, 0.0, rise, c)
        lo_, hi_ = 0.0, rise
        for _ in range(30):
            mid = 0.5 * (lo_ + hi_)
            if _pv(c, mid) < top_prev + C_UP_MM:
                lo_ = mid
            else:
                hi_ = mid
        t_up = t_from + hi_
        we = min(t_from + XY_HANDOVER_S, tm + 0.5 * (t_to - tm))
        ws = t_from
        _set_piece(F, C, I, 0, t_from, t_from + rise, 0, 0.0, 1.0, t_up, tm, 0.0, 1.0, ws, we,
                   ax, ay, exa, exb, 1)
        for j in range(6):
            C[0, j] = c[j]
        C[0, 6] = H + h_end
        _set_piece(F, C, I, 1, t_from + rise, tm, 0, 0.0, 1.0, t_up, tm, 0.0, 1.0, ws, we,
                   ax, ay, exa, exb, 1)
        C[1, 0] = z_hi
        C[1, 6] = H + h_end
        _set_piece(F, C, I, 2, tm, t_to, 2, 1.0, 1.0, tm, tm, 0.0, 1.0, ws, we, ax, ay,
                   exa, exb, 1)
        _quintic_nb(H + h_end, 0.0, h_end, -v, t_to - tm, c)
        for j in range(6):
            C[2, 6 + j] = c[j]
        for k in range(3):
            F[k, XA1] = t_up + EX_AFTER_S
            F[k, XB0] = t_to - EX_BEFORE_S
        return F, C, I, t_up
    _set_piece(F, C, I, 0, t_from, tm, 2, 0.0, 1.0, t_from, tm, 1.0, 1.0, t_from, t_from,
               0.0, 0.0, exa, exb, 1)
    _quintic_nb(0.0, 0.0, H + h_end, 0.0, tm - t_from, c)
    for j in range(6):
        C[0, 6 + j] = c[j]
    _set_piece(F, C, I, 1, tm, t_to, 2, 1.0, 1.0, tm, tm, 1.0, 1.0, tm, tm, 0.0, 0.0, exa, exb,
               1)
    _quintic_nb(H + h_end, 0.0, h_end, -v, t_to - tm, c)
    for j in range(6):
        C[1, 6 + j] = c[j]
    _set_piece(F, C, I, 2, t_to, t_to, 2, 1.0, 1.0, tm, tm, 1.0, 1.0, tm, tm, 0.0, 0.0, exa, exb,
               1)
    for k in range(3):   # from the free path: exa is the key approached
        I[k, EXB] = exa
        I[k, EXA] = -1
        F[k, XB0] = t_to - EX_BEFORE_S
    return F[:2].copy(), C[:2].copy(), I[:2].copy(), t_from


# ------------------------------------------------------------------ finger IK
@njit(cache=True)
def _chain_tip(qf, wR, wP, c_off, c_start, c_count, c_axis, c_src, c_scale, Jac):
    """Tip of a finger chain hanging from the wrist frame (wR, wP) and its Jacobian."""
    nj = c_off.shape[0]
    nt = c_axis.shape[0]
    R = wR.copy()
    p = wP.copy()
    piv = np.empty((nt, 3))
    axw = np.empty((nt, 3))
    rr = np.empty((3, 3))
    tmp = np.empty((3, 3))
    for j in range(nj):
        for a in range(3):
            p[a] = p[a] + R[a, 0] * c_off[j, 0] + R[a, 1] * c_off[j, 1] + R[a, 2] * c_off[j, 2]
        for k in range(c_start[j], c_start[j] + c_count[j]):
            ax = c_axis[k]
            for a in range(3):
                axw[k, a] = R[a, 0] * ax[0] + R[a, 1] * ax[1] + R[a, 2] * ax[2]
                piv[k, a] = p[a]
            _rot(ax, qf[c_src[k]] * c_scale[k], rr)
            for a in range(3):
                for b in range(3):
                    tmp[a, b] = R[a, 0] * rr[0, b] + R[a, 1] * rr[1, b] + R[a, 2] * rr[2, b]
            R[:, :] = tmp
    Jac[:, :] = 0.0
    for k in range(nt):
        r0 = p[0] - piv[k, 0]
        r1 = p[1] - piv[k, 1]
        r2 = p[2] - piv[k, 2]
        a = axw[k]
        i = c_src[k]
        Jac[0, i] += c_scale[k] * (a[1] * r2 - a[2] * r1)
        Jac[1, i] += c_scale[k] * (a[2] * r0 - a[0] * r2)
        Jac[2, i] += c_scale[k] * (a[0] * r1 - a[1] * r0)
    return p


@njit(cache=True)
def _chain_jacobians(qf, wR, wP, c_off, c_start, c_count, c_axis, c_src, c_scale):
    """`_chain_tip`'s Jacobian (n, 3, nf) for n poses of one finger (qf (n, nf)) hanging
    from the wrist frames (wR (n, 3, 3), wP (n, 3))."""
    n, nf = qf.shape
    out = np.empty((n, 3, nf))
    Jac = np.empty((3, nf))
    for i in range(n):
        _chain_tip(qf[i], wR[i], wP[i], c_off, c_start, c_count, c_axis, c_src, c_scale, Jac)
        out[i] = Jac
    return out


@njit(cache=True)
def _arrow_solve(H, g, mu, free, L, x, y, perm, bs, be):
    """x = (H + mu·diag(H + 1))⁻¹ g over the free coordinates (x = 0 elsewhere), by an
    in-place Cholesky factorisation (H symmetric positive definite), for the hand IK's
    arrow-shaped H: in the order `perm` (each finger's
    coordinates together, the wrist's last) a coordinate couples only with its own finger's
    and the wrist's, so the Cholesky factor has no fill outside those blocks; bs[r] / be[r]
    are where r's block starts and ends in that order (a wrist coordinate: 0 and m)."""
    m = H.shape[0]
    for r in range(m):
        pr = perm[r]
        if not free[pr]:
            for c in range(bs[r], r):
                L[r, c] = 0.0
            L[r, r] = 1.0
            continue
        for c in range(bs[r], r + 1):
            pc = perm[c]
            if not free[pc]:
                L[r, c] = 0.0
                continue
            v = H[pr, pc]
            if r == c:
                v += mu * (H[pr, pr] + 1.0)
            for k in range(bs[c], c):
                v -= L[r, k] * L[c, k]
            if r == c:
                L[r, r] = np.sqrt(max(v, 1e-12))
            else:
                L[r, c] = v / L[c, c]
    for r in range(m):        # forward: L y = g
        if not free[perm[r]]:
            y[r] = 0.0
            continue
        v = g[perm[r]]
        for k in range(bs[r], r):
            v -= L[r, k] * y[k]
        y[r] = v / L[r, r]
    w0 = m
    while w0 > 0 and be[w0 - 1] == m and bs[w0 - 1] == 0:
        w0 -= 1                # the wrist's rows: [w0, m)
    for r in range(m - 1, -1, -1):   # back: Lᵀ x = y
        if not free[perm[r]]:
            y[r] = 0.0
            continue
        v = y[r]
        for k in range(r + 1, be[r]):
            v -= L[k, r] * y[k]
        if be[r] < m:
            for k in range(max(w0, be[r]), m):
                v -= L[k, r] * y[k]
        y[r] = v / L[r, r]
    for r in range(m):
        x[perm[r]] = y[r]


@njit(cache=True)
def _barrier(x, lo, hi, m):
    """Soft bound: (lo + m − x)² inside the margin m above lo (and likewise below hi), else
    0; returns the value and its first and second derivatives in x."""
    a = lo + m - x
    if a > 0.0:
        return a * a, -2.0 * a, 2.0
    b = x - (hi - m)
    if b > 0.0:
        return b * b, 2.0 * b, 2.0
    return 0.0, 0.0, 0.0



# Segment clearance in the hand IK: per finger three points that must stay out of the keys
# the finger does not play — the DIP joint (thumb: IP), the middle of the distal segment and
# the PIP joint (thumb: MCP) — each kept above the key under it (`seg_floor`, the finger's
# open keys excluded), a one-sided residual of weight SEG_W
# per mm² (a curled finger rising out of a white key lifts or uncurls before its DIP can
# pass through the black keys behind).
SEG_W = 6.0
SEG_W_CONTACT = 3.0      # ... and this while the finger holds a key (the contact ramps; the
                         # thumb always): as firm as its tip's contact (IK_CONTACT). At 1 the
                         # IK traded the floor of a striking finger's DIP (or PIP, the thumb's
                         # distal) beside its key for the contact: as the key went down the
                         # DIP sank with the tip into the next white key (Maple Leaf
                         # performed, session 5: 4 such events -> 0, the exercise's motion
                         # unchanged; 2: one left; 4: the jerk ratio up)
# (SEG_CLEAR_MM, from keyframes: the segment floor is this far above the key top under the point)
SEG_GROW_MM = 1.0        # ... a black key's box grown by this (a DIP meets it ahead of its edge)
NSEG = 4                 # DIP, distal middle, PIP, and the tip itself
SEG_BEFORE_S = 0.002     # a finger's segments may enter its key only from (just before) the strike
SEG_GRAD_H = 0.05        # the IK takes the floor's slope over this step (mm)
SEG_SLOPE = 4.0          # the IK's floor rises toward a neighbouring key's top this steeply near it
                         # (mm per mm; 0: it steps at the key edges)


SEGMENT_POINTS = ("tip", "distal", "dip", "pip")


def finger_points(arm: ArmModel, P: np.ndarray, f: int | None = None) -> dict[str, np.ndarray]:
    """Points along every finger that must stay out of other keys, from joint positions P
    (n, J, 3): the tip, the middle of the distal segment, the DIP and the PIP joint (for
    the thumb: its IP and MCP). Each (n, 5, 3), or (n, 3) for finger `f` alone. (The
    penetration measure and the repair of `smooth_hand` test these.)"""
    tip = arm.tips if f is None else arm.tips[f]
    dip = arm.parents[tip]
    pip = arm.parents[dip]
    return {"tip": P[:, tip], "distal": 0.5 * (P[:, tip] + P[:, dip]), "dip": P[:, dip],
            "pip": P[:, pip]}


@njit(cache=True, inline="always")
def seg_floor(x, y, kx0, kx1, ky0, ktop, kblack, wmidi, ex_a, ex_b):
    """Lowest height of a finger segment point at (x, y): SEG_CLEAR_MM above the top of
    the key under it (a black key's box grown by SEG_GROW_MM, else the white key's), none (−1e3)
    over the keys ex_a / ex_b, in front of or behind the keyboard. Unlike `key_floor` this
    follows the real key boxes: a DIP over its own white key's narrow back part, between
    the black keys, is over its own key."""
    if y < 0.0 or y > 150.0:
        return -1e3
    w = int((x - kx0[wmidi[0] - 21]) / 23.5)
    if w < 0 or w >= wmidi.shape[0]:
        return -1e3
    m = wmidi[w]
    for d in (-1, 1):
        b = m + d - 21
        if 0 <= b < kblack.shape[0] and kblack[b] and kx0[b] - SEG_GROW_MM <= x \
                <= kx1[b] + SEG_GROW_MM and y >= ky0[b] - SEG_GROW_MM:
            m = m + d
            break
    if m == ex_a or m == ex_b:
        return -1e3
    return ktop[m - 21] + SEG_CLEAR_MM


@njit(cache=True, inline="always")
def seg_floor_ik(x, y, kx0, kx1, ky0, ktop, kblack, wmidi, ex_a, ex_b):
    """`seg_floor` as the hand IK keeps it, rising near the edge of a key with a higher
    top (SEG_SLOPE mm per mm from its box, black boxes grown by SEG_GROW_MM) instead of
    stepping there: over a white key the point is kept out of, toward the top of a black
    key beside it (a free tip low in front of a black key otherwise meets its front face
    as a wall it can only jump over, a branch change of the IK that the smoothing then
    cuts through); over the finger's own white key, toward the tops of the white keys
    beside it (a DIP held deep in its key otherwise sits right at the edge of the next,
    where a hair of smoothing puts it inside). (Over its own key not toward the black
    keys: a strike point on a white key's narrow back part has its DIP between them.)"""
    fl = seg_floor(x, y, kx0, kx1, ky0, ktop, kblack, wmidi, ex_a, ex_b)
    if SEG_SLOPE <= 0.0 or y < 0.0 or y > 150.0:
        return fl
    w = int((x - kx0[wmidi[0] - 21]) / 23.5)
    if w < 0 or w >= wmidi.shape[0]:
        return fl
    m = wmidi[w]
    if m == ex_a or m == ex_b:
        if fl > -100.0:          # (over a black key beside it)
            return fl
        for d in (-1, 1):        # its own white key: the white keys beside it
            if 0 <= w + d < wmidi.shape[0]:
                n = wmidi[w + d]
                if n != ex_a and n != ex_b:
                    dd = x - kx0[m - 21] if d < 0 else kx1[m - 21] - x
                    fl = max(fl, ktop[n - 21] + SEG_CLEAR_MM - SEG_SLOPE * dd)
        return fl
    if fl < -100.0 or ktop[m - 21] + SEG_CLEAR_MM < fl:   # over an open / a black key
        return fl
    g = SEG_GROW_MM
    for d in (-1, 1):            # a white key: the black keys beside it
        b = m + d - 21
        if 0 <= b < kblack.shape[0] and kblack[b] and m + d != ex_a and m + d != ex_b:
            dx = max(kx0[b] - g - x, x - kx1[b] - g, 0.0)
            dy = max(ky0[b] - g - y, 0.0)
            fl = max(fl, ktop[b] + SEG_CLEAR_MM - SEG_SLOPE * np.sqrt(dx * dx + dy * dy))
    return fl


@njit(cache=True, nogil=True)
def seg_depths(pts, ex, kx0, kx1, ky0, ktop, kblack, wmidi):
    """How far (mm) each point (n, 3) is below the top of the key under it (keys ex[i, 0]
    and ex[i, 1] open; ≤ 0 when clear)."""
    n = pts.shape[0]
    out = np.full(n, -1e3)
    for i in range(n):
        fl = seg_floor(pts[i, 0], pts[i, 1], kx0, kx1, ky0, ktop, kblack, wmidi, ex[i, 0],
                       ex[i, 1])
        if fl > -100.0:
            out[i] = fl - SEG_CLEAR_MM - pts[i, 2]
    return out


@njit(cache=True, nogil=True)
def finger_depths(P, tip, dip, pip, own, kx0, kx1, ky0, ktop, kblack, wmidi):
    """`seg_depths` of one finger's four segment points (`finger_points`: the tip, the
    middle of the distal segment, the DIP and the PIP joint), the deepest of them per
    row, read straight from the joint positions P (n, J, 3) (keys own[i, 0], own[i, 1]
    open): the repair's test of every grid sample and midpoint, in one pass instead of
    four point copies and four calls. Only depths > 0 are exact: a point above the
    highest key top is taken as clear (−1e3) without a look at the keys under it (every
    caller asks only whether a point is inside, and by how much)."""
    n = P.shape[0]
    out = np.empty(n)
    zmax = ktop.max()
    for i in range(n):
        best = -1e3
        for p in range(4):
            if p == 0:
                x, y, z = P[i, tip, 0], P[i, tip, 1], P[i, tip, 2]
            elif p == 1:
                x = 0.5 * (P[i, tip, 0] + P[i, dip, 0])
                y = 0.5 * (P[i, tip, 1] + P[i, dip, 1])
                z = 0.5 * (P[i, tip, 2] + P[i, dip, 2])
            elif p == 2:
                x, y, z = P[i, dip, 0], P[i, dip, 1], P[i, dip, 2]
            else:
                x, y, z = P[i, pip, 0], P[i, pip, 1], P[i, pip, 2]
            if z >= zmax:
                continue
            fl = seg_floor(x, y, kx0, kx1, ky0, ktop, kblack, wmidi, own[i, 0], own[i, 1])
            if fl > -100.0:
                d = fl - SEG_CLEAR_MM - z
                if d > best:
                    best = d
        out[i] = best
    return out


@njit(cache=True, inline="always")
def _seg_point(P, parents, tip, p, out):
    """Point p (0 DIP, 1 distal middle, 2 PIP, 3 tip) of the finger ending at joint `tip`; returns
    the joint(s) it hangs from (a, b) with weights (a gets 1 − w, b gets w)."""
    dip = parents[tip]
    if p == 0:
        for a in range(3):
            out[a] = P[dip, a]
        return dip, dip, 0.0
    if p == 1:
        for a in range(3):
            out[a] = 0.5 * (P[dip, a] + P[tip, a])
        return dip, tip, 0.5
    if p == 3:
        for a in range(3):
            out[a] = P[tip, a]
        return tip, tip, 0.0
    pip = parents[dip]
    for a in range(3):
        out[a] = P[pip, a]
    return pip, pip, 0.0


@njit(cache=True)
def _seg_resid(P, parents, tips, exk, kx0, kx1, ky0, ktop, kblack, wmidi, sw_seg, es, segj,
               segw, segg, zmax):
    """Residuals (sw·(floor − z) where the point is below its floor, else 0) of the
    segment points of every finger; fills es (5·NSEG), the joints and weights of each
    active point (segj (5·NSEG, 2), segw) and the floor's slope there (segg (5·NSEG, 2):
    ∂floor/∂x, ∂floor/∂y where `seg_floor_ik` ramps, 0 at a step); returns their summed
    squares. A point at or above `zmax` (no floor is higher: the highest key top +
    SEG_CLEAR_MM) is clear without a look at the keys."""
    pt = np.empty(3)
    tot = 0.0
    for f in range(tips.shape[0]):
        for p in range(NSEG):
            r = f * NSEG + p
            ja, jb, w = _seg_point(P, parents, tips[f], p, pt)
            if pt[2] >= zmax:
                es[r] = 0.0
                segj[r, 0] = -1
                continue
            e0 = 2 if p == 3 else 0     # the tip's open keys: from EX_BEFORE_S before a strike
            fl = seg_floor_ik(pt[0], pt[1], kx0, kx1, ky0, ktop, kblack, wmidi, exk[f, e0],
                              exk[f, e0 + 1])
            h = fl - pt[2]
            if fl > -100.0 and h > 0.0:
                es[r] = sw_seg[f] * h
                segj[r, 0] = ja
                segj[r, 1] = jb
                segw[r] = w
                tot += es[r] * es[r]
                # the slope (central differences): on a ramp the point may also move off
                # it sideways, not only up; across a step (a key's edge) no slope
                if p == 3:               # (the tip: height only, its target places it)
                    segg[r, 0] = 0.0
                    segg[r, 1] = 0.0
                    continue
                for a in range(2):
                    xp, yp = pt[0] + SEG_GRAD_H * (a == 0), pt[1] + SEG_GRAD_H * (a == 1)
                    xm, ym = pt[0] - SEG_GRAD_H * (a == 0), pt[1] - SEG_GRAD_H * (a == 1)
                    fp = seg_floor_ik(xp, yp, kx0, kx1, ky0, ktop, kblack, wmidi, exk[f, e0],
                                      exk[f, e0 + 1])
                    fm = seg_floor_ik(xm, ym, kx0, kx1, ky0, ktop, kblack, wmidi, exk[f, e0],
                                      exk[f, e0 + 1])
                    gr = (fp - fm) / (2.0 * SEG_GRAD_H)
                    segg[r, a] = gr if fp > -100.0 and fm > -100.0 \
                        and abs(gr) <= 1.5 * SEG_SLOPE else 0.0
            else:
                es[r] = 0.0
                segj[r, 0] = -1
    return tot


@njit(cache=True, nogil=True)
def hand_ik(t, qb, targets, wts, theta_src, theta_scale, parents, offsets, dof_start, dof_count,
            dof_axis, dof_joint, anc, tips, col, lam, lo, hi, iters, bmargin, seg_ex, kx0, kx1,
            ky0, ktop, kblack, wmidi, w_seg):
    """The hand's joints putting all five fingertips on their targets (n, 5, 3), per
    sample: bounded Levenberg-Marquardt (active set at the bounds) over the q indices
    with col[q] >= 0 (the wrist and every finger joint), minimising
    Σ_f w_f |tip_f − target_f|² + Σ_k lam_k (q_k − qb_k)² (w_f per sample: high for a
    fingertip on its key, 1 for a free one; lam in mm²/rad²: a stiff wrist moves
    only where the fingers cannot reach alone). Started from the previous sample's solution
    when samples follow closely in time (the solution is tracked continuously), else from
    the base qb. Returns q (n, Q) and the residual distance of every fingertip (n, 5)."""
    n, Q = qb.shape
    T = theta_src.shape[0]
    J_ = parents.shape[0]
    m = 0
    for k in range(Q):
        if col[k] >= 0:
            m += 1
    idx = np.empty(m, dtype=np.int64)
    for k in range(Q):
        if col[k] >= 0:
            idx[col[k]] = k
    nt = tips.shape[0]
    out = np.empty((n, Q))
    res = np.empty((n, nt))
    theta = np.empty(T)
    P = np.empty((J_, 3))
    Rw = np.empty((J_, 3, 3))
    Loc = np.empty((J_, 3, 3))
    A = np.empty((T, 3))
    Jac = np.zeros((3 * nt, m))
    e = np.empty(3 * nt)
    q = np.empty(Q)
    qn = np.empty(Q)
    H = np.empty((m, m))
    L = np.empty((m, m))
    g = np.empty(m)
    dq = np.empty(m)
    free = np.ones(m, dtype=np.bool_)
    sw = np.ones((nt, 3))
    ns = nt * NSEG
    sws = np.empty(nt)
    use_seg = False
    es = np.zeros(ns)
    segj = np.full((ns, 2), -1, dtype=np.int64)
    segw = np.zeros(ns)
    segg = np.zeros((ns, 2))
    Js = np.zeros((ns, m))
    zmax = np.max(ktop) + SEG_CLEAR_MM         # no segment floor is higher than this
    act_n = np.zeros(nt, dtype=np.int64)       # the active segment rows of each finger
    act_r = np.zeros((nt, NSEG), dtype=np.int64)
    # per solved coordinate, the fingers whose tip (and segment points) it moves (bits)
    cmask = np.zeros(m, dtype=np.int64)
    for k in range(T):
        c = col[theta_src[k]]
        if c >= 0:
            for f in range(nt):
                if anc[dof_joint[k], tips[f]]:
                    cmask[c] |= 1 << f
    # the order in which H is arrow-shaped: each finger's coordinates (those moving one
    # fingertip) together, the wrist's (moving several) last
    perm = np.empty(m, dtype=np.int64)
    bs = np.empty(m, dtype=np.int64)
    be = np.empty(m, dtype=np.int64)
    ys = np.empty(m)
    r_ = 0
    for f in range(nt):
        s0 = r_
        for c in range(m):
            if cmask[c] == 1 << f:
                perm[r_] = c
                r_ += 1
        for j in range(s0, r_):
            bs[j] = s0
            be[j] = r_
    for c in range(m):
        if cmask[c] == 0 or (cmask[c] & (cmask[c] - 1)) != 0:
            perm[r_] = c
            bs[r_] = 0
            be[r_] = m
            r_ += 1
    # the joints before the first one with a solved coordinate (shoulder to forearm) keep
    # the sample's pose: a trial step recomputes the kinematics from there on
    j_first = J_
    for k in range(T):
        if col[theta_src[k]] >= 0:
            j_first = min(j_first, dof_joint[k])
    # each sample tracked from the previous one; where that leaves a tip on its key (or
    # striking) more than IK_RETRY_MM off, solved again from the base in the same pass and
    # the better kept by a margin, so the next samples are tracked from the kept solution
    # rather than from the branch the tracking was stuck on
    f_best = np.inf
    for ia in range(2 * n):
        i = ia >> 1
        attempt = ia & 1
        warm0 = WARM_START and i > 0 and 0.0 < t[i] - t[i - 1] <= 0.02
        if attempt == 1:
            if not warm0:
                continue
            far = False
            for f in range(nt):
                if max(wts[i, f, 0], wts[i, f, 1], wts[i, f, 2]) > IK_RETRY_W \
                        and res[i, f] > IK_RETRY_MM:
                    far = True
            if not far:
                continue
        exk = seg_ex[i]
        use_seg = False
        for f in range(nt):
            sws[f] = np.sqrt(w_seg[i, f])
            use_seg = use_seg or w_seg[i, f] > 0.0
        warm = warm0 and attempt == 0
        for k in range(Q):
            q[k] = qb[i, k]
        for j in range(m):
            k = idx[j]
            q[k] = min(max(out[i - 1, k] if warm else qb[i, k], lo[k]), hi[k])

        def_f = 0.0
        # objective and residual at q
        for k in range(T):
            theta[k] = q[theta_src[k]] * theta_scale[k]
        _fk(theta, parents, offsets, dof_start, dof_count, dof_axis, Rw, P, A, Loc, False)
        for f in range(nt):
            for a in range(3):
                sw[f, a] = np.sqrt(wts[i, f, a])
                e[3 * f + a] = sw[f, a] * (targets[i, f, a] - P[tips[f], a])
                def_f += e[3 * f + a] ** 2
        if use_seg:
            def_f += _seg_resid(P, parents, tips, exk, kx0, kx1, ky0, ktop, kblack, wmidi, sws, es,
                                segj, segw, segg, zmax)
        for j in range(m):
            k = idx[j]
            def_f += lam[j] * (q[k] - qb[i, k]) ** 2
            bv, _b1, _b2 = _barrier(q[k], lo[k], hi[k], bmargin[j])
            def_f += IK_BOUND_W * bv
        fcur = def_f
        mu = 1e-3
        for it in range(iters):
            # Jacobian of the tips over the solved coordinates
            Jac[:, :] = 0.0
            for k in range(T):
                c = col[theta_src[k]]
                if c < 0:
                    continue
                jk = dof_joint[k]
                for f in range(nt):
                    tj = tips[f]
                    if anc[jk, tj]:
                        r0 = P[tj, 0] - P[jk, 0]
                        r1 = P[tj, 1] - P[jk, 1]
                        r2 = P[tj, 2] - P[jk, 2]
                        a = A[k]
                        s = theta_scale[k]
                        Jac[3 * f, c] += s * sw[f, 0] * (a[1] * r2 - a[2] * r1)
                        Jac[3 * f + 1, c] += s * sw[f, 1] * (a[2] * r0 - a[0] * r2)
                        Jac[3 * f + 2, c] += s * sw[f, 2] * (a[0] * r1 - a[1] * r0)
            nact = 0
            if use_seg:
                Js[:, :] = 0.0
                for f in range(nt):
                    act_n[f] = 0
                for r_ in range(ns):
                    if segj[r_, 0] < 0:
                        continue
                    nact += 1
                    act_r[r_ // NSEG, act_n[r_ // NSEG]] = r_
                    act_n[r_ // NSEG] += 1
                    for k in range(T):
                        c = col[theta_src[k]]
                        if c < 0:
                            continue
                        jk = dof_joint[k]
                        a = A[k]
                        for h_ in range(2):
                            jj = segj[r_, h_]
                            ww = segw[r_] if h_ == 1 else 1.0 - segw[r_]
                            if ww == 0.0 or not anc[jk, jj]:
                                continue
                            r0 = P[jj, 0] - P[jk, 0]
                            r1 = P[jj, 1] - P[jk, 1]
                            r2 = P[jj, 2] - P[jk, 2]
                            # d(z − floor(x, y)): the floor's slope moves the point sideways too
                            Js[r_, c] += sws[r_ // NSEG] * ww * theta_scale[k] * (
                                (a[0] * r1 - a[1] * r0) - segg[r_, 0] * (a[1] * r2 - a[2] * r1)
                                - segg[r_, 1] * (a[2] * r0 - a[0] * r2))
            # gradient and Gauss-Newton matrix; the rows of one finger (its tip and
            # segment points) are zero outside its own and the wrist's columns, so only
            # the rows of the fingers both columns move are summed (the same sums)
            for r in range(m):
                mr = cmask[r]
                acc = 0.0
                for f in range(nt):
                    if (mr >> f) & 1:
                        for a in range(3 * f, 3 * f + 3):
                            acc += Jac[a, r] * e[a]
                if nact > 0:
                    for f in range(nt):
                        if (mr >> f) & 1:
                            for p_ in range(act_n[f]):
                                a = act_r[f, p_]
                                acc += Js[a, r] * es[a]
                bv, b1, b2 = _barrier(q[idx[r]], lo[idx[r]], hi[idx[r]], bmargin[r])
                g[r] = acc - lam[r] * (q[idx[r]] - qb[i, idx[r]]) - 0.5 * IK_BOUND_W * b1
                for c in range(r, m):
                    both = mr & cmask[c]
                    acc = 0.0
                    if both != 0:
                        for f in range(nt):
                            if (both >> f) & 1:
                                for a in range(3 * f, 3 * f + 3):
                                    acc += Jac[a, r] * Jac[a, c]
                        if nact > 0:
                            for f in range(nt):
                                if (both >> f) & 1:
                                    for p_ in range(act_n[f]):
                                        a = act_r[f, p_]
                                        acc += Js[a, r] * Js[a, c]
                    H[r, c] = acc
                    H[c, r] = acc
                H[r, r] += lam[r] + 0.5 * IK_BOUND_W * b2
            accepted = False
            fn = fcur
            for _ in range(8):
                for j in range(m):
                    free[j] = True
                for _a in range(m):
                    _arrow_solve(H, g, mu, free, L, dq, ys, perm, bs, be)
                    changed = False
                    for j in range(m):
                        k = idx[j]
                        if free[j] and ((q[k] <= lo[k] + 1e-12 and dq[j] < 0.0)
                                        or (q[k] >= hi[k] - 1e-12 and dq[j] > 0.0)):
                            free[j] = False
                            changed = True
                    if not changed:
                        break
                for k in range(Q):
                    qn[k] = q[k]
                for j in range(m):
                    k = idx[j]
                    qn[k] = min(max(q[k] + dq[j], lo[k]), hi[k])
                for k in range(T):
                    theta[k] = qn[theta_src[k]] * theta_scale[k]
                _fk(theta, parents, offsets, dof_start, dof_count, dof_axis, Rw, P, A, Loc, False,
                    j_first)
                fn = 0.0
                for f in range(nt):
                    for a in range(3):
                        fn += wts[i, f, a] * (targets[i, f, a] - P[tips[f], a]) ** 2
                if use_seg:
                    fn += _seg_resid(P, parents, tips, exk, kx0, kx1, ky0, ktop, kblack, wmidi, sws,
                                     es, segj, segw, segg, zmax)
                for j in range(m):
                    k = idx[j]
                    fn += lam[j] * (qn[k] - qb[i, k]) ** 2
                    bv, _b1, _b2 = _barrier(qn[k], lo[k], hi[k], bmargin[j])
                    fn += IK_BOUND_W * bv
                if fn <= fcur:
                    accepted = True
                    break
                mu *= 10.0
            if not accepted:
                # restore the kinematics of q
                for k in range(T):
                    theta[k] = q[theta_src[k]] * theta_scale[k]
                _fk(theta, parents, offsets, dof_start, dof_count, dof_axis, Rw, P, A, Loc, False,
                    j_first)
                break
            big = 0.0
            for k in range(Q):
                big = max(big, abs(qn[k] - q[k]))
                q[k] = qn[k]
            for f in range(nt):
                for a in range(3):
                    e[3 * f + a] = sw[f, a] * (targets[i, f, a] - P[tips[f], a])
            small = fcur - fn < IK_FTOL + 1e-9 * fcur
            fcur = fn
            mu = max(mu * 0.1, 1e-6)
            if big < 1e-7 or small:
                break
        if attempt == 1 and not fcur < f_best * (1.0 - IK_RETRY_GAIN):
            continue
        f_best = fcur
        for f in range(nt):
            res[i, f] = np.sqrt((e[3 * f] / sw[f, 0]) ** 2 + (e[3 * f + 1] / sw[f, 1]) ** 2
                                + (e[3 * f + 2] / sw[f, 2]) ** 2)
        out[i] = q
    return out, res


# --------------------------------------------------------- compiled via-point search
@njit(cache=True)
def _approach_cost(H, phi, kind, t_from, t_to, bed, top_prev, v, ax, ay, exa, exb, h_end, ts, b,
                   qb, Jp, lo, hi, relaxed, pscale, kx0, kx1, ky0, ktop, kblack, w_post, w_acc,
                   w_lim):
    """Summed load of one approach with via-point (H, phi): the finger's posture through its
    linearised IK at the hand-carried pose (q ≈ q_b + J⁺ (p − b)), range excess, and the
    squared vertical acceleration of the tip relative to the hand."""
    F, C, I, _ = gap_pieces(kind, H, phi, t_from, t_to, bed, top_prev, v, ax, ay, exa, exb,
                            h_end)
    n = ts.shape[0]
    nf = qb.shape[1]
    P = F.shape[0]
    dt = (t_to - t_from) / n
    cost = 0.0
    qf = np.empty(nf)
    p = np.empty(3)
    t0 = np.ascontiguousarray(F[:, T0])
    for i in range(n):
        t = ts[i]
        k = np.searchsorted(t0, t, side="right") - 1
        k = min(max(k, 0), P - 1)
        _target_piece(t, k, F, C, I, b[i, 0], b[i, 1], b[i, 2], kx0, kx1, ky0, ktop, kblack, p,
                      True)
        dx = p[0] - b[i, 0]
        dy = p[1] - b[i, 1]
        dz = p[2] - b[i, 2]
        for j in range(nf):
            qf[j] = qb[i, j] + Jp[i, j, 0] * dx + Jp[i, j, 1] * dy + Jp[i, j, 2] * dz
            if qf[j] < lo[j]:
                cost += w_lim * (lo[j] - qf[j]) ** 2 * dt
            elif qf[j] > hi[j]:
                cost += w_lim * (qf[j] - hi[j]) ** 2 * dt
            e = (qf[j] - relaxed[j]) / pscale[j]
            cost += w_post * e * e * dt
        u = t - F[k, T0]
        acc_h = ((20 * C[k, 11] * u + 12 * C[k, 10]) * u + 6 * C[k, 9]) * u + 2 * C[k, 8]
        acc_a = ((20 * C[k, 5] * u + 12 * C[k, 4]) * u + 6 * C[k, 3]) * u + 2 * C[k, 2]
        wz = _ramp(t, F[k, WZA], F[k, WZB], F[k, ZS], F[k, ZE])
        acc = wz * acc_h if I[k, MODE] == 2 else (1.0 - wz) * acc_a + wz * acc_h
        cost += w_acc * (acc * 1e-3) ** 2 * dt
    return cost


@njit(cache=True, nogil=True)
def search_approach(H0, phi0, n_start, n_iter, seed, kind, t_from, t_to, bed, top_prev, v, ax,
                    ay, exa, exb, h_end, ts, b, qb, Jp, lo, hi, relaxed, pscale, kx0, kx1, ky0, ktop,
                    kblack, w_post, w_acc, w_lim, H_lo, H_hi):
    """Random multi-start pattern search over the via-point (H, phi) from the heuristic
    (H0, phi0)."""
    np.random.seed(seed)
    best_H, best_phi = H0, phi0
    best = 1e300
    for st in range(n_start):
        if st == 0:
            H, phi = H0, phi0
        else:
            H = H_lo + np.random.random() * (H_hi - H_lo)
            phi = 0.25 + 0.5 * np.random.random()
        f = _approach_cost(H, phi, kind, t_from, t_to, bed, top_prev, v, ax, ay, exa, exb, h_end,
                           ts, b, qb, Jp, lo, hi, relaxed, pscale, kx0, kx1, ky0, ktop, kblack,
                           w_post, w_acc, w_lim)
        sH, sp = 3.0, 0.1
        # the point the last move came from: a step back onto it (the same numbers) costs
        # what it cost then, more than now — not evaluated again
        bH, bphi = np.nan, np.nan
        for it in range(n_iter):
            improved = False
            for d in range(4):
                Hn, pn = H, phi
                if d == 0:
                    Hn = H + sH
                elif d == 1:
                    Hn = H - sH
                elif d == 2:
                    pn = phi + sp
                else:
                    pn = phi - sp
                if Hn < H_lo or Hn > H_hi or pn < 0.15 or pn > 0.85:
                    continue
                if Hn == bH and pn == bphi:
                    continue
                fn = _approach_cost(Hn, pn, kind, t_from, t_to, bed, top_prev, v, ax, ay, exa,
                                    exb, h_end, ts, b, qb, Jp, lo, hi, relaxed, pscale, kx0, kx1, ky0,
                                    ktop, kblack, w_post, w_acc, w_lim)
                if fn < f:
                    bH, bphi = H, phi
                    H, phi, f = Hn, pn, fn
                    improved = True
            if not improved:
                sH *= 0.5
                sp *= 0.5
        if f < best:
            best, best_H, best_phi = f, H, phi
    return best_H, best_phi, best


# ------------------------------------------------------------------ base layer
def _pchip_slopes(T: np.ndarray, Q: np.ndarray) -> np.ndarray:
    K = len(T)
    V = np.zeros_like(Q)
    if K < 3:
        return V
    h = np.diff(T)[:, None]
    d = np.diff(Q, axis=0) / h
    same = (d[:-1] * d[1:]) > 0
    w1 = 2 * h[1:] + h[:-1]
    w2 = h[1:] + 2 * h[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        hm = (w1 + w2) / (w1 / d[:-1] + w2 / d[1:])
    V[1:-1] = np.where(same, hm, 0.0)
    return V


def dip_profile(s: Strike) -> tuple[float, float]:
    """Duration and depth of the press: a C2 quintic from the strike speed to rest at the
    key bed (10 mm) in DIP_RATIO·10 mm / v, shallower if the note is released before."""
    v = s.speed_m_s * 1000.0
    tau_full = DIP_RATIO * KEY_DIP_MM / v
    avail = max(s.release_s - s.time_s - 1e-3, 1e-3)
    if avail >= tau_full:
        return tau_full, KEY_DIP_MM
    return avail, v * avail / DIP_RATIO


@dataclass
class Engagement:
    """One keystroke of one finger as the plan sees it."""

    strike: Strike
    top: float            # key top z at rest
    x: float              # where the tip struck (the keyframe's tip)
    y: float
    z: float
    tau: float
    depth: float
    t_out: float = 0.0    # when the tip is back above its key (end of the key's travel)


@dataclass
class HandTrajectory:
    arm: ArmModel
    kin: Kinematics
    T: np.ndarray            # (K,) knot times
    Q: np.ndarray            # (K, Q) keyframe poses
    V: np.ndarray            # (K, Q) knot velocities
    A: np.ndarray            # (K-1,) arm lifts (mm)
    D: np.ndarray            # (K-1, Q) arm lift directions (per mm)
    plans: dict[int, FingerPlan] = field(default_factory=dict)
    engagements: dict[int, list[Engagement]] = field(default_factory=dict)
    finger_strikes: dict[int, list[Strike]] = field(default_factory=dict)
    deltas: dict[int, np.ndarray] = field(default_factory=dict)  # per finger (S, Q): 1 mm lift
    chains: dict[int, tuple] = field(default_factory=dict)
    lifts: dict[int, object] = field(default_factory=dict)   # finger -> C2 spline of the lift
    ik_lambda: float = 50.0
    ik_iters: int = 8
    seg_w: float = SEG_W       # segment clearance weight in the hand IK (0: tips only)
    smooth: tuple | None = None    # (C2 spline of the smoothed IK deviation, IK columns)
    boost: tuple | None = None     # (grid, (n, 5)): segment clearance factors of the repair

    def base(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        K = len(self.T)
        if K == 1:
            return np.repeat(self.Q[:1], len(t), axis=0)
        k = np.clip(np.searchsorted(self.T, t, side="right") - 1, 0, K - 2)
        h = (self.T[k + 1] - self.T[k])
        s = np.clip((t - self.T[k]) / h, 0.0, 1.0)[:, None]
        h = h[:, None]
        s3 = s ** 3
        H0 = 1 - 10 * s3 + 15 * s3 * s - 6 * s3 * s * s
        H1 = s - 6 * s3 + 8 * s3 * s - 3 * s3 * s * s
        H5 = -4 * s3 + 7 * s3 * s - 3 * s3 * s * s
        q = H0 * self.Q[k] + (1 - H0) * self.Q[k + 1] + h * (H1 * self.V[k] + H5 * self.V[k + 1])
        bump = 64.0 * s3 * (1 - s) ** 3
        q += bump * self.A[k][:, None] * self.D[k]
        return q

    def targets(self, t: np.ndarray, qb: np.ndarray | None = None):
        """Planned fingertip targets {finger: (n, 3)} and the base pose's joint positions."""
        t = np.asarray(t, float)
        qb = self.base(t) if qb is None else qb
        P = self.kin.points(np.clip(qb, self.arm.lo, self.arm.hi))
        out = {}
        for f in range(5):
            out[f] = self._finger_targets(f, t, np.ascontiguousarray(P[:, self.arm.tips[f]]))
        return out, P

    def _finger_targets(self, f: int, t: np.ndarray, b: np.ndarray) -> np.ndarray:
        tg = plan_targets(t, b, *self.plans[f].arrays(), *key_arrays())
        lift = self.lifts.get(f)
        if lift is not None:
            x = np.maximum(lift(np.clip(t, lift.t[0], lift.t[-1])), 0.0)
            # saturate smoothly near a finger's own reach (beyond it no finger can follow)
            tg[:, 2] += x / (1.0 + (x / LIFT_SAT_MM) ** 4) ** 0.25
        return tg

    def ik_lam(self, f: int) -> np.ndarray:
        """Per-joint IK regularisation toward the base (mm²/rad²) of one finger: the MCP
        spread (IK_STIFF times) moves only when flexion alone cannot reach; the thumb CMC
        (IK_CMC times) a little stiffer than the thumb MCP and IP."""
        qidx = self.chains[f][1]
        names = [self.arm.q_names[i] for i in qidx]
        return np.array([self.ik_lambda * (IK_STIFF if "Spread" in n else (IK_CMC if "CMC" in n else 1.0))
                         for n in names])

    def _hand_ik_setup(self):
        arm = self.arm
        col = np.full(arm.n_q, -1, dtype=np.int64)
        lam = []
        wrist = [i for i, n in enumerate(arm.q_names) if "Wrist" in n]
        for i in wrist:
            col[i] = len(lam)
            lam.append(self.ik_lambda * IK_WRIST)
        for f in range(5):
            for i, l in zip(self.chains[f][1], self.ik_lam(f)):
                col[i] = len(lam)
                lam.append(l)
        return col, np.array(lam)

    def q(self, t: np.ndarray, clamp: bool = True, with_residual: bool = False):
        """Joint angles (n, Q) at times t: the base, with the wrist and the fingers solved
        by the whole-hand IK onto the planned fingertip targets — once the trajectory is
        finished (`smooth_hand`), the IK's deviation from the base smoothed in time,
        interpolated (C2) from a dense grid. `with_residual` (the IK's fingertip
        residuals, mm) always solves afresh."""
        if self.smooth is None or with_residual:
            return self.q_ik(t, clamp, with_residual)
        t = np.asarray(t, float)
        qb = self.base(t)
        sp, col = self.smooth
        ik = col >= 0
        q = qb.copy()
        q[:, ik] = np.clip(qb[:, ik] + sp(np.clip(t, sp.t[0], sp.t[-1])), self.arm.lo[ik],
                           self.arm.hi[ik])
        if clamp:
            q = np.clip(q, self.arm.lo, self.arm.hi)
        return q

    def q_ik(self, t: np.ndarray, clamp: bool = True, with_residual: bool = False,
             repair: bool = False):
        """Joint angles (n, Q) at times t: the base, with the wrist and the fingers solved
        by the whole-hand IK onto the planned fingertip targets, sample by sample (with
        `repair`, the segment clearance of the repair of `smooth_hand`: black key boxes
        grown by REPAIR_GROW_MM, key tops raised by REPAIR_LIFT_MM)."""
        t = np.asarray(t, float)
        qb = self.base(t)
        tg, _ = self.targets(t, qb)
        col, lam = self._hand_ik_setup()
        tgt = np.ascontiguousarray(np.stack([tg[f] for f in range(5)], axis=1))
        qc0 = np.clip(qb, self.arm.lo, self.arm.hi)
        free0 = np.stack([self.free(f, t) for f in range(5)], axis=1)
        w0 = np.stack([self.tip_weight(f, t) for f in range(5)], axis=1)
        ex = np.ascontiguousarray(np.stack(
            [np.concatenate([self.open_keys(f, t), self.open_keys(f, t, EX_BEFORE_S)], axis=1)
             for f in range(5)], axis=1))
        # a fingertip on its key (or about to be) weighs more than its segments' clearance
        ws0 = np.stack(
            [self.seg_w * (1.0 - (1.0 - SEG_W_CONTACT / max(self.seg_w, 1e-9))
                           * self.contact(f, t)) for f in range(5)], axis=1)
        ws0[:, 0] = np.minimum(ws0[:, 0], SEG_W_CONTACT)   # the thumb plays lying on its side
        if self.boost is not None:     # where the repair of `smooth_hand` strengthened it
            tb, fb = self.boost
            ws0 = ws0 * np.stack([np.interp(t, tb, fb[:, f], left=1.0, right=1.0)
                                  for f in range(5)], axis=1)
        keys = grown_keys(REPAIR_GROW_MM, REPAIR_LIFT_MM) if repair else key_arrays()
        args = self.kin.objective_args()[:10]
        wrist = np.array([i for i, n in enumerate(self.arm.q_names) if "Wrist" in n])
        col_f = col.copy()              # the IK's columns without the wrist
        col_f[wrist] = -1
        keep_f = np.sort(col[col_f >= 0])
        col_f[col_f >= 0] = np.searchsorted(keep_f, col[col_f >= 0])
        margins = self._bound_margins(col, len(lam))

        def solve(sel, relax: bool, tracked: bool, iters: int, q_fixed=None):
            """The hand IK on samples sel; `relax`: free fingers drawn toward the relaxed
            posture with their tip targets loosened (else the plain objective); `q_fixed`:
            the wrist held there, only the fingers solved."""
            free = free0[sel] if relax else np.zeros_like(free0[sel])
            qc = qc0[sel].copy()
            for f in range(5):
                qi = self.chains[f][1]
                qc[:, qi] += (RELAX_ALPHA * free[:, f])[:, None] * (self.arm.relaxed[qi] - qc[:, qi])
            w = np.repeat(w0[sel][:, :, None], 3, axis=2)
            w[:, :, :2] *= (1.0 - (1.0 - IK_FREE) * free)[:, :, None]
            w[:, :, 2] *= 1.0 - (1.0 - IK_FREE_Z) * free
            ws = ws0[sel] * (1.0 + (SEG_W_FREE - 1.0) * free)
            ts = t[sel] if tracked else np.arange(len(sel)) * 1.0   # not tracked: from the base
            c_, l_, m_ = col, lam, margins
            if q_fixed is not None:
                qc[:, wrist] = q_fixed[:, wrist]
                c_, l_, m_ = col_f, lam[keep_f], margins[keep_f]
            return hand_ik(ts, qc, np.ascontiguousarray(tgt[sel]), np.ascontiguousarray(w),
                           *args, c_, l_, self.arm.lo, self.arm.hi, iters, m_,
                           np.ascontiguousarray(ex[sel]), *keys, white_midis(),
                           np.ascontiguousarray(ws))

        every = np.arange(len(t))
        q, r = solve(every, False, True, self.ik_iters)
        # a tracked solution stuck (a contact tip far off its target): solved again from
        # the base, the nearer kept
        wc = w0 > IK_RETRY_W
        bad = np.flatnonzero((r * wc).max(axis=1) > IK_RETRY_MM)
        if len(bad):
            q2, r2 = solve(bad, False, False, IK_RETRY_ITERS)
            keep = np.sum(w0[bad] * r2 ** 2, axis=1) < 0.5 * np.sum(w0[bad] * r[bad] ** 2, axis=1)
            q[bad[keep]] = q2[keep]
            r[bad[keep]] = r2[keep]
        # (not for the residuals: they judge the playing fingers, which this leaves alone)
        sel = np.flatnonzero(free0.max(axis=1) > 0.0) if RELAX_ALPHA > 0 and not with_residual else []
        if len(sel):
            # the free fingers relaxed on the hand the playing ones placed: solved again with
            # the wrist held (relaxing, a finger resting on its clearance floor would push
            # the hand away from the keys the others play); the playing ones kept
            sub = sel[::RELAX_STRIDE]
            if sub[-1] != sel[-1]:
                sub = np.append(sub, sel[-1])
            q3, _ = solve(sub, True, True, RELAX_ITERS, q_fixed=q[sub])
            if len(sub) < len(sel):
                q3 = np.stack([np.interp(t[sel], t[sub], q3[:, k]) for k in range(q3.shape[1])],
                              axis=1)
            for f in range(5):
                qi = self.chains[f][1]
                on = free0[sel, f] > 0.0
                q[sel[on][:, None], qi[None, :]] = q3[on][:, qi]
        fixed = col < 0            # shoulder..forearm: the base's values, unclamped
        q[:, fixed] = qb[:, fixed]
        if clamp:
            q = np.clip(q, self.arm.lo, self.arm.hi)
        res = {f: r[:, f] for f in range(5)}
        return (q, res) if with_residual else q

    def _bound_margins(self, col: np.ndarray, m: int) -> np.ndarray:
        """Per IK coordinate the margin (rad) inside its range where the soft bound acts:
        IK_BOUND_MARGIN (at most a quarter of the range) for the finger and thumb flexions
        (the keyframes keep those as far inside: `keyframes.working_range`), none for the
        wrist, the spreads and the thumb's CMC."""
        out = np.zeros(m)
        for k in range(self.arm.n_q):
            n = self.arm.q_names[k]
            if col[k] >= 0 and "Flexion" in n and "Wrist" not in n and "CMC" not in n:
                out[col[k]] = min(IK_BOUND_MARGIN, 0.25 * (self.arm.hi[k] - self.arm.lo[k]))
        return out

    def free(self, f: int, t: np.ndarray) -> np.ndarray:
        """How free finger f is at each time (0..1): 1 inside the stretches where its plan
        follows the hand (from RISE_S + BLEND_S after a release to LEAD_APPROACH_S before
        the next strike, gaps too short for that excluded), C2 ramps of RELAX_GUARD_S
        inside their ends."""
        engs = self.engagements.get(f, [])
        t = np.asarray(t, float)
        if not engs:
            return np.ones(len(t))
        out = np.zeros(len(t))
        lo = -np.inf
        for e in engs + [None]:
            hi = np.inf if e is None else e.strike.time_s - LEAD_APPROACH_S
            if hi > lo:
                a = np.ones(len(t)) if not np.isfinite(lo) else _minjerk((t - lo) / RELAX_GUARD_S)
                b = np.ones(len(t)) if not np.isfinite(hi) else _minjerk((hi - t) / RELAX_GUARD_S)
                out = np.maximum(out, a * b)
            if e is not None:
                lo = e.strike.release_s + RISE_S + BLEND_S
        return out

    def tip_weight(self, f: int, t: np.ndarray) -> np.ndarray:
        """Weight of finger f's tip target in the hand IK: 1 when free, IK_CONTACT on a key
        (C2 ramps of HOLD_GUARD_S)."""
        return 1.0 + (IK_CONTACT - 1.0) * self.contact(f, t)

    def contact(self, f: int, t: np.ndarray, guard: float = HOLD_GUARD_S) -> np.ndarray:
        """1 while finger f holds a key, falling C2-smoothly to 0 within `guard` s."""
        engs = self.engagements.get(f, [])
        if not engs:
            return np.zeros(len(t))
        a = np.array([e.strike.time_s for e in engs])
        z = np.array([max(e.strike.release_s, e.strike.time_s + e.tau) for e in engs])
        i = np.clip(np.searchsorted(a, t, side="right") - 1, 0, len(a) - 1)
        j = np.clip(i + 1, 0, len(a) - 1)
        d_i = np.maximum(np.maximum(a[i] - t, t - z[i]), 0.0)
        d_j = np.maximum(np.maximum(a[j] - t, t - z[j]), 0.0)
        return 1.0 - _minjerk(np.minimum(d_i, d_j) / guard)

    def open_keys(self, f: int, t: np.ndarray, before: float = SEG_BEFORE_S) -> np.ndarray:
        """(n, 2) the keys finger f's segments may enter at each time (-1: none): a key from
        `before` its strike (the tip goes in first) until EX_AFTER_S after the tip is back
        above it (consecutive keystrokes alternate between the two slots)."""
        out = np.full((len(t), 2), -1, dtype=np.int64)
        ordered = len(t) < 2 or bool(np.all(t[1:] >= t[:-1]))
        for i, e in enumerate(self.engagements.get(f, [])):
            t_out = max(e.t_out, e.strike.release_s)
            lo, hi = e.strike.time_s - before, t_out + EX_AFTER_S
            if ordered:   # the same samples, found by bisection
                out[np.searchsorted(t, lo, "left"):np.searchsorted(t, hi, "right"), i % 2] = \
                    e.strike.midi
            else:
                out[(t >= lo) & (t <= hi), i % 2] = e.strike.midi
        return out

    def engaged(self, f: int, t: np.ndarray) -> np.ndarray:
        """The key finger f is in contact with at each time (-1: none): from its strike
        until the tip is back above the key."""
        out = np.full(len(t), -1)
        for e in self.engagements.get(f, []):
            out[(t >= e.strike.time_s - 0.004) & (t <= e.t_out)] = e.strike.midi
        return out

    def keys_down(self, t: np.ndarray) -> dict[int, np.ndarray]:
        """Key depression (mm) over times t of every key this hand plays: the key follows
        the fingertip from the strike until the tip is back above it."""
        t = np.asarray(t, float)
        out: dict[int, np.ndarray] = {}
        sel_any = np.zeros(len(t), bool)
        for es in self.engagements.values():
            for e in es:
                sel_any |= (t >= e.strike.time_s) & (t <= e.t_out)
        if not sel_any.any():
            return out
        idx = np.flatnonzero(sel_any)
        tg, _ = self.targets(t[idx])
        for f, es in self.engagements.items():
            for e in es:
                sel = (t[idx] >= e.strike.time_s) & (t[idx] <= e.t_out)
                if not sel.any():
                    continue
                depth = np.clip(e.top - tg[f][sel, 2], 0.0, KEY_DIP_MM)
                arr = out.setdefault(e.strike.midi, np.zeros(len(t)))
                arr[idx[sel]] = np.maximum(arr[idx[sel]], depth)
        return out


_KEYS: list = []
_WHITE: list = []


def white_midis() -> np.ndarray:
    """MIDI numbers of the 52 white keys, left to right."""
    if not _WHITE:
        _WHITE.append(np.array([k.midi for k in standard_keyboard() if not k.black],
                               dtype=np.int64))
    return _WHITE[0]


def grown_keys(g: float, lift: float = 0.0) -> tuple:
    """`key_arrays` with the black keys' boxes grown by g mm (sideways and to the front)
    and every key top raised by `lift` mm."""
    kx0, kx1, ky0, top, black = key_arrays()
    return (np.where(black, kx0 - g, kx0), np.where(black, kx1 + g, kx1),
            np.where(black, ky0 - g, ky0), top + lift, black)


def key_arrays() -> tuple:
    """All 88 key boxes at rest (x0, x1, y0, top, black), indexed by MIDI − 21."""
    if not _KEYS:
        kb = standard_keyboard()
        _KEYS.append((np.array([k.x0 for k in kb]), np.array([k.x1 for k in kb]),
                      np.array([k.y0 for k in kb]), np.array([k.z1 for k in kb]),
                      np.array([k.black for k in kb])))
    return _KEYS[0]


@dataclass
class TrajectorySettings:
    multistart: int = 4
    iterations: int = 6
    samples: int = 16
    seed: int = 0
    w_post: float = 1.0
    w_acc: float = 0.02
    w_lim: float = 1e4
    lift_min_mm: float = 2.0        # via-point lift above the hand-carried fingertip
    lift_max_mm: float = 10.0
    arm_lift_max_mm: float = 30.0   # the arm via-point lift never exceeds this
    finger_reach_mm: float = 8.0    # ... and takes only what the fingers cannot lift themselves
    hold_tol_mm: float = 1.0        # a held tip further than this from its key: let go earlier
    hold_drift_mm: float = 6.0      # ... and so when the hand has carried it this far away
    smooth: bool = True             # smooth the free fingers' joint motion (smooth_hand)


def _finger_chain(arm: ArmModel, f: int):
    """Sub-arrays of one finger's chain below the wrist, for the compiled kernels."""
    tip = int(arm.tips[f])
    chain = []
    j = tip
    wrist = arm.index(f"{arm.side}_Wrist")
    while j != wrist:
        chain.append(j)
        j = int(arm.parents[j])
    chain.reverse()
    qidx = arm.finger_all_q[f]
    qmap = {int(q): i for i, q in enumerate(qidx)}
    offs, starts, counts, axes, src, scale = [], [], [], [], [], []
    for j in chain:
        offs.append(arm.offsets[j])
        starts.append(len(axes))
        counts.append(int(arm.dof_count[j]))
        for k in range(arm.dof_start[j], arm.dof_start[j] + arm.dof_count[j]):
            axes.append(arm.dof_axis[k])
            src.append(qmap[int(arm.theta_src[k])])
            scale.append(arm.theta_scale[k])
    return (np.array(offs), np.array(starts, dtype=np.int64), np.array(counts, dtype=np.int64),
            np.array(axes).reshape(-1, 3), np.array(src, dtype=np.int64), np.array(scale)), qidx


def _lift_direction(j_row: np.ndarray, idx: np.ndarray, Q: int) -> np.ndarray:
    """Minimum-norm joint direction over `idx` that raises a point by 1 mm."""
    out = np.zeros(Q)
    j = j_row[idx]
    nn = float(dot(np.ascontiguousarray(j, dtype=np.float64),
                   np.ascontiguousarray(j, dtype=np.float64)))
    if nn < 1.0:  # degenerate (a fully stretched chain): no lift from these joints
        return out
    out[idx] = j / nn
    return out


def _dip_coef(v: float, tau: float, depth: float, top: float) -> np.ndarray:
    return quintic(top, -v, 0.0, top - depth, 0.0, 0.0, tau)


def _first_cross(c: np.ndarray, T: float, level: float) -> float:
    """First local time in [0, T] at which the (rising) quintic c reaches `level`."""
    u = np.linspace(0.0, T, 201)
    z = ((((c[5] * u + c[4]) * u + c[3]) * u + c[2]) * u + c[1]) * u + c[0]
    above = np.flatnonzero(z >= level)
    return float(u[above[0]]) if len(above) else T


class _Planner:
    """Builds (and searches) the fingertip plans of one hand."""

    def __init__(self, traj: HandTrajectory, st: TrajectorySettings):
        self.traj, self.st = traj, st
        self.arm, self.kin = traj.arm, traj.kin
        self.rng = np.random.default_rng(st.seed)
        self.wrist = self.arm.index(f"{self.arm.side}_Wrist")

    def _carried(self, f: int, t: np.ndarray):
        """The base pose's fingertip, finger joints, and the finger's damped IK
        pseudo-inverse there (the search's linearised IK), at the times t (one batch for
        all of a finger's searches: row by row the same numbers as one search at a time)."""
        qb = np.clip(self.traj.base(t), self.arm.lo, self.arm.hi)
        chain, qidx = self.traj.chains[f]
        P, Rw, _ = self.kin.fk(qb)
        b = np.ascontiguousarray(P[:, self.arm.tips[f]])
        lam = np.diag(self.traj.ik_lam(f))
        qf = np.ascontiguousarray(qb[:, qidx])
        Jac = _chain_jacobians(qf, np.ascontiguousarray(Rw[:, self.wrist]),
                               np.ascontiguousarray(P[:, self.wrist]), *chain)
        # per sample (JᵀJ + λ)⁻¹Jᵀ in compiled loops: the same bits on every CPU
        Jp = damped_pinv_stack(np.ascontiguousarray(Jac, dtype=np.float64),
                               np.ascontiguousarray(np.diag(lam), dtype=np.float64))
        return b, qf, Jp

    def _sample_times(self, t_from: float, t_to: float) -> np.ndarray:
        """The times a search of the approach over [t_from, t_to] weighs the load at."""
        n = self.st.samples
        return t_from + (np.arange(n) + 0.5) / n * (t_to - t_from)

    def _search(self, f, kind, t_from, t_to, bed, top_prev, v, anchor, ex, H0, carried):
        """The via-point (H, phi) of one approach; `carried`: its `_sample_times` and
        `_carried` there."""
        st = self.st
        qidx = self.traj.chains[f][1]
        ts, b, qb, Jp = carried
        H0 = float(np.clip(H0, st.lift_min_mm, st.lift_max_mm))
        H, phi, _ = search_approach(
            H0, 0.45, st.multistart, st.iterations, int(self.rng.integers(2 ** 31)), kind,
            t_from, t_to, bed, top_prev, v, anchor[0], anchor[1], ex[0], ex[1], CONTACT_DEPTH_MM, ts,
            b, qb, Jp,
            self.arm.lo[qidx], self.arm.hi[qidx], self.arm.relaxed[qidx],
            self.arm.posture_scale[qidx], *key_arrays(), st.w_post, st.w_acc, st.w_lim,
            st.lift_min_mm, st.lift_max_mm)
        return float(H), float(phi)

    def _gaps(self, engagements: list[Engagement]) -> list[tuple]:
        """Per engagement, its approach: (long_gap, t_free, t_from) — from the free path
        after a long gap (t_free: where that free path starts), else straight from the
        finger's previous key (t_from: its release); it ends at the strike."""
        out = []
        t_free = -np.inf
        prev: Engagement | None = None
        for e in engagements:
            ts = e.strike.time_s
            long_gap = prev is None or ts - prev.strike.release_s > RISE_S + BLEND_S + 0.15
            if prev is not None and long_gap:
                t_free = prev.strike.release_s + RISE_S + BLEND_S
            if long_gap:
                t0 = ts - LEAD_APPROACH_S if not np.isfinite(t_free) else \
                    max(ts - LEAD_APPROACH_S, t_free)
                out.append((True, t_free, t0))
            else:
                out.append((False, t_free, prev.strike.release_s))
            prev = e
        return out

    def plan(self, f: int, engagements: list[Engagement]) -> FingerPlan:
        pb = _PlanBuilder()
        if not engagements:
            pb.free(-np.inf)
            return pb.build()
        gaps = self._gaps(engagements)
        n = self.st.samples
        # the carried poses of all the finger's searches in one batch
        times = np.concatenate([self._sample_times(g[2], e.strike.time_s)
                                for g, e in zip(gaps, engagements)])
        batch = (times, *self._carried(f, times))
        prev: Engagement | None = None
        for i, (e, (long_gap, t_free, t0)) in enumerate(zip(engagements, gaps)):
            s = e.strike
            v = s.speed_m_s * 1000.0
            ts = s.time_s
            carried = tuple(np.ascontiguousarray(a[i * n:(i + 1) * n]) for a in batch)
            if prev is not None and long_gap:
                self._rise_and_blend(pb, prev)
            if long_gap:
                pb.free(t_free, t0)
                H, phi = self._search(f, 1, t0, ts, 0.0, 0.0, v, (0.0, 0.0), (s.midi, -1),
                                      3.0 + 0.01 * v, carried)
                F, C, I, _ = gap_pieces(1, H, phi, t0, ts, 0.0, 0.0, v, 0.0, 0.0, s.midi, -1,
                                        CONTACT_DEPTH_MM)
                pb.add(F, C, I)
            else:
                p = prev
                tr = p.strike.release_s
                travel = float(np.hypot(e.x - p.x, e.y - p.y))
                args = (tr, ts, p.top - p.depth, p.top, v, p.x, p.y, p.strike.midi, s.midi)
                H, phi = self._search(f, 0, tr, ts, p.top - p.depth, p.top, v, (p.x, p.y),
                                      (p.strike.midi, s.midi), 3.0 + 0.15 * travel + 0.01 * v,
                                      carried)
                F, C, I, t_up = gap_pieces(0, H, phi, *args, CONTACT_DEPTH_MM)
                p.t_out = float(t_up)
                pb.add(F, C, I)
            # the hold: dip then rest at the key bed, pinned where the tip struck
            pb.piece(ts, ts + e.tau, za=_dip_coef(v, e.tau, e.z - (e.top - e.depth), e.z), wx=(0.0, 0.0),
                     anchor=(e.x, e.y), clear=0)
            end = max(s.release_s, ts + e.tau)
            if end > ts + e.tau:
                pb.piece(ts + e.tau, end, za=[e.top - e.depth], wx=(0.0, 0.0), anchor=(e.x, e.y),
                         clear=0)
            prev = e
        self._rise_and_blend(pb, prev)
        pb.free(prev.strike.release_s + RISE_S + BLEND_S)
        return pb.build()

    def _rise_and_blend(self, pb: _PlanBuilder, e: Engagement) -> None:
        """Out of the key straight up (anchored), then hand over to the free path."""
        tr = e.strike.release_s
        hr = e.top + C_UP_MM + 3.0
        c = quintic(e.top - e.depth, 0, 0, hr, 0, 0, RISE_S)
        t_up = tr + _first_cross(c, RISE_S, e.top + C_UP_MM)
        e.t_out = t_up
        we = tr + RISE_S + BLEND_S
        win = dict(mode=1, wz=(0.0, 1.0), zwin=(t_up, we), wx=(0.0, 1.0),
                   xwin=(tr, min(we, tr + XY_HANDOVER_S)),
                   anchor=(e.x, e.y), ex=(e.strike.midi, -1),
                   exwin=(t_up + EX_AFTER_S, -np.inf))
        pb.piece(tr, tr + RISE_S, za=c, **win)
        pb.piece(tr + RISE_S, we, za=[hr], **win)


def build_hand_trajectory(arm: ArmModel, kin: Kinematics, frames: list[Keyframe],
                          settings: TrajectorySettings | None = None,
                          progress=None) -> HandTrajectory:
    st = settings or TrajectorySettings()
    K = len(frames)
    Tk = np.array([kf.time_s for kf in frames])
    Qk = np.array([kf.q for kf in frames])
    V = _pchip_slopes(Tk, Qk) if K >= 3 else np.zeros_like(Qk)
    Jacs = []
    for k, kf in enumerate(frames):
        _, Jac = kin.tip_jacobian(Qk[k])
        Jacs.append(Jac)
        fixed = sorted(set(kf.strikes) | set(kf.holds))
        if fixed:
            Js = np.concatenate([Jac[f] for f in fixed], axis=0)
            # remove the fingertip velocities of the striking/holding fingers
            V[k] = remove_rows_motion(np.ascontiguousarray(Js), np.ascontiguousarray(V[k]),
                                      1e-6)
    A = np.zeros(max(K - 1, 1))
    D = np.zeros((max(K - 1, 1), arm.n_q))
    for k in range(K - 1):
        D[k] = _lift_direction(Jacs[k][2, 2], arm.arm_q, arm.n_q)
    traj = HandTrajectory(arm, kin, Tk, Qk, V, A, D)
    if K >= 2 and st.arm_lift_max_mm > 0:
        traj.A = arm_lifts(traj, frames, st)
    kb = standard_keyboard()
    by_f: dict[int, list[tuple[Strike, int]]] = {}
    for k, kf in enumerate(frames):
        for f, s in kf.strikes.items():
            by_f.setdefault(f, []).append((s, k))
    for f in range(5):
        traj.chains[f] = _finger_chain(arm, f)
        seq = by_f.get(f, [])
        traj.finger_strikes[f] = [s for s, _ in seq]
        traj.deltas[f] = np.array([_lift_direction(Jacs[k][f, 2], arm.finger_q[f], arm.n_q)
                                   for _, k in seq]).reshape(-1, arm.n_q)
    planner = _Planner(traj, st)
    n_total = sum(len(v) for v in by_f.values())
    done = 0
    for f in range(5):
        seq = by_f.get(f, [])
        engs = []
        for s, k in seq:
            tau, depth = dip_profile(s)
            # the plan strikes the key's strike point itself, not where the keyframe pose
            # put the tip (up to tol_mm off on a chord at full stretch): the hand IK closes
            # the rest; without a target, the keyframe's tip (with the key CONTACT_DEPTH_MM
            # down there: the strike is that much higher)
            x, y, z = (s.target if np.all(np.isfinite(s.target)) else
                       frames[k].tips[f] + np.array([0.0, 0.0, CONTACT_DEPTH_MM]))
            engs.append(Engagement(s, kb[s.midi].top_z, float(x), float(y), float(z), tau,
                                   depth))
        traj.engagements[f] = engs
        traj.plans[f] = planner.plan(f, engs)
        done += len(seq)
        if progress is not None:
            progress(done / max(n_total, 1), f"{arm.side} finger {f + 1} planned")
    last = max([float(Tk[-1])] + [s.release_s for v in by_f.values() for s, _ in v])
    clearance_lifts(traj, t_end=last + 1.5)
    # a held fingertip the hand cannot keep on its key lets go earlier
    for _ in range(2):
        changed = _shorten_holds(traj, st)
        if not changed:
            break
        for f in changed:
            for e in traj.engagements[f]:
                e.tau, e.depth = dip_profile(e.strike)
            traj.plans[f] = planner.plan(f, traj.engagements[f])
        clearance_lifts(traj, t_end=last + 1.5, fingers=sorted(changed))
    if st.smooth:
        smooth_hand(traj, t_end=last + 1.5)
    return traj


def _whittaker3(y: np.ndarray, w: np.ndarray, lam: float) -> np.ndarray:
    """Weighted smoother of the columns of y (n, m): minimises Σ w (z − y)² + lam Σ (Δ³z)²
    (a banded SPD solve: w large keeps z on y, w small lets the third differences — the
    jerk — decide)."""
    n = len(y)
    if n < 8:
        return y.copy()
    # D3ᵀD3 as upper banded form (bandwidth 3)
    d = np.array([-1.0, 3.0, -3.0, 1.0])
    ab = np.zeros((4, n))
    r = n - 3                      # rows of D3; row i touches columns i..i+3
    for a in range(4):
        for b in range(a, 4):
            ab[3 - (b - a), b:b + r] += lam * d[a] * d[b]
    ab[3] += w
    return banded_spd_solve(ab, np.ascontiguousarray(w[:, None] * y, dtype=np.float64))


def _key_window(traj: HandTrajectory, f: int, t: np.ndarray) -> np.ndarray:
    """1 from SMOOTH_PRE_S before each strike of finger f (its final descent) until
    SMOOTH_POST_S after the tip is back above the key, falling C2-smoothly to 0 over
    SMOOTH_RAMP_S. t ascending."""
    out = np.zeros(len(t))
    for e in traj.engagements.get(f, []):
        a = e.strike.time_s - SMOOTH_PRE_S
        z = max(e.strike.release_s, e.strike.time_s + e.tau, e.t_out) + SMOOTH_POST_S
        # (t sorted) beyond the ramps the window is 0 and changes nothing: skip those
        # samples (a little margin keeps every sample of the ramps)
        i0 = np.searchsorted(t, a - SMOOTH_RAMP_S - 1e-6, "left")
        i1 = np.searchsorted(t, z + SMOOTH_RAMP_S + 1e-6, "right")
        ts = t[i0:i1]
        d = np.maximum(np.maximum(a - ts, ts - z), 0.0)
        out[i0:i1] = np.maximum(out[i0:i1], 1.0 - _minjerk(d / SMOOTH_RAMP_S))
    return out


def _c2_kernel(half: int) -> np.ndarray:
    """The cubic B-spline kernel over ±half samples, summing to 1: convolved with a running
    maximum it gives a C2 curve never below the values the maximum covers."""
    au = np.abs(np.linspace(-2.0, 2.0, 2 * half + 1))
    k = np.where(au < 1, 4 - 6 * au ** 2 + 3 * au ** 3, np.clip(2 - au, 0, None) ** 3)
    return k / k.sum()


def _strike_distance(traj: HandTrajectory, t: np.ndarray) -> np.ndarray:
    """How far (s) each time is from the nearest strike of the hand (inf: none)."""
    ts = np.unique([e.strike.time_s for es in traj.engagements.values() for e in es])
    if not len(ts):
        return np.full(len(t), np.inf)
    i = np.clip(np.searchsorted(ts, t), 1, max(len(ts) - 1, 1))
    near = np.abs(t - ts[np.minimum(i, len(ts) - 1)])
    return np.minimum(near, np.abs(t - ts[i - 1])) if len(ts) > 1 else near


def _clamp_base(traj: HandTrajectory, qb: np.ndarray, col: np.ndarray) -> np.ndarray:
    """The base qb (n, Q) with the joints outside the IK (col < 0) clamped to their ranges
    (in place; returned)."""
    o = col < 0
    qb[:, o] = np.clip(qb[:, o], traj.arm.lo[o], traj.arm.hi[o])
    return qb


def _smoothed_points(traj: HandTrajectory, qb: np.ndarray, out: np.ndarray, ik: np.ndarray,
                     r: np.ndarray) -> np.ndarray:
    """Joint positions (len(r), J, 3) of the smoothed motion at the grid rows r: the base qb
    with the smoothed deviations `out` in the IK's columns `ik`, clamped as `q` clamps them
    (what `smooth_hand`'s checks and the nudge test)."""
    arm = traj.arm
    qs = qb[r]
    qs[:, ik] = np.clip(qs[:, ik] + out[r], arm.lo[ik], arm.hi[ik])
    return traj.kin.points(qs)


def _soft_mask(m: np.ndarray, n: int) -> np.ndarray:
    """A boolean mask eroded by n samples and ramped smoothly (two box filters of n) back
    up: 0 wherever m is False, 1 well inside its True runs, no step between."""
    from scipy.ndimage import minimum_filter1d, uniform_filter1d

    if n < 2 or m.all():
        return m.astype(float)
    a = minimum_filter1d(m.astype(float), size=2 * n + 1, mode="nearest")
    a = uniform_filter1d(uniform_filter1d(a, size=n, mode="nearest"), size=n, mode="nearest")
    return np.minimum(a, m)


def smooth_hand(traj: HandTrajectory, t_end: float, rate: float = SMOOTH_RATE_HZ) -> None:
    """Finish the trajectory: the whole-hand IK on a dense grid, its deviation from the base
    smoothed in time by `_whittaker3` — weight SMOOTH_CONTACT_W on a fingertip on its key
    (the contact ramps of `contact`), 1 where it is free, so only the free flight is
    smoothed — and stored as a C2 spline that `q` adds to the base. The per-sample IK
    changes branch or meets a limit now and then (a kink: a large jerk); smoothing the
    free fingers' joints removes it without moving a tip on its key."""
    from scipy.interpolate import make_interp_spline

    t0 = min(float(traj.T[0]) - 1.0, 0.0)
    t = np.arange(t0, t_end, 1.0 / rate)
    traj.boost = None
    q = traj.q_ik(t)
    col, _ = traj._hand_ik_setup()
    ik = np.flatnonzero(col >= 0)
    # the joints the IK leaves to the base (shoulder to forearm) clamped to their ranges as
    # `q` clamps them: the checks below then see the motion `q` gives (the base's forearm
    # now and then turns past its range, and the fingers checked there were not the
    # fingers played)
    qb = _clamp_base(traj, traj.base(t), col)
    dev = q[:, ik] - qb[:, ik]
    c = np.stack([_key_window(traj, f, t) for f in range(5)], axis=1)
    lam = SMOOTH_LAMBDA * (rate / 240.0) ** 6
    relax_n = max(int(round(SMOOTH_RELAX_RAMP_S * rate)), 1)
    out = np.empty_like(dev)
    owner = np.full(len(ik), -1)
    for f in range(5):
        for k in traj.chains[f][1]:
            owner[np.flatnonzero(ik == k)] = f
    # where the smoothed motion puts a finger point into a key the IK kept it out of, the
    # smoother is held to the IK there (SMOOTH_HOLD_W, SMOOTH_HOLD_N samples around) and run
    # again for that finger (and the wrist)
    arm = traj.arm
    ka = (*key_arrays(), white_midis())

    def points(P, f):      # the tip first: its keys open earlier (`ex` below)
        fp = finger_points(arm, P, f)
        return (fp["tip"], fp["dip"], fp["pip"], fp["distal"])

    ex = []
    for f in range(5):
        seg = np.ascontiguousarray(traj.open_keys(f, t))
        ex.append((np.ascontiguousarray(traj.open_keys(f, t, EX_BEFORE_S)), seg, seg, seg))
    Pi = traj.kin.points(np.clip(q, arm.lo, arm.hi))
    di = [[seg_depths(np.ascontiguousarray(p), e, *ka) for p, e in zip(points(Pi, f), ex[f])]
          for f in range(5)]
    extra = np.zeros((len(t), 5))
    inside_at = np.zeros((len(t), 5), bool)   # the smoothed motion in a key at the grid sample
    todo = set(range(-1, 5))
    # verify and repair: where a finger point of the smoothed motion is inside a key (the
    # test of `evaluate.penetration`, keys at rest) and the IK put it there too, or between
    # two grid samples, that finger's segment clearance is strengthened (`_Repair`) and the
    # IK solved again over that window, then smoothed again
    rep = _Repair(traj, t, ka)
    dm = [rep.depths(Pi, f) for f in range(5)]
    P = Pi                 # the smoothed motion's joint positions, updated where it moves
    out_prev = None
    for rnd in range(SMOOTH_ROUNDS + REPAIR_ROUNDS):
        for f in sorted(todo):         # the wrist (-1) goes with whichever finger is on a key
            cols = np.flatnonzero(owner == f)
            if len(cols):
                cf = c[:, f] if f >= 0 else c.max(axis=1)
                w = 1.0 + (SMOOTH_CONTACT_W - 1.0) * cf
                # where the repair re-solved the IK (away from strikes), a held finger is
                # smoothed too: the repaired IK's margin allows it
                w = np.minimum(w, rep.wcap[:, f] if f >= 0 else rep.wcap.min(axis=1))
                w = np.maximum(w, extra[:, f] if f >= 0 else extra.max(axis=1))
                y = dev[:, cols]
                if f >= 0 and SMOOTH_RELAX_W > 0:
                    # free flight drawn toward the relaxed posture (the load's posture term)
                    p = SMOOTH_RELAX_W * (1.0 - cf) * _soft_mask(extra[:, f] == 0, relax_n)
                    z = arm.relaxed[ik[cols]][None, :] - qb[:, ik[cols]]
                    y = (w[:, None] * y + p[:, None] * z) / (w + p)[:, None]
                    w = w + p
                out[:, cols] = _whittaker3(y, w, lam * (SMOOTH_FINGER_LAMBDA[f] if f >= 0 else 1.0))
        if rnd == SMOOTH_ROUNDS + REPAIR_ROUNDS - 1:
            break
        # only the samples the smoothing changed since the last round are checked again
        moved = np.ones(len(t), bool) if out_prev is None else \
            np.any(np.abs(out - out_prev) > 1e-7, axis=1)
        out_prev = out.copy()
        r = np.flatnonzero(moved)
        Pr = _smoothed_points(traj, qb, out, ik, r)
        P[r] = Pr
        todo = set()
        fix = np.zeros((len(t), 5), bool)
        for f in range(5):
            bad = np.zeros(len(t), bool)
            if rnd < SMOOTH_ROUNDS:
                for p, e, d_ik in zip(points(Pr, f), ex[f], di[f]):
                    ds = seg_depths(np.ascontiguousarray(p), np.ascontiguousarray(e[r]), *ka)
                    bad[r] |= (ds > 0.5) & (ds > d_ik[r] + 0.5)
            inside = rep.depths(Pr, f, r) > REPAIR_TOL_MM
            inside_at[r, f] = inside
            # inside where the IK put it, or between two grid samples (which the IK does
            # not see): a stronger clearance (black keys grown) in the IK there
            # (or inside where the IK is clear though the smoother is already held to it:
            # at a black key's front face a millimetre of smoothing is a deep dip)
            fix[r, f] = inside & ((dm[f][r] > REPAIR_TOL_MM - 0.5) | (extra[r, f] >= SMOOTH_HOLD_W))
            bad[r] |= inside & ~fix[r, f]
            if bad.any():
                hit = np.convolve(bad.astype(float), np.ones(2 * SMOOTH_HOLD_N + 1), "same") > 0
                held = np.maximum(extra[hit, f], SMOOTH_HOLD_W)
                if np.any(held > extra[hit, f]):
                    todo |= {f, -1}
                extra[hit, f] = held
        fix |= rep.between(out, ik, P, points, moved, inside_at)
        if fix.any():
            rows = rep.boost_and_solve(fix)
            if len(rows):
                qn = traj.q_ik(t[rep.solve_rows], repair=True)[rep.keep]
                q[rows] = qn
                dev[rows] = qn[:, ik] - qb[rows][:, ik]
                Pn = traj.kin.points(np.clip(qn, arm.lo, arm.hi))
                for f in range(5):
                    for d_ik, p, e in zip(di[f], points(Pn, f), ex[f]):
                        d_ik[rows] = seg_depths(np.ascontiguousarray(p), e[rows], *ka)
                    dm[f][rows] = rep.depths(Pn, f, rows)
                todo = set(range(-1, 5))
        if not todo:
            break
    if out_prev is not None:       # the last smoothing round's changes (not checked above)
        r = np.flatnonzero(np.any(np.abs(out - out_prev) > 1e-7, axis=1))
        if len(r):
            P[r] = _smoothed_points(traj, qb, out, ik, r)
    _nudge_out(traj, t, out, ik, qb, P, points, rep, owner)
    traj.smooth = (make_interp_spline(t, out, k=3), col)


def _nudge_out(traj: HandTrajectory, t, out, ik, qb, P, points, rep: "_Repair",
               owner) -> None:
    """Last step of `smooth_hand` (in place on `out`, the smoothed deviations, and `P`, their
    joint positions): wherever a point of finger f is still more than SMOOTH_NUDGE_TOL_MM
    inside a key (at a grid sample or at the spline's midpoint between two: the measure
    oversamples), the run gets a C2 bump (1 over the run, cubic B-spline ramps
    SMOOTH_NUDGE_S wide) of the minimal-norm change of that finger's joints that,
    linearised (finite differences) at every moment of the bump where it lifts at least
    SMOOTH_NUDGE_ROW_MIN and the finger is within SMOOTH_NUDGE_NEAR_MM of a key, puts the
    finger SMOOTH_NUDGE_MARGIN_MM out there (at most SMOOTH_NUDGE_RAD a joint), the depth
    at a black key being the distance to its box's nearest face (`_Repair.face_depths`:
    a DIP that came in through the front face is backed out through it, where lifting it
    through the top took it, at the bump's earlier moments, into the key through that
    face) — a smooth lift, not a pull onto the per-sample IK, whose
    branch changes the smoothing exists to remove (blending onto the IK there raised the
    jerk past the linear baseline's). A millimetre of smoothing at a black key's front
    face, the relax pull on a free finger or the little finger's heavy smoothing across a
    fast lift is undone this way (a joint at its limit is left out of the step — the
    motion is clamped there, so a step along it would do nothing — and no joint is
    stepped past its range: the little finger's leap over a black key, its spread at
    the limit, is lifted by its flexions). At the hand's strikes, for a finger on or about
    to strike its key (ramped in over SMOOTH_NUDGE_S after REPAIR_STRIKE_S), only with its
    tip kept (SMOOTH_NUDGE_KEEP_TIP: the linearised tip moves at most SMOOTH_NUDGE_TIP_MM
    at the deepest moment and at the finger's strikes in the bump, as far as those rows can
    be met together; a step that moves it more than SMOOTH_NUDGE_TIP_DROP_MM there is
    dropped) — a held finger's DIP beside a black key as its key goes down; the wrist is
    left alone (it carries the other fingers). SMOOTH_NUDGE_ROUNDS rounds, each checking
    again."""
    from scipy.interpolate import make_interp_spline
    from scipy.ndimage import maximum_filter1d

    n = len(t)
    if n < 8 or SMOOTH_NUDGE_ROUNDS <= 0:
        return
    arm = traj.arm
    rate = 1.0 / (t[1] - t[0])
    pad = max(int(round(SMOOTH_NUDGE_S * rate)), 1)
    kern = _c2_kernel(pad)
    rows = np.arange(n)
    tol = SMOOTH_NUDGE_TOL_MM
    # no nudge at the hand's strikes, ramped in as slowly as the nudge itself
    near = _strike_distance(traj, t)
    gw = _minjerk(np.clip((near - REPAIR_STRIKE_S) / SMOOTH_NUDGE_S, 0.0, 1.0))
    guard = [None] * 5                 # per finger: a free finger's tip has no target

    for _ in range(SMOOTH_NUDGE_ROUNDS):
        # each finger's depth at the grid samples and at the midpoints after them
        low = np.zeros((n, 5), bool)
        dg = np.zeros((n, 5))
        for f in range(5):
            pts = points(P, f)
            low[:, f] = np.min(np.stack([p[:, 2] for p in pts]), axis=0) < BLACK_HEIGHT + 4.0
            r = np.flatnonzero(low[:, f])
            if len(r):
                dg[r, f] = rep.depths(P[r], f, r)
        dmid = np.zeros((n, 5))
        lw = low.any(axis=1)
        cand = np.flatnonzero(lw[:-1] | lw[1:])
        sp = None
        if len(cand):
            sp = make_interp_spline(t, out, k=3)
            dmid[cand] = rep.mid_depths(sp, ik, points, cand)
        changed = np.zeros(n, bool)
        for f in range(5):
            dd = np.maximum(dg[:, f], dmid[:, f])
            if not np.any(dd > tol):
                continue
            if guard[f] is None:
                guard[f] = np.maximum(gw * SMOOTH_NUDGE_HELD, 1.0 - traj.contact(f, t))
            ok = guard[f] > 0.5
            ins = (dd > tol) & ok
            # (a held finger at a strike: its tip kept where it is)
            kt = (dd > tol) & ~ok if SMOOTH_NUDGE_KEEP_TIP else np.zeros(n, bool)
            if not ins.any() and not kt.any():
                continue
            runs = []
            for msk, keep_tip in ((ins, False), (kt, True)):
                st = np.flatnonzero(np.diff(np.concatenate([[0], msk.astype(int)])) == 1)
                en = np.flatnonzero(np.diff(np.concatenate([msk.astype(int), [0]])) == -1)
                runs += [(a, b, keep_tip) for a, b in zip(st, en)]
            cols = np.flatnonzero(owner == f)
            nc = len(cols)
            for a, b, keep_tip in runs:
                m = np.zeros(n)
                m[a:min(b + 2, n)] = 1.0        # (a midpoint run: both its samples)
                bump = np.convolve(maximum_filter1d(m, 2 * pad + 1, mode="nearest"), kern,
                                   mode="same")
                if not keep_tip:
                    bump *= guard[f]
                # the bump's moments (grid samples and the midpoints between them) where it
                # lifts enough to matter, each linearised (finite differences)
                gi = np.flatnonzero(bump > SMOOTH_NUDGE_ROW_MIN)
                mi = gi[:-1][np.diff(gi) == 1]
                if not len(gi):
                    continue
                if sp is None:
                    sp = make_interp_spline(t, out, k=3)
                q0 = np.concatenate([qb[gi], rep.qbm[mi]])
                q0[:, ik] = np.clip(q0[:, ik] + np.concatenate([out[gi], sp(rep.tm[mi])]),
                                    arm.lo[ik], arm.hi[ik])
                own = np.concatenate([rep.own[f][gi], rep.own_m[f][mi]])
                rw = np.concatenate([bump[gi], 0.5 * (bump[mi] + bump[mi + 1])])
                R = len(q0)
                Q = np.repeat(q0[:, None, :], nc + 1, axis=1)
                Q[:, np.arange(1, nc + 1), ik[cols]] += SMOOTH_NUDGE_FD
                Q = Q.reshape(R * (nc + 1), -1)
                PQ = traj.kin.points(Q)
                dq = rep.face_depths(points(PQ, f),
                                     np.repeat(own, nc + 1, axis=0)).reshape(R, nc + 1)
                near_ = dq[:, 0] > -SMOOTH_NUDGE_NEAR_MM
                if not near_.any():
                    continue
                k = int(np.argmax(dq[:, 0]))
                tipj = None
                if keep_tip:            # the tip's Jacobians at the deepest moment and the strikes
                    tr_ = np.concatenate([t[gi], rep.tm[mi]])
                    sts = np.array([e.strike.time_s for e in traj.engagements.get(f, [])])
                    sel = np.zeros(R, bool)
                    sel[k] = True
                    if len(sts):
                        sel |= np.min(np.abs(tr_[:, None] - sts[None, :]), axis=1) < 0.75 / rate
                    pt = PQ[:, arm.tips[f]].reshape(R, nc + 1, 3)[sel]
                    tipj = (rw[sel, None, None] * (pt[:, 1:] - pt[:, :1]) / SMOOTH_NUDGE_FD
                            ).transpose(0, 2, 1).reshape(-1, nc)
                step = _nudge_step((dq[near_, 1:] - dq[near_, :1]) / SMOOTH_NUDGE_FD,
                                   dq[near_, 0], q0[k, ik[cols]], arm.lo[ik[cols]],
                                   arm.hi[ik[cols]], rw[near_], tipj)
                if step is None or (keep_tip and np.max(np.abs(matvec(
                        np.ascontiguousarray(tipj), step))) > SMOOTH_NUDGE_TIP_DROP_MM):
                    continue            # (the tip cannot be kept: left as it is)
                out[:, cols] += bump[:, None] * step[None, :]
                changed |= bump > 0
        if not changed.any():
            break
        r = rows[changed]
        P[r] = _smoothed_points(traj, qb, out, ik, r)


def _nudge_step(g: np.ndarray, depth, q: np.ndarray, lo: np.ndarray,
                hi: np.ndarray, w: np.ndarray | None = None,
                keep: np.ndarray | None = None) -> np.ndarray | None:
    """The nudge's joint step: the minimal-norm change that, linearised (depth gradient g,
    mm/rad, of the joints q), puts a point `depth` mm inside a key SMOOTH_NUDGE_MARGIN_MM
    out — at most SMOOTH_NUDGE_RAD a joint and never past a joint's range [lo, hi]; a
    joint at its limit (the motion is clamped there: a step along it does nothing) is
    left out and the others take the step. None: no joint can lift the point.
    With rows (g (R, k), depth (R,), w (R,): the moments of a bump, each getting w of the
    step), the smallest step that puts every row out (Hildreth's method, at most
    SMOOTH_NUDGE_ITERS sweeps): a lift computed at the deepest moment alone took the
    finger at the bump's other moments — a DIP just in front of a black key's face —
    into the key. `keep` (m, k): rows kept within ±SMOOTH_NUDGE_TIP_MM (the tip's)."""
    g = np.atleast_2d(np.asarray(g, float))
    d = np.atleast_1d(np.asarray(depth, float))
    w = np.ones(len(d)) if w is None else np.asarray(w, float)
    up, dn = hi - q, q - lo
    lim = np.any(((g < 0) & (up < 1e-6)) | ((g > 0) & (dn < 1e-6)), axis=0)
    A = w[:, None] * np.where(lim[None, :], 0.0, g)
    aa = np.einsum("ij,ij->i", A, A)
    keep_r = aa >= 1e-6 * w ** 2
    if not keep_r.any():
        return None
    A, aa, c = A[keep_r], aa[keep_r], -SMOOTH_NUDGE_MARGIN_MM - d[keep_r]
    if keep is not None:        # |keep s| <= SMOOTH_NUDGE_TIP_MM (the tip kept), both ways
        E = np.where(lim[None, :], 0.0, keep)
        ee = np.einsum("ij,ij->i", E, E)
        E, ee = E[ee > 1e-9], ee[ee > 1e-9]
        A = np.concatenate([A, E, -E])
        aa = np.concatenate([aa, ee, ee])
        c = np.concatenate([c, np.full(2 * len(E), SMOOTH_NUDGE_TIP_MM)])
    if len(c) == 1:
        if c[0] >= 0.0:            # already out
            return None
        s = c[0] * A[0] / aa[0]
    else:
        lam = np.zeros(len(c))
        s = np.zeros(A.shape[1])
        for _ in range(SMOOTH_NUDGE_ITERS):
            moved = 0.0
            for i in range(len(c)):
                nl = max(0.0, lam[i] + (dot(A[i], s) - c[i]) / aa[i])
                if nl != lam[i]:
                    s -= (nl - lam[i]) * A[i]
                    moved = max(moved, abs(nl - lam[i]) * np.sqrt(aa[i]))
                    lam[i] = nl
            if moved < 1e-4:
                break
        if not np.any(s):
            return None
    return np.clip(s, np.maximum(-SMOOTH_NUDGE_RAD, -dn), np.minimum(SMOOTH_NUDGE_RAD, up))


class _Repair:
    """The verify-and-repair state of `smooth_hand` on its grid t: per finger, where the
    IK's segment clearance is strengthened (log of the factor, `level`, raised by
    REPAIR_STEP wherever a point is still inside a key, up to REPAIR_MAX) and the factor
    the IK uses (`boost`: the level's running maximum over ±REPAIR_PAD_S, smoothed by a
    C2 kernel as wide, so it is at least the level everywhere and the IK's weights change
    smoothly in time)."""

    def __init__(self, traj: HandTrajectory, t: np.ndarray, ka: tuple):
        self.traj, self.t, self.ka = traj, t, ka
        n = len(t)
        rate = 1.0 / (t[1] - t[0]) if n > 1 else SMOOTH_RATE_HZ
        # the measure's own key: the one the finger is engaged in (strike to out of it)
        self.own = [np.ascontiguousarray(np.stack(
            [traj.engaged(f, t), np.full(n, -1)], axis=1).astype(np.int64)) for f in range(5)]
        self.level = np.zeros((n, 5))
        self.boost = np.ones((n, 5))
        self.pad = max(int(round(REPAIR_PAD_S * rate)), 1)
        self.lead = max(int(round(REPAIR_LEAD_S * rate)), 1)
        self.kern = _c2_kernel(self.pad)
        self.solve_rows = np.zeros(0, dtype=np.int64)
        self.keep = np.zeros(0, bool)
        self.wcap = np.full((n, 5), SMOOTH_CONTACT_W)
        # no boost at the hand's strikes (a tip must meet its target there, and the fingers
        # share the wrist)
        near = _strike_distance(traj, t)
        g = _minjerk(np.maximum(near - REPAIR_STRIKE_S, 0.0) / REPAIR_STRIKE_S)
        self.guard = np.repeat(g[:, None], 5, axis=1)
        self.h = t[1] - t[0] if n > 1 else 1.0 / SMOOTH_RATE_HZ
        self.tm = t[:-1] + 0.5 * self.h
        self.qbm = _clamp_base(traj, traj.base(self.tm), traj._hand_ik_setup()[0])
        self.own_m = [np.ascontiguousarray(np.stack(
            [traj.engaged(f, self.tm), np.full(n - 1, -1)], axis=1).astype(np.int64))
            for f in range(5)]

    def between(self, out, ik, P, points, moved, inside_at) -> np.ndarray:
        """(n, 5) the grid samples either side of a midpoint where the smoothed motion puts
        a finger point more than REPAIR_TOL_MM into a key (only midpoints next to a sample
        that `moved` and where a point is low enough to be in a key at either side) while
        at both samples it is out (`inside_at` False: a grid sample inside is the grid
        test's, which holds the smoother to the IK where the IK is clear)."""
        from scipy.interpolate import make_interp_spline

        n = len(self.t)
        flags = np.zeros((n, 5), bool)
        zmin = np.min(np.stack([np.min(np.stack([p[:, 2] for p in points(P, f)]), axis=0)
                                for f in range(5)]), axis=0)
        low = zmin < BLACK_HEIGHT + 4.0
        cand = np.flatnonzero((low[:-1] | low[1:]) & (moved[:-1] | moved[1:]))
        if not len(cand):
            return flags
        d = self.mid_depths(make_interp_spline(self.t, out, k=3), ik, points, cand)
        for f in range(5):
            b = cand[(d[:, f] > REPAIR_TOL_MM) & ~inside_at[cand, f] & ~inside_at[cand + 1, f]]
            flags[b, f] = True
            flags[b + 1, f] = True
        return flags

    def mid_depths(self, sp, ik, points, cand) -> np.ndarray:
        """(len(cand), 5) each finger's deepest point below the key tops at the midpoints
        `cand` (after those grid samples) of the smoothed motion `sp` (the spline of its
        deviations in the IK's columns `ik`), its engaged key there excluded."""
        arm = self.traj.arm
        qm = self.qbm[cand].copy()
        qm[:, ik] = np.clip(qm[:, ik] + sp(self.tm[cand]), arm.lo[ik], arm.hi[ik])
        Pm = self.traj.kin.points(qm)
        return np.stack([self._deepest(Pm, f, np.ascontiguousarray(self.own_m[f][cand]))
                         for f in range(5)], axis=1)

    def depths(self, P, f: int, rows=None) -> np.ndarray:
        """Deepest of finger f's segment points (joint positions P (n, J, 3), the grid
        samples `rows`) below the key top under each (keys at rest, black boxes grown by
        SEG_GROW_MM), its engaged key excluded."""
        own = self.own[f] if rows is None else np.ascontiguousarray(self.own[f][rows])
        return self._deepest(P, f, own)

    def face_depths(self, pts, own: np.ndarray) -> np.ndarray:
        """The depth the nudge lifts (`_nudge_out`): the deepest of the points `pts` as in
        `_deepest`, except that at a black key's (grown) box, below its top and not beside
        it, a point's depth is its signed distance to the box's nearest face (> 0 inside,
        < 0 in front of or beside it). The height under the point jumps (−20 to +1 mm) as
        a DIP enters a black key through its front face, which a finite-difference
        gradient does not see; the distance to the face is continuous there, and its
        gradient backs the point out through the face it came in by."""
        kx0, kx1, ky0, ktop, kblack, wmidi = self.ka
        own = np.asarray(own)
        best = None
        for p in pts:
            x, y, z = p[:, 0], p[:, 1], p[:, 2]
            w = np.floor((x - kx0[wmidi[0] - 21]) / 23.5).astype(np.int64)
            ok = (y >= 0.0) & (y <= 150.0) & (w >= 0) & (w < len(wmidi))
            m = wmidi[np.clip(w, 0, len(wmidi) - 1)]
            mine = (m == own[:, 0]) | (m == own[:, 1])
            d = np.where(ok & ~mine, ktop[m - 21] - z, -1e3)
            g = SEG_GROW_MM
            for sd in (-1, 1):
                kb = m + sd - 21
                bi = np.clip(kb, 0, len(kblack) - 1)
                on = ok & (kb >= 0) & (kb < len(kblack)) & kblack[bi] & \
                    (bi + 21 != own[:, 0]) & (bi + 21 != own[:, 1])
                face = np.minimum(np.minimum(ktop[bi] - z, y - (ky0[bi] - g)),
                                  np.minimum(x - (kx0[bi] - g), kx1[bi] + g - x))
                d = np.where(on, np.maximum(d, face), d)
            best = d if best is None else np.maximum(best, d)
        return best

    def _deepest(self, P, f: int, own: np.ndarray) -> np.ndarray:
        """The deepest of finger f's segment points (joint positions P) below the key top
        under each, keys `own` open (`finger_depths`)."""
        arm = self.traj.arm
        tip = int(arm.tips[f])
        dip = int(arm.parents[tip])
        return finger_depths(np.ascontiguousarray(P), tip, dip, int(arm.parents[dip]), own,
                             *self.ka)

    def boost_and_solve(self, fix: np.ndarray) -> np.ndarray:
        """Raise the level where `fix` (n, 5); set the trajectory's boost; returns the grid
        rows whose boost changed (to solve again), and sets `solve_rows` (those with the
        warm-start lead-in before each) and `keep` (which of them are the changed rows)."""
        from scipy.ndimage import maximum_filter1d

        n = len(self.t)
        changed = np.zeros(n, bool)
        for f in range(5):
            if not fix[:, f].any():
                continue
            hit = maximum_filter1d(fix[:, f].astype(float), 2 * self.pad + 1) > 0
            self.level[hit, f] = np.minimum(self.level[hit, f] + np.log(REPAIR_STEP),
                                            np.log(REPAIR_MAX))
            M = maximum_filter1d(self.level[:, f], 2 * self.pad + 1, mode="nearest")
            new = np.exp(np.convolve(M, self.kern, mode="same") * self.guard[:, f])
            changed |= np.abs(new - self.boost[:, f]) > 1e-6
            self.boost[:, f] = new
        self.traj.boost = (self.t, self.boost.copy())
        on = np.clip(np.log(self.boost) / np.log(REPAIR_STEP), 0.0, 1.0) * self.guard
        self.wcap = np.exp(np.log(SMOOTH_CONTACT_W) * (1 - on) + np.log(REPAIR_CONTACT_W) * on)
        sel = np.convolve(changed[::-1].astype(float), np.ones(self.lead + 1))[:n][::-1] > 0
        self.solve_rows = np.flatnonzero(sel)
        self.keep = changed[self.solve_rows]
        return np.flatnonzero(changed)


def arm_lifts(traj: HandTrajectory, frames: list[Keyframe], st: TrajectorySettings,
              samples: int = 24) -> np.ndarray:
    """The arm via-point of every knot interval: the smallest lift A (mm, at most
    arm_lift_max_mm) of the bump A·64 s³(1−s)³ that brings every free hand-carried fingertip
    (a finger not within 50 ms of its own keystrokes) to within finger_reach_mm of the key
    floor wherever the bump is at least 0.3: the hand, not the fingers alone, clears the
    keys where the fingers could not (a leap with the thumb tucked under)."""
    K = len(traj.T)
    s = (np.arange(samples) + 0.5) / samples
    bump = 64.0 * s ** 3 * (1 - s) ** 3
    use = bump >= 0.3
    t = (traj.T[:-1, None] + s[None, use] * np.diff(traj.T)[:, None]).ravel()
    qb = np.clip(traj.base(t), traj.arm.lo, traj.arm.hi)
    P = traj.kin.points(qb)
    busy = np.zeros((len(t), 5), bool)
    for kf in frames:
        for f, s_ in kf.strikes.items():
            busy[:, f] |= (t >= s_.time_s - 0.05) & (t <= s_.release_s + 0.05)
    ka = key_arrays()
    need = np.zeros(len(t))
    for f in range(5):
        tip = P[:, traj.arm.tips[f]]
        fl = np.array([key_floor(x, y, *ka, -1, -1) for x, y in tip[:, :2]])
        d = np.where(busy[:, f], 0.0, np.maximum(fl - tip[:, 2] - st.finger_reach_mm, 0.0))
        need = np.maximum(need, d)
    need = need.reshape(K - 1, -1) / bump[None, use]
    # a short interval lifts less (the bump's summed squared jerk grows as A² / T⁵)
    cap = st.arm_lift_max_mm * np.minimum(1.0, (np.diff(traj.T) / ARM_LIFT_T_S) ** 2.5)
    return np.minimum(need.max(axis=1), cap)


def clearance_lifts(traj: HandTrajectory, rate: float = 200.0, window_s: float = CLEAR_WINDOW_S,
                    t_end: float | None = None, fingers=range(5)) -> None:
    """The time-smoothed clearance lift of every finger (of `fingers`: a finger's lift
    depends only on its own plan and the base; set on `traj.lifts`).

    Along the planned path (sampled at `rate`), the deficit d(t) below the key floor; its
    running maximum M over ±w; M smoothed by a C2 cubic B-spline kernel of support ±w —
    which is ≥ d everywhere, since every value it averages is ≥ d(t) — and zero during the
    finger's holds (C2 ramps of LIFT_GUARD_S); stored as a C2 interpolating cubic spline.
    A fingertip is thus raised over the keys in time, not by the instantaneous floor under
    it, and a fast sideways hand meets no steps."""
    from scipy.interpolate import make_interp_spline
    from scipy.ndimage import maximum_filter1d

    t_end = t_end if t_end is not None else float(traj.T[-1]) + 1.0
    t = np.arange(float(traj.T[0]) - 1.0, t_end, 1.0 / rate)
    qb = np.clip(traj.base(t), traj.arm.lo, traj.arm.hi)
    P = traj.kin.points(qb)
    hw = max(int(round(window_s * rate)), 1)
    kern = _c2_kernel(hw)
    for f in fingers:
        b = np.ascontiguousarray(P[:, traj.arm.tips[f]])
        p = plan_targets(t, b, *traj.plans[f].arrays(), *key_arrays())
        d = plan_deficit(t, p, traj.plans[f].F, traj.plans[f].I, *key_arrays())
        if d.max() <= 0.0:
            traj.lifts[f] = None
            continue
        M = maximum_filter1d(d, size=2 * hw + 1, mode="nearest")
        E = np.convolve(M, kern, mode="same")
        mask = np.ones(len(t))
        for e in traj.engagements.get(f, []):
            a = e.strike.time_s
            z = max(e.strike.release_s, a + e.tau)
            # only the samples within the guard (elsewhere the factor is 1)
            i0 = np.searchsorted(t, a - LIFT_GUARD_S - 1e-6, "left")
            i1 = np.searchsorted(t, z + LIFT_GUARD_S + 1e-6, "right")
            dist = np.maximum(np.maximum(a - t[i0:i1], t[i0:i1] - z), 0.0)
            mask[i0:i1] = np.minimum(mask[i0:i1], _minjerk(dist / LIFT_GUARD_S))
        traj.lifts[f] = make_interp_spline(t, E * mask, k=3)


def _shorten_holds(traj: HandTrajectory, st: TrajectorySettings) -> set[int]:
    """Let go of every hold at which the tip cannot stay on its key (IK residual beyond
    tolerance) or from which the hand has moved on (the hand-carried tip more than
    hold_drift_mm away from the pinned one): the release moves to just before the first
    such moment. Returns the fingers whose releases changed."""
    spans = []
    for f, engs in traj.engagements.items():
        for e in engs:
            s = e.strike
            if s.release_s - s.time_s > e.tau + 0.01:
                spans.append(np.arange(s.time_s + e.tau, s.release_s, HOLD_CHECK_S))
    if not spans:
        return set()
    t = np.unique(np.concatenate(spans))
    P = traj.kin.points(np.clip(traj.base(t), traj.arm.lo, traj.arm.hi))
    # the drift needs no IK: a hold's samples from its first drifted one on cannot move its
    # release again, so the IK solves only the samples some hold still needs
    drift_bad, need = {}, np.zeros(len(t), bool)
    for f, engs in traj.engagements.items():
        b = P[:, traj.arm.tips[f]]
        # the pinned point each sample belongs to (the hold covering it)
        pin = np.full((len(t), 2), np.nan)
        for e in engs:
            sel = (t >= e.strike.time_s) & (t <= e.strike.release_s)
            pin[sel] = (e.x, e.y)
        drift_bad[f] = np.nan_to_num(np.hypot(b[:, 0] - pin[:, 0], b[:, 1] - pin[:, 1])) \
            > st.hold_drift_mm
        for e in engs:
            s = e.strike
            i0, i1 = np.searchsorted(t, [s.time_s + e.tau, s.release_s + 1e-9])
            if i1 > i0 and s.release_s - s.time_s > e.tau + 0.01:
                d = np.flatnonzero(drift_bad[f][i0:i1])
                need[i0:i0 + (d[0] + 1 if len(d) else i1 - i0)] = True
    rows = np.flatnonzero(need)
    res = {f: np.zeros(len(t)) for f in range(5)}
    if len(rows):
        _, r = traj.q(t[rows], with_residual=True)
        for f in range(5):
            res[f][rows] = r[f]
    changed = set()
    for f, engs in traj.engagements.items():
        bad = t[(need & (res[f] > st.hold_tol_mm)) | drift_bad[f]]
        if not len(bad):
            continue
        for i, e in enumerate(engs):
            s = e.strike
            b = bad[(bad >= s.time_s + e.tau) & (bad <= s.release_s)]
            if len(b):
                new = max(s.time_s + min(e.tau, 0.03) + 0.002, float(b[0]) - 0.03)
                if new < s.release_s - 1e-6:
                    s.release_s = new
                    changed.add(f)
    return changed


def linear_trajectory(traj: HandTrajectory, t: np.ndarray) -> np.ndarray:
    """The baseline: joint-space linear interpolation of the same keyframe poses."""
    return np.stack([np.interp(t, traj.T, traj.Q[:, i]) for i in range(traj.Q.shape[1])], axis=1)
