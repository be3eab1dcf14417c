"""3D trajectories view (pyvistaqt QtInteractor): the capture's points at the current
time and each marker's path around it (±window) coloured by finger; gaps as red dashed
segments across the gap; filled (inserted) points as cubes and filled path runs pale;
the selected marker labelled; the keyboard drawn in the keyboard frame.

A raw (unlabelled) capture has no identities across frames, so only its points are
drawn, grey.

Clocks: the optical captures (raw, system-labelled, labelled) run on the capture clock,
the synced capture and the virtual markers on the audio clock, which is the timeline's.
With a sync report the view maps the timeline's time to the capture clock (see
`workbench.app.clocks`); the title says which clock is shown. The camera frames the
hands' bounding box around the current time with the key tops under them, and follows
the hands as the time moves (keeping the orientation and zoom the user chose).

Manual relabel (undoable edits of the labelled capture): swap two markers over a frame
range, assign the selected marker's points to another marker over a frame range, or pick
an *unlabelled* point — a point of the capture the labeller read that no marker holds,
drawn as an orange dot — and assign it to a marker: it is followed through the frames
of the range (`workbench.relabel`)."""

from __future__ import annotations

import numpy as np
from PyQt6.QtCore import pyqtSignal
from PyQt6.QtWidgets import (QSizePolicy, QCheckBox, QComboBox, QDoubleSpinBox, QHBoxLayout, QLabel,
                             QSpinBox,
                             QPushButton, QVBoxLayout, QWidget)

from ...model import Capture
from ...relabel import unlabelled_points
from ..colors import FILLED_RGB, GAP_RGB, marker_rgb
from ..clocks import ClockMap, clock_of
from ..compute import dashes, frame_span, framing_box, hand_marker_mask, window_geometry
from ..layers import Layer
from ..scene import (BACKGROUND, key_separators, keyboard_frame_mesh, keyboard_meshes, points,
                     polylines, segments, set_camera)
from .header import view_header

CAPTURE_TITLES = {"labelled": "labelled", "system_capture": "system-labelled",
                  "raw_capture": "raw", "synced": "synced", "markers": "virtual markers"}


