"""Marker-set model TOML (DESIGN §6).

```
name = "hands"
key_markers = ["key_60", …]            # optional
[limits]
max_speed_mm_s = 3000.0                # all markers
key_travel_mm = 10.0                   # optional: key markers sink at most this (the key dip)
[limits.marker_max_speed_mm_s]         # optional, per marker
R_IDX_NAIL = 4000.0
[[marker]]
name = "R_IDX_NAIL"
segment = "R_index_distal"
[[link]]
a = "R_IDX_NAIL"
b = "R_IDX_DIP"
length_mm = 24.1
tolerance_mm = 2.0
[[cluster]]
markers = ["R_HAND_1", "R_HAND_2", "R_HAND_3"]
[reference]
R_IDX_NAIL = [512.0, 40.2, 18.0]
```
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from ..errors import InputError
from ..model.markerset import Link, Marker, MarkerSet
from .atomic import atomic_write_text


def read_markerset(path: str | Path) -> MarkerSet:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not valid TOML ({str(exc).splitlines()[0]})") from None
    try:
        markers = [Marker(str(m["name"]), str(m.get("segment", ""))) for m in data.get("marker", [])]
        names = {m.name for m in markers}
        if not markers:
            raise InputError(path, "model declares no [[marker]]")
        if len(names) != len(markers):
            raise InputError(path, "model declares a marker name twice")
        links = []
        for l in data.get("link", []):
            if l["a"] not in names or l["b"] not in names:
                raise InputError(path, f"link {l['a']}–{l['b']} names a marker the model lacks")
            links.append(Link(str(l["a"]), str(l["b"]), float(l["length_mm"]),
                              float(l.get("tolerance_mm", 3.0))))
        for l in links:
            if not (np.isfinite(l.length_mm) and l.length_mm > 0):
                raise InputError(path, f"link {l.a}–{l.b}: length_mm {l.length_mm} is not positive")
            if not (np.isfinite(l.tolerance_mm) and l.tolerance_mm >= 0):
                raise InputError(path, f"link {l.a}–{l.b}: tolerance_mm {l.tolerance_mm} is negative")
        clusters = [[str(n) for n in c["markers"]] for c in data.get("cluster", [])]
        for c in clusters:
            unknown = [n for n in c if n not in names]
            if unknown:
                raise InputError(path, f"cluster names a marker the model lacks ({unknown[0]})")
        reference = {}
        for k, v in data.get("reference", {}).items():
            if k not in names:
                raise InputError(path, f"reference pose names a marker the model lacks ({k})")
            arr = np.asarray(v, dtype=float)
            if arr.shape != (3,) or not np.isfinite(arr).all():
                raise InputError(path, f"reference pose of {k} is not [x, y, z]")
            reference[k] = arr
        limits = data.get("limits", {})
        speeds = {}
        if "max_speed_mm_s" in limits:
            speeds["*"] = float(limits["max_speed_mm_s"])
        for k, v in limits.get("marker_max_speed_mm_s", {}).items():
            speeds[k] = float(v)
        for k, v in speeds.items():
            if not (np.isfinite(v) and v > 0):
                raise InputError(path, f"speed limit of {k} ({v}) is not positive")
        travel = float(limits.get("key_travel_mm", 0.0))
        if not (np.isfinite(travel) and travel >= 0):
            raise InputError(path, f"key_travel_mm {travel} is negative")
    except KeyError as exc:
        raise InputError(path, f"malformed model (missing key {exc})") from None
    except (TypeError, ValueError, AttributeError) as exc:
        raise InputError(path, f"malformed model ({exc})") from None
    keys = data.get("key_markers", [])
    if not isinstance(keys, list):
        raise InputError(path, "key_markers is not a list of names")
    return MarkerSet(markers, links, reference, clusters, speeds,
                     [str(k) for k in keys], str(data.get("name", "")), travel)


def format_markerset(ms: MarkerSet) -> str:
    data: dict = {"name": ms.name} if ms.name else {}
    if ms.key_markers:
        data["key_markers"] = list(ms.key_markers)
    limits: dict = {}
    if "*" in ms.max_speed_mm_s:
        limits["max_speed_mm_s"] = float(ms.max_speed_mm_s["*"])
    per = {k: float(v) for k, v in ms.max_speed_mm_s.items() if k != "*"}
    if ms.key_travel_mm > 0:
        limits["key_travel_mm"] = float(ms.key_travel_mm)
    if per:
        limits["marker_max_speed_mm_s"] = per
    if limits:
        data["limits"] = limits
    data["marker"] = [{"name": m.name, **({"segment": m.segment} if m.segment else {})}
                      for m in ms.markers]
    if ms.links:
        data["link"] = [{"a": l.a, "b": l.b, "length_mm": round(float(l.length_mm), 3),
                         "tolerance_mm": round(float(l.tolerance_mm), 3)} for l in ms.links]
    if ms.clusters:
        data["cluster"] = [{"markers": list(c)} for c in ms.clusters]
    if ms.reference:
        data["reference"] = {k: [round(float(x), 3) for x in v] for k, v in ms.reference.items()
                             if np.all(np.isfinite(v))}
    return tomli_w.dumps(data)


def write_markerset(path: str | Path, ms: MarkerSet) -> Path:
    return atomic_write_text(path, format_markerset(ms))
