"""Many sessions at once on Dask (`pianocg batch`).

The batch layer turns session folders into a Dask graph of one task per (session, stage)
and calls, on each worker, the same `Session.run_stage` that `pianocg run` calls: stages
never learn they run on a cluster. Modules, one job each:

* `targets`  — command-line arguments (folders and globs) to session folders;
* `plan`     — per session, the stages to run, their dependencies, and what the run
  records already serve;
* `task`     — what a worker does for one (session, stage) and the outcome it returns;
* `cluster`  — an embedded `LocalCluster` sized for the machine, or a client of a
  running scheduler;
* `runner`   — submits the graph, follows it, cancels it cleanly;
* `monitor`  — the terminal progress display;
* `summary`  — the per-session table (CSV, and printed at the end).
"""
