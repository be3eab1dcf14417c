"""Qualisys Track Manager 3D export (TSV): read.

QTM writes tab-separated text: header lines `KEY<TAB>value…` (`NO_OF_FRAMES`,
`NO_OF_MARKERS`, `FREQUENCY`, `MARKER_NAMES`, and in newer versions `TRAJECTORY_TYPES`,
`FIRST_FRAME`…), then either a column row (`Frame Time NAME X NAME Y NAME Z …`, QTM 2.x
and later; it may carry a `NAME Type` column per marker) followed by one row per frame,
or (older QTM) bare rows of 3 × markers numbers. QTM writes a gap as `0 0 0` (and some
versions as empty fields or NaN): all read as NaN. Units: millimetres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.capture import Capture


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def read_qualisys_tsv(path: str | Path) -> Capture:
    """A capture from a QTM 3D TSV export; gaps (0,0,0, empty or NaN) read as NaN."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    try:
        lines = path.read_text(encoding="utf-8-sig", errors="strict").splitlines()
    except UnicodeDecodeError:
        raise InputError(path, "not a Qualisys TSV file (not text)") from None
    if not any(line.strip() for line in lines):
        raise InputError(path, "file is empty")
    head: dict[str, list[str]] = {}
    k = 0
    while k < len(lines):
        cells = lines[k].rstrip("\r\n").split("\t")
        key = cells[0].strip()
        if not key or _is_number(key) or key.lower() == "frame":
            break
        head[key.upper()] = [c.strip() for c in cells[1:]]
        k += 1
    if "MARKER_NAMES" not in head or "FREQUENCY" not in head:
        raise InputError(path, "not a Qualisys TSV export (no FREQUENCY or MARKER_NAMES header)")
    names = [n for n in head["MARKER_NAMES"] if n]
    try:
        rate = float(head["FREQUENCY"][0])
    except (IndexError, ValueError):
        raise InputError(path, "FREQUENCY is not a number") from None
    if not np.isfinite(rate) or rate <= 0:
        raise InputError(path, f"FREQUENCY {rate:g} Hz is not positive")
    if not names:
        raise InputError(path, "MARKER_NAMES lists no marker")
    first_frame = 0
    cols: list[int] | None = None
    if k < len(lines) and lines[k].split("\t")[0].strip().lower() == "frame":
        # a column row: each marker's X, Y, Z columns by name
        header = [c.strip() for c in lines[k].split("\t")]
        at = {c: i for i, c in enumerate(header)}
        try:
            cols = [at[f"{n} {ax}"] for n in names for ax in "XYZ"]
        except KeyError as exc:
            raise InputError(path, f"column row lacks {exc.args[0]!r}") from None
        k += 1
    M = len(names)
    rows = []
    frame_no = []
    for i, line in enumerate(lines[k:], start=k + 1):
        if not line.strip():
            continue
        cells = line.rstrip("\r\n").split("\t")
        if cols is None:
            # bare rows: 3 × markers numbers, optionally after Frame and Time
            take = cells[2:] if len(cells) >= 3 * M + 2 else cells
            take = (take + [""] * (3 * M))[:3 * M]
        else:
            take = [cells[c] if c < len(cells) else "" for c in cols]
            if cells[0].strip():
                frame_no.append(cells[0])
        try:
            rows.append([float(c) if c.strip() else np.nan for c in take])
        except ValueError:
            raise InputError(path, f"line {i}: a coordinate is not a number") from None
    if not rows:
        raise InputError(path, "Qualisys TSV file holds no frames")
    pos = np.array(rows).reshape(len(rows), M, 3)
    pos[(pos == 0).all(axis=2) | np.isnan(pos).any(axis=2)] = np.nan
    if frame_no and _is_number(frame_no[0]):
        first_frame = max(int(float(frame_no[0])) - 1, 0)
    elif head.get("FIRST_FRAME") and _is_number(head["FIRST_FRAME"][0]):
        first_frame = max(int(float(head["FIRST_FRAME"][0])) - 1, 0)
    return Capture(pos, names, rate, first_frame=first_frame, source=str(path))
