"""Background jobs: every callback of a job reaches the main thread, however fast the job."""

from __future__ import annotations

import time

from workbench.app.jobs import JobManager


def test_a_job_that_ends_at_once_still_calls_every_callback(qapp):
    """A job that has ended (its signals emitted from the pool's thread) before its caller
    got control back: `on_done`, `on_error` and `on_finished` given to `submit` are called
    all the same (they are connected before the job starts; a connection made after a
    cross-thread emission never hears of it — a stage run that failed at once once left
    its Pipeline row showing "running" for good)."""
    jobs = JobManager(max_threads=2)
    seen: list[str] = []
    for ok in (True, False):
        def fn(_p, ok=ok):
            if not ok:
                raise ValueError("the score is empty")
            return 7

        job = jobs.submit("quick", fn,
                          on_done=lambda r: seen.append(f"done {r}"),
                          on_error=lambda m: seen.append(f"error {m}"),
                          on_finished=lambda j: seen.append(f"finished {j.title}"))
        deadline = time.monotonic() + 10
        while jobs.pool.activeThreadCount() and time.monotonic() < deadline:
            time.sleep(0.01)  # no events processed here: the job ends before anyone listens
        assert not jobs.pool.activeThreadCount()
        assert jobs.wait_idle(10)
        assert job.done
    assert seen == ["done 7", "finished quick", "error the score is empty", "finished quick"]
