"""TRC marker files (OpenSim, Motion Analysis Cortex/EVaRT): read and write.

A TRC is tab-separated text: a `PathFileType` line, a line of header names
(`DataRate CameraRate NumFrames NumMarkers Units OrigDataRate OrigDataStartFrame
OrigNumFrames`) and their values, a row `Frame# Time NAME … ` (each name over its three
columns), a row `X1 Y1 Z1 X2 …`, then one row per frame. A gap is an empty field (some
writers put NaN, or leave a short row); units are `mm`, `cm` or `m` and read as mm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.capture import Capture
from .atomic import atomic_write

_UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


def _text(path: Path) -> list[str]:
    if not path.is_file():
        raise InputError(path, "no such file")
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError:
        raise InputError(path, "not a TRC file (not text)") from None
    if not text.strip():
        raise InputError(path, "file is empty")
    return text.splitlines()


def read_trc(path: str | Path) -> Capture:
    """A capture from a TRC file; gaps NaN, positions in mm."""
    path = Path(path)
    lines = _text(path)
    if not lines[0].startswith("PathFileType") or len(lines) < 5:
        raise InputError(path, "not a TRC file (no PathFileType header)")
    keys = lines[1].split("\t")
    vals = lines[2].split("\t")
    head = {k.strip(): v.strip() for k, v in zip(keys, vals)}
    try:
        rate = float(head.get("DataRate") or head.get("CameraRate"))
        n_markers = int(float(head["NumMarkers"]))
    except (KeyError, TypeError, ValueError):
        raise InputError(path, "TRC header lacks DataRate or NumMarkers") from None
    if not np.isfinite(rate) or rate <= 0:
        raise InputError(path, f"DataRate {rate:g} Hz is not positive")
    units = head.get("Units", "mm").lower() or "mm"
    if units not in _UNITS_TO_MM:
        raise InputError(path, f"unknown Units {units!r} (mm, cm or m)")
    first_frame = int(float(head.get("OrigDataStartFrame") or 1))
    cols = lines[3].split("\t")
    names = [c.strip() for c in cols[2:] if c.strip()]
    if len(names) < n_markers:
        raise InputError(path, f"TRC header announces {n_markers} markers, its name row holds {len(names)}")
    names = names[:n_markers]
    rows = []
    for k, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        f = line.split("\t")
        vals = np.full(3 * n_markers, np.nan)
        try:
            cells = [float(c) if c.strip() else np.nan for c in f[2:2 + 3 * n_markers]]
        except ValueError:
            raise InputError(path, f"line {k}: a coordinate is not a number") from None
        vals[:len(cells)] = cells
        rows.append(vals)
    if not rows:
        raise InputError(path, "TRC file holds no frames")
    pos = np.array(rows).reshape(len(rows), n_markers, 3) * _UNITS_TO_MM[units]
    pos[np.isnan(pos).any(axis=2)] = np.nan
    return Capture(pos, names, rate, first_frame=max(first_frame - 1, 0), source=str(path))


def write_trc(path: str | Path, capture: Capture) -> Path:
    """Write a capture as a TRC (mm, tab-separated; gaps as empty fields)."""
    F, M, _ = capture.positions.shape
    rate = float(capture.rate)

    def fmt(x: float) -> str:
        return "" if np.isnan(x) else f"{x:.5f}"

    def write(tmp: Path) -> None:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}\n")
            fh.write("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
                     "OrigDataStartFrame\tOrigNumFrames\n")
            fh.write(f"{rate:g}\t{rate:g}\t{F}\t{M}\tmm\t{rate:g}\t{capture.first_frame + 1}\t{F}\n")
            fh.write("Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in capture.names) + "\n")
            fh.write("\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(M)) + "\n")
            fh.write("\n")
            for f in range(F):
                t = (f + capture.first_frame) / rate
                cells = "\t".join(fmt(x) for x in capture.positions[f].ravel())
                fh.write(f"{f + capture.first_frame + 1}\t{t:.6f}\t{cells}\n")

    return atomic_write(path, write)
