"""Where a batch runs: an embedded `LocalCluster` sized for this machine, or an existing
Dask cluster by its scheduler's address.

The embedded cluster has one single-threaded worker *process* per core (stages hold the
GIL in their Python parts, so threads would not run them side by side), a memory limit
per worker (the machine's memory shared evenly: a worker past it is restarted by its
nanny and its task retried elsewhere), and the numba and numexpr thread pools of each
worker held to one thread so N workers do not oversubscribe N cores (see
`WORKER_THREAD_ENV`).

A worker that dies has its task retried by the scheduler; after `WORKER_DEATHS_ALLOWED`
deaths on the same task the scheduler gives up on it and that session fails with a
"worker died" error. On a cluster of one's own the scheduler's configuration decides
(`distributed.scheduler.allowed-failures`, 3 by default).
"""

from __future__ import annotations

import logging
import os
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator

from ..errors import InputError

# Each worker's own thread pools, BLAS's included: one thread (the worker's task thread is
# the parallelism), so N workers do not oversubscribe N cores. The stages' results do not
# depend on the BLAS thread count (onset_dp's band sums are sparse products, the bone
# solver calls no BLAS), so a batch's outputs stay byte-identical to `pianocg run`'s.
WORKER_THREAD_ENV = {v: "1" for v in ("NUMBA_NUM_THREADS", "NUMEXPR_NUM_THREADS", "OMP_NUM_THREADS",
                                      "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}


WORKER_DEATHS_ALLOWED = 3
CONNECT_TIMEOUT_S = 5.0
# How long a batch waits on a running scheduler for its first worker: a scheduler with no
# workers would otherwise take the tasks and run none, and the batch would wait forever.
WORKER_WAIT_S = 30.0
DASHBOARD_ADDRESS = ":0"  # any free port: two batches on one machine never collide


@dataclass
class ClusterInfo:
    """What the batch ran on, for the terminal and the JSON report."""

    kind: str  # "local" or "scheduler"
    address: str
    workers: int
    dashboard: str | None
    memory_limit_bytes: int | None = None

    def describe(self) -> str:
        if self.kind == "local":
            mem = (f", {self.memory_limit_bytes / 2**30:.1f} GiB each"
                   if self.memory_limit_bytes else "")
            return f"local cluster: {self.workers} worker process(es), 1 thread{mem}"
        return f"scheduler {self.address}: {self.workers} worker(s)"


def ignore_interrupt_plugin():
    """A Dask worker plugin for the embedded cluster's workers: Ctrl-C in the terminal
    reaches every process of its group, and the batch's client cancels the batch itself
    (`runner`); a worker that took the interrupt too would die mid-task with a traceback
    and be restarted by its nanny. (Workers spawned while SIGINT is ignored start ignoring
    it; a worker restarted later gets this plugin.) Built on call: `distributed` is
    imported only when a cluster is used, so a batch served from its records starts fast."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class IgnoreInterrupt(WorkerPlugin):
        name = "pianocg-ignore-interrupt"

        def setup(self, worker) -> None:
            import signal
            import threading

            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    return IgnoreInterrupt()


@contextmanager
def _interrupt_ignored() -> Iterator[None]:
    """SIGINT ignored while worker processes are spawned (they inherit it), then restored."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def dashboard_link(client) -> str | None:
    """The Dask dashboard's address, or None when the scheduler serves none (the
    dashboard needs bokeh, which the workbench does not install)."""
    import importlib.util

    if importlib.util.find_spec("bokeh") is None:
        return None
    return client.dashboard_link


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def memory_per_worker(workers: int) -> int:
    """The machine's memory (or its cgroup limit) shared evenly between the workers."""
    from distributed.system import MEMORY_LIMIT

    return int(MEMORY_LIMIT // max(1, workers))


@contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[tuple]:
    """Yield `(client, ClusterInfo)`: a client of a new `LocalCluster` of `workers`
    processes (default one per core), or of the running scheduler at `scheduler`.
    An address no scheduler answers at is bad input (`InputError` naming it)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError(scheduler, f"no Dask scheduler answers at this address ({reason})") from None
        try:
            try:
                client.wait_for_workers(1, timeout=WORKER_WAIT_S)
            except TimeoutError:
                raise InputError(scheduler, f"the Dask scheduler has no workers (none joined in "
                                            f"{WORKER_WAIT_S:g} s; start one with `dask worker "
                                            f"{scheduler}`)") from None
            n = len(client.scheduler_info().get("workers", {}))
            yield client, ClusterInfo("scheduler", scheduler, n, dashboard_link(client))
        finally:
            client.close()
        return
    n = workers or default_workers()
    mem = memory_per_worker(n)
    with dask.config.set({"distributed.scheduler.allowed-failures": WORKER_DEATHS_ALLOWED}):
        with _interrupt_ignored():
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   memory_limit=mem, dashboard_address=DASHBOARD_ADDRESS,
                                   silence_logs=logging.CRITICAL, env=dict(WORKER_THREAD_ENV))
        try:
            client = Client(cluster)
            try:
                client.register_plugin(ignore_interrupt_plugin())
                yield client, ClusterInfo("local", cluster.scheduler_address, n,
                                          dashboard_link(client), mem)
            finally:
                client.close()
        finally:
            cluster.close()
