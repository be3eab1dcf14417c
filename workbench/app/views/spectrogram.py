"""Spectrogram view: a constant-Q spectrogram on a log-frequency axis labelled with note
names (pyqtgraph ImageItem, computed in a worker), the detected onsets overlaid and
coloured by confidence (pitches on hover), the truth onsets optionally, the selected
event's onset draggable (an undoable edit), its weight curve W_i(t) below, and a
keystroke lane (keystrokes against onsets, before and after sync)."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PyQt6.QtCore import pyqtSignal
from PyQt6.QtWidgets import QSizePolicy, QCheckBox, QHBoxLayout, QLabel, QVBoxLayout, QWidget

from ...model import Onsets, Recording, Score
from ...model.keyboard import HIGHEST_MIDI, LOWEST_MIDI, note_name
from ..colors import confidence_rgb
from ..compute import (Spectrogram, compute_spectrogram, event_times, keystroke_stats, note_ticks,
                       sync_error_rgb)
from ..jobs import JobManager


def _note_axis(plot: pg.PlotItem) -> None:
    major, minor = note_ticks()
    ax = plot.getAxis("left")
    ax.setTicks([major, minor])
    ax.setLabel("pitch (log frequency)")


class SpectrogramView(QWidget):
    eventSelected = pyqtSignal(int)
    onsetMoved = pyqtSignal(int, float, float)  # event, old time, new time
    seekRequested = pyqtSignal(float)

    def __init__(self, jobs: JobManager, parent=None) -> None:
        super().__init__(parent)
        self.jobs = jobs
        self.spec: Spectrogram | None = None
        self.onsets: Onsets | None = None
        self.truth: Onsets | None = None
        self.score: Score | None = None
        self.selected: int | None = None
        self._token = 0
        self._job = None
        self.time = 0.0

        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        bar = QHBoxLayout()
        bar.setContentsMargins(4, 2, 4, 2)
        self.title = QLabel("<b>Spectrogram</b>")
        self.title.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        self.title.setMinimumWidth(80)
        bar.addWidget(self.title, 1)
        self.readout = QLabel("")
        self.readout.setStyleSheet("font-family: monospace; color: #bbb;")
        bar.addWidget(self.readout)
        self.show_truth = QCheckBox("truth")
        self.show_truth.setToolTip("Show the true onsets of a synthesized session (cyan +)")
        self.show_truth.setChecked(True)
        self.show_truth.toggled.connect(self._draw_truth)
        bar.addWidget(self.show_truth)
        lay.addLayout(bar)

        self.glw = pg.GraphicsLayoutWidget()
        lay.addWidget(self.glw, 1)
        self.plot: pg.PlotItem = self.glw.addPlot(row=0, col=0)
        self.plot.setMenuEnabled(False)
        self.plot.hideButtons()
        _note_axis(self.plot)
        self.plot.showGrid(x=True, y=False, alpha=0.25)
        self.plot.getViewBox().setMouseEnabled(x=True, y=True)
        self.plot.setLimits(yMin=LOWEST_MIDI - 1, yMax=HIGHEST_MIDI + 1, xMin=-1)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.image.setColorMap(pg.colormap.get("inferno"))
        self.plot.addItem(self.image)
        self.placeholder = pg.TextItem("no audio in this session", color="#aaa", anchor=(0.5, 0.5))
        self.plot.addItem(self.placeholder)
        self.placeholder.setPos(5, 64)

        self.skipped = pg.ScatterPlotItem(symbol="o", size=9, pen=pg.mkPen("#bbb", width=1.2),
                                          brush=pg.mkBrush(0, 0, 0, 0), hoverable=True,
                                          tip=self._tip)
        self.truth_item = pg.ScatterPlotItem(symbol="+", size=15, pen=pg.mkPen("#7fe0ff", width=1.5),
                                             brush=pg.mkBrush("#7fe0ff"))
        self.scatter = pg.ScatterPlotItem(symbol="o", size=8, pen=pg.mkPen("#111", width=0.8),
                                          hoverable=True, hoverSize=12, tip=self._tip)
        self.scatter.sigClicked.connect(self._clicked)
        self.skipped.sigClicked.connect(self._clicked)
        # the onsets before a live parameter change, faint, beside the new ones
        self.previous = pg.ScatterPlotItem(symbol="o", size=11, pen=pg.mkPen(255, 255, 255, 110, width=1.2),
                                           brush=pg.mkBrush(0, 0, 0, 0))
        for it in (self.truth_item, self.previous, self.skipped, self.scatter):
            self.plot.addItem(it)
        self.selected_line = pg.InfiniteLine(angle=90, movable=True,
                                             pen=pg.mkPen("#ffe14d", width=2),
                                             hoverPen=pg.mkPen("#fff38a", width=3),
                                             label="", labelOpts={"position": 0.96, "color": "#ffe14d"})
        self.selected_line.setVisible(False)
        self.selected_line.sigPositionChangeFinished.connect(self._onset_dragged)
        self.plot.addItem(self.selected_line)
        self.selected_spots = pg.ScatterPlotItem(symbol="o", size=14, pen=pg.mkPen("#ffe14d", width=2),
                                                 brush=pg.mkBrush(0, 0, 0, 0))
        self.plot.addItem(self.selected_spots)
        self.cursor = pg.InfiniteLine(angle=90, movable=True, pen=pg.mkPen("w", width=1))
        self.cursor.sigDragged.connect(lambda l: self.seekRequested.emit(max(l.value(), 0.0)))
        self.plot.addItem(self.cursor)

        # keystroke lane
        self.lane: pg.PlotItem = self.glw.addPlot(row=1, col=0)
        self.lane.setMenuEnabled(False)
        self.lane.hideButtons()
        self.lane.setXLink(self.plot)
        self.lane.setMouseEnabled(x=True, y=False)
        self.lane.getAxis("left").setTicks([[(2, "onsets"), (1, "after sync"), (0, "before")]])
        self.lane.setYRange(-0.5, 2.5, padding=0)
        # three rows of labels need ~16 px each above the time axis: a squeezed lane (the
        # Motion workspace gives the spectrogram's room to it) overlapped them
        self.lane.setMaximumHeight(110)
        self.lane_onsets = pg.ScatterPlotItem(symbol="t", size=8, pen=None, brush=pg.mkBrush("#ffd54f"))
        self.lane_capture = pg.ScatterPlotItem(symbol="s", size=6, pen=None, brush=pg.mkBrush("#b0b0b0"))
        self.lane_synced = pg.ScatterPlotItem(symbol="s", size=6, pen=None, brush=pg.mkBrush("#66bb6a"))
        self.lane_links = pg.PlotCurveItem(pen=pg.mkPen(120, 120, 120, 120), connect="pairs")
        self.lane_all_onsets = pg.ScatterPlotItem(symbol="|", size=10, pen=pg.mkPen(255, 213, 79, 90),
                                                  brush=None)
        self.lane_stats: dict = {"keystrokes": 0}
        for it in (self.lane_links, self.lane_all_onsets, self.lane_onsets, self.lane_capture,
                   self.lane_synced):
            self.lane.addItem(it)
        self.lane_cursor = pg.InfiniteLine(angle=90, pen=pg.mkPen("w", width=1))
        self.lane.addItem(self.lane_cursor)

        # weight curve
        self.wplot: pg.PlotItem = self.glw.addPlot(row=2, col=0)
        self.wplot.setMenuEnabled(False)
        self.wplot.hideButtons()
        self.wplot.setXLink(self.plot)
        self.wplot.setMouseEnabled(x=True, y=False)
        self.wplot.setMaximumHeight(110)
        self.wplot.setLabel("left", "W(t)")
        self.wplot.setLabel("bottom", "time", units="s")
        self.wcurve = self.wplot.plot([], [], pen=pg.mkPen("#4fc3f7", width=1.5),
                                      fillLevel=0, brush=pg.mkBrush(79, 195, 247, 50))
        self.wzero = pg.InfiniteLine(angle=0, pos=0, pen=pg.mkPen(120, 120, 120))
        self.wplot.addItem(self.wzero)
        self.wsel = pg.InfiniteLine(angle=90, pen=pg.mkPen("#ffe14d", width=1.5))
        self.wsel.setVisible(False)
        self.wplot.addItem(self.wsel)
        self.wcursor = pg.InfiniteLine(angle=90, pen=pg.mkPen("w", width=1))
        self.wplot.addItem(self.wcursor)
        self.wmsg = pg.TextItem("select an onset to see its weight curve", color="#999", anchor=(0.5, 0.5))
        self.wplot.addItem(self.wmsg, ignoreBounds=True)
        self.glw.ci.layout.setRowStretchFactor(0, 6)
        self.plot.scene().sigMouseMoved.connect(self._hover)
        self._set_lane_visible(False)

    # ------------------------------------------------------------------- audio
    def set_recording(self, rec: Recording | None) -> None:
        self._token += 1
        if self._job is not None:
            self._job.cancel()
        self.spec = None
        self.image.clear()
        if rec is None:
            self.placeholder.setText("no audio in this session")
            self.placeholder.setVisible(True)
            self._set_title("<b>Spectrogram</b> — no audio")
            return
        self.placeholder.setText("computing the spectrogram…")
        self.placeholder.setPos(min(rec.duration_s, 10) / 2, 64)
        self.placeholder.setVisible(True)
        self._set_title(f"<b>Spectrogram</b> — {rec.duration_s:.1f} s at {rec.rate} Hz (computing…)")
        token = self._token
        samples, rate = rec.samples, rec.rate
        self._job = self.jobs.submit(  # first in the queue: the longest load of a session
            "spectrogram", lambda progress: compute_spectrogram(samples, rate, progress=progress),
            on_done=lambda spec, tk=token: self._spectrogram_ready(spec, tk),
            on_error=lambda msg: self._set_title(f"<b>Spectrogram</b> — failed: {msg}"), priority=1)
        self.set_view_range(0.0, min(rec.duration_s, 10.0))

    def computing(self) -> bool:
        """Whether a spectrogram is being computed."""
        return self._job is not None and not self._job.done

    def _spectrogram_ready(self, spec: Spectrogram, token: int) -> None:
        if token != self._token:
            return
        self.spec = spec
        hi = float(np.percentile(spec.db, 99.8)) if spec.db.size else 0.0
        self.image.setImage(spec.db, levels=(hi - 60.0, hi), autoLevels=False)
        x, y, w, h = spec.rect()
        self.image.setRect(x, y, w, h)
        self.placeholder.setVisible(False)
        self._set_title(f"<b>Spectrogram</b> — constant-Q, {spec.bins_per_semitone} bins/semitone, "
                           f"hop {spec.hop_s * 1000:.1f} ms")
        self.plot.setLimits(xMax=x + w + 1)

    def has_image(self) -> bool:
        img = self.image.image
        return img is not None and img.size > 0

    # ------------------------------------------------------------------ onsets
    def set_score(self, score: Score | None) -> None:
        self.score = score
        if score is not None and len(score):
            ps = [p for e in score.events for p in e.pitches]
            self.plot.setYRange(max(min(ps) - 8, LOWEST_MIDI - 0.5), min(max(ps) + 14, HIGHEST_MIDI + 0.5),
                                padding=0)

    def set_onsets(self, onsets: Onsets | None) -> None:
        self.onsets = onsets
        spots, skipped = [], []
        if onsets is not None and len(onsets):
            rgb = (confidence_rgb(onsets.confidence) * 255).astype(int)
            times = onsets.times_s
            if self.score is not None and onsets.skipped.any():
                times_all, _ = event_times(self.score, onsets)
            else:
                times_all = None
            for i in range(len(onsets)):
                ev = int(onsets.events[i])
                pitches = onsets.pitches[i] or (self.score.events[ev].pitches
                                                if self.score is not None and ev < len(self.score) else ())
                if onsets.skipped[i] or not np.isfinite(times[i]):
                    if times_all is not None and ev < len(times_all):
                        for p in pitches:
                            skipped.append({"pos": (times_all[ev], p), "data": ev})
                    continue
                brush = pg.mkBrush(*rgb[i])
                for p in pitches:
                    spots.append({"pos": (times[i], p), "data": ev, "brush": brush})
        self.scatter.setData(spots)
        self.skipped.setData(skipped)
        if self.selected is not None:
            self.select_event(self.selected, emit=False)

    def set_previous_onsets(self, onsets: Onsets | None) -> None:
        """Faint rings where the onsets were before the last live change (None clears)."""
        spots = []
        if onsets is not None:
            for i in range(len(onsets)):
                t = float(onsets.times_s[i])
                if np.isfinite(t):
                    spots.extend({"pos": (t, p)} for p in onsets.pitches[i])
        self.previous.setData(spots)

    def n_previous_spots(self) -> int:
        return len(self.previous.data)

    def n_onset_spots(self) -> int:
        return len(self.scatter.data)

    def set_truth(self, truth: Onsets | None) -> None:
        self.truth = truth
        self._draw_truth()

    def _draw_truth(self, *_a) -> None:
        spots = []
        if self.truth is not None and self.show_truth.isChecked():
            for ev, t in zip(self.truth.events, self.truth.times_s):
                if not np.isfinite(t):
                    continue
                pitches = ()
                if self.score is not None and 0 <= ev < len(self.score):
                    pitches = self.score.events[ev].pitches
                for p in pitches or (LOWEST_MIDI,):
                    spots.append({"pos": (t, p)})
        self.truth_item.setData(spots)

    def _index_of(self, event: int) -> int | None:
        if self.onsets is None:
            return None
        hit = np.flatnonzero(self.onsets.events == event)
        return int(hit[0]) if len(hit) else None

    def _tip(self, x: float, y: float, data) -> str:
        ev = int(data)
        i = self._index_of(ev)
        pitches = ()
        if self.score is not None and 0 <= ev < len(self.score):
            pitches = self.score.events[ev].pitches
        elif i is not None:
            pitches = self.onsets.pitches[i]
        names = " ".join(note_name(p) for p in pitches)
        if i is None:
            return f"event {ev}\n{names}"
        conf = self.onsets.confidence[i]
        state = "skipped" if self.onsets.skipped[i] else f"{self.onsets.times_s[i]:.3f} s"
        extra = ""
        if self.truth is not None:
            ht = np.flatnonzero(self.truth.events == ev)
            if len(ht) and np.isfinite(self.truth.times_s[ht[0]]) and not self.onsets.skipped[i]:
                extra = f"\nerror {1000 * (self.onsets.times_s[i] - self.truth.times_s[ht[0]]):+.1f} ms vs truth"
        return f"event {ev} · {state}\n{names}\nconfidence {conf:.2f}{extra}"

    def _clicked(self, _item, points, _ev=None) -> None:
        if len(points):
            ev = int(points[0].data())
            self.select_event(ev)

    def select_event(self, event: int | None, emit: bool = True) -> None:
        self.selected = event
        i = None if event is None else self._index_of(event)
        if event is None or i is None or not np.isfinite(self.onsets.times_s[i]):
            self.selected_line.setVisible(False)
            self.selected_spots.setData([])
            self.wsel.setVisible(False)
        else:
            t = float(self.onsets.times_s[i])
            self.selected_line.setValue(t)
            self.selected_line.label.setFormat(f"event {event}")
            self.selected_line.setVisible(True)
            self.selected_spots.setData([{"pos": (t, p)} for p in self.onsets.pitches[i]])
            self.wsel.setValue(t)
            self.wsel.setVisible(True)
            self._line_start = t
        if emit and event is not None:
            self.eventSelected.emit(int(event))

    def _onset_dragged(self, line) -> None:
        if self.selected is None:
            return
        i = self._index_of(self.selected)
        if i is None:
            return
        old = float(self.onsets.times_s[i])
        new = float(line.value())
        if abs(new - old) > 1e-4:
            self.onsetMoved.emit(int(self.selected), old, new)

    # ----------------------------------------------------------- weight curve
    def set_weight_curve(self, times: np.ndarray | None, values: np.ndarray | None,
                         message: str = "") -> None:
        if times is None or values is None or len(times) == 0:
            self.wcurve.setData([], [])
            self.wmsg.setText(message or "no weight curve")
            self.wmsg.setVisible(True)
            vr = self.plot.getViewBox().viewRange()[0]
            self.wmsg.setPos(0.5 * (vr[0] + vr[1]), 0.5)
            self.wplot.setYRange(0, 1)
            return
        self.wmsg.setVisible(False)
        self.wcurve.setData(np.asarray(times), np.asarray(values))
        self.wplot.enableAutoRange(axis="y")

    def weight_points(self) -> int:
        x, _ = self.wcurve.getData()
        return 0 if x is None else len(x)

    # -------------------------------------------------------------- keystrokes
    def _set_lane_visible(self, on: bool) -> None:
        self._lane_wanted = on
        self.lane.setVisible(on)
        if getattr(self, "lane_only", False):
            self.setVisible(on)

    def _set_title(self, text: str) -> None:
        self._spec_title = text
        if not getattr(self, "lane_only", False):
            self.title.setText(text)

    def set_lane_only(self, on: bool) -> None:
        """Reduce the view to its keystroke lane (the Motion workspace) or show it whole.
        Reduced, the view shows only while there are keystrokes to draw."""
        self.lane_only = bool(on)
        self.plot.setVisible(not on)
        # a hidden item still takes its row in a graphics layout: give the lane the room
        self.plot.setMaximumHeight(0 if on else 16777215)
        self.wplot.setVisible(not on)
        self.show_truth.setVisible(not on)
        self.title.setText("<b>Keystrokes</b> — before and after the sync, against the onsets"
                           if on else getattr(self, "_spec_title", "<b>Spectrogram</b>"))
        self.lane.setMaximumHeight(16777215 if on else 110)
        # reduced, the lane's three row labels need ~18 px each besides its summary line and
        # time axis: squeezed to the workspace's share they overlapped
        self.setMinimumHeight(175 if on else 0)
        self.lane.setLabel("bottom", "time", units="s") if on else self.lane.setLabel("bottom", None)
        if on:
            self.setVisible(getattr(self, "_lane_wanted", False))

    def set_keystrokes(self, keystrokes, onsets: Onsets | None, frame_s: float = 1 / 120) -> None:
        """Keystrokes against onsets: the capture-clock times (before the sync), the synced
        times (after it, coloured by their distance to the onset: green within a capture
        frame), the onsets, and links between a keystroke's three places; every detected
        onset is a faint tick so unmatched ones show."""
        if not keystrokes:
            self._set_lane_visible(False)
            self.lane_stats = {"keystrokes": 0}
            return
        self._set_lane_visible(True)
        cap = [(k.capture_time_s, 0) for k in keystrokes if k.capture_time_s is not None]
        ons = [(k.onset_s, 2) for k in keystrokes if k.onset_s is not None]
        syn_ks = [k for k in keystrokes if k.synced_time_s is not None]
        err = np.array([np.nan if k.onset_s is None else k.synced_time_s - k.onset_s for k in syn_ks])
        rgb = sync_error_rgb(err, frame_s)
        syn = [{"pos": (k.synced_time_s, 1), "brush": pg.mkBrush(*c)} for k, c in zip(syn_ks, rgb)]
        self.lane_capture.setData(pos=cap) if cap else self.lane_capture.setData([])
        self.lane_synced.setData(syn)
        self.lane_onsets.setData(pos=ons) if ons else self.lane_onsets.setData([])
        all_on = []
        if onsets is not None and len(onsets):
            all_on = [(float(t), 2) for t, sk in zip(onsets.times_s, onsets.skipped)
                      if not sk and np.isfinite(t)]
        self.lane_all_onsets.setData(pos=all_on) if all_on else self.lane_all_onsets.setData([])
        xs, ys = [], []
        for k in keystrokes:
            if k.synced_time_s is not None and k.onset_s is not None:
                xs += [k.synced_time_s, k.onset_s]
                ys += [1, 2]
            if k.capture_time_s is not None and k.synced_time_s is not None:
                xs += [k.capture_time_s, k.synced_time_s]
                ys += [0, 1]
        self.lane_links.setData(np.array(xs, float), np.array(ys, float))
        st = keystroke_stats(keystrokes)
        self.lane_stats = st

        def ms(v):
            return "–" if v is None else f"{1000 * v:.0f} ms" if v >= 0.0995 else f"{1000 * v:.1f} ms"

        self.lane.setTitle(
            f"<span style='font-size:8pt;color:#bbb'>keystrokes {st['detected']}/{st['keystrokes']} · "
            f"before sync |capture − onset| median {ms(st['before_median_s'])}, max {ms(st['before_max_s'])}"
            f" · after sync median {ms(st['after_median_s'])}, max {ms(st['after_max_s'])}</span>")

    # -------------------------------------------------------------------- time
    def set_view_range(self, t0: float, t1: float) -> None:
        self.plot.setXRange(t0, t1, padding=0)

    def set_time(self, t: float, follow: bool = True) -> None:
        self.time = t
        for line in (self.cursor, self.wcursor, self.lane_cursor):
            line.blockSignals(True)
            line.setValue(t)
            line.blockSignals(False)
        if follow:
            lo, hi = self.plot.getViewBox().viewRange()[0]
            if t < lo or t > hi:
                w = hi - lo
                self.set_view_range(t - 0.2 * w, t + 0.8 * w)

    def _hover(self, pos) -> None:
        vb = self.plot.getViewBox()
        if not self.plot.sceneBoundingRect().contains(pos):
            return
        p = vb.mapSceneToView(pos)
        m = p.y()
        if LOWEST_MIDI - 0.5 <= m <= HIGHEST_MIDI + 0.5:
            midi = int(round(m))
            hz = 440.0 * 2 ** ((m - 69) / 12)
            self.readout.setText(f"{p.x():7.3f} s  {note_name(midi):>4} ({hz:7.1f} Hz)")
