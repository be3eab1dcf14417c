"""The `bone_solver` stage: drive the hand–finger–arm bone model to play a fingered score
(SPEC §5, route B). Outputs the animation (`Motion`, written as BVH) and the virtual
markers (`Capture`, written as C3D)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from workbench.stages import Param, Problem, Progress, Stage, StageResult

from .anatomy import presets
from .evaluate import summary
from .pipeline import animate

_PRESETS = tuple(presets())


@dataclass
class BoneSolverParams:
    frame_rate: Annotated[float, Param("frames per second of the animation", "Hz", 24, 480, main=True)] = 120.0
    hand_size: Annotated[str, Param("hand-size preset (anatomy.toml)", choices=_PRESETS, main=True)] = "medium"
    loudness_scale: Annotated[float, Param("multiplies every MIDI velocity before the "
                                           "velocity → fingertip-speed map", "", 0.1, 4.0)] = 1.0
    tempo_bpm: Annotated[float, Param("tempo for a score without note times (0: the score's)",
                                      "BPM", 0, 400, main=True)] = 0.0
    multistart: Annotated[int, Param("random starts per approach search", "", 1, 32)] = 4
    iterations: Annotated[int, Param("local-search iterations per start", "", 1, 40)] = 6
    seed: Annotated[int, Param("random seed of the multi-start search", "", 0, 2 ** 31 - 1)] = 0


class BoneSolver(Stage):
    """Bone-model animation from the score and its fingering.

    Every keystroke is a keyframe: its finger is put on the key's strike point by L-BFGS-B
    (joint ranges as bounds) minimising change from the previous keyframe and the load
    (gravity torques, deviation from a relaxed posture). Between keyframes the arm follows
    C2 quintic blends; every fingertip follows a planned path (pinned on its key while it
    holds it, out of the key straight up, over the other keys, onto the next key at the
    speed its loudness asks for, through the 10 mm dip), with via-points found by random
    multi-start local search, and the wrist and fingers follow those paths by whole-hand
    inverse kinematics, whose free flight is then smoothed in time (no single-frame
    jumps). A chord as written is one keyframe even when performed spread over a few
    tens of ms. Both arms from the shoulder (torso fixed)."""

    name = "bone_solver"
    title = "Bone model: animate the fingered score"
    version = "7"
    inputs = ("score", "fingering")
    outputs = ("animation", "markers")
    Params = BoneSolverParams

    def run(self, inputs: dict, params: BoneSolverParams, progress: Progress) -> StageResult:
        score = inputs["score"]
        fingering = inputs["fingering"]
        anim = animate(score, fingering, rate=params.frame_rate, preset=params.hand_size,
                       loudness_scale=params.loudness_scale,
                       multistart=params.multistart, iterations=params.iterations,
                       seed=params.seed, tempo_bpm=params.tempo_bpm or None,
                       fingering_path=getattr(fingering, "source", None) or None,
                       progress=progress.sub(0.0, 0.9))
        progress(0.92, "measuring")
        rep = summary(anim)
        problems = [
            Problem(stage=self.name, kind="unreachable", message=s.unreachable,
                    time_s=s.time_s - anim.time_offset_s, event=s.event, severity="error",
                    marker=f"{'R' if s.hand == 0 else 'L'}_finger{s.finger}")
            for s in anim.unreachable]
        report = {
            "keystrokes": rep["keystrokes"],
            "joint_limit_violations": rep["joint_limit_violations"],
            "solve_s": anim.solve_s,
            # kernels compiled or loaded from numba's cache before the solve (not in solve_s)
            "compile_s": anim.compile_s,
            "music_s": float(anim.times[-1]),
            # how the two hands ran (processes, threads or one after the other) and each
            # hand's CPU seconds: what a solve time is made of
            "parallel": anim.parallel,
            "hand_cpu_s": {("right" if h == 0 else "left"): v for h, v in anim.hand_cpu_s.items()},
            "error_max_mm": rep["error_max_mm"],
            "error_median_mm": rep["error_median_mm"],
            "speed_within_15pct": rep["speed_within_15pct"],
            "penetration": rep["penetration"],
            "joint_limit_held_at_limit_samples": rep["joint_limit_held_at_limit_samples"],
            "load": rep["load"],
            "motion": rep["motion"],
            "unreachable": [{"time_s": s.time_s - anim.time_offset_s, "midi": s.midi,
                             "finger": s.finger, "hand": "right" if s.hand == 0 else "left",
                             "why": s.unreachable} for s in anim.unreachable],
            "frames": int(anim.motion.n_frames), "frame_rate": anim.rate,
            "time_offset_s": anim.time_offset_s, "units": "mm", "hand_size": params.hand_size,
        }
        progress(1.0, "done")
        return StageResult(outputs={"animation": anim.motion, "markers": anim.markers},
                           report=report, problems=problems)
