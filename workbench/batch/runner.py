"""Submit a batch's graph to Dask, follow it to the end, cancel it cleanly.

One task per (session, stage) that its run record does not already serve; a task's
arguments include the futures of the stages it reads from, so Dask runs a session's
stages in dependency order and independent stages and sessions side by side. Keys carry
a per-batch token, so two batches on one shared scheduler never share a result.

Ctrl-C sets the batch's cancel event (running stages stop at their next progress call)
and cancels every task not yet finished; what already finished stays written.
"""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass, field
from typing import Any, Protocol

from .cluster import ClusterInfo, open_client
from .plan import SessionPlan
from .task import StageOutcome, TaskSpec, run_stage_task

class BatchEvents(Protocol):
    """What the runner tells whoever follows the batch (the terminal monitor, a test)."""

    def started(self, info: ClusterInfo | None, plans: list[SessionPlan]) -> None: ...
    def stage_event(self, event: dict) -> None: ...  # a worker's start/progress/end of a stage
    def outcome(self, outcome: StageOutcome) -> None: ...


@dataclass
class SessionResult:
    plan: SessionPlan
    outcomes: dict[str, StageOutcome] = field(default_factory=dict)  # by stage, plan order

    @property
    def status(self) -> str:
        """`ok`, `failed` or `cancelled`."""
        if self.plan.error or any(o.status == "failed" for o in self.outcomes.values()):
            return "failed"
        if any(o.status in ("cancelled", "skipped") for o in self.outcomes.values()) or \
                len(self.outcomes) < len(self.plan.stages):
            return "cancelled"
        return "ok"

    @property
    def error(self) -> str | None:
        if self.plan.error:
            return self.plan.error
        for o in self.outcomes.values():
            if o.status == "failed":
                return f"{o.stage}: {o.error}"
        return "cancelled" if self.status == "cancelled" else None

    @property
    def input_error(self) -> bool:
        return bool(self.plan.error) or any(o.status == "failed" and o.input_error
                                            for o in self.outcomes.values())


@dataclass
class BatchResult:
    sessions: list[SessionResult]
    cluster: ClusterInfo | None
    wall_s: float
    cancelled: bool = False
    started_at: float = 0.0  # time.time() when the batch began

    @property
    def all_ok(self) -> bool:
        return not self.cancelled and all(s.status == "ok" for s in self.sessions)

    def usage(self) -> dict[str, float] | None:
        """Where the wall time went, from the workers' own clocks: `startup_s` (batch start
        to the first task's start: planning, cluster start, worker imports) and `busy`
        (the share of workers × the time from the first task's start to the last one's
        end spent inside tasks). None when no task ran."""
        runs = [o for s in self.sessions for o in s.outcomes.values()
                if o.started is not None and o.finished is not None]
        if not runs or self.cluster is None or not self.cluster.workers:
            return None
        first, last = min(o.started for o in runs), max(o.finished for o in runs)
        busy = sum(o.finished - o.started for o in runs)
        span = max(last - first, 1e-9) * self.cluster.workers
        return {"startup_s": first - self.started_at, "busy": min(1.0, busy / span)}


