"""The batch summary: one row per session — status, stages run / served, time, each stage's
headline figures from its run record's report, the number of problems, the one-line
error — as CSV (`--summary OUT.csv`) and as the table printed at the end.

Figures are read back from the sessions' run records after the batch, on the client:
the record is what the worker wrote, so the table shows exactly what a later
`pianocg run` or the app would serve.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Callable

from ..io.atomic import atomic_write_text
from ..session import Session
from .runner import BatchResult, SessionResult


def _share(v: Any) -> Any:
    return None if v is None else round(100.0 * float(v), 2)


def _count(v: Any) -> Any:
    return len(v) if isinstance(v, (list, tuple)) else v


# stage -> [(column, report key, how to turn the value into the cell)]
HEADLINES: dict[str, list[tuple[str, str, Callable[[Any], Any]]]] = {
    "labeller": [("labelled_pct", "labelled_share", _share), ("fills", "filled", _count),
                 ("swaps", "swaps_fixed", _count)],
    "onset_dp": [("onsets_low_confidence", "low_confidence", _count),
                 ("onsets_skipped", "skipped", _count)],
    "sync": [("keystrokes_detected", "keystrokes_detected", _count),
             ("keystrokes_matched", "events_matched", _count)],
    "bone_solver": [("tip_error_median_mm", "error_median_mm", lambda v: v),
                    ("tip_error_max_mm", "error_max_mm", lambda v: v),
                    ("unreachable_keystrokes", "keystrokes",
                     lambda rows: sum(1 for r in rows or [] if r.get("unreachable")))],
}
BASE_COLUMNS = ["session", "status", "stages_run", "stages_served", "time_s", "problems", "error",
                "path"]


def summary_rows(result: BatchResult) -> list[dict[str, Any]]:
    """One dict per session, keys `BASE_COLUMNS` + the headline columns of its stages."""
    return [_row(s) for s in result.sessions]


def _row(s: SessionResult) -> dict[str, Any]:
    ran = [o.stage for o in s.outcomes.values() if o.status == "ran"]
    served = [o.stage for o in s.outcomes.values() if o.status == "cached"]
    row: dict[str, Any] = {
        "session": s.plan.label, "status": s.status, "stages_run": " ".join(ran),
        "stages_served": " ".join(served),
        "time_s": round(sum(o.duration_s for o in s.outcomes.values()), 2),
        "problems": None, "error": s.error or "", "path": str(s.plan.root)}
    try:
        session = Session(s.plan.root)
    except Exception:  # a folder that could not even be planned: its error says why
        return row
    problems = 0
    for sp in s.plan.stages:
        out = s.outcomes.get(sp.name)
        rec = session.record(sp.name) if out is not None and out.ok else None
        if rec is None:
            continue
        problems += len(rec.get("problems", []))
        report = rec.get("report", {}) or {}
        for col, key, how in HEADLINES.get(sp.name, []):
            try:
                row[col] = how(report.get(key))
            except (TypeError, ValueError, AttributeError):
                row[col] = None
    row["problems"] = problems
    return row


def columns(rows: list[dict[str, Any]]) -> list[str]:
    """`BASE_COLUMNS` then the headline columns that occur, in stage order."""
    seen = {k for r in rows for k in r}
    extra = [c for cols in HEADLINES.values() for c, _, _ in cols if c in seen]
    return [c for c in BASE_COLUMNS if c != "path"] + extra + ["path"]


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def write_csv(path: str | Path, rows: list[dict[str, Any]]) -> Path:
    """The summary as CSV (atomically)."""
    buf = io.StringIO()
    cols = columns(rows)
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: _cell(r.get(c)) for c in cols})
    return atomic_write_text(path, buf.getvalue())


def format_table(rows: list[dict[str, Any]], max_error: int = 60) -> str:
    """The summary as an aligned text table (the error column cut to `max_error`)."""
    cols = [c for c in columns(rows) if c != "path"]
    cells = [[_cell(r.get(c)) for c in cols] for r in rows]
    for line in cells:
        i = cols.index("error")
        if len(line[i]) > max_error:
            line[i] = line[i][:max_error - 1] + "…"
    heads = [c.replace("_", " ") for c in cols]
    widths = [max(len(h), *(len(line[i]) for line in cells)) if cells else len(h)
              for i, h in enumerate(heads)]
    out = ["  ".join(h.ljust(w) for h, w in zip(heads, widths)).rstrip()]
    out += ["  ".join(v.ljust(w) for v, w in zip(line, widths)).rstrip() for line in cells]
    return "\n".join(out)


class BatchSummary:
    """A summary CSV read back (what File → Open batch summary shows): its columns in file
    order and one dict of strings per session, `path` resolved against the CSV's folder."""

    def __init__(self, path: Path, columns: list[str], rows: list[dict[str, str]]) -> None:
        self.path = path
        self.columns = columns
        self.rows = rows

    def session_path(self, i: int) -> Path:
        """Row `i`'s session folder."""
        return Path(self.rows[i]["path"])

    def counts(self) -> dict[str, int]:
        """Sessions by status (`done`, `failed`, …)."""
        out: dict[str, int] = {}
        for r in self.rows:
            out[r.get("status", "")] = out.get(r.get("status", ""), 0) + 1
        return out


def read_csv(path: str | Path) -> BatchSummary:
    """Read a summary written by `pianocg batch --summary`; InputError naming the file when
    it is missing, not a CSV or not a batch summary (no `session`/`status`/`path` columns)."""
    from ..errors import InputError

    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(p, "no such file") from None
    except IsADirectoryError:
        raise InputError(p, "is a folder, not a batch summary CSV") from None
    except UnicodeDecodeError:
        raise InputError(p, "not a text file (a batch summary is a CSV)") from None
    except OSError as exc:
        raise InputError(p, f"cannot be read ({exc.strerror or exc})") from None
    if not text.strip():
        raise InputError(p, "empty file: no batch summary in it")
    try:
        reader = csv.DictReader(io.StringIO(text))
        cols = list(reader.fieldnames or [])
        rows = [dict(r) for r in reader]
    except csv.Error as exc:
        raise InputError(p, f"not a valid CSV ({exc})") from None
    missing = [c for c in ("session", "status", "path") if c not in cols]
    if missing:
        raise InputError(p, f"not a batch summary: no {', '.join(missing)} column")
    for r in rows:
        if r.get("path") is None or r.get("session") is None:
            raise InputError(p, "not a batch summary: a row has fewer cells than the header")
        sp = Path(r["path"])
        r["path"] = str(sp if sp.is_absolute() else (p.parent / sp))
    return BatchSummary(p, cols, rows)
