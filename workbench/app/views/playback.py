"""Playback view: a 3D 88-key keyboard (black keys raised) whose keys go down, and, when
the session has `out/animation.bvh`, the bone model as tubes and joint spheres following
the timeline; the virtual markers and the synced capture can be laid over it; camera
presets (player, top, side). Without an animation the keys still follow the score at
the detected (or nominal) times, so the view is useful before the bone solver runs."""

from __future__ import annotations

import numpy as np
from PyQt6.QtCore import Qt, QTimer
from PyQt6.QtGui import QImage, QPainter
from PyQt6.QtWidgets import (QSizePolicy, QCheckBox, QHBoxLayout, QLabel, QPushButton, QStackedWidget,
                             QVBoxLayout, QWidget)

from ...model import Capture, Motion
from ...model.keyboard import KEY_DIP_MM, LOWEST_MIDI, standard_keyboard
from ..colors import marker_rgb
from ..compute import GRADE_RGB, KeyMark, RollNote, TimeMap, follow_track
from ..layers import Layer
from ..scene import (BACKGROUND, BLACK_RGB, DOWN_BLACK_RGB, DOWN_WHITE_RGB, WHITE_RGB,
                     KeyboardMesh, keyboard_frame_mesh, points, set_camera)


def key_colour(key, pressed: bool) -> tuple[float, float, float]:
    """A key's colour, pressed or not."""
    if pressed:
        return DOWN_BLACK_RGB if key.black else DOWN_WHITE_RGB
    return BLACK_RGB if key.black else WHITE_RGB
from .header import view_header


class _Raster(QWidget):
    """Shows the playback's offscreen frame (rendered at a fraction of the view's pixels)
    scaled up to the view: while the timeline moves, a frame costs a small software-GL
    render and one image draw instead of a full-size render and the composition of a
    native OpenGL window."""

    def __init__(self, view) -> None:
        super().__init__()
        self.view = view
        self.image: QImage | None = None
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)

    def paintEvent(self, _e) -> None:
        self.view._render_raster()
        p = QPainter(self)
        if self.image is not None:
            p.drawImage(self.rect(), self.image)
        p.end()


