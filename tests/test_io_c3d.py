"""C3D: round-trips keep every value, other tools' files read the c3d.org way, and broken
files give a clean InputError (never a crash, a hang or silently lost frames)."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.errors import InputError
from workbench.io import read_c3d, write_c3d
from workbench.io.c3d import residual_unit
from workbench.model import Capture

import c3d as c3dlib  # the `c3d` package: an independent, c3d.org-faithful reader/writer (test extra)


def _capture(frames=90, names=("R_INDEX_NAIL", "R_INDEX_DIP", "*0", "*1", "KEY_60"), seed=0):
    rng = np.random.default_rng(seed)
    m = len(names)
    pos = rng.normal(0, 1, (frames, m, 3)).cumsum(axis=0) + np.array([600.0, 80.0, 40.0])
    pos[10:17, 1] = np.nan            # a gap
    pos[40:, 3] = np.nan              # a raw slot that goes away
    pos[0, 4] = np.nan                # a single missing frame
    filled = np.zeros((frames, m), bool)
    filled[20:26, 0] = True           # points the labeller inserted
    resid = np.where(np.isnan(pos).any(axis=2), np.nan, rng.uniform(0.2, 3.0, (frames, m)))
    resid[filled] = 0.0
    return Capture(pos, list(names), 240.0, filled=filled, residuals=resid, first_frame=37)


def test_round_trip_keeps_every_value(tmp_path):
    cap = _capture()
    path = write_c3d(tmp_path / "take.c3d", cap)
    back = read_c3d(path)
    assert back.names == cap.names
    assert back.rate == cap.rate and back.first_frame == 37
    assert back.positions.shape == cap.positions.shape
    np.testing.assert_array_equal(np.isnan(back.positions), np.isnan(cap.positions))
    ok = ~np.isnan(cap.positions)
    np.testing.assert_array_equal(back.positions[ok], cap.positions[ok].astype(np.float32))
    np.testing.assert_array_equal(back.filled, cap.filled)
    # measured residuals come back to the file's residual resolution |POINT:SCALE|
    unit = residual_unit(cap)
    meas = cap.present & ~cap.filled
    assert np.all(np.abs(back.residuals[meas] - cap.residuals[meas]) <= unit / 2 + 1e-9)
    assert np.all(back.residuals[meas] > 0)
    assert np.all(back.residuals[cap.filled] == 0)
    assert np.isnan(back.residuals[~cap.present]).all()
    np.testing.assert_array_equal(back.times, cap.times)


def test_measured_point_with_tiny_residual_is_not_read_as_filled(tmp_path):
    cap = _capture()
    cap.residuals[cap.present & ~cap.filled] = 0.001  # far below one residual unit
    back = read_c3d(write_c3d(tmp_path / "t.c3d", cap))
    np.testing.assert_array_equal(back.filled, cap.filled)


def test_many_markers_use_labels2(tmp_path):
    names = [f"*{i}" for i in range(300)]
    names[280] = "R_THUMB_CMC"
    pos = np.random.default_rng(1).uniform(0, 900, (4, 300, 3))
    back = read_c3d(write_c3d(tmp_path / "raw.c3d", Capture(pos, names, 100.0)))
    assert back.names == names and back.is_raw is False


def test_uppercase_suffix_and_no_temp_files_left(tmp_path):
    write_c3d(tmp_path / "TAKE.C3D", _capture(frames=5))
    assert read_c3d(tmp_path / "TAKE.C3D").n_frames == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["TAKE.C3D"]


def test_our_file_reads_the_c3d_org_way_in_another_library(tmp_path):
    """What ezc3d writes for a gap is 0,0,0 with word 4 = -1; our residual byte is the
    low byte and 0 for filled points, so the `c3d` package sees what we mean."""
    cap = _capture()
    path = write_c3d(tmp_path / "take.c3d", cap)
    with open(path, "rb") as fh:
        reader = c3dlib.Reader(fh)
        frames = [pts.copy() for _, pts, _ in reader.read_frames()]
        assert [lbl.strip() for lbl in reader.point_labels] == cap.names
    pts = np.stack(frames)  # frames × markers × 5 (x, y, z, residual, cameras)
    gap = ~cap.present
    assert np.all(pts[gap][:, 3] == -1) and np.all(pts[gap][:, :3] == 0)
    assert np.all(pts[cap.filled][:, 3] == 0)
    meas = cap.present & ~cap.filled
    assert np.all(np.abs(pts[meas][:, 3] - cap.residuals[meas]) <= residual_unit(cap) / 2 + 1e-6)
    np.testing.assert_allclose(pts[cap.present][:, :3], cap.positions[cap.present], atol=1e-3)


@pytest.mark.parametrize("point_scale", [-0.1, 0.1])  # float and integer storage
def test_file_written_by_another_tool(tmp_path, point_scale):
    """A c3d.org-conformant file (the `c3d` package, as Vicon/Qualisys write them):
    residual < 0 = invalid point (NaN), 0 = filled, > 0 = camera residual."""
    rng = np.random.default_rng(3)
    w = c3dlib.Writer(point_rate=120.0, point_scale=point_scale)
    w.set_point_labels(["A", "B", "C"])
    expected_res = []
    coords = []
    for f in range(12):
        pts = np.zeros((3, 5), dtype=np.float32)
        pts[:, :3] = rng.uniform(100, 900, (3, 3)).round(1)
        res = [1.3, 0.0, -1.0] if f % 2 else [0.5, 2.0, 0.7]
        pts[:, 3] = res
        pts[:, 4] = 0x1E  # cameras 2..5 saw it
        expected_res.append(res)
        coords.append(pts[:, :3].copy())
        w.add_frames([(pts, np.zeros((0, 0), dtype=np.float32))])
    path = tmp_path / "vicon_like.c3d"
    with open(path, "wb") as fh:
        w.write(fh)
    cap = read_c3d(path)
    res = np.array(expected_res)
    coords = np.array(coords)
    assert cap.names == ["A", "B", "C"] and cap.rate == 120.0
    invalid = res < 0
    assert np.isnan(cap.positions[invalid]).all()
    # integer storage: the writer truncates to one POINT:SCALE unit
    np.testing.assert_allclose(cap.positions[~invalid], coords[~invalid], atol=abs(point_scale) + 1e-4)
    np.testing.assert_array_equal(cap.filled, res == 0)
    np.testing.assert_allclose(cap.residuals[res > 0], res[res > 0], atol=0.051)


def test_file_written_by_plain_ezc3d_keeps_ezc3ds_reading(tmp_path):
    import ezc3d

    c = ezc3d.c3d()
    pts = np.ones((4, 2, 3))
    pts[:3] = 100.0
    c["parameters"]["POINT"]["RATE"]["value"] = [50.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ["a", "b"]
    c["data"]["points"] = pts
    c["data"]["meta_points"] = {"residuals": np.array([[[2.0, 0.0, 3.0], [-1.0, 1.0, 1.0]]]),
                                "camera_masks": np.zeros((7, 2, 3), dtype=bool)}
    c.write(str(tmp_path / "e.c3d"))
    cap = read_c3d(tmp_path / "e.c3d")
    np.testing.assert_array_equal(cap.filled, [[False, False], [True, False], [False, False]])
    assert np.isnan(cap.positions[0, 1]).all() and cap.residuals[2, 0] == 3.0


# ------------------------------------------------------------------- bad input
def _valid_bytes(tmp_path) -> bytes:
    return write_c3d(tmp_path / "valid.c3d", _capture(frames=40)).read_bytes()


def _rejects(path: Path, match: str | None = None) -> str:
    with pytest.raises(InputError, match=match) as err:
        read_c3d(path)
    assert str(path) in str(err.value)
    return str(err.value)


def test_random_bytes_empty_and_missing(tmp_path):
    rng = np.random.default_rng(5)
    for n in (1, 300, 512, 4096):
        p = tmp_path / f"rand{n}.c3d"
        p.write_bytes(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        _rejects(p)
    (tmp_path / "empty.c3d").write_bytes(b"")
    _rejects(tmp_path / "empty.c3d", "empty")
    _rejects(tmp_path / "nope.c3d", "no such file")


def test_truncated_files_never_read_short(tmp_path):
    good = _valid_bytes(tmp_path)
    data_start = 512 * (struct.unpack_from("<H", good, 16)[0] - 1)
    for n in list(range(0, data_start, 97)) + list(range(data_start, len(good) - 512, 211)):
        p = tmp_path / "cut.c3d"
        p.write_bytes(good[:n])
        msg = _rejects(p)
        if n > data_start:
            assert "truncated" in msg


def _param_records(b: bytes):
    """(start, name, body) of each parameter record of a little-endian C3D (for the
    corruption tests: aim at the fields ezc3d chokes on)."""
    pos = 512 * (b[0] - 1) + 4
    out = []
    while True:
        n = abs(struct.unpack_from("b", b, pos)[0])
        gid = struct.unpack_from("b", b, pos + 1)[0]
        if n == 0:
            return out
        (off,) = struct.unpack_from("<h", b, pos + 2 + n)
        out.append((pos, b[pos + 2:pos + 2 + n].decode(), gid, pos + 4 + n))
        if off == 0:
            return out
        pos = pos + 2 + n + off


def test_rate_not_positive(tmp_path):
    """(ezc3d itself aborts the process when asked to write rate 0, so the rate is
    patched into a valid file: POINT:RATE and the header's rate words.)"""
    good = _valid_bytes(tmp_path)
    start, body = next((s, b) for s, n, g, b in _param_records(good) if n == "RATE" and g == 1)
    for rate in (0.0, -100.0, float("nan")):
        x = bytearray(good)
        struct.pack_into("<f", x, body + 2 + 0, rate)  # type, ndims (0), then the float
        struct.pack_into("<f", x, 20, rate)
        (tmp_path / "r.c3d").write_bytes(bytes(x))
        _rejects(tmp_path / "r.c3d", "rate")


def test_corrupt_parameter_records_are_rejected_without_crash_or_hang(tmp_path):
    """Each of these made ezc3d 1.7 crash (segfault), hang or misread in our fuzzing
    (benchmarks/io_c3d_fuzz.py); all must end in one InputError, in a child process so
    a crash would show as a failure rather than kill the test run."""
    good = _valid_bytes(tmp_path)
    recs = {name: (start, body) for start, name, gid, body in _param_records(good) if gid == 1}  # POINT
    point_labels = next((s, b) for s, n, g, b in _param_records(good) if n == "LABELS" and g == 1)
    cases = {}
    x = bytearray(good)
    x[point_labels[1] + 1] = 129            # 129 dimensions
    cases["ndims"] = x
    x = bytearray(good)
    x[point_labels[0] + 1] = 79             # parameter of an undeclared group
    cases["orphan"] = x
    x = bytearray(good)
    x[point_labels[0] + 1] = 0xC3           # parameter turned into a group with a long description
    cases["group"] = x
    used_start, used_body = recs["USED"]
    x = bytearray(good)
    x[used_body + 2 + 2] = 44               # description longer than the record
    cases["desc"] = x
    x = bytearray(good)
    x[used_body + 2] = 179                  # POINT:USED disagrees with the header
    cases["used"] = x
    x = bytearray(good)
    struct.pack_into("<H", x, 300, 101)     # 101 time events in the header
    cases["events"] = x
    x = bytearray(good)
    x[point_labels[0] + 3] = 0x07           # a control character in a name
    cases["name"] = x
    files = []
    for k, v in cases.items():
        p = tmp_path / f"{k}.c3d"
        p.write_bytes(bytes(v))
        files.append(str(p))
    code = ("import sys\nfrom workbench.io import read_c3d\nfrom workbench.errors import InputError\n"
            "for f in sys.argv[1:]:\n"
            "    try:\n        read_c3d(f); print('READ', f)\n"
            "    except InputError as e: print('INPUT_ERROR', f)\n")
    p = subprocess.run([sys.executable, "-c", code, *files], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines == [f"INPUT_ERROR {f}" for f in files]
    assert p.stderr == ""


def test_corrupt_file_makes_no_noise_on_stdout_or_stderr(tmp_path):
    good = _valid_bytes(tmp_path)
    (tmp_path / "a.c3d").write_bytes(good[:700])
    (tmp_path / "b.c3d").write_bytes(os.urandom(2000))
    (tmp_path / "c.c3d").write_bytes(good[:512] + b"\x00" * 1024)
    code = ("import sys\nfrom workbench.io import read_c3d\n"
            "for f in sys.argv[1:]:\n"
            "    try: read_c3d(f)\n    except Exception: pass\n")
    files = [str(tmp_path / n) for n in ("a.c3d", "b.c3d", "c.c3d")]
    p = subprocess.run([sys.executable, "-c", code, *files], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout == "" and p.stderr == ""
