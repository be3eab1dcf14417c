"""`pianocg batch SESSION_OR_GLOB... [--stage NAME ...] [--set stage.param=value ...]
[--workers N | --scheduler ADDRESS] [--summary OUT.csv]` — many sessions on Dask.

Exit status: 0 when every session completed; 2 on bad input (no session found, a folder
that is not a session, a scheduler nobody answers at, a bad --set) and when a session
failed on its own bad input; 1 when a session failed for another reason; 130 on Ctrl-C.
"""

from __future__ import annotations

import sys
import time

from ..errors import InputError
from ..stages import registry
from .common import parse_sets


def add_parser(sub):
    p = sub.add_parser("batch", help="run many sessions at once on Dask",
                       description="Run the stages of many sessions at once: one Dask task per "
                                   "(session, stage), on a local cluster of worker processes or "
                                   "on a running Dask scheduler. A failed session stops nothing "
                                   "else; runs whose inputs and parameters are unchanged are "
                                   "served from the run records.")
    p.add_argument("sessions", nargs="+", metavar="SESSION_OR_GLOB",
                   help="session folders or quoted glob patterns (e.g. 'takes/*')")
    p.add_argument("--stage", action="append", metavar="NAME", help="run only this stage (repeatable)")
    p.add_argument("--set", action="append", metavar="stage.param=value", dest="sets",
                   help="override a stage parameter in every session (repeatable)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N",
                       help="worker processes of the local cluster (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on the Dask cluster of this scheduler (e.g. tcp://host:8786)")
    p.add_argument("--summary", metavar="OUT.csv", help="write the summary table as CSV")
    p.add_argument("--force", action="store_true", help="re-run even when the records match")
    return p


def check_arguments(stages: list[str] | None, overrides: dict[str, dict[str, str]]) -> None:
    """An unknown --stage, a --set naming an unknown stage or a value out of range is bad
    input for the whole batch (not a failure of every session)."""
    from ..stages import make_params

    reg = registry()
    known = {s.name: s for s in reg.available()}
    for name in stages or []:
        if name not in known:
            raise InputError(None, f"--stage names unknown stage '{name}' "
                                   f"(known: {', '.join(sorted(known))})")
    for stage, values in overrides.items():
        if stage not in known:
            raise InputError(None, f"--set names unknown stage '{stage}'")
        try:
            make_params(known[stage].Params, values)
        except ValueError as exc:
            raise InputError(None, f"--set {stage}: {exc}") from None


def run(args) -> int:
    from ..batch.monitor import BatchMonitor
    from ..batch.plan import plan_session
    from ..batch.runner import run_batch
    from ..batch.summary import format_table, summary_rows, write_csv
    from ..batch.targets import find_sessions, session_labels

    t0 = time.perf_counter()
    if args.workers is not None and args.workers < 1:
        raise InputError(None, "--workers must be at least 1")
    overrides = parse_sets(args.sets)
    check_arguments(args.stage, overrides)
    roots = find_sessions(args.sessions)
    plans = [plan_session(r, label, args.stage, overrides, args.force)
             for r, label in zip(roots, session_labels(roots))]
    monitor = BatchMonitor()
    result = run_batch(plans, overrides, args.force, args.workers, args.scheduler, monitor)
    monitor.close()
    rows = summary_rows(result)
    print(format_table(rows))
    if args.summary:
        write_csv(args.summary, rows)
    usage = result.usage()
    how = (f" (first task {usage['startup_s']:.1f} s in, workers busy {usage['busy'] * 100:.0f} % "
           "from then on)" if usage else "")
    print(monitor.status_line() + f"; {time.perf_counter() - t0:.1f} s{how}", file=sys.stderr)
    if result.cancelled:
        return 130
    failed = [s for s in result.sessions if s.status != "ok"]
    if not failed:
        return 0
    return 2 if any(s.input_error for s in failed) else 1