class TrajectoriesView(QWidget):
    markerPicked = pyqtSignal(str)
    swapRequested = pyqtSignal(str, str, int, int)  # marker a, marker b, first, last frame
    assignRequested = pyqtSignal(str, str, int, int)  # source marker, target marker, first, last
    assignPointRequested = pyqtSignal(str, int, object, int, int)  # target, source frame, xyz, first, last
    captureChanged = pyqtSignal(object)  # the user chose another capture to show

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        import pyvista as pv
        from pyvistaqt import QtInteractor

        lay, bar, self.title = view_header(self, "Trajectories")
        self.which = QComboBox()
        self.which.setToolTip("Which capture to show")
        self.which.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
        self.which.setMinimumContentsLength(12)
        self.which.currentIndexChanged.connect(self._which_changed)
        bar.addWidget(self.which)
        bar.addWidget(QLabel("±"))
        self.window = QDoubleSpinBox()
        self.window.setRange(0.05, 5.0)
        self.window.setSingleStep(0.1)
        self.window.setValue(0.5)
        self.window.setSuffix(" s")
        self.window.setToolTip("Path shown around the current time")
        self.window.valueChanged.connect(lambda _v: self.update_frame())
        bar.addWidget(self.window)
        self.show_keys = QCheckBox("keyboard")
        self.show_keys.setChecked(True)
        self.show_keys.toggled.connect(self._keys_toggled)
        bar.addWidget(self.show_keys)
        self.show_unlabelled = QCheckBox("unlabelled")
        self.show_unlabelled.setToolTip("Points of the capture the labeller read that no marker "
                                        "holds (orange): click one to assign it to a marker")
        self.show_unlabelled.setChecked(True)
        self.show_unlabelled.toggled.connect(lambda _on: self.update_frame())
        bar.addWidget(self.show_unlabelled)
        self.follow = QCheckBox("follow")
        self.follow.setToolTip("Keep the hands in frame as the time moves")
        self.follow.setChecked(True)
        self.follow.toggled.connect(lambda on: on and self._follow(force=True))
        bar.addWidget(self.follow)
        for name in ("player", "top", "side"):
            b = QPushButton(name)
            b.setToolTip(f"Camera: {name} view")
            b.setFixedWidth(46)
            b.clicked.connect(lambda _c=False, n=name: self.camera(n))
            bar.addWidget(b)
        lay.addLayout(bar)
        # manual relabel: swap two markers over a frame range (an undoable edit)
        rel = QHBoxLayout()
        rel.setContentsMargins(4, 0, 4, 2)
        self.sel_label = QLabel("click a point to select its marker")
        self.sel_label.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        rel.addWidget(self.sel_label, 1)
        rel.addWidget(QLabel("⇄"))
        self.swap_with = QComboBox()
        self.swap_with.setToolTip("The marker to swap the selected one with")
        self.swap_with.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
        self.swap_with.setMinimumContentsLength(10)
        rel.addWidget(self.swap_with)
        rel.addWidget(QLabel("frames"))
        self.swap_start = QSpinBox()
        self.swap_end = QSpinBox()
        for sb in (self.swap_start, self.swap_end):
            sb.setRange(0, 0)
            sb.setToolTip("First / last frame of the swap (inclusive)")
            rel.addWidget(sb)
        self.swap_button = QPushButton("Swap")
        self.swap_button.setToolTip("Swap the two markers' points over the frames (Edit → Undo reverts)")
        self.swap_button.clicked.connect(self._swap_clicked)
        rel.addWidget(self.swap_button)
        self.assign_button = QPushButton("Assign")
        self.assign_button.setToolTip("Give the selected marker's points over the frames to the "
                                      "marker chosen on the left (the selected one is left with a "
                                      "gap there), or a picked unlabelled point, followed through "
                                      "the frames, to that marker (Edit → Undo reverts)")
        self.assign_button.clicked.connect(self._assign_clicked)
        rel.addWidget(self.assign_button)
        lay.addLayout(rel)

        # Software GL (Mesa llvmpipe) is the common case on render nodes and CI: no MSAA
        # (5× the fill cost), one headlight instead of the light kit (2×); the snapshot
        # turns FXAA on for its stills; no 5 Hz auto-render timer: a change schedules a
        # paint (benchmarks/app_views.py measures the rates).
        self.plotter = QtInteractor(self, multi_samples=0, auto_update=False)
        self.plotter.remove_all_lights()
        self.plotter.add_light(pv.Light(light_type="headlight", intensity=0.9))
        self.plotter.set_background(BACKGROUND)
        lay.addWidget(self.plotter.interactor, 1)
        whites, blacks = keyboard_meshes()
        # the keyboard is context here: flat (unlit) and muted so the markers stand out
        self.key_actors = [
            self.plotter.add_mesh(whites, color=(0.50, 0.50, 0.47), lighting=False, reset_camera=False),
            self.plotter.add_mesh(blacks, color=(0.16, 0.16, 0.17), lighting=False, reset_camera=False),
            self.plotter.add_mesh(keyboard_frame_mesh(), color=(0.22, 0.19, 0.17), lighting=False,
                                  reset_camera=False),
            self.plotter.add_mesh(key_separators(), color=(0.22, 0.22, 0.22), line_width=1.5,
                                  lighting=False, reset_camera=False),
        ]
        self.l_paths = Layer(self.plotter, rgb=True, line_width=2.5)
        self.l_filled_paths = Layer(self.plotter, color=FILLED_RGB, line_width=2.0, opacity=0.9)
        self.l_gaps = Layer(self.plotter, color=GAP_RGB, line_width=3.0)
        self.l_points = Layer(self.plotter, rgb=True, render_points_as_spheres=True, point_size=11)
        self.l_filled = Layer(self.plotter, rgb=True, render_points_as_spheres=False, point_size=1,
                              style="wireframe", line_width=2)
        self.l_raw = Layer(self.plotter, color=(0.75, 0.75, 0.75), render_points_as_spheres=True,
                           point_size=8)
        self.l_unlabelled = Layer(self.plotter, color=(1.0, 0.55, 0.1), render_points_as_spheres=True,
                                  point_size=9)
        self.l_missing = Layer(self.plotter, color=GAP_RGB, render_points_as_spheres=True,
                               point_size=14, opacity=0.45)
        self.l_selected = Layer(self.plotter, color=(1.0, 1.0, 0.3), render_points_as_spheres=True,
                                point_size=18, opacity=0.6)
        self._cube = pv.Cube(x_length=7, y_length=7, z_length=7)
        self._label_actor = None
        self.placeholder = self.plotter.add_text("no capture in this session", position="upper_left",
                                                 font_size=10, color="#aaaaaa")
        # which clock the capture runs on, and the frame shown (the bar's title is often cut)
        self.clock_text = self.plotter.add_text("", position="lower_left", font_size=8, color="#c8c8c8")
        self.captures: dict[str, Capture] = {}
        self.capture: Capture | None = None
        self.kind: str | None = None
        self.time = 0.0
        self.selected_marker: str | None = None
        self.source: Capture | None = None  # the capture the labeller read (unlabelled points)
        self.picked_point: tuple[int, np.ndarray] | None = None  # (source frame, xyz)
        # a ghost the triage went to: its source frames (first, last); its unlabelled
        # points are drawn selected while the time is inside
        self.ghost_frames: tuple[int, int] | None = None
        self._colours: list[tuple] = []
        self.clock_map = ClockMap.identity()
        self._focus, self._span = None, None
        self._frame_mask: np.ndarray | None = None
        self._follow_marker: int | None = None  # follow one marker after focusing it
        set_camera(self.plotter, "player")
        try:
            self.plotter.enable_point_picking(callback=self._picked, show_message=False,
                                              left_clicking=True, show_point=False)
        except Exception:  # picking is a convenience; the view works without it
            pass

    def _redraw(self) -> None:
        """Schedule one repaint: the render happens in the widget's paint event, so a
        burst of timeline changes renders once, not once per change and once more when
        Qt paints (screenshots render by themselves)."""
        self.plotter.update()

    # ------------------------------------------------------------------- data
    def set_captures(self, captures: dict[str, Capture], prefer: str | None = None,
                     keep: bool = True) -> None:
        """Show these captures; keep the one shown (if `keep` and still there) or `prefer`."""
        self.captures = dict(captures)
        # the labeller reads the raw capture when there is one (plugins/labeller/stage.py)
        self.source = self.captures.get("raw_capture") or self.captures.get("system_capture")
        self.picked_point = None
        current = self.kind if keep and self.kind in self.captures else prefer
        self.which.blockSignals(True)
        self.which.clear()
        for k, c in self.captures.items():
            self.which.addItem(f"{CAPTURE_TITLES.get(k, k)} ({c.n_markers} markers)", k)
        if current is not None:
            self.which.setCurrentIndex(max(self.which.findData(current), 0))
        self.which.blockSignals(False)
        self._use(self.which.currentData())

    def _which_changed(self, _i: int) -> None:
        self._use(self.which.currentData())
        self.captureChanged.emit(self.capture)

    def _use(self, kind: str | None) -> None:
        self.kind = kind
        self.capture = self.captures.get(kind) if kind else None
        c = self.capture
        if c is None:
            self._focus, self._span = None, None
            set_camera(self.plotter, "player")
            self.placeholder.SetVisibility(True)
            self.title.setText("<b>Trajectories</b> — no capture")
            self.clock_text.SetText(0, "")
            for l in (self.l_paths, self.l_filled_paths, self.l_gaps, self.l_points, self.l_filled,
                      self.l_raw, self.l_selected, self.l_missing, self.l_unlabelled):
                l.set(None)
            self._redraw()
            return
        self.picked_point = None
        self.placeholder.SetVisibility(False)
        self._colours = [marker_rgb(n) for n in c.names]
        self._present = c.present
        self.swap_with.clear()
        if not c.is_raw:
            self.swap_with.addItems(c.names)
        for sb in (self.swap_start, self.swap_end):
            sb.setRange(0, c.n_frames - 1)  # frame indices of the loaded capture
        n_gaps = len(c.gaps()) if not c.is_raw else 0
        n_filled = int(c.filled.sum())
        self._title_text = (f"<b>Trajectories</b> — {CAPTURE_TITLES.get(kind, kind)}: {c.n_markers} "
                            f"{'slots' if c.is_raw else 'markers'}, {c.n_frames} frames @ {c.rate:g} Hz"
                            + ("" if c.is_raw else f", {n_gaps} gaps, {n_filled} filled points"))
        self._frame_mask = hand_marker_mask(c.names)
        self._show_title()
        self._fit_camera()
        self.update_frame()

    @property
    def clock(self) -> str:
        """'capture' or 'audio': the clock the shown capture's frames run on."""
        return clock_of(self.kind)

    def set_clock_map(self, clock_map: ClockMap | None) -> None:
        """The capture ↔ audio map (from the sync report) used to show a capture-clock
        capture at the timeline's (audio) time."""
        self.clock_map = clock_map or ClockMap.identity()
        if self.capture is not None:
            self._show_title()
            self.update_frame()

    def _show_title(self) -> None:
        text = getattr(self, "_title_text", "<b>Trajectories</b>")
        desc = self.clock_map.describe(self.clock)
        self.title.setText(f"{text} — <i>{desc}</i>")
        self._clock_desc = f"{CAPTURE_TITLES.get(self.kind, self.kind)} capture · {desc}"
        self.title.setToolTip(f"Shows the {CAPTURE_TITLES.get(self.kind, self.kind)} capture on the {desc}")

    def framing(self) -> tuple[np.ndarray, tuple[float, float]] | None:
        """Focus and span of the hands around the current time (±1.5 s), or None."""
        c = self.capture
        if c is None or c.n_frames == 0:
            return None
        f = min(max(self.frame_at(self.time), 0), c.n_frames - 1)
        box = framing_box(c, f, int(round(1.5 * c.rate)), self._frame_mask)
        if box is None:  # nothing around now: the whole take
            box = framing_box(c, c.n_frames // 2, c.n_frames, self._frame_mask)
        return None if box is None else frame_span(*box)

    def _fit_camera(self, preset: str = "player") -> None:
        self._follow_marker = None
        fr = self.framing()
        if fr is None:
            self._focus, self._span = None, None
            set_camera(self.plotter, preset)
            return
        self._focus, self._span = fr
        set_camera(self.plotter, preset, *fr)

    def camera(self, preset: str) -> None:
        """A camera preset framed on the hands at the current time."""
        self._fit_camera(preset)
        self._redraw()

    def _follow(self, force: bool = False) -> None:
        """Move the camera with the hands (same direction and distance) when their box
        centre has left the middle of the frame, or always when `force`."""
        if self._focus is None or self.capture is None:
            return
        if self._follow_marker is not None:
            c = self.capture
            f = min(max(self.frame_at(self.time), 0), c.n_frames - 1)
            p = c.positions[f, self._follow_marker] if self._follow_marker < c.n_markers else None
            if p is None or not np.isfinite(p).all():
                return
            centre = np.asarray(p, dtype=float)
        else:
            fr = self.framing()
            if fr is None:
                return
            centre = fr[0]
        delta = centre - self._focus
        if not force and abs(delta[0]) < 0.2 * self._span[0] and abs(delta[1]) < 0.3 * self._span[1]:
            return
        cam = self.plotter.camera
        pos, foc = np.array(cam.position), np.array(cam.focal_point)
        cam.position = tuple(pos + delta)
        cam.focal_point = tuple(foc + delta)
        self._focus = centre

    def _keys_toggled(self, on: bool) -> None:
        for a in self.key_actors:
            a.SetVisibility(on)
        self._redraw()

    # ------------------------------------------------------------------- time
    def frame_at(self, t: float) -> int:
        """Frame index of the shown capture at timeline (audio) time `t`, through the
        clock map for a capture-clock capture."""
        c = self.capture
        if c is None:
            return 0
        tc = self.clock_map.time_on(self.clock, t)
        return int(round(tc * c.rate)) - c.first_frame

    def time_of_frame(self, frame: int) -> float:
        """Timeline (audio) time of a frame index of the shown capture."""
        c = self.capture
        if c is None:
            return 0.0
        return self.clock_map.audio_time(self.clock, (frame + c.first_frame) / c.rate)

    def set_time(self, t: float) -> None:
        self.time = t
        self.update_frame()

    def update_frame(self) -> None:
        c = self.capture
        if c is None:
            return
        f = self.frame_at(self.time)
        inside = 0 <= f < c.n_frames
        fi = min(max(f, 0), c.n_frames - 1)
        pos = c.positions[fi]
        present = getattr(self, "_present", None)
        if present is None or present.shape[0] != c.n_frames:
            present = self._present = c.present
        pres = present[fi] & inside
        tc = self.clock_map.time_on(self.clock, self.time)
        self.clock_text.SetText(0, f"{getattr(self, '_clock_desc', '')}\n"
                                 f"frame {f} of {c.n_frames} · {self.clock} time {tc:.3f} s"
                                 + ("" if inside else " (outside the capture)"))
        if c.is_raw:
            self.l_raw.set(points(pos[pres]))
            for l in (self.l_paths, self.l_filled_paths, self.l_gaps, self.l_points, self.l_filled,
                      self.l_missing, self.l_unlabelled):
                l.set(None)
            self._redraw()
            return
        half = int(round(self.window.value() * c.rate))
        pieces, gaps = window_geometry(c, f, half, present)
        measured = [p for p in pieces if not p.filled]
        filled = [p for p in pieces if p.filled]
        self.l_paths.set(polylines([p.points for p in measured], [self._colours[p.marker] for p in measured]))
        self.l_filled_paths.set(polylines([p.points for p in filled]))
        dash = [dashes(g.before, g.after) for g in gaps if g.before is not None and g.after is not None]
        self.l_gaps.set(segments(np.concatenate(dash)) if dash else None)
        # where a marker missing now would be, interpolated across its gap
        where = []
        for g in gaps:
            if g.before is not None and g.after is not None and g.first_missing <= f <= g.last_missing:
                a = (f - g.first_missing + 1) / (g.last_missing - g.first_missing + 2)
                where.append(g.before + a * (g.after - g.before))
        self.l_missing.set(points(np.array(where)) if where else None)
        filled_now = pres & c.filled[fi]
        meas_now = pres & ~c.filled[fi]
        rgb = np.array(self._colours) if self._colours else np.zeros((0, 3))
        self.l_points.set(points(pos[meas_now], rgb[meas_now]))
        if filled_now.any():
            cubes = points(pos[filled_now], rgb[filled_now]).glyph(geom=self._cube, scale=False, orient=False)
            self.l_filled.set(cubes)
        else:
            self.l_filled.set(None)
        loose = self.unlabelled_now() if inside else np.zeros((0, 3))
        self.l_unlabelled.set(points(loose) if len(loose) else None)
        self._draw_selected(fi, pres)
        if self.follow.isChecked():
            self._follow()
        self._redraw()

    def source_frame(self) -> int | None:
        """Frame of the labeller's input capture at the current time (same clock as the
        labelled capture), or None when there is none or the time is outside it."""
        c, s = self.capture, self.source
        if c is None or s is None or self.kind != "labelled":
            return None
        f = self.frame_at(self.time) + c.first_frame - s.first_frame
        return f if 0 <= f < s.n_frames else None

    def unlabelled_now(self) -> np.ndarray:
        """k × 3: the unlabelled points at the current time (empty unless the labelled
        capture is shown with its input capture and the layer is on)."""
        f = self.source_frame()
        if f is None or not self.show_unlabelled.isChecked():
            return np.zeros((0, 3))
        return unlabelled_points(self.source, self.capture, f)

    # -------------------------------------------------------------- selection
    def _picked(self, point, *_args) -> None:
        """A click in the scene: select the marker, or the unlabelled point, nearest to
        the picked point now."""
        c = self.capture
        if c is None or point is None or c.is_raw:
            return
        p = np.asarray(point, dtype=float)
        f = min(max(self.frame_at(self.time), 0), c.n_frames - 1)
        d = np.linalg.norm(c.positions[f] - p, axis=1)
        d = np.where(np.isfinite(d), d, np.inf)
        j = int(np.argmin(d))
        loose = self.unlabelled_now()
        if len(loose):
            dl = np.linalg.norm(loose - p, axis=1)
            k = int(np.argmin(dl))
            if dl[k] <= 25.0 and dl[k] < d[j]:
                self.pick_unlabelled(loose[k])
                return
        if d[j] <= 25.0:
            self.select_marker(c.names[j])
            self.markerPicked.emit(c.names[j])

    def pick_unlabelled(self, point) -> None:
        """Select an unlabelled point at the current time (to assign it to a marker)."""
        f = self.source_frame()
        if f is None:
            return
        self.picked_point = (f, np.asarray(point, dtype=float))
        self.selected_marker = None
        x, y, z = self.picked_point[1]
        self.sel_label.setText(f"unlabelled point ({x:.0f}, {y:.0f}, {z:.0f}) at frame {f}: choose "
                               "its marker, then Assign")
        c = self.capture
        if c is not None and not (self.swap_start.value() or self.swap_end.value()):
            half = int(round(self.window.value() * c.rate))
            g = self.frame_at(self.time)
            self.set_swap_range(max(g - half, 0), g + half)
        self.update_frame()

    def set_swap_range(self, first: int, last: int) -> None:
        self.swap_start.setValue(int(first))
        self.swap_end.setValue(int(last))

    def _swap_clicked(self) -> None:
        a, b = self.selected_marker, self.swap_with.currentText()
        if not a or not b or a == b:
            self.sel_label.setText("select a marker, then the one to swap it with")
            return
        s, e = sorted((self.swap_start.value(), self.swap_end.value()))
        self.swapRequested.emit(a, b, s, e)

    def _assign_clicked(self) -> None:
        b = self.swap_with.currentText()
        if self.picked_point is not None and b:
            s, e = sorted((self.swap_start.value(), self.swap_end.value()))
            c, src = self.capture, self.source
            shift = c.first_frame - src.first_frame  # labelled rows → source frames
            f, p = self.picked_point
            self.picked_point = None
            self.assignPointRequested.emit(b, f, p, s + shift, e + shift)
            return
        a = self.selected_marker
        if not a or not b or a == b:
            self.sel_label.setText("select a point, then the marker to assign it to")
            return
        s, e = sorted((self.swap_start.value(), self.swap_end.value()))
        self.assignRequested.emit(a, b, s, e)

    def select_ghost(self, first: int, last: int) -> None:
        """Select the unlabelled points of a ghost (source frames `first`..`last`): drawn
        as the selection, the camera on them."""
        self.selected_marker = None
        self.picked_point = None
        self.ghost_frames = (int(first), int(last))
        self.sel_label.setText("selected <b>ghost</b> (unlabelled points)")
        loose = self.unlabelled_now()
        if len(loose):
            p = np.asarray(loose, dtype=float).mean(axis=0)
            self._follow_marker = None
            self._focus, self._span = p, (300.0, 200.0)
            set_camera(self.plotter, "player", p, (300.0, 200.0))
        self.update_frame()

    def select_marker(self, name: str | None, focus: bool = False) -> None:
        self.selected_marker = name
        self.ghost_frames = None
        if name:
            self.picked_point = None
        c = self.capture
        if name:
            self.sel_label.setText(f"selected <b>{name}</b>")
            if c is not None and not (self.swap_start.value() or self.swap_end.value()):
                f = self.frame_at(self.time)
                half = int(round(self.window.value() * c.rate))
                self.set_swap_range(max(f - half, 0), f + half)
        if c is None:
            return
        if focus and name in c.names:
            j = c.index(name)
            f = min(max(self.frame_at(self.time), 0), c.n_frames - 1)
            col = c.positions[:, j]
            ok = np.flatnonzero(np.isfinite(col).all(axis=1))
            if len(ok):
                k = ok[np.argmin(np.abs(ok - f))]
                p = col[k]
                self._focus, self._span = np.array(p, dtype=float), (300.0, 200.0)
                self._follow_marker = j
                set_camera(self.plotter, "player", p, (300.0, 200.0))
        self.update_frame()

    def _draw_selected(self, fi: int, pres: np.ndarray) -> None:
        c = self.capture
        if self._label_actor is not None:
            self.plotter.remove_actor(self._label_actor)
            self._label_actor = None
        name = self.selected_marker
        if self.picked_point is not None and self.source_frame() == self.picked_point[0]:
            self.l_selected.set(points(self.picked_point[1][None]))
            return
        if self.ghost_frames is not None and not name:
            g0, g1 = self.ghost_frames
            sf = self.source_frame()
            loose = self.unlabelled_now() if sf is not None and g0 <= sf <= g1 else np.zeros((0, 3))
            self.l_selected.set(points(loose) if len(loose) else None)
            return
        if c is None or name not in c.names:
            self.l_selected.set(None)
            return
        j = c.index(name)
        if pres[j]:
            p = c.positions[fi, j][None]
            self.l_selected.set(points(p))
            self._label_actor = self.plotter.add_point_labels(
                p, [name], font_size=12, text_color="white", shape_color="#333333",
                shape_opacity=0.7, always_visible=True, reset_camera=False, show_points=False)
        else:
            self.l_selected.set(None)

    # ------------------------------------------------------------------ tests
    def counts(self) -> dict[str, int]:
        return {"points": self.l_points.n_points, "paths": self.l_paths.n_points,
                "filled_paths": self.l_filled_paths.n_points, "gaps": self.l_gaps.n_points,
                "filled_points": self.l_filled.n_points, "raw": self.l_raw.n_points,
                "missing_now": self.l_missing.n_points, "unlabelled": self.l_unlabelled.n_points}
