"""The stage contract, the registry and session folders: records, caching, atomic writes."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Annotated

import numpy as np
import pytest

from workbench.errors import Cancelled, InputError, StageUnavailable
from workbench.io import read_onsets, write_audio
from workbench.model import Onsets, Recording
from workbench.session import Session, create_session
from workbench.stages import (Param, Progress, Registry, Stage, StageResult, make_params,
                              param_specs, register_stage, registry)


@dataclass
class LoudParams:
    threshold: Annotated[float, Param("level above which a frame counts", unit="dB", min=-120, max=0, live=True)] = -30.0
    hop: Annotated[int, Param("frame hop", unit="samples", min=16, max=4096)] = 512
    mode: Annotated[str, Param("how to pick", choices=("first", "all"))] = "first"


class LoudFrames(Stage):
    """Marks the first loud frame as an onset of every event (a test stage)."""

    name = "loud_frames"
    title = "Loud frames (test stage)"
    inputs = ("audio",)
    outputs = ("onsets",)
    Params = LoudParams
    runs = 0

    def run(self, inputs, params, progress):
        LoudFrames.runs += 1
        rec = inputs["audio"]
        frames = rec.samples[: len(rec.samples) // params.hop * params.hop].reshape(-1, params.hop)
        db = 20 * np.log10(np.abs(frames).max(axis=1) + 1e-12)
        progress(0.5, "levels")
        loud = np.flatnonzero(db > params.threshold)
        t = loud[0] * params.hop / rec.rate if len(loud) else np.nan
        return StageResult({"onsets": Onsets([0], [t], [(60,)])}, {"loud_frames": len(loud)})


@pytest.fixture
def session_with_audio(tmp_path):
    rate = 8000
    x = np.zeros(rate, dtype=np.float32)
    x[4000:4800] = 0.5 * np.sin(np.arange(800) * 0.3)
    write_audio(tmp_path / "s" / "a.wav", Recording(x, rate))
    create_session(tmp_path / "s", {"audio": "a.wav"})
    reg = Registry(use_entry_points=False)
    reg.register(LoudFrames)
    return Session(tmp_path / "s", reg)


def test_param_specs_carry_declarations():
    specs = {s.name: s for s in param_specs(LoudParams)}
    assert specs["threshold"].meta.unit == "dB" and specs["threshold"].meta.live
    assert specs["hop"].type is int and specs["hop"].default == 512
    assert make_params(LoudParams, {"hop": "256"}).hop == 256
    with pytest.raises(ValueError):
        make_params(LoudParams, {"hop": "2"})
    with pytest.raises(ValueError):
        make_params(LoudParams, {"mode": "some"})
    with pytest.raises(ValueError):
        make_params(LoudParams, {"nope": 1})


def test_run_writes_outputs_record_and_serves_cache(session_with_audio):
    s = session_with_audio
    LoudFrames.runs = 0
    assert s.state("onsets") == "missing"
    rec = s.run_stage("loud_frames")
    assert not rec.cached and LoudFrames.runs == 1
    on = read_onsets(s.root / "out" / "onsets.csv")
    assert abs(on.times_s[0] - 0.5) < 0.07
    assert json.loads((s.root / "out" / "onsets.json").read_text())["loud_frames"] > 0
    record = json.loads((s.root / "out" / "runs" / "loud_frames.json").read_text())
    assert record["params"]["hop"] == 512 and "audio" in record["inputs"]
    assert s.state("onsets") == "fresh"
    assert s.run_stage("loud_frames").cached and LoudFrames.runs == 1
    # a parameter change makes it stale and re-runs
    assert not s.run_stage("loud_frames", {"hop": 256}).cached and LoudFrames.runs == 2
    s.config.setdefault("params", {})["loud_frames"] = {"hop": 1024}
    assert s.state("onsets") == "stale"
    # no temporary files left behind by atomic writes
    assert not [p for p in (s.root / "out").rglob(".*") if p.is_file()]


def test_changed_input_makes_output_stale(session_with_audio):
    s = session_with_audio
    s.run_stage("loud_frames")
    write_audio(s.root / "a.wav", Recording(np.zeros(8000, dtype=np.float32) + 0.1, 8000))
    assert s.state("onsets") == "stale"


def test_plan_skips_stages_without_inputs(tmp_session):
    reg = Registry(use_entry_points=False)
    reg.register(LoudFrames)
    todo, skipped = Session(tmp_session, reg).plan()
    assert todo == [] and "needs audio" in skipped["loud_frames"]


def test_progress_cancel_raises():
    seen = []
    p = Progress(lambda f, m: seen.append(f))
    p.sub(0.5, 1.0)(0.5)
    assert seen == [0.75]
    p.cancel()
    with pytest.raises(Cancelled):
        p(0.9)


def test_unbuilt_entry_point_is_reported_not_fatal(monkeypatch):
    monkeypatch.setenv("PIANOCG_STAGES", "no_such_module_xyz:Ghost")
    reg = Registry()
    with pytest.raises(StageUnavailable):
        reg.get("ghost")
    assert "ghost" in reg.errors
    assert all(s.name != "ghost" for s in reg.available())


def test_register_hook_reaches_process_registry():
    register_stage(LoudFrames)
    try:
        assert registry().get("loud_frames") is LoudFrames
    finally:
        registry().unregister("loud_frames")


def test_session_errors_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="no such session"):
        Session(tmp_path / "nope")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "session.toml").write_text("[inputs\n")
    with pytest.raises(InputError, match="session.toml"):
        Session(tmp_path / "bad")


def test_export_writes_the_output_with_its_edits_and_never_a_session_file(tmp_path):
    from workbench.io import read_c3d, write_c3d
    from workbench.model import Capture

    root = tmp_path / "s"
    n = 50
    pos = np.stack([np.column_stack([np.arange(n) + 5.0, np.zeros(n), 10 + np.zeros(n)]),
                    np.column_stack([np.arange(n), 30 + np.zeros(n), np.zeros(n)])], axis=1).astype(float)
    write_c3d(root / "cap.c3d", Capture(pos, ["A", "B"], 100.0))
    create_session(root, {"system_capture": "cap.c3d"})
    (root / "out").mkdir()
    write_c3d(root / "out" / "labelled.c3d", Capture(pos, ["A", "B"], 100.0))
    s = Session(root, Registry(use_entry_points=False))
    s.edits.push("labelled", {"op": "swap_markers", "a": "A", "b": "B", "start": 10, "end": 19})
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    out = s.export("labelled", tmp_path / "edited.c3d")
    got = read_c3d(out)
    assert np.allclose(got.positions[10:20, 0], pos[10:20, 1], atol=0.01)
    assert np.allclose(got.positions[:10, 0], pos[:10, 0], atol=0.01)
    for dest in (root / "out" / "labelled.c3d", root / "cap.c3d", root / "session.toml"):
        with pytest.raises(InputError, match="file of the session"):
            s.export("labelled", dest)
    with pytest.raises(InputError, match="input of the session"):
        s.export("system_capture", tmp_path / "x.c3d")
    with pytest.raises(InputError, match="has no onsets"):
        s.export("onsets", tmp_path / "o.csv")
    assert {p: p.read_bytes() for p in root.rglob("*") if p.is_file()} == before
