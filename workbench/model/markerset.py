"""The marker-set model: markers, links between them, a reference pose and limits.

This is the paper's hand–finger–arm model (SPEC §1) for any marker set: names, which
pairs are linked at a nearly constant distance, rigid clusters, and speed limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Marker:
    name: str
    segment: str = ""


@dataclass(frozen=True)
class Link:
    a: str
    b: str
    length_mm: float
    tolerance_mm: float = 3.0


@dataclass
class MarkerSet:
    markers: list[Marker]
    links: list[Link] = field(default_factory=list)
    reference: dict[str, np.ndarray] = field(default_factory=dict)
    clusters: list[list[str]] = field(default_factory=list)  # rigid groups
    max_speed_mm_s: dict[str, float] = field(default_factory=dict)  # per marker ("*" = all)
    key_markers: list[str] = field(default_factory=list)  # markers on piano keys, if any
    name: str = ""
    # key markers are fixed to the piano: they move only down from their reference (the
    # key at rest) by up to this much (the key dip); 0 = not stated
    key_travel_mm: float = 0.0

    @property
    def names(self) -> list[str]:
        return [m.name for m in self.markers]

    def segment_of(self, name: str) -> str:
        for m in self.markers:
            if m.name == name:
                return m.segment
        raise KeyError(name)

    def links_of(self, name: str) -> list[Link]:
        return [l for l in self.links if name in (l.a, l.b)]

    def speed_limit(self, name: str, default: float = 3000.0) -> float:
        return float(self.max_speed_mm_s.get(name, self.max_speed_mm_s.get("*", default)))

    def reference_array(self) -> np.ndarray:
        """markers × 3 reference pose (NaN for markers without one)."""
        out = np.full((len(self.markers), 3), np.nan)
        for i, m in enumerate(self.markers):
            if m.name in self.reference:
                out[i] = self.reference[m.name]
        return out
