"""How long `pianocg open` takes to show something, for `benchmarks/app_views.py`.

With `PIANOCG_REPORT_FIRST_PAINT` set, `run_app` calls `report_first_paint`: the window
prints one line when it paints its first frame (`first-frame`), one when the current
workspace's main view has painted with the data it draws (`view-shown`; the rest of the
session may still be loading) and one when all of the session's data has loaded, every
job has ended and the main view has painted (`session-shown`), each with the
seconds since the process started and the CPU seconds it has used (`cpu=`: what the
start costs, whatever else the machine is doing); with the variable set to `exit` it then quits. The
benchmark reads the lines as they come, so the figures include the interpreter's start,
the imports and the window's construction — what a user waits for.
"""

from __future__ import annotations

import os
import sys
import time

from PyQt6.QtCore import QEvent, QObject, QTimer
from PyQt6.QtWidgets import QApplication


def process_age_s() -> float:
    """Seconds since this process started (from /proc; the monotonic clock elsewhere)."""
    try:
        import psutil

        return time.time() - psutil.Process(os.getpid()).create_time()
    except Exception:
        return time.perf_counter()


class _FirstPaint(QObject):
    def __init__(self, win, quit_after: bool) -> None:
        super().__init__(win)
        self.win, self.quit_after = win, quit_after
        self.first = self.view_shown = False
        self.poll = QTimer(self)
        self.poll.setInterval(10)
        self.poll.timeout.connect(self._check_loaded)

    def eventFilter(self, obj, ev) -> bool:
        if ev.type() == QEvent.Type.Paint and not self.first:
            self.first = True
            print(f"first-frame {process_age_s():.3f} cpu={time.process_time():.3f}", flush=True)
            self.poll.start()
        return False

    def _paint_main_view(self) -> None:
        view = self.win.main_view()
        view.repaint()
        for pl in (getattr(view, "plotter", None),):
            if pl is not None:
                pl.render()
        QApplication.processEvents()

    def _main_view_drawn(self) -> bool:
        """Whether the main view has what it draws (the spectrogram: its image too)."""
        w = self.win
        if w.workspaces.current.main == "spectrogram" and w.data.audio is not None:
            return w.spectrogram.has_image()
        return True

    def _report(self, moment: str) -> None:
        print(f"{moment} {process_age_s():.3f} cpu={time.process_time():.3f} "
              f"workspace={self.win.workspaces.current.name}", flush=True)

    def _check_loaded(self) -> None:
        w = self.win
        if w.session is not None and w.loads_shown and not self.view_shown and self._main_view_drawn():
            self.view_shown = True
            self._paint_main_view()
            self._report("view-shown")
        if w.jobs.jobs or w.session is None or w.data is None:
            return
        self.poll.stop()
        self._paint_main_view()
        if not self.view_shown:  # everything came at once
            self.view_shown = True
            self._report("view-shown")
        self._report("session-shown")
        sys.stdout.flush()
        if self.quit_after:
            QTimer.singleShot(0, w.close)
            QTimer.singleShot(50, QApplication.instance().quit)


class _AfterPaint(QObject):
    def __init__(self, win, fn) -> None:
        super().__init__(win)
        self.fn, self.done = fn, False
        QTimer.singleShot(3000, self._run)  # never painted (hidden, minimised): open anyway

    def eventFilter(self, obj, ev) -> bool:
        if ev.type() == QEvent.Type.Paint and not self.done:
            QTimer.singleShot(0, self._run)  # after this paint has been shown
        return False

    def _run(self) -> None:
        if not self.done:
            self.done = True
            self.fn()


def open_after_first_paint(win, fn) -> None:
    """Call `fn` once `win` has painted its first frame (at the latest after 3 s)."""
    f = _AfterPaint(win, fn)
    win.installEventFilter(f)
    win._after_first_paint = f


def report_first_paint(win) -> None:
    """Print when `win` first paints and when its session shows (see the module docstring)."""
    f = _FirstPaint(win, os.environ.get("PIANOCG_REPORT_FIRST_PAINT", "") == "exit")
    win.installEventFilter(f)
    win._first_paint_reporter = f
