"""Artefact kinds: one name per concept, its type, its file in a session, its reader/writer.

Stages declare their inputs and outputs by these names. Inputs come from the
`[inputs]` table of `session.toml`; outputs live under the fixed names of DESIGN §4.
A plugin may add a kind with `register_kind`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from . import io as wio
from .model import Capture, Fingering, MarkerSet, Motion, Onsets, Recording, Score


@dataclass(frozen=True)
class Kind:
    name: str
    type: type
    title: str
    output_path: str | None = None  # fixed file under the session for stage outputs
    read: Callable[[Path], Any] | None = None
    write: Callable[[Path, Any], Any] | None = None


def _read_bvh(path: Path):
    from .io.bvh import read_bvh  # written with the bone solver

    return read_bvh(path)


def _write_bvh(path: Path, motion):
    from .io.bvh import write_bvh

    return write_bvh(path, motion)


KINDS: dict[str, Kind] = {}


def register_kind(kind: Kind) -> Kind:
    KINDS[kind.name] = kind
    return kind


for _k in [
    Kind("score", Score, "Score (MusicXML, MIDI or PIG)", None, wio.read_score),
    Kind("audio", Recording, "Studio audio (WAV)", None, wio.read_audio, wio.write_audio),
    Kind("raw_capture", Capture, "Raw capture (unlabelled C3D, TRC or TSV)", None, wio.read_capture, wio.write_c3d),
    Kind("system_capture", Capture, "System-labelled capture (C3D, TRC or TSV)", None, wio.read_capture, wio.write_c3d),
    Kind("markerset", MarkerSet, "Marker-set model (TOML)", None, wio.read_markerset, wio.write_markerset),
    Kind("onsets", Onsets, "Onsets", "out/onsets.csv", wio.read_onsets, wio.write_onsets),
    Kind("fingering", Fingering, "Fingering (PIG)", "out/fingering.txt", wio.read_pig, wio.write_pig),
    Kind("labelled", Capture, "Labelled capture", "out/labelled.c3d", wio.read_c3d, wio.write_c3d),
    Kind("synced", Capture, "Synced capture", "out/synced.c3d", wio.read_c3d, wio.write_c3d),
    Kind("animation", Motion, "Bone-model animation (BVH)", "out/animation.bvh", _read_bvh, _write_bvh),
    Kind("markers", Capture, "Virtual markers of the bone model", "out/markers.c3d", wio.read_c3d, wio.write_c3d),
]:
    register_kind(_k)


def kind(name: str) -> Kind:
    try:
        return KINDS[name]
    except KeyError:
        raise KeyError(f"unknown artefact kind '{name}'") from None
