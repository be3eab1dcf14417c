"""`pianocg batch` on a real Dask `LocalCluster` of 2 worker processes (one per module).

Four copies of a small synthesized session (score, audio, raw capture made by the same
code as the bundled samples), one with its raw C3D cut short: the other three complete
with outputs byte-identical to `pianocg run`'s, the broken one fails with its one-line
error; a second run is served from the records; a worker killed while it runs a stage has
that stage retried and the batch completes; bad arguments are one line and exit 2.
"""

from __future__ import annotations

import os
import shutil
import signal
import threading
from pathlib import Path

import pytest

from workbench.batch.cluster import open_client
from workbench.batch.plan import plan_session
from workbench.batch.runner import run_batch
from workbench.batch.targets import session_labels
from workbench.cli import main

STAGES = ["labeller", "onset_dp", "sync"]
OUTPUTS = ["out/labelled.c3d", "out/onsets.csv", "out/synced.c3d"]
INPUTS = ["score.musicxml", "audio.wav", "capture_raw.c3d", "capture_system.c3d", "model.toml",
          "session.toml"]


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    """A short session made by `pianocg synth`, and `pianocg run`'s outputs for it."""
    root = tmp_path_factory.mktemp("batch_src") / "take"
    assert main(["synth", "mozart/k545/movement1_exposition.mxl", "-o", str(root), "--seconds", "2.5",
                 "--seed", "19", "--tempo", "112", "--quiet"]) == 0
    ref = copy_session(root, root.parent / "reference")
    args = ["run", str(ref)]
    for s in STAGES:
        args += ["--stage", s]
    assert main(args) == 0
    return root


@pytest.fixture(scope="module")
def cluster():
    """The module's cluster: 2 worker processes, as `pianocg batch --workers 2` makes it."""
    with open_client(workers=2) as (client, info):
        yield client, info


def copy_session(src: Path, dest: Path) -> Path:
    dest.mkdir(parents=True)
    for name in INPUTS:
        shutil.copy2(src / name, dest / name)
    return dest


def plans_for(roots: list[Path]):
    return [plan_session(r, label, STAGES, {}) for r, label in zip(roots, session_labels(roots))]


class Recorder:
    """Collects what the runner reports (BatchEvents); `on_event` may act on an event."""

    def __init__(self, on_event=None) -> None:
        self.events: list[dict] = []
        self.outcomes = []
        self.on_event = on_event
        self.lock = threading.Lock()

    def started(self, info, plans) -> None:
        self.info = info

    def stage_event(self, event: dict) -> None:
        with self.lock:
            self.events.append(event)
        if self.on_event:
            self.on_event(event)

    def outcome(self, outcome) -> None:
        self.outcomes.append(outcome)