def run_batch(plans: list[SessionPlan], overrides: dict[str, dict[str, Any]] | None = None,
              force: bool = False, workers: int | None = None, scheduler: str | None = None,
              events: BatchEvents | None = None) -> BatchResult:
    """Run the planned sessions on Dask (a new `LocalCluster` of `workers` processes, or
    the cluster at `scheduler`) and return every session's outcome. A batch whose every
    stage is served from its records starts no local cluster."""
    t0, started_at = time.perf_counter(), time.time()
    overrides = overrides or {}
    results = [SessionResult(p) for p in plans]
    for r in results:
        for sp in r.plan.stages:
            if sp.served:
                r.outcomes[sp.name] = StageOutcome(r.plan.label, sp.name, "cached")
    pending = [(r, sp) for r in results if not r.plan.error for sp in r.plan.to_run]
    if not pending and not scheduler:
        if events:
            events.started(None, plans)
            for r in results:
                for o in r.outcomes.values():
                    events.outcome(o)
        return BatchResult(results, None, time.perf_counter() - t0, started_at=started_at)
    with open_client(workers, scheduler) as (client, info):
        if events:
            events.started(info, plans)
            for r in results:
                for o in r.outcomes.values():
                    events.outcome(o)
        cancelled = _follow(client, pending, overrides, force, events)
    for r in results:  # what never reported (cancelled before it ran) is cancelled
        for sp in r.plan.stages:
            if sp.name not in r.outcomes and not r.plan.error:
                r.outcomes[sp.name] = StageOutcome(r.plan.label, sp.name, "cancelled",
                                                   error="cancelled")
                if events:
                    events.outcome(r.outcomes[sp.name])
        r.outcomes = {sp.name: r.outcomes[sp.name] for sp in r.plan.stages if sp.name in r.outcomes}
    return BatchResult(results, info, time.perf_counter() - t0, cancelled, started_at)


def _follow(client, pending: list, overrides: dict, force: bool,
            events: BatchEvents | None) -> bool:
    """Submit the tasks, record each outcome as it arrives; True if cancelled (Ctrl-C)."""
    from distributed import Event, as_completed

    token = uuid.uuid4().hex[:12]
    topic, cancel_name = f"pianocg-batch-{token}", f"pianocg-cancel-{token}"
    cancel = Event(cancel_name, client=client)
    if events:
        client.subscribe_topic(topic, lambda ev: events.stage_event(ev[1]))
    futures: dict[tuple[str, str], Any] = {}
    owner: dict[str, tuple] = {}
    for r, sp in pending:
        spec = TaskSpec(str(r.plan.root), r.plan.label, sp.name, overrides.get(sp.name), force,
                        topic, cancel_name)
        deps = [futures[(r.plan.label, d)] for d in sp.deps if (r.plan.label, d) in futures]
        fut = client.submit(run_stage_task, spec, *deps, pure=False,
                            key=f"pianocg-{sp.name}-{r.plan.label}-{token}")
        futures[(r.plan.label, sp.name)] = fut
        owner[fut.key] = (r, sp, deps)
    done = as_completed(list(futures.values()))
    try:
        for fut in done:
            r, sp, deps = owner[fut.key]
            out = _outcome_of(fut, r.plan.label, sp.name, deps, owner)
            r.outcomes[sp.name] = out
            if events:
                events.outcome(out)
        return False
    except KeyboardInterrupt:
        cancel.set()  # running stages raise `Cancelled` at their next progress call
        for f in futures.values():
            r, sp, deps = owner[f.key]
            if sp.name not in r.outcomes and f.status == "finished":
                r.outcomes[sp.name] = f.result()
        client.cancel([f for f in futures.values() if not f.done()], force=True)
        return True
    finally:
        if events:
            try:
                client.unsubscribe_topic(topic)
            except Exception:  # the client may already be closing
                pass


def _outcome_of(fut, label: str, stage: str, deps: list, owner: dict) -> StageOutcome:
    """A finished future as a `StageOutcome`; a task Dask itself gave up on (its worker
    died too often, it could not be unpickled there, …) is a failure of that session."""
    if fut.status == "finished":
        return fut.result()
    for d in deps:
        if d.status != "finished" or not d.result().ok:
            up = owner[d.key][1].name
            return StageOutcome(label, stage, "skipped", error=f"not run: {up} failed")
    if fut.status == "cancelled":
        return StageOutcome(label, stage, "cancelled", error="cancelled")
    exc = fut.exception()
    name = type(exc).__name__
    if name == "KilledWorker":
        msg = "its worker died every time it ran it (out of memory or killed)"
    else:
        msg = f"{name}: {str(exc).splitlines()[0] if str(exc) else ''}".rstrip(": ")
    return StageOutcome(label, stage, "failed", error=msg)
