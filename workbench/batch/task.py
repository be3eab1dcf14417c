"""What a worker does for one (session, stage): `Session.run_stage`, as `pianocg run` does.

The task is a plain function of picklable arguments, so any Dask worker that has the
workbench installed and sees the session folder can run it. It never raises for a
session's own failure (bad input, a stage error, a cancel): it returns a `StageOutcome`
saying so, which keeps the failure inside its session — the tasks after it in the same
session are skipped, every other session goes on. Only the loss of the worker itself
reaches the scheduler, which then retries the task on another worker.

Outputs are written by the worker that made them, each atomically (the session's
writers write beside the target and rename), so a worker killed mid-write leaves no
half file; a stage whose record was not yet written simply runs again on retry.
"""

from __future__ import annotations

import os
import socket
import time
from dataclasses import dataclass, field
from typing import Any

from ..errors import Cancelled, InputError, StageUnavailable
from ..session import Session
from ..stages import Progress

OK_STATUSES = frozenset({"ran", "cached"})


@dataclass
class StageOutcome:
    """How one (session, stage) ended: `ran`, `cached` (served from its run record),
    `failed` (with its one-line `error`; `input_error` when the session's input is to
    blame), `skipped` (an earlier stage of its session did not succeed) or `cancelled`."""

    session: str
    stage: str
    status: str
    duration_s: float = 0.0
    error: str | None = None
    input_error: bool = False
    worker: str | None = None
    host: str | None = None
    pid: int | None = None
    started: float | None = None
    finished: float | None = None
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status in OK_STATUSES


@dataclass
class TaskSpec:
    """Everything a worker needs for one task (absolute session path: the workers see the
    same shared filesystem as the client)."""

    root: str
    label: str
    stage: str
    overrides: dict[str, Any] | None
    force: bool
    topic: str  # Dask event topic the progress goes to
    cancel_event: str  # name of the Dask Event a cancel sets


# A worker reports progress at most this often (plus every start and end), and looks at
# the batch's cancel flag at most this often: each look is a round trip to the scheduler.
PROGRESS_EVERY_S = 0.5
CANCEL_CHECK_EVERY_S = 1.0


class WorkerProgress:
    """A stage's progress callback on a Dask worker: sends throttled `(session, stage,
    fraction, message)` events to the client and raises `Cancelled` once the batch's
    cancel event is set. Outside a worker it does nothing."""

    def __init__(self, spec: TaskSpec) -> None:
        self.spec = spec
        self._worker = _current_worker()
        self._last_sent = 0.0
        self._last_check = time.monotonic()

    def send(self, kind: str, fraction: float = 0.0, message: str = "") -> None:
        if self._worker is None:
            return
        self._worker.log_event(self.spec.topic, {
            "kind": kind, "session": self.spec.label, "stage": self.spec.stage,
            "fraction": float(fraction), "message": message, "worker": self._worker.address})

    def __call__(self, fraction: float, message: str = "") -> None:
        now = time.monotonic()
        if self._worker is not None and now - self._last_check >= CANCEL_CHECK_EVERY_S:
            self._last_check = now
            if self._cancel_is_set():
                raise Cancelled()
        if now - self._last_sent >= PROGRESS_EVERY_S:
            self._last_sent = now
            self.send("progress", fraction, message)

    def _cancel_is_set(self) -> bool:
        """Ask the scheduler whether the batch's cancel event (a `distributed.Event` the
        client set) is set, through the worker's own connection: a `distributed.Event`
        here would start a client inside the worker, which a cancelled batch's workers
        leave behind with a traceback at exit."""
        from distributed.utils import sync

        return bool(sync(self._worker.loop, self._worker.scheduler.event_is_set,
                         name=self.spec.cancel_event))


def run_stage_task(spec: TaskSpec, *upstream: StageOutcome) -> StageOutcome:
    """Run one stage of one session on this worker (Dask passes the outcomes of the
    stages it depends on as `upstream`)."""
    blocked = [u for u in upstream if not u.ok]
    if blocked:
        u = blocked[0]
        return StageOutcome(spec.label, spec.stage, "skipped",
                            error=f"not run: {u.stage} {u.status}")
    reporter = WorkerProgress(spec)
    out = StageOutcome(spec.label, spec.stage, "failed", started=time.time(),
                       worker=getattr(reporter._worker, "address", None),
                       host=socket.gethostname(), pid=os.getpid())
    reporter.send("start")
    try:
        session = Session(spec.root)
        rec = session.run_stage(spec.stage, spec.overrides, progress=Progress(reporter),
                                force=spec.force)
        out.status = "cached" if rec.cached else "ran"
        out.duration_s = 0.0 if rec.cached else float(rec.duration_s)
    except (InputError, StageUnavailable) as exc:
        out.error, out.input_error = str(exc), True
    except Cancelled:
        out.status, out.error = "cancelled", "cancelled"
    except Exception as exc:  # a stage's own bug: still one line, still only this session
        out.error = f"internal error in {spec.stage}: {type(exc).__name__}: {exc}"
    out.finished = time.time()
    reporter.send("end", 1.0, out.status)
    return out


def _current_worker():
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError):
        return None
