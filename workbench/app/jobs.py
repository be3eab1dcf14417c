"""Background runs: a `Job` executes a function in the thread pool with a
`workbench.stages.Progress`, reports progress and its result through Qt signals, and
can be cancelled. The `JobManager` keeps the running jobs for the status bar.

A job's function never touches widgets; the result is handed to the main thread.
"""

from __future__ import annotations

import time
import traceback
from typing import Any, Callable

from PyQt6.QtCore import QCoreApplication, QEventLoop, QObject, QRunnable, QThreadPool, pyqtSignal

from ..errors import Cancelled, InputError, StageUnavailable
from ..stages import Progress


def error_line(exc: BaseException) -> str:
    """The one line a user sees for an error (the CLI prints the same)."""
    if isinstance(exc, (InputError, StageUnavailable)):
        return str(exc)
    if isinstance(exc, Cancelled):
        return "cancelled"
    if isinstance(exc, ValueError):
        return str(exc)
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"internal error: {type(exc).__name__}: {text}"


class Job(QObject):
    progressed = pyqtSignal(float, str)
    succeeded = pyqtSignal(object)
    failed = pyqtSignal(str)
    finished = pyqtSignal()

    def __init__(self, title: str, fn: Callable[[Progress], Any], parent=None) -> None:
        super().__init__(parent)
        self.title = title
        self.fn = fn
        self.progress = Progress(self._report)
        self.fraction = 0.0
        self.message = ""
        self.result: Any = None
        self.error: str | None = None
        self.done = False
        self.traceback = ""

    def _report(self, fraction: float, message: str) -> None:
        self.progressed.emit(float(fraction), message)

    def cancel(self) -> None:
        self.progress.cancel()

    def _execute(self) -> None:  # in a pool thread
        try:
            self.progress(0.0, "started")
            result = self.fn(self.progress)
        except BaseException as exc:  # every failure becomes one line, never a crash
            self.traceback = traceback.format_exc()
            self.failed.emit(error_line(exc))
        else:
            self.succeeded.emit(result)
        finally:
            self.finished.emit()


class _Runnable(QRunnable):
    def __init__(self, job: Job) -> None:
        super().__init__()
        self.job = job
        self.setAutoDelete(True)

    def run(self) -> None:
        self.job._execute()


class JobManager(QObject):
    """Starts jobs and tracks the running ones."""

    started = pyqtSignal(object)
    ended = pyqtSignal(object)
    changed = pyqtSignal()

    def __init__(self, parent=None, max_threads: int = 3) -> None:
        super().__init__(parent)
        self.pool = QThreadPool(self)
        self.pool.setMaxThreadCount(max_threads)
        self.jobs: list[Job] = []

    def submit(self, title: str, fn: Callable[[Progress], Any],
               on_done: Callable[[Any], None] | None = None,
               on_error: Callable[[str], None] | None = None, priority: int = 0,
               on_finished: Callable[[Job], None] | None = None) -> Job:
        """Run `fn` in the pool; a higher `priority` starts before queued jobs of a lower one.
        `on_finished(job)` runs after `on_done` / `on_error`, once the job has ended. Every
        callback is connected here, before the job starts: a job that ends at once emits
        its signals before a caller could connect to them, and a signal from the pool's
        thread reaches only the connections made before it was emitted."""
        job = Job(title, fn, self)

        def progressed(f: float, m: str) -> None:
            job.fraction, job.message = f, m
            self.changed.emit()

        def succeeded(result: Any) -> None:
            job.result = result
            if on_done is not None:
                on_done(result)

        def failed(msg: str) -> None:
            job.error = msg
            if on_error is not None:
                on_error(msg)

        def finished() -> None:
            job.done = True
            if job in self.jobs:
                self.jobs.remove(job)
            self.ended.emit(job)
            self.changed.emit()

        job.progressed.connect(progressed)
        job.succeeded.connect(succeeded)
        job.failed.connect(failed)
        job.finished.connect(finished)
        if on_finished is not None:
            job.finished.connect(lambda: on_finished(job))
        self.jobs.append(job)
        self.started.emit(job)
        self.changed.emit()
        self.pool.start(_Runnable(job), priority)
        return job

    def running(self) -> list[Job]:
        return list(self.jobs)

    def cancel_all(self) -> None:
        for j in self.jobs:
            j.cancel()

    def wait_idle(self, timeout_s: float = 60.0) -> bool:
        """Process events until no job runs (and no new one starts). For the snapshot
        command and tests; True when idle before the timeout."""
        end = time.monotonic() + timeout_s
        quiet_since = None
        while time.monotonic() < end:
            QCoreApplication.processEvents(QEventLoop.ProcessEventsFlag.AllEvents, 50)
            if self.jobs:
                quiet_since = None
                time.sleep(0.01)
                continue
            quiet_since = quiet_since or time.monotonic()
            if time.monotonic() - quiet_since > 0.15:
                return True
        return not self.jobs
