"""A batch summary CSV reads back as written (what the app's File → Open batch summary
shows), and a file that is not one is a one-line InputError naming it."""

from __future__ import annotations

import pytest

from workbench.batch.summary import read_csv, write_csv
from workbench.errors import InputError


def test_summary_round_trips_with_paths_resolved(tmp_path):
    rows = [{"session": "a", "status": "done", "stages_run": "labeller sync", "stages_served": "",
             "time_s": 3.25, "problems": 2, "error": "", "path": "takes/a", "labelled_pct": 99.9},
            {"session": "b", "status": "failed", "stages_run": "", "stages_served": "",
             "time_s": 0.1, "problems": None, "error": "capture_raw.c3d: truncated", "path": "/abs/b"}]
    p = write_csv(tmp_path / "s.csv", rows)
    s = read_csv(p)
    assert s.columns[-1] == "path" and "labelled_pct" in s.columns
    assert [r["session"] for r in s.rows] == ["a", "b"]
    assert s.rows[0]["labelled_pct"] == "99.9" and s.rows[1]["labelled_pct"] == ""
    assert s.session_path(0) == tmp_path / "takes" / "a"
    assert str(s.session_path(1)) == "/abs/b"
    assert s.counts() == {"done": 1, "failed": 1}


@pytest.mark.parametrize("content, problem", [
    (None, "no such file"), ("", "empty file"), (b"\xff\xfe\x00binary", "not a text file"),
    ("x,y\n1,2\n", "not a batch summary: no session, status, path column"),
])
def test_bad_summary_files_are_one_line(tmp_path, content, problem):
    p = tmp_path / "s.csv"
    if isinstance(content, bytes):
        p.write_bytes(content)
    elif content is not None:
        p.write_text(content)
    with pytest.raises(InputError) as e:
        read_csv(p)
    assert str(e.value).startswith(str(p)) and problem in str(e.value) and "\n" not in str(e.value)
