"""`pianocg snapshot SESSION -o DIR`: the real main window and each view rendered to PNG
headless: `window.png`, `spectrogram.png`, `trajectories.png`, `playback.png`,
`score.png`.

Qt widgets are grabbed with `QWidget.grab()`; the VTK views' pixels come from their
render windows' screenshots, painted into the grab where the render widget sits (a
grab of an OpenGL surface is not reliable on every platform). With no display, a
virtual X display (Xvfb through pyvirtualdisplay) is started for the run: VTK needs an
OpenGL context, which Qt's offscreen platform does not give it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from ..errors import InputError

VIEW_FILES = ("window.png", "spectrogram.png", "trajectories.png", "playback.png", "score.png")


def ensure_display():
    """Start a virtual display when there is none; returns it (or None) to stop later."""
    if sys.platform != "linux" or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return None
    try:
        from pyvirtualdisplay import Display

        d = Display(visible=False, size=(1920, 1200), color_depth=24)
        d.start()
        os.environ.setdefault("QT_QPA_PLATFORM", "xcb")
        return d
    except Exception:
        # no Xvfb: Qt's offscreen platform still renders the Qt views; VTK may not.
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
        return None


def _grab(widget, plotters=()):
    """A QPixmap of `widget` with each plotter's render-window screenshot painted in."""
    from PyQt6.QtGui import QImage, QPainter

    pm = widget.grab()
    if not plotters:
        return pm
    p = QPainter(pm)
    for plotter in plotters:
        try:
            plotter.render()
            img = plotter.screenshot(None, return_img=True)
        except Exception:
            continue
        if img is None:
            continue
        img = np.ascontiguousarray(img[..., :3])
        h, w = img.shape[:2]
        qimg = QImage(img.data, w, h, 3 * w, QImage.Format.Format_RGB888)
        inter = plotter.interactor if hasattr(plotter, "interactor") else plotter
        top_left = inter.mapTo(widget, inter.rect().topLeft()) if inter is not widget else inter.rect().topLeft()
        p.drawImage(top_left.x(), top_left.y(), qimg.scaled(inter.width(), inter.height()))
    p.end()
    return pm


def write_pngs(win, out: Path) -> list[Path]:
    """`window.png` and one PNG per view the current workspace shows."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    win.playback.leave_fast()  # the stills come from the full-size render
    plotters = tuple(v.plotter for v in (win.trajectories, win.playback) if v.isVisible())
    shots = {
        "window.png": (win, plotters),
        "spectrogram.png": (win.spectrogram, ()),
        "trajectories.png": (win.trajectories, (win.trajectories.plotter,)),
        "playback.png": (win.playback, (win.playback.plotter,)),
        "score.png": (win.score_view, ()),
    }
    shots = {k: v for k, v in shots.items() if k == "window.png" or v[0].isVisible()}
    for pl in plotters:  # stills get anti-aliasing; interactive rendering goes without
        pl.enable_anti_aliasing("fxaa")
    written = []
    for name, (widget, pl) in shots.items():
        pm = _grab(widget, pl)
        path = out / name
        tmp = path.with_name(f".{name}.tmp.png")
        if not pm.save(str(tmp), "PNG"):
            raise InputError(path, "could not write the PNG")
        os.replace(tmp, path)
        written.append(path)
    for pl in plotters:
        pl.disable_anti_aliasing()
    return written


def interesting_time(win, near_gap: bool = True) -> float:
    """Where a snapshot shows most: a few seconds into the music, where the capture
    has data and, if any (and `near_gap`), near the first gap."""
    d = win.data
    t = 0.0
    if d.onsets is not None and np.isfinite(d.onsets.times_s).any():
        ts = d.onsets.times_s[np.isfinite(d.onsets.times_s)]
        t = float(ts[min(len(ts) - 1, max(len(ts) // 6, 0))])
    elif d.score is not None and len(d.score):
        nt = d.score.nominal_times()
        t = float(nt[min(len(nt) - 1, len(nt) // 6)])
    cap = win.trajectories.capture
    if near_gap and cap is not None and not cap.is_raw:
        gaps = cap.gaps()
        if gaps:
            _m, s, e = min(gaps, key=lambda g: g[1])
            t = (cap.first_frame + (s + e) / 2) / cap.rate
    return min(t, win.timeline.model.duration)


def snapshot(session: str, out: str, time_s: float | None = None, size=(1600, 1000),
             workspace: str | None = None) -> int:
    """Open the session in the real window (in `workspace`, else the overview), let every
    load finish, and write the PNGs; prints each file and the main view's share."""
    from ..session import Session
    from .workspaces import workspace as find_workspace

    root = Path(session)
    Session(root)  # bad session -> InputError -> one line, exit status 2 (before any window)
    try:
        ws = find_workspace(workspace or "overview")
    except ValueError as exc:
        raise InputError(None, str(exc)) from None
    display = ensure_display()
    from PyQt6.QtWidgets import QApplication

    from .main import MainWindow, _style

    app = QApplication.instance() or QApplication(sys.argv[:1])
    _style(app)
    win = MainWindow(root, dialogs=False, workspace=ws.name)
    win.resize(*size)
    win.show()
    app.processEvents()
    win.settle(120.0)
    win.set_workspace(ws.name)  # the shares once the window has its size
    t = interesting_time(win, near_gap=ws.name in ("labelling", "overview")) if time_s is None \
        else float(time_s)
    win.timeline.set_time(t)
    if win.selected_event is None and win.data.onsets is not None and len(win.data.onsets):
        i = int(np.argmin(np.abs(np.nan_to_num(win.data.onsets.times_s, nan=1e9) - t)))
        win.select_event(int(win.data.onsets.events[i]))
    win.spectrogram.set_view_range(max(t - 3.0, 0.0), max(t - 3.0, 0.0) + 9.0)
    win.score_view.set_view_range(max(t - 3.0, 0.0), max(t - 3.0, 0.0) + 9.0)
    win.settle(60.0)
    for _ in range(5):
        app.processEvents()
    if ws.name == "labelling" and win.trajectories.capture is not None:
        worst = win.problems.step(1)  # the worst finding, as F8 shows it
        if worst is not None and worst.time_s is None and worst.frame is None:
            win.timeline.set_time(t)
    win.settle(60.0)
    for _ in range(5):
        app.processEvents()
    written = write_pngs(win, Path(out))
    for p in written:
        print(p)
    share = win.main_view_share()
    print(f"{ws.name}: the main view ({ws.main}) takes {share * 100:.0f}% of the "
          f"{win.width()}×{win.height()} window")
    for m in win.errors:
        print(f"note: {m}", file=sys.stderr)
    win.close()
    app.processEvents()
    if display is not None:
        # Qt keeps its X connection until the interpreter tears it down; stopping the
        # server first would make that teardown fail. End the process here instead.
        sys.stdout.flush()
        sys.stderr.flush()
        display.stop()
        os._exit(0)
    return 0
