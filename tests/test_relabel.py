"""Unlabelled points and picking one up (workbench.relabel) and the assign_points edit."""

from __future__ import annotations

import numpy as np

from workbench.edits import apply_edits
from workbench.model import Capture
from workbench.relabel import assign_points_edit, trace_point, unlabelled_points


def _pair(n: int = 200) -> tuple[Capture, Capture]:
    """A source capture of three moving points and the labelled capture that holds two
    of them; the third ('C') is unlabelled over frames 50..149."""
    t = np.arange(n) / 100.0
    a = np.column_stack([100 * t, np.zeros(n), np.zeros(n)])
    b = np.column_stack([100 * t, 40 + np.zeros(n), np.zeros(n)])
    c = np.column_stack([100 * t, 20 + 5 * np.sin(3 * t), 30 + np.zeros(n)])
    src = Capture(np.stack([b, c, a], axis=1), ["*0", "*1", "*2"], 100.0)
    lab_pos = np.stack([a, b, c], axis=1).copy()
    lab_pos[50:150, 2] = np.nan
    lab = Capture(lab_pos, ["A", "B", "C"], 100.0)
    return src, lab


def test_unlabelled_points_are_the_ones_no_marker_holds():
    src, lab = _pair()
    assert len(unlabelled_points(src, lab, 10)) == 0
    u = unlabelled_points(src, lab, 80)
    assert u.shape == (1, 3) and np.allclose(u[0], src.positions[80, 1])
    lab.filled[80, 0] = True  # a filled point does not hold a measured one
    assert len(unlabelled_points(src, lab, 80)) == 2


def test_trace_follows_the_point_through_its_run_only():
    src, lab = _pair()
    frames, pos = trace_point(src, lab, 100, src.positions[100, 1] + [2.0, 1.0, 0.0], 0, 199)
    assert frames[0] == 50 and frames[-1] == 149 and len(frames) == 100  # the unlabelled run
    assert np.allclose(pos, src.positions[50:150, 1])
    frames, _ = trace_point(src, lab, 100, src.positions[100, 1], 90, 120)
    assert frames[0] == 90 and frames[-1] == 120  # the range bounds it
    src.positions[120, 1] = np.nan  # a gap in the point stops the trace
    frames, _ = trace_point(src, lab, 100, src.positions[100, 1], 0, 199)
    assert frames[-1] == 119


def test_trace_stops_where_two_points_are_equally_near():
    src, lab = _pair()
    pos = np.concatenate([src.positions, src.positions[:, 1:2] + [1.0, 0.0, 0.0]], axis=1)
    pos[:130, 3] = np.nan  # a ghost appears beside the point at frame 130
    src2 = Capture(pos, ["*0", "*1", "*2", "*3"], 100.0)
    frames, _ = trace_point(src2, lab, 100, src.positions[100, 1], 0, 199)
    assert frames[0] == 50 and frames[-1] == 129


def test_assign_points_edit_replays_on_the_labelled_capture():
    src, lab = _pair()
    frames, pos = trace_point(src, lab, 100, src.positions[100, 1], 0, 199)
    e = assign_points_edit("C", src, lab, frames, pos)
    out = apply_edits("labelled", lab, [e])
    assert np.allclose(out.positions[50:150, 2], src.positions[50:150, 1])
    assert not out.filled[50:150, 2].any()
    assert np.isnan(lab.positions[50:150, 2]).all()  # the artefact itself is untouched
    # a source that starts later than the labelled capture: rows shift
    late = Capture(src.positions[20:], src.names, 100.0, first_frame=20)
    f2, p2 = trace_point(late, lab, 80, late.positions[80, 1], 0, late.n_frames - 1)
    e2 = assign_points_edit("C", late, lab, f2, p2)
    assert e2["frames"][0] == 50 and e2["frames"][-1] == 149
