"""Workspaces (as in Blender): one window arrangement per job, its main view dominant.

* *Labelling* — the 3D trajectories large, the gap strip, the marker list and the
  Problems list: diagnosing and repairing the labeller's output.
* *Onsets* — the spectrogram large (with the selected onset's weight curve), the onset
  stage's parameters (the noise slider first) and the onset table: tuning the onset DP.
* *Motion* — the bone-model playback large, the score with fingers and the keystroke
  lane above it: visually validating the motion.
* *Overview* — every view at once (the workbench's first layout).

A workspace is plain data here (which views show, how the centre's height is shared,
which docks are open, which side tab is current, which stage's panel opens); the window
applies it (`MainWindow.set_workspace`) and remembers each workspace's layout once the
user has changed it. No Qt in this module, so tests and the snapshot command can reason
about workspaces without a window.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Workspace:
    """One arrangement of the window.

    `views`: the centre views shown, top to bottom, each with its share of the centre's
    height (the 3D views "trajectories" and "playback" share one row side by side when
    both show). `main`: the view that must dominate. `left`/`right`: whether the left
    dock (session and pipeline) and the right dock (side tabs) show; `tab`: the right
    dock's current tab; `stage_output`: the artefact whose producing stage's parameter
    panel opens; `gaps`: whether the transport shows the gap strip; `lane_only`: the
    spectrogram view reduced to its keystroke lane; `dock_px`: the docks' widths.
    """

    name: str
    title: str
    key: str
    main: str
    views: tuple[tuple[str, int], ...]
    left: bool = False
    right: bool = True
    tab: str = "problems"
    stage_output: str | None = None
    gaps: bool = True
    lane_only: bool = False
    dock_px: tuple[int, int] = (300, 330)
    tip: str = field(default="", compare=False)


WORKSPACES: tuple[Workspace, ...] = (
    Workspace("labelling", "Labelling", "Ctrl+1", "trajectories", (("trajectories", 1),),
              left=False, right=True, tab="problems", stage_output="labelled", gaps=True,
              dock_px=(300, 380),
              tip="3D trajectories large, the gap strip, the marker list and the problems"),
    Workspace("onsets", "Onsets", "Ctrl+2", "spectrogram", (("spectrogram", 1),),
              left=True, right=True, tab="onsets", stage_output="onsets", gaps=False,
              dock_px=(300, 280),
              tip="the spectrogram large, the weight curve, the onset table and the noise slider"),
    Workspace("motion", "Motion", "Ctrl+3", "playback",
              (("lane", 15), ("score", 21), ("playback", 64)),
              left=False, right=False, gaps=False, lane_only=True, stage_output="animation",
              tip="the playback close-up large, the score with fingers and the keystroke lane"),
    Workspace("overview", "Overview", "Ctrl+4", "spectrogram",
              (("spectrogram", 38), ("score", 20), ("trajectories", 42), ("playback", 42)),
              left=True, right=True, tab="problems", gaps=True, dock_px=(330, 330),
              tip="every view at once"),
)

NAMES = tuple(w.name for w in WORKSPACES)


def workspace(name: str) -> Workspace:
    """The workspace called `name` (case-insensitive); ValueError naming the choices."""
    for w in WORKSPACES:
        if w.name == str(name).strip().lower():
            return w
    raise ValueError(f"unknown workspace {name!r} (choose {', '.join(NAMES)})")


def centre_rows(ws: Workspace) -> list[tuple[str, int]]:
    """The centre's rows top to bottom: 'spectrogram' (also in lane-only form), 'score'
    and '3d' (trajectories and/or playback side by side), each with its height share."""
    rows: list[tuple[str, int]] = []
    three_d = 0
    for v, share in ws.views:
        if v in ("trajectories", "playback"):
            three_d = max(three_d, share)
        else:
            rows.append(("spectrogram" if v == "lane" else v, share))
    if three_d:
        rows.append(("3d", three_d))
    return rows


def shows(ws: Workspace, view: str) -> bool:
    """Whether the workspace shows `view` (the keystroke lane counts as the spectrogram view)."""
    names = {("spectrogram" if v == "lane" else v) for v, _ in ws.views}
    return view in names


def view_share(view_w: int, view_h: int, win_w: int, win_h: int) -> float:
    """The share of the window's area a view takes."""
    return (max(view_w, 0) * max(view_h, 0)) / float(max(win_w * win_h, 1))
