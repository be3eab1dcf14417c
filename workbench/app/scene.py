"""3D scene pieces the two 3D views share (PyVista, no Qt): the keyboard as meshes in
the keyboard frame of DESIGN §7, and the camera presets (player, top, side)."""

from __future__ import annotations

import numpy as np
import pyvista as pv

from ..model.keyboard import Keyboard, standard_keyboard

WHITE_RGB = (0.93, 0.92, 0.88)
BLACK_RGB = (0.12, 0.12, 0.13)
DOWN_WHITE_RGB = (0.55, 0.80, 1.00)
DOWN_BLACK_RGB = (0.20, 0.45, 0.85)
BACKGROUND = "#1e1f22"


def key_mesh(key, gap_mm: float = 0.7) -> pv.PolyData:
    """One key's box, a little narrower than its slot so neighbouring keys read apart."""
    g = 0.0 if key.black else gap_mm / 2
    return pv.Box(bounds=(key.x0 + g, key.x1 - g, key.y0, key.y1, key.z0, key.z1))


def keyboard_meshes(keyboard: Keyboard | None = None) -> tuple[pv.PolyData, pv.PolyData]:
    """All white keys merged into one mesh and all black keys into another (static)."""
    kb = keyboard or standard_keyboard()
    whites = pv.merge([key_mesh(k) for k in kb if not k.black])
    blacks = pv.merge([key_mesh(k) for k in kb if k.black])
    return whites, blacks


class KeyboardMesh:
    """All 88 keys in one mesh (one actor: a render costs about half what 88 actors do
    under software GL), with each key's points and cells known so a key can go down and
    change colour in place (`set_keys`)."""

    def __init__(self, keyboard: Keyboard, colour_of, gap_mm: float = 0.7) -> None:
        pts, faces, self.point_slices, self.cell_slices = [], [], [], []
        n_pts = n_cells = 0
        for k in keyboard:
            box = key_mesh(k, gap_mm).triangulate()
            f = box.faces.reshape(-1, 4).copy()
            f[:, 1:] += n_pts
            pts.append(box.points)
            faces.append(f)
            self.point_slices.append(slice(n_pts, n_pts + box.n_points))
            self.cell_slices.append(slice(n_cells, n_cells + len(f)))
            n_pts += box.n_points
            n_cells += len(f)
        self.base = np.concatenate(pts).astype(float)
        self.mesh = pv.PolyData(self.base.copy(), np.concatenate(faces).ravel())
        self.colour_of = colour_of  # (key, pressed) -> rgb in 0..1
        rgb = np.zeros((n_cells, 3), dtype=np.uint8)
        for k, cs in zip(keyboard, self.cell_slices):
            rgb[cs] = (np.asarray(colour_of(k, False)) * 255).astype(np.uint8)
        self.mesh.cell_data["rgb"] = rgb
        self.keys = list(keyboard)

    def set_keys(self, indices, down_mm: np.ndarray) -> None:
        """Keys `indices` pressed `down_mm[i]` millimetres (coloured as pressed past 0.5)."""
        pts = self.mesh.points
        rgb = self.mesh.cell_data["rgb"]
        for i in indices:
            ps, cs = self.point_slices[i], self.cell_slices[i]
            pts[ps, 2] = self.base[ps, 2] - float(down_mm[i])
            rgb[cs] = (np.asarray(self.colour_of(self.keys[i], down_mm[i] > 0.5)) * 255).astype(np.uint8)
        self.mesh.points = pts
        self.mesh.cell_data["rgb"] = rgb
        self.mesh.Modified()


def key_separators(keyboard: Keyboard | None = None) -> pv.PolyData:
    """Lines between neighbouring white keys on their top surface (unlit views need them
    to tell the keys apart)."""
    kb = keyboard or standard_keyboard()
    xs = [k.x0 for k in kb if not k.black] + [kb.width_mm]
    pairs = np.array([[[x, 0.0, 0.3], [x, 150.0, 0.3]] for x in xs])
    return segments(pairs)


