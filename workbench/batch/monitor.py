"""The terminal progress display of a batch: one line per session (its state and current
stage), the done / running / failed counts, redrawn in place on a terminal.

On a terminal the block of lines is redrawn at most `REDRAW_EVERY_S` apart; when stderr
is a file or a pipe (a render farm's log), one plain line is printed per change of a
stage's state instead, so the log reads as a history. Events arrive from the Dask
client's thread, so every method takes the display's lock.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import TextIO

from .cluster import ClusterInfo
from .plan import SessionPlan
from .task import StageOutcome

REDRAW_EVERY_S = 0.25
BAR_WIDTH = 20


class _Row:
    """What the display knows of one session."""

    def __init__(self, plan: SessionPlan) -> None:
        self.label = plan.label
        self.total = len(plan.stages)
        self.finished = 0  # stages ran or served
        self.stage: str | None = None  # the one running now
        self.fraction = 0.0
        self.state = "failed" if plan.error else ("waiting" if plan.stages else "done")
        self.error = plan.error

    def line(self, width: int) -> str:
        if self.state == "running" and self.stage:
            n = int(round(self.fraction * BAR_WIDTH))
            what = f"{self.stage} [{'#' * n}{'-' * (BAR_WIDTH - n)}] {self.fraction * 100:3.0f}%"
        elif self.state == "failed":
            what = f"FAILED {self.error or ''}"
        else:
            what = self.state
        return f"{self.label:<{width}}  {self.finished}/{self.total}  {what}"[:160]


class BatchMonitor:
    """Follows a batch (the runner's `BatchEvents`) and draws it on `stream` (stderr)."""

    def __init__(self, stream: TextIO | None = None, tty: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.tty = (hasattr(self.stream, "isatty") and self.stream.isatty()) if tty is None else tty
        self.rows: dict[str, _Row] = {}
        self._lock = threading.Lock()
        self._drawn = 0  # lines of the last redraw
        self._last_draw = 0.0
        self._width = 8

    # ------------------------------------------------------------------ events
    def started(self, info: ClusterInfo | None, plans: list[SessionPlan]) -> None:
        with self._lock:
            self.rows = {p.label: _Row(p) for p in plans}
            self._width = max([8, *(len(p.label) for p in plans)])
            if info is None:
                self._say("every stage is served from its run record: no cluster started")
            else:
                self._say(info.describe())
                self._say(f"dashboard: {info.dashboard}" if info.dashboard
                          else "dashboard: none (it needs bokeh, which is not installed)")
            for r in self.rows.values():
                if r.state == "failed":
                    self._say(f"{r.label}: failed: {r.error}")
            self._draw(force=True)

    def stage_event(self, event: dict) -> None:
        with self._lock:
            r = self.rows.get(event.get("session", ""))
            if r is None or r.state == "failed":
                return
            kind = event.get("kind")
            if kind in ("start", "progress"):
                if kind == "start" and not self.tty:
                    self._say(f"{r.label}: {event['stage']} started on {event.get('worker', '?')}")
                r.state, r.stage = "running", event.get("stage")
                r.fraction = float(event.get("fraction", 0.0))
            self._draw()

    def outcome(self, outcome: StageOutcome) -> None:
        with self._lock:
            r = self.rows.get(outcome.session)
            if r is None:
                return
            if outcome.ok:
                r.finished += 1
                r.stage, r.fraction = None, 0.0
                if r.state != "failed":
                    r.state = "done" if r.finished >= r.total else "waiting"
                if not self.tty:
                    how = ("served from its run record" if outcome.status == "cached"
                           else f"ran in {outcome.duration_s:.1f} s")
                    self._say(f"{r.label}: {outcome.stage} {how}")
            elif outcome.status == "failed":
                r.state, r.error = "failed", f"{outcome.stage}: {outcome.error}"
                self._say(f"{r.label}: failed: {r.error}")
            elif outcome.status == "cancelled" and r.state != "failed":
                r.state, r.stage = "cancelled", None
            self._draw(force=True)

    def close(self) -> None:
        """Leave the last state on screen."""
        with self._lock:
            self._draw(force=True)

    # ----------------------------------------------------------------- drawing
    def counts(self) -> dict[str, int]:
        """Sessions done / running / waiting / failed / cancelled."""
        out = {k: 0 for k in ("done", "running", "waiting", "failed", "cancelled")}
        for r in self.rows.values():
            out[r.state] = out.get(r.state, 0) + 1
        return out

    def status_line(self) -> str:
        c = self.counts()
        return (f"sessions: {c['done']} done, {c['running']} running, {c['waiting']} waiting, "
                f"{c['failed']} failed" + (f", {c['cancelled']} cancelled" if c["cancelled"] else "")
                + f" (of {len(self.rows)})")

    def _say(self, line: str) -> None:
        """A line that stays (above the redrawn block on a terminal)."""
        if self.tty:
            self._erase()
        self.stream.write(line + "\n")
        self.stream.flush()

    def _erase(self) -> None:
        if self._drawn:
            self.stream.write(f"\x1b[{self._drawn}F\x1b[J")
            self._drawn = 0

    def _draw(self, force: bool = False) -> None:
        if not self.tty:
            return
        now = time.monotonic()
        if not force and now - self._last_draw < REDRAW_EVERY_S:
            return
        self._last_draw = now
        self._erase()
        lines = [r.line(self._width) for r in self.rows.values()] + [self.status_line()]
        self.stream.write("\n".join(lines) + "\n")
        self.stream.flush()
        self._drawn = len(lines)
