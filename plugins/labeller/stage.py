"""The `labeller` stage: label and repair an optical capture with a marker-set model.

Inputs: `markerset` and one of `raw_capture` (unlabelled slots) or `system_capture`
(labelled by the optical system; its names are hints at most) — the raw capture is used
when both are present. Output: `labelled`, a capture with the model's marker names,
inserted points flagged (residual 0) and listed in the report, NaN where the model
cannot support a position.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from workbench.errors import InputError
from workbench.stages import Param, Progress, Stage, StageResult

from .fill import FillParams
from .pipeline import LabelParams, label_capture
from .track import TrackParams


@dataclass
class LabellerParams:
    gate_mm: Annotated[float, Param("admissible radius around a tracked marker's prediction",
                                    unit="mm", min=1.0, max=100.0, main=True)] = 10.0
    grow_mm_per_frame: Annotated[float, Param("growth of the radius while a marker is missing",
                                              unit="mm/frame", min=0.0, max=10.0)] = 0.6
    reacquire_mm: Annotated[float, Param("largest radius for a marker coming back after a long gap",
                                         unit="mm", min=5.0, max=500.0)] = 60.0
    link_tolerance_scale: Annotated[float, Param("hard link gate for returning markers, in link tolerances",
                                                 min=0.5, max=10.0)] = 1.6
    link_weight: Annotated[float, Param("weight of link consistency in the assignment cost",
                                        min=0.0, max=10.0)] = 1.0
    hint_bonus: Annotated[float, Param("cost bonus when a system label agrees (system captures)",
                                       min=0.0, max=5.0)] = 0.5
    max_fill_gap: Annotated[int, Param("longest interior gap filled by link-constrained interpolation",
                                       unit="frames", min=0, max=100000, main=True)] = 240
    max_spline_gap: Annotated[int, Param("longest gap filled by a plain spline when no anchor is seen",
                                         unit="frames", min=0, max=10000)] = 24
    repair_swaps: Annotated[bool, Param("detect and repair swaps by link violations", main=True)] = True

    def to_label_params(self) -> LabelParams:
        return LabelParams(
            track=TrackParams(gate_mm=self.gate_mm, grow_mm_per_frame=self.grow_mm_per_frame,
                              reacquire_mm=self.reacquire_mm, link_weight=self.link_weight,
                              link_gate=self.link_tolerance_scale, hint_bonus=self.hint_bonus),
            fill=FillParams(max_gap=self.max_fill_gap, max_spline_gap=self.max_spline_gap),
            repair=self.repair_swaps)


class Labeller(Stage):
    """Label and repair an optical capture (SPEC §1).

    Initial identification by rigid registration of the model's clusters and growth
    along its links; then frame by frame: prediction from each marker's motion (or its
    cluster and links when missing), gating, one global assignment per frame with link
    consistency, ghost rejection and re-acquisition; a backward pass; whole segments
    relabelled where links and each marker's place in its hand's frame say they carry
    the wrong label; swap repair by link violations; gap filling from clusters, links
    and splines, every filled point flagged.
    """

    name = "labeller"
    title = "Label and repair an optical capture with the marker-set model"
    version = "4"  # 4: chain fill, learned models without key links
    inputs = ("markerset",)
    optional_inputs = ("raw_capture", "system_capture")
    outputs = ("labelled",)
    Params = LabellerParams

    def run(self, inputs, params, progress: Progress) -> StageResult:
        ms = inputs["markerset"]
        cap = inputs.get("raw_capture")
        if cap is None:
            cap = inputs.get("system_capture")
        if cap is None:
            raise InputError(None, "the labeller needs a raw_capture or a system_capture input")
        progress(0.0, "identifying")
        out = label_capture(cap, ms, params.to_label_params(), progress)
        progress(1.0, "done")
        return StageResult(outputs={"labelled": out.capture}, report=out.report, problems=out.problems)