class PlaybackView(QWidget):
    # while time moves: render offscreen at this fraction of the view's size (each way)
    RASTER_SCALE = 0.5
    # back to the interactive (full-size, mouse-driven) render this long after the last change
    RASTER_IDLE_MS = 350

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        import pyvista as pv
        from pyvistaqt import QtInteractor

        lay, bar, self.title = view_header(self, "Playback")
        self.show_markers = QCheckBox("markers")
        self.show_markers.setToolTip("Show the bone model's virtual markers (out/markers.c3d)")
        self.show_markers.toggled.connect(lambda _v: self.update_frame())
        bar.addWidget(self.show_markers)
        self.show_synced = QCheckBox("synced")
        self.show_synced.setToolTip("Lay the synced capture's markers over the bone model")
        self.show_synced.toggled.connect(lambda _v: self.update_frame())
        bar.addWidget(self.show_synced)
        for name in ("close", "player", "top", "side"):
            b = QPushButton(name)
            b.setFixedWidth(50)
            b.setToolTip("Camera: close-up at key level, following the active hand" if name == "close"
                         else f"Camera: {name} view")
            b.clicked.connect(lambda _c=False, n=name: self.camera(n))
            bar.addWidget(b)
        lay.addLayout(bar)
        # Software GL (Mesa llvmpipe) is the common case on render nodes and CI: no MSAA
        # (5× the fill cost), one headlight instead of the light kit (2×); the snapshot
        # turns FXAA on for its stills; no 5 Hz auto-render timer: a change schedules a
        # paint (benchmarks/app_views.py measures the rates).
        self.plotter = QtInteractor(self, multi_samples=0, auto_update=False)
        self.plotter.remove_all_lights()
        self.plotter.add_light(pv.Light(light_type="headlight", intensity=0.9))
        self.plotter.set_background(BACKGROUND)
        self.stack = QStackedWidget()
        self.stack.addWidget(self.plotter.interactor)
        self.raster = _Raster(self)
        self.stack.addWidget(self.raster)
        lay.addWidget(self.stack, 1)
        self.raster_enabled = True
        self.fast = False  # the raster is showing
        self._fast_plotter = None
        self._fast_dirty = True
        self.raster_renders = 0
        self._idle = QTimer(self)
        self._idle.setSingleShot(True)
        self._idle.setInterval(self.RASTER_IDLE_MS)
        self._idle.timeout.connect(self.leave_fast)
        kb = standard_keyboard()
        self.keyboard = kb
        self.keys_mesh = KeyboardMesh(kb, key_colour)
        self.keys_actor = self.plotter.add_mesh(self.keys_mesh.mesh, scalars="rgb", rgb=True,
                                                smooth_shading=False, reset_camera=False,
                                                ambient=0.25, specular=0.15, show_scalar_bar=False)
        self._frame_mesh = keyboard_frame_mesh()
        self.plotter.add_mesh(self._frame_mesh, color=(0.22, 0.16, 0.12), reset_camera=False)
        self.l_bones = Layer(self.plotter, color=(0.86, 0.74, 0.62), line_width=9,
                             render_lines_as_tubes=True)
        self.l_joints = Layer(self.plotter, color=(0.95, 0.88, 0.8), render_points_as_spheres=True,
                              point_size=13)
        self.l_markers = Layer(self.plotter, rgb=True, render_points_as_spheres=True, point_size=8)
        self.l_synced = Layer(self.plotter, rgb=True, render_points_as_spheres=True, point_size=8,
                              opacity=0.8)
        # each keystroke's grade at the moment it happens: a sphere over the key, a line of text
        self.l_marks = Layer(self.plotter, rgb=True, render_points_as_spheres=True, point_size=22)
        self.message = self.plotter.add_text("", position="upper_left", font_size=9, color="#bbbbbb")
        self.mark_texts = [self.plotter.add_text("", position=(10, 10 + 22 * i), font_size=11,
                                                 color=GRADE_RGB[g]) for i, g in
                           enumerate(("green", "amber", "red"))]
        self.marks: list[KeyMark] = []
        self._mark_t = np.zeros(0)
        self.close_up = False
        self.track: np.ndarray | None = None
        self.shown_marks: list[KeyMark] = []
        self.motion: Motion | None = None
        self.world: np.ndarray | None = None
        self.bone_pairs: np.ndarray = np.zeros((0, 2), dtype=int)
        self.markers: Capture | None = None
        self.synced: Capture | None = None
        self.roll: list[RollNote] = []
        self._roll_arrays = (np.zeros(0), np.zeros(0), np.zeros(0, dtype=int))
        self.time = 0.0
        self.down = np.zeros(len(kb))
        self._shown_down = np.zeros(len(kb))
        self._focus = None
        set_camera(self.plotter, "player")

    def _redraw(self) -> None:
        """Schedule one repaint: the render happens in the widget's paint event, so a
        burst of timeline changes renders once, not once per change and once more when
        Qt paints (screenshots render by themselves)."""
        if self.fast:
            self._fast_dirty = True
            self.raster.update()
        else:
            self.plotter.update()

    # ------------------------------------------------------------ raster mode
    def enter_fast(self) -> None:
        """Show the low-resolution offscreen frames (while the timeline moves)."""
        if not self.raster_enabled or self.fast:
            return
        if self._fast_plotter is None:
            try:
                self._build_fast()
            except Exception:  # no offscreen GL: stay interactive
                self.raster_enabled = False
                return
        self.fast = True
        self._fast_dirty = True
        self.stack.setCurrentWidget(self.raster)

    def leave_fast(self) -> None:
        """Back to the interactive render widget (after the timeline stops moving)."""
        self._idle.stop()
        if not self.fast:
            return
        self.fast = False
        self.stack.setCurrentWidget(self.plotter.interactor)
        self.plotter.update()

    def _build_fast(self) -> None:
        import pyvista as pv

        sc = self.RASTER_SCALE
        w, h = self._fast_size()
        fp = pv.Plotter(off_screen=True, window_size=(w, h))
        fp.ren_win.SetMultiSamples(0)
        fp.remove_all_lights()
        fp.add_light(pv.Light(light_type="headlight", intensity=0.9))
        fp.set_background(BACKGROUND)
        fp.add_mesh(self.keys_mesh.mesh, scalars="rgb", rgb=True, smooth_shading=False, reset_camera=False,
                    ambient=0.25, specular=0.15, show_scalar_bar=False)
        fp.add_mesh(self._frame_mesh, color=(0.22, 0.16, 0.12), reset_camera=False)
        for layer in (self.l_bones, self.l_joints, self.l_markers, self.l_synced, self.l_marks):
            layer.mirror(fp, sc)
        self._fast_message = fp.add_text("", position="upper_left", font_size=max(5, round(9 * sc)),
                                         color="#bbbbbb")
        self._fast_texts = [fp.add_text("", position=(5, 5), font_size=max(6, round(11 * sc)),
                                        color=GRADE_RGB[g]) for g in ("green", "amber", "red")]
        self._fast_plotter = fp

    def close_plotters(self) -> None:
        """Release both render windows (the interactive one and the offscreen raster's)
        while the display is still there: a render window finalised at interpreter exit,
        after the X server has gone, ends the process with an X I/O error."""
        for p in (self._fast_plotter, self.plotter):
            if p is not None:
                try:
                    p.close()
                except Exception:
                    pass
        self._fast_plotter = None
        self.raster_enabled = False

    def _fast_size(self) -> tuple[int, int]:
        s = self.stack.size()
        sc = self.RASTER_SCALE
        return max(int(s.width() * sc), 16), max(int(s.height() * sc), 16)

    def _render_raster(self) -> None:
        fp = self._fast_plotter
        if fp is None or not self._fast_dirty:
            return
        self._fast_dirty = False
        self.raster_renders += 1
        from vtkmodules.vtkCommonCore import vtkUnsignedCharArray
        from vtkmodules.util.numpy_support import vtk_to_numpy

        w, h = self._fast_size()
        if tuple(fp.window_size) != (w, h):
            fp.window_size = (w, h)
        fp.camera.DeepCopy(self.plotter.camera)
        fp.camera.SetClippingRange(self.plotter.camera.GetClippingRange())
        self._fast_message.SetText(2, self.message.GetText(2) or "")
        sc = self.RASTER_SCALE
        for src, dst in zip(self.mark_texts, self._fast_texts):
            dst.SetInput(src.GetInput() or "")
            x, y = src.GetPosition()
            dst.SetPosition(x * sc, y * sc)
        rw = fp.ren_win
        rw.Render()
        arr = vtkUnsignedCharArray()
        rw.GetPixelData(0, 0, w - 1, h - 1, 0, arr, 0)
        rgb = vtk_to_numpy(arr).reshape(h, w, 3)[::-1]
        # 0xffRRGGBB words (B, G, R, 255 bytes): Qt's own raster format, drawn without a conversion
        img = np.empty((h, w, 4), dtype=np.uint8)
        img[..., 0], img[..., 1], img[..., 2], img[..., 3] = rgb[..., 2], rgb[..., 1], rgb[..., 0], 255
        self._fast_pixels = img  # the QImage borrows the buffer
        self.raster.image = QImage(img.data, w, h, 4 * w, QImage.Format.Format_RGB32)

    # ------------------------------------------------------------------- data
    def set_data(self, motion: Motion | None, markers: Capture | None = None,
                 synced: Capture | None = None, roll: list[RollNote] | None = None,
                 marks: list[KeyMark] | None = None, time_map: TimeMap | None = None) -> None:
        """What to play: the bone model (on its own clock, through `time_map` from the
        timeline's; None: the same clock), its virtual markers, the synced capture (on the
        timeline's clock), the notes (keys from the score when there is no motion) and the
        keystrokes to mark."""
        self.motion = motion
        self.time_map = time_map
        self.marks = list(marks or [])
        self._mark_t = np.array([m.time_s for m in self.marks])
        self._focus, self._span = None, None
        self.markers = markers
        self.synced = synced
        self.roll = list(roll or [])
        if self.roll:
            self._roll_arrays = (np.array([n.start_s for n in self.roll]),
                                 np.array([n.end_s for n in self.roll]),
                                 np.array([n.pitch for n in self.roll], dtype=int))
        else:
            self._roll_arrays = (np.zeros(0), np.zeros(0), np.zeros(0, dtype=int))
        self.show_markers.setEnabled(markers is not None)
        self.show_synced.setEnabled(synced is not None)
        if motion is not None:
            self.world = motion.world_positions()
            par = motion.skeleton.parents
            self.bone_pairs = np.array([(int(p), j) for j, p in enumerate(par) if p >= 0], dtype=int)
            self.title.setText(f"<b>Playback</b> — bone model: {len(motion.skeleton.names)} joints, "
                               f"{motion.n_frames} frames @ {motion.rate:g} Hz")
            self.message.SetText(2, "")
            self.track = follow_track(self.world, list(motion.skeleton.names), motion.rate,
                                      self.marks, motion.keys_down)
            if not np.isfinite(self.track).any():
                self.track = None
            pts = self.world.reshape(-1, 3)
            pts = pts[np.isfinite(pts).all(axis=1)]
            if len(pts):
                lo, hi = np.percentile(pts, 1, axis=0), np.percentile(pts, 99, axis=0)
                self._focus = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])])
                self._span = (float(max(hi[0] - lo[0], 500.0)) + 100.0,
                              float(max(hi[1] - lo[1], hi[2] - lo[2], 200.0)) + 100.0)
        else:
            self.world = None
            self.track = None
            self.bone_pairs = np.zeros((0, 2), dtype=int)
            self.title.setText("<b>Playback</b> — keys from the score" if self.roll
                               else "<b>Playback</b>")
            self.message.SetText(2, "no out/animation.bvh yet: run bone_solver to see the hands"
                                 + ("; keys follow the score" if self.roll else ""))
            if self.roll:
                p = self._roll_arrays[2]
                xs = [self.keyboard[int(m)].centre_x for m in (p.min(), p.max())]
                self._focus = np.array([0.5 * (xs[0] + xs[1]), 75.0, 0.0])
                self._span = (float(max(xs[1] - xs[0] + 200.0, 600.0)), 200.0)
        self.camera("close" if self.close_up else "player")
        self.update_frame()

    CLOSE_SPAN_MM = (330.0, 160.0)  # about an octave and a half, a hand's reach

    def camera(self, preset: str) -> None:
        """A camera preset; 'close' follows the active hand at key level as time moves
        (with no animation it frames the keys the score plays, like 'player')."""
        self.close_up = preset == "close"
        if self.close_up and self.track is not None:
            if self.synced is not None and self.show_synced.isEnabled():
                self.show_synced.setChecked(True)  # the captured hands beside the solved ones
            self._follow_hand()
        else:
            set_camera(self.plotter, "player" if preset == "close" else preset, self._focus,
                       getattr(self, "_span", None))
        self._redraw()

    def _follow_hand(self) -> None:
        tr = self.track
        f = min(max(int(round(self.motion_time() * self.motion.rate)), 0), len(tr) - 1)
        p = tr[f]
        if not np.isfinite(p).all():
            ok = np.flatnonzero(np.isfinite(tr).all(axis=1))
            p = tr[ok[np.argmin(np.abs(ok - f))]]
        # look at the keys under the hand: the fingertips' height, not the wrist's
        focus = np.array([p[0], min(max(p[1], 40.0), 150.0), 0.35 * max(p[2], 0.0)])
        set_camera(self.plotter, "close", focus, self.CLOSE_SPAN_MM)

    # ------------------------------------------------------------------- time
    def set_time(self, t: float) -> None:
        self.time = t
        if self.raster_enabled and self.isVisible():
            self.enter_fast()
            self._idle.start()
        self.update_frame()

    def motion_time(self) -> float:
        """The bone model's time at the timeline's time."""
        tm = getattr(self, "time_map", None)
        return self.time if tm is None else tm.motion_time(self.time)

    def _keys_down(self) -> np.ndarray:
        m = self.motion
        if m is not None and m.keys_down is not None and m.n_frames:
            f = min(max(int(round(self.motion_time() * m.rate)), 0), m.n_frames - 1)
            return np.asarray(m.keys_down[f], dtype=float)
        down = np.zeros(len(self.keyboard))
        s, e, p = self._roll_arrays
        if len(s):
            on = (s <= self.time) & (self.time < e)
            down[p[on] - LOWEST_MIDI] = KEY_DIP_MM
        return down

    def update_frame(self) -> None:
        down = self._keys_down()
        changed = np.flatnonzero(np.abs(down - self._shown_down) > 1e-3)
        if len(changed):
            self.keys_mesh.set_keys(changed, down)
        self._shown_down = down
        self.down = down
        if self.world is not None and self.motion is not None and len(self.world):
            f = min(max(int(round(self.motion_time() * self.motion.rate)), 0), len(self.world) - 1)
            pos = self.world[f]
            import pyvista as pv

            if len(self.bone_pairs):
                n = len(self.bone_pairs)
                lines = np.column_stack([np.full(n, 2), self.bone_pairs]).ravel()
                self.l_bones.set(pv.PolyData(pos, lines=lines.astype(np.int64)))
            self.l_joints.set(points(pos))
        else:
            self.l_bones.set(None)
            self.l_joints.set(None)
        if self.close_up and self.track is not None:
            self._follow_hand()
        self._draw_marks()
        # the bone model's virtual markers are on its clock, the synced capture on the timeline's
        self.l_markers.set(self._capture_points(self.markers, self.motion_time())
                           if self.show_markers.isChecked() else None)
        self.l_synced.set(self._capture_points(self.synced, self.time) if self.show_synced.isChecked() else None)
        self._redraw()

    MARK_BEFORE_S, MARK_AFTER_S = 0.02, 0.45

    def _draw_marks(self) -> None:
        """The keystrokes struck in the last moment (and just about to be): a sphere over
        each key in its grade's colour and one line per keystroke, grouped by grade."""
        if not len(self._mark_t):
            self.shown_marks = []
            self.l_marks.set(None)
            for t in self.mark_texts:
                t.SetInput("")
            return
        t = self.time
        lo, hi = np.searchsorted(self._mark_t, [t - self.MARK_AFTER_S, t + self.MARK_BEFORE_S])
        shown = self.marks[lo:hi]
        self.shown_marks = shown
        if shown:
            kb = self.keyboard
            pos = np.array([[kb[m.midi].centre_x, 0.5 * (kb[m.midi].y0 + kb[m.midi].y1) - 40.0,
                             kb[m.midi].z1 + 14.0] for m in shown])
            rgb = np.array([GRADE_RGB[m.grade] for m in shown])
            self.l_marks.set(points(pos, rgb))
        else:
            self.l_marks.set(None)
        lines = {g: [] for g in ("green", "amber", "red")}
        for m in shown[-6:]:
            lines[m.grade].append(m.label())
        # the three grades' lines stacked from the bottom: red lowest, where the eye lands
        y = 10
        for actor, g in zip(self.mark_texts[::-1], ("red", "amber", "green")):
            txt = "\n".join(lines[g])
            actor.SetInput(txt)
            actor.SetPosition(10, y)
            y += 20 * len(lines[g])

    def _capture_points(self, c: Capture | None, t: float):
        if c is None or c.n_frames == 0:
            return None
        f = int(round(t * c.rate)) - c.first_frame
        if not 0 <= f < c.n_frames:
            return None
        pres = c.present[f]
        rgb = np.array([marker_rgb(n) for n in c.names])
        return points(c.positions[f][pres], rgb[pres])

    def pressed_keys(self) -> list[int]:
        return [LOWEST_MIDI + int(i) for i in np.flatnonzero(self.down > 0.5)]

    def counts(self) -> dict[str, int]:
        return {"keys": len(self.keys_mesh.keys), "bones": self.l_bones.n_points,
                "joints": self.l_joints.n_points, "markers": self.l_markers.n_points,
                "pressed": len(self.pressed_keys())}
