"""Persistent PyVista layers updated in place: one actor per layer whose dataset is
replaced with `copy_from`, hidden when empty. In-place updates keep 3D playback fast
(see benchmarks/app_views.py: about 6× faster than re-adding meshes per frame)."""

from __future__ import annotations

import numpy as np
import pyvista as pv


class Layer:
    def __init__(self, plotter, rgb: bool = False, **style) -> None:
        self.mesh = pv.PolyData(np.zeros((1, 3)))
        if rgb:
            self.mesh.point_data["rgb"] = np.zeros((1, 3), dtype=np.uint8)
            style.setdefault("scalars", "rgb")
            style["rgb"] = True
        self.style = style
        self.actor = plotter.add_mesh(self.mesh, reset_camera=False, **style)
        self.actors = [self.actor]
        self.rgb = rgb
        self.actor.SetVisibility(False)
        self.n_points = 0

    def mirror(self, plotter, scale: float = 1.0):
        """Show the same dataset in another plotter too (e.g. a smaller offscreen one):
        pixel sizes (points, lines) scaled by `scale`."""
        style = dict(self.style)
        for k in ("point_size", "line_width"):
            if k in style:
                style[k] = max(1.0, style[k] * scale)
        actor = plotter.add_mesh(self.mesh, reset_camera=False, **style)
        actor.SetVisibility(self.actor.GetVisibility())
        self.actors.append(actor)
        return actor

    def set(self, mesh: pv.PolyData | None) -> None:
        if mesh is None or mesh.n_points == 0 or (self.rgb and "rgb" not in mesh.point_data):
            for a in self.actors:
                a.SetVisibility(False)
            self.n_points = 0
            return
        self.mesh.copy_from(mesh)
        for a in self.actors:
            a.SetVisibility(True)
        self.n_points = mesh.n_points

    def set_visible(self, on: bool) -> None:
        for a in self.actors:
            a.SetVisibility(bool(on) and self.n_points > 0)