@pytest.fixture(scope="module")
def first_batch(source, cluster, tmp_path_factory):
    base = tmp_path_factory.mktemp("batch4")
    roots = [copy_session(source, base / f"take{i}") for i in range(4)]
    broken = roots[2] / "capture_raw.c3d"
    data = broken.read_bytes()
    broken.write_bytes(data[: len(data) // 3])
    rec = Recorder()
    result = run_batch(plans_for(roots), scheduler=cluster[1].address, events=rec)
    return roots, result, rec


def test_a_corrupt_capture_fails_its_session_only(first_batch, source):
    roots, result, rec = first_batch
    status = {s.plan.label: s.status for s in result.sessions}
    assert sorted(status.values()) == ["failed", "ok", "ok", "ok"]
    bad = next(s for s in result.sessions if s.status == "failed")
    assert bad.plan.root == roots[2].resolve()
    assert "\n" not in bad.error and "capture_raw.c3d" in bad.error
    assert bad.input_error
    assert bad.outcomes["labeller"].status == "failed"
    assert bad.outcomes["sync"].status == "skipped"  # it reads the labeller's output
    assert not (roots[2] / "out" / "synced.c3d").exists()
    assert not (roots[2] / "out" / "labelled.c3d").exists()
    reference = source.parent / "reference"
    for s in result.sessions:
        if s.status != "ok":
            continue
        assert [o.status for o in s.outcomes.values()] == ["ran"] * 3
        for rel in OUTPUTS:
            assert (s.plan.root / rel).read_bytes() == (reference / rel).read_bytes(), rel
        assert not [p for p in (s.plan.root / "out").rglob(".*")]  # no temporary file left
    # the work was spread: both workers ran stages
    assert len({o.worker for s in result.sessions for o in s.outcomes.values() if o.worker}) == 2
    assert {e["kind"] for e in rec.events} >= {"start", "end"}


def test_a_second_run_is_served_from_the_records(first_batch, tmp_path, capsys):
    roots, result, _ = first_batch
    good = [str(r) for r, s in zip(roots, result.sessions) if s.status == "ok"]
    records = {p: p.stat().st_mtime_ns for r in good for p in (Path(r) / "out").rglob("*.json")}
    out_csv = tmp_path / "summary.csv"
    args = ["batch", *good, "--summary", str(out_csv)]
    for s in STAGES:
        args += ["--stage", s]
    assert main(args) == 0
    assert {p: p.stat().st_mtime_ns for p in records} == records  # nothing re-ran or rewrote
    err = capsys.readouterr().err
    assert "no cluster started" in err and "3 done" in err and "0 failed" in err
    import csv

    rows = list(csv.DictReader(out_csv.open()))
    assert len(rows) == 3
    for row in rows:
        assert row["status"] == "ok" and row["stages_run"] == ""
        assert row["stages_served"].split() == STAGES
        assert 50.0 <= float(row["labelled_pct"]) <= 100.0
        assert int(row["keystrokes_matched"]) >= 1


def test_a_killed_worker_has_its_task_retried(source, cluster, tmp_path):
    client, info = cluster
    roots = [copy_session(source, tmp_path / f"take{i}") for i in range(2)]
    pids = client.run(os.getpid)  # worker address -> process id
    killed: dict[str, object] = {}

    def kill_on_first_labeller_start(event: dict) -> None:
        if event["kind"] == "start" and event["stage"] == "labeller" and not killed:
            killed.update(session=event["session"], pid=pids[event["worker"]])
            os.kill(pids[event["worker"]], signal.SIGKILL)

    rec = Recorder(kill_on_first_labeller_start)
    result = run_batch(plans_for(roots), scheduler=info.address, events=rec)
    assert killed, "no labeller started"
    assert [s.status for s in result.sessions] == ["ok", "ok"]
    victim = next(s for s in result.sessions if s.plan.label == killed["session"])
    assert victim.outcomes["labeller"].status == "ran"
    assert victim.outcomes["labeller"].pid != killed["pid"]  # it finished elsewhere
    starts = [e for e in rec.events if e["kind"] == "start" and e["stage"] == "labeller"
              and e["session"] == killed["session"]]
    assert len(starts) >= 2  # it was started again after the kill
    reference = source.parent / "reference"
    for s in result.sessions:
        for rel in OUTPUTS:
            assert (s.plan.root / rel).read_bytes() == (reference / rel).read_bytes(), rel


@pytest.mark.parametrize("what", ["glob", "not_a_session", "scheduler"])
def test_bad_input_is_one_line_and_exit_2(what, source, tmp_path, capsys):
    if what == "glob":
        args = ["batch", str(tmp_path / "no-such-take-*")]
    elif what == "not_a_session":
        (tmp_path / "notes").mkdir()
        args = ["batch", str(tmp_path / "notes")]
    else:
        args = ["batch", str(source), "--scheduler", "tcp://127.0.0.1:9", "--stage", "sync"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    named = {"glob": "no-such-take-*", "not_a_session": "notes", "scheduler": "tcp://127.0.0.1:9"}
    assert named[what] in err[0]


def test_the_dashboard_address_printed_answers(cluster):
    from urllib.request import urlopen

    info = cluster[1]
    assert info.dashboard and info.dashboard.startswith("http://")
    with urlopen(info.dashboard, timeout=20) as page:
        assert page.status == 200
        assert b"Dask" in page.read()


def test_a_scheduler_with_no_workers_is_one_line_and_exit_2(source, tmp_path, capsys, monkeypatch):
    from distributed import LocalCluster

    import workbench.batch.cluster as cluster_module

    monkeypatch.setattr(cluster_module, "WORKER_WAIT_S", 1.0)
    take = copy_session(source, tmp_path / "take")
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as empty:
        code = main(["batch", str(take), "--scheduler", empty.scheduler_address, "--stage", "labeller"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert empty.scheduler_address in err[0] and "no workers" in err[0]
    assert not (take / "out" / "labelled.c3d").exists()


def test_ctrl_c_cancels_cleanly(source, tmp_path):
    """SIGINT to the terminal's process group while stages run: exit 130 soon, one status
    line and no traceback, no half-written file, and no process of the group left."""
    import subprocess
    import sys
    import time

    roots = [copy_session(source, tmp_path / f"take{i}") for i in range(2)]
    pianocg = Path(sys.executable).with_name("pianocg")
    # a terminal's foreground command starts with SIGINT at its default; one started in the
    # background of a non-interactive shell (a CI runner's `make test &`) inherits it
    # ignored, and so would the batch: the command is exec'd with the default restored
    # (a `preexec_fn` is unsafe here: earlier tests leave threads in this process)
    launch = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
              "os.execv(sys.argv[1], sys.argv[1:])")
    proc = subprocess.Popen([sys.executable, "-c", launch, str(pianocg), "batch", *map(str, roots),
                             "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    lines: list[str] = []
    deadline = time.monotonic() + 120
    try:
        for line in proc.stderr:  # one plain line per stage start and end (not a terminal)
            lines.append(line)
            if " started on " in line:
                break
            assert time.monotonic() < deadline, "no stage started"
        assert any(" started on " in ln for ln in lines), "".join(lines)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, "".join(lines) + err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "cancelled" in err.strip().splitlines()[-1]
    for root in roots:
        left = [p.name for p in root.rglob(".*") if p.is_file()]
        assert not left, left  # an atomic write's temporary file would start with "."
        for name in INPUTS:
            assert (root / name).read_bytes() == (source / name).read_bytes(), name
    for _ in range(100):  # the cluster's processes end with the command
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        pytest.fail("processes of the batch are still running after it exited")


def _progress_until_cancelled(spec) -> str:
    """On a worker: call a stage's progress callback until the batch's cancel is seen."""
    import time

    from workbench.batch.task import CANCEL_CHECK_EVERY_S, WorkerProgress
    from workbench.errors import Cancelled

    progress = WorkerProgress(spec)
    end = time.monotonic() + 10 * CANCEL_CHECK_EVERY_S
    while time.monotonic() < end:
        try:
            progress(0.5, "working")
        except Cancelled:
            return "cancelled"
        time.sleep(0.05)
    return "never saw the cancel"


def test_a_running_stage_sees_the_batch_cancel(cluster):
    from distributed import Event

    from workbench.batch.task import TaskSpec

    client, _ = cluster
    spec = TaskSpec("/nowhere", "take", "labeller", None, False, "pianocg-test-topic",
                    "pianocg-test-cancel")
    Event(spec.cancel_event, client=client).set()
    assert client.submit(_progress_until_cancelled, spec, pure=False).result(timeout=60) == "cancelled"
    spec.cancel_event = "pianocg-test-never-set"
    assert client.submit(_progress_until_cancelled, spec, pure=False).result(timeout=60) \
        == "never saw the cancel"
