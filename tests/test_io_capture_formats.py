"""Captures from other systems' files: a TRC, a Qualisys TSV and a Qualisys-style C3D
(gaps written as 0,0,0 with a residual ≥ 0) read back equal to the same capture, and
broken files give one clean InputError."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.errors import InputError
from workbench.io import read_capture, read_qualisys_tsv, read_trc, write_trc
from workbench.model import Capture


def _capture(frames=60, names=("LASI", "RASI", "LKNE", "RKNE"), seed=3) -> Capture:
    rng = np.random.default_rng(seed)
    pos = rng.normal(0, 2, (frames, len(names), 3)).cumsum(axis=0) + np.array([100.0, -250.0, 900.0])
    pos[5:12, 1] = np.nan
    pos[0, 3] = np.nan
    pos[-4:, 0] = np.nan
    return Capture(pos, list(names), 200.0, first_frame=9)


def _same(back: Capture, cap: Capture, tol: float) -> None:
    assert back.names == cap.names
    assert back.rate == cap.rate
    assert back.positions.shape == cap.positions.shape
    np.testing.assert_array_equal(back.present, cap.present)
    ok = cap.present
    assert np.abs(back.positions[ok] - cap.positions[ok]).max() <= tol


def test_trc_reads_back_equal(tmp_path):
    cap = _capture()
    path = write_trc(tmp_path / "take.trc", cap)
    back = read_capture(path)
    _same(back, cap, 1e-5)
    assert back.first_frame == cap.first_frame


def test_trc_in_metres_with_nan_and_short_rows(tmp_path):
    pos = np.random.default_rng(1).normal(0, 50, (4, 2, 3)) + 500.0
    cap = Capture(pos, ["A", "B"], 100.0)
    lines = ["PathFileType\t4\t(X/Y/Z)\tx.trc",
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             "100\t100\t4\t2\tm\t100\t1\t4", "Frame#\tTime\tA\t\t\tB\t\t", "\t\tX1\tY1\tZ1\tX2\tY2\tZ2", ""]
    for f in range(4):
        a, b = cap.positions[f] / 1000.0
        bs = "\t".join(f"{v:.9f}" for v in b) if f != 2 else "NaN\tNaN\tNaN"
        row = f"{f + 1}\t{f / 100:.3f}\t" + "\t".join(f"{v:.9f}" for v in a) + ("\t" + bs if f != 3 else "")
        lines.append(row)
    (tmp_path / "m.trc").write_text("\n".join(lines) + "\n")
    back = read_trc(tmp_path / "m.trc")
    assert back.names == ["A", "B"] and back.rate == 100.0
    assert not back.present[2, 1] and not back.present[3, 1] and back.present[3, 0]
    np.testing.assert_allclose(back.positions[0], cap.positions[0], atol=1e-5)


def _tsv(cap: Capture, header_row: bool) -> str:
    F, M, _ = cap.positions.shape
    head = [f"NO_OF_FRAMES\t{F}", "NO_OF_CAMERAS\t8", f"NO_OF_MARKERS\t{M}", f"FREQUENCY\t{cap.rate:g}",
            "NO_OF_ANALOG\t0", "ANALOG_FREQUENCY\t0", "DESCRIPTION\t--", "TIME_STAMP\t2024-01-01, 10:00:00",
            "DATA_INCLUDED\t3D", "MARKER_NAMES\t" + "\t".join(cap.names)]
    if header_row:
        head.append("TRAJECTORY_TYPES\t" + "\t".join(["Measured"] * M))
        head.append("Frame\tTime\t" + "\t".join(f"{n} {ax}" for n in cap.names for ax in "XYZ"))
    rows = []
    for f in range(F):
        p = np.nan_to_num(cap.positions[f], nan=0.0)     # QTM writes a gap as 0 0 0
        cells = "\t".join(f"{v:.3f}" for v in p.ravel())
        rows.append(f"{f + 1 + cap.first_frame}\t{(f + cap.first_frame) / cap.rate:.5f}\t{cells}" if header_row
                    else cells)
    return "\n".join(head + rows) + "\n"


@pytest.mark.parametrize("header_row", [True, False])
def test_qualisys_tsv_reads_back_equal(tmp_path, header_row):
    cap = _capture()
    (tmp_path / "take.tsv").write_text(_tsv(cap, header_row))
    back = read_capture(tmp_path / "take.tsv")
    _same(back, cap, 5e-4 + 1e-9)
    if header_row:
        assert back.first_frame == cap.first_frame


def test_qualisys_style_c3d_zero_gaps_read_as_gaps(tmp_path):
    """Qualisys writes a gap as (0,0,0) with a residual ≥ 0, not as a negative residual."""
    import ezc3d

    cap = _capture()
    F, M, _ = cap.positions.shape
    c = ezc3d.c3d()
    pts = np.ones((4, M, F))
    pts[:3] = np.transpose(np.nan_to_num(cap.positions, nan=0.0), (2, 1, 0))
    c["parameters"]["POINT"]["RATE"]["value"] = [cap.rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = list(cap.names)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c["data"]["points"] = pts
    c["data"]["meta_points"] = {"residuals": np.zeros((1, M, F)), "camera_masks": np.zeros((7, M, F), bool)}
    c.write(str(tmp_path / "qtm.c3d"))
    back = read_capture(tmp_path / "qtm.c3d")
    _same(back, cap, 1e-3)


@pytest.mark.parametrize("name,text,problem", [
    ("a.trc", "", "empty"),
    ("b.trc", "hello\nworld\n", "not a TRC"),
    ("c.trc", "PathFileType\t4\nDataRate\tNumMarkers\nabc\t2\nFrame#\tTime\tA\t\t\tB\n\n\n1\t0\t1\t2\t3\t4\t5\t6\n",
     "DataRate"),
    ("d.tsv", "NO_OF_FRAMES\t1\n", "not a Qualisys"),
    ("e.tsv", "FREQUENCY\t100\nMARKER_NAMES\tA\n1\tx\t3\n", "not a number"),
])
def test_bad_files_name_the_file_and_problem(tmp_path, name, text, problem):
    (tmp_path / name).write_text(text)
    with pytest.raises(InputError) as exc:
        read_capture(tmp_path / name)
    assert name in str(exc.value) and problem in str(exc.value)
    with pytest.raises(InputError, match="no such file"):
        read_capture(tmp_path / ("missing" + name))