def keyboard_frame_mesh(keyboard: Keyboard | None = None) -> pv.PolyData:
    """The key bed and the fallboard behind the keys, for context."""
    kb = keyboard or standard_keyboard()
    w = kb.width_mm
    bed = pv.Box(bounds=(-20, w + 20, -5, 180, -40, -22))
    back = pv.Box(bounds=(-20, w + 20, 150, 185, -22, 40))
    return pv.merge([bed, back])


def set_camera(plotter, preset: str, focus: np.ndarray | None = None,
               span_mm: float | tuple[float, float] | None = None) -> None:
    """Camera presets in the keyboard frame: 'player' (from the bench, above and in
    front of the keys), 'top' (straight down), 'side' (from the right end).
    `span_mm` is the scene's (width, height) in mm that should fill the view, or one
    number for the width (the height is then taken as half of it)."""
    kb = standard_keyboard()
    if focus is None or not np.all(np.isfinite(focus)):
        focus = np.array([kb.width_mm / 2, 75.0, 0.0])
    if span_mm is None:
        span_mm = (kb.width_mm, 250.0)
    sw, sh = (float(span_mm), 0.5 * float(span_mm)) if np.isscalar(span_mm) else map(float, span_mm)
    f = np.asarray(focus, dtype=float)
    directions = {"top": ((0.0, -0.08, 1.0), (0.0, 1.0, 0.0)),
                  "side": ((1.0, -0.35, 0.45), (0.0, 0.0, 1.0)),
                  "player": ((0.0, -0.62, 0.78), (0.0, 0.0, 1.0)),
                  # the close-up: low, from the bench, at the height of the key tops
                  "close": ((0.0, -0.86, 0.50), (0.0, 0.0, 1.0))}
    d, up = directions.get(preset, directions["player"])
    d = np.asarray(d) / np.linalg.norm(d)
    if preset == "side":  # from the end of the keyboard the depth is what spreads across
        sw, sh = max(sh * 1.6, 250.0), sh
    w, h = plotter.window_size if hasattr(plotter, "window_size") else (4, 3)
    aspect = max(w / max(h, 1), 0.5)
    # a 30° view angle shows about 0.54 × the distance across vertically
    # the close-up keeps a little slack round the hand it follows; the others fit the data
    slack = 1.15 if preset == "close" else 1.02
    dist = slack * max(sw / (0.536 * aspect), sh / 0.536)
    pos = f + d * dist
    plotter.camera_position = [tuple(pos), tuple(f), up]
    plotter.camera.clipping_range = (1.0, 20.0 * max(sw, sh, dist))


def polylines(pieces: list[np.ndarray], colours: list[tuple] | None = None) -> pv.PolyData:
    """One PolyData of many polylines (each k × 3), with an optional 'rgb' colour per
    line (uint8 per point)."""
    pieces = [p for p in pieces if len(p) >= 2]
    if not pieces:
        return pv.PolyData()
    pts = np.concatenate(pieces)
    cells = []
    o = 0
    for p in pieces:
        cells.append(np.concatenate([[len(p)], np.arange(o, o + len(p))]))
        o += len(p)
    mesh = pv.PolyData(pts, lines=np.concatenate(cells).astype(np.int64))
    if colours is not None:
        cols = [c for p, c in zip(pieces, colours)] if len(colours) == len(pieces) else colours
        rgb = np.concatenate([np.tile(np.asarray(c) * 255, (len(p), 1)) for p, c in zip(pieces, cols)])
        mesh.point_data["rgb"] = rgb.astype(np.uint8)
    return mesh


def segments(pairs: np.ndarray) -> pv.PolyData:
    """Line segments from k × 2 × 3 endpoints."""
    if len(pairs) == 0:
        return pv.PolyData()
    pts = pairs.reshape(-1, 3)
    n = len(pairs)
    lines = np.column_stack([np.full(n, 2), 2 * np.arange(n), 2 * np.arange(n) + 1]).ravel()
    return pv.PolyData(pts, lines=lines.astype(np.int64))


def points(pts: np.ndarray, rgb: np.ndarray | None = None) -> pv.PolyData:
    if len(pts) == 0:
        return pv.PolyData()
    mesh = pv.PolyData(np.asarray(pts, dtype=float))
    if rgb is not None:
        mesh.point_data["rgb"] = (np.asarray(rgb) * 255).astype(np.uint8)
    return mesh
