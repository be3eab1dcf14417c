"""A session folder: inputs, parameters, outputs, run records, edits.

```
SESSION/
  session.toml       [session] name, piece; [inputs] kind = "file"; [truth] …;
                     [params.STAGE] name = value
  <input files>      never modified
  out/               stage outputs under fixed names (DESIGN §4) + out/NAME.json reports
  out/runs/STAGE.json  run record: stage, version, params, input hashes, time, duration
  out/edits.json     manual edits over stage outputs
```
A re-run with the same stage version, parameters and input hashes is served from the
record. Every write is atomic.
"""

from __future__ import annotations

import hashlib
import json
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import tomli_w

from .artifacts import KINDS, kind as get_kind
from .edits import EditLog, apply_edits
from .errors import InputError, StageUnavailable
from .io.atomic import atomic_write, atomic_write_text
from .stages import Problem, Progress, Registry, StageResult, make_params, params_dict, registry


def file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class RunRecord:
    stage: str
    version: str
    params: dict
    inputs: dict[str, str]
    outputs: dict[str, dict]
    started: str
    duration_s: float
    report: dict = field(default_factory=dict)
    problems: list[dict] = field(default_factory=list)
    cached: bool = False

    def to_json(self) -> dict:
        d = dict(self.__dict__)
        d.pop("cached")
        return d


class Session:
    """One session folder. Loaded artefacts are cached by file modification time."""

    def __init__(self, root: str | Path, registry_: Registry | None = None) -> None:
        self.root = Path(root)
        toml_path = self.root / "session.toml"
        if not self.root.is_dir():
            raise InputError(self.root, "no such session folder")
        if not toml_path.is_file():
            raise InputError(toml_path, "session folder has no session.toml")
        try:
            self.config = tomllib.loads(toml_path.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise InputError(toml_path, f"not valid TOML ({exc})") from None
        self.registry = registry_ or registry()
        self._cache: dict[str, tuple[float, Any]] = {}
        self.edits = EditLog.from_json(self._read_json(self.out_dir / "edits.json") or {})
        for k in self.config.get("inputs", {}):
            if k not in KINDS:
                raise InputError(toml_path, f"[inputs] names unknown kind '{k}'")

    # ------------------------------------------------------------------ paths & state
    @property
    def name(self) -> str:
        return self.config.get("session", {}).get("name", self.root.name)

    @property
    def out_dir(self) -> Path:
        return self.root / "out"

    def input_path(self, kind: str) -> Path | None:
        rel = self.config.get("inputs", {}).get(kind)
        return None if rel is None else self.root / rel

    def truth_path(self, name: str) -> Path | None:
        rel = self.config.get("truth", {}).get(name)
        if rel is not None:
            return self.root / rel
        default = self.root / "truth" / name
        return default if default.exists() else None

    def output_path(self, kind: str) -> Path | None:
        k = get_kind(kind)
        return None if k.output_path is None else self.root / k.output_path

    def path_of(self, kind: str) -> Path | None:
        """Where the artefact lives: the input file if the session names one, else the
        stage output."""
        return self.input_path(kind) or self.output_path(kind)

    def has(self, kind: str) -> bool:
        p = self.path_of(kind)
        return p is not None and p.is_file()

    def producer(self, kind: str) -> type | None:
        for s in self.registry.available():
            if kind in s.outputs:
                return s
        return None

    def state(self, kind: str) -> str:
        """'input', 'missing', 'stale' or 'fresh'."""
        if self.input_path(kind) is not None:
            return "input" if self.input_path(kind).is_file() else "missing"
        out = self.output_path(kind)
        if out is None or not out.is_file():
            return "missing"
        stage = self.producer(kind)
        if stage is None:
            return "fresh"
        rec = self.record(stage.name)
        if rec is None:
            return "stale"
        try:
            if self._record_matches(stage, rec, self.stage_params(stage.name)):
                return "fresh"
        except (InputError, ValueError):
            pass
        return "stale"

    # --------------------------------------------------------------------- loading
    def load(self, kind: str, with_edits: bool = True) -> Any:
        path = self.path_of(kind)
        if path is None or not path.is_file():
            raise InputError(path or self.root, f"session has no {kind}")
        mtime = path.stat().st_mtime_ns
        hit = self._cache.get(kind)
        if hit is None or hit[0] != mtime:
            k = get_kind(kind)
            if k.read is None:
                raise InputError(path, f"no reader for {kind}")
            hit = (mtime, k.read(path))
            self._cache[kind] = hit
        obj = hit[1]
        if with_edits and self.input_path(kind) is None:
            obj = apply_edits(kind, obj, self.edits.for_kind(kind))
        return obj

    def remember(self, kind: str, mtime_ns: int, obj: Any) -> None:
        """Hold `obj` as the artefact read from its file at `mtime_ns` (a reader's result
        from elsewhere, e.g. a cache), so `load` serves it while the file is unchanged."""
        self._cache[kind] = (mtime_ns, obj)

    def export(self, kind: str, dest: str | Path) -> Path:
        """Write a stage output with its manual edits applied to `dest` (a file outside
        the session's inputs and fixed outputs: the edits stay edits over the stage's
        own file, and a tool that reads `dest` gets what the user sees)."""
        dest = Path(dest)
        k = get_kind(kind)
        if k.write is None:
            raise InputError(dest, f"{kind} cannot be written")
        if self.input_path(kind) is not None:
            raise InputError(dest, f"{kind} is an input of the session, not an output to export")
        taken = {p.resolve() for p in (self.input_path(n) for n in KINDS) if p is not None}
        taken |= {p.resolve() for p in (self.output_path(n) for n in KINDS) if p is not None}
        taken.add((self.root / "session.toml").resolve())
        if dest.resolve() in taken:
            raise InputError(dest, "is a file of the session: export to another file")
        obj = self.load(kind)
        atomic_write(dest, lambda tmp: k.write(tmp, obj))
        return dest

    def save_edits(self) -> None:
        self.out_dir.mkdir(exist_ok=True)
        atomic_write_text(self.out_dir / "edits.json", json.dumps(self.edits.to_json(), indent=1))

    # ------------------------------------------------------------------ parameters
    def stage_params(self, stage_name: str, overrides: dict[str, Any] | None = None) -> Any:
        cls = self.registry.get(stage_name)
        values = dict(self.config.get("params", {}).get(stage_name, {}))
        values.update(overrides or {})
        return make_params(cls.Params, values)

    def set_stage_params(self, stage_name: str, values: dict[str, Any]) -> None:
        """Store parameters in session.toml (atomically)."""
        self.config.setdefault("params", {}).setdefault(stage_name, {}).update(values)
        atomic_write_text(self.root / "session.toml", tomli_w.dumps(self.config))

    # ---------------------------------------------------------------------- records
    def record(self, stage_name: str) -> dict | None:
        return self._read_json(self.out_dir / "runs" / f"{stage_name}.json")

    def report(self, kind: str) -> dict | None:
        p = self.output_path(kind)
        return None if p is None else self._read_json(p.with_suffix(".json"))

    def problems(self) -> list[Problem]:
        out = []
        for s in self.registry.available():
            rec = self.record(s.name)
            for p in (rec or {}).get("problems", []):
                out.append(Problem(**p))
        return out

    @staticmethod
    def _read_json(path: Path) -> dict | None:
        if not path.is_file():
            return None
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError):
            return None

    def _input_hashes(self, stage: type) -> dict[str, str]:
        hashes = {}
        for k in (*stage.inputs, *stage.optional_inputs):
            p = self.path_of(k)
            if p is not None and p.is_file():
                hashes[k] = file_hash(p)
                if self.input_path(k) is None and self.edits.for_kind(k):
                    hashes[k] += ":" + hashlib.sha256(
                        json.dumps(self.edits.for_kind(k)).encode()).hexdigest()[:16]
        return hashes

    def _record_matches(self, stage: type, rec: dict, params: Any) -> bool:
        if rec.get("version") != stage.version or rec.get("params") != _jsonable(params_dict(params)):
            return False
        if rec.get("inputs") != self._input_hashes(stage):
            return False
        for kind, info in rec.get("outputs", {}).items():
            p = self.root / info["path"]
            if not p.is_file() or file_hash(p) != info["sha256"]:
                return False
        return True

    def is_current(self, stage_name: str, overrides: dict[str, Any] | None = None) -> bool:
        """Whether `run_stage` would serve this stage from its run record (same version,
        parameters, input hashes, and outputs as recorded) without running it."""
        rec = self.record(stage_name)
        if rec is None:
            return False
        return self._record_matches(self.registry.get(stage_name), rec,
                                    self.stage_params(stage_name, overrides))

    # ------------------------------------------------------------------------- runs
    def missing_inputs(self, stage: type, planned: set[str] = frozenset()) -> list[str]:
        return [k for k in stage.inputs if not self.has(k) and k not in planned]

    def gather_inputs(self, stage: type) -> dict[str, Any]:
        inputs = {}
        for k in stage.inputs:
            inputs[k] = self.load(k)
        for k in stage.optional_inputs:
            if self.has(k):
                inputs[k] = self.load(k)
        return inputs

    def run_stage(self, stage_name: str, overrides: dict[str, Any] | None = None,
                  progress: Progress | None = None, force: bool = False) -> RunRecord:
        stage = self.registry.get(stage_name)
        params = self.stage_params(stage_name, overrides)
        progress = progress or Progress()
        rec = self.record(stage_name)
        if not force and rec is not None and self._record_matches(stage, rec, params):
            r = RunRecord(**{k: rec[k] for k in RunRecord.__dataclass_fields__ if k in rec})
            r.cached = True
            progress(1.0, "served from the run record")
            return r
        missing = self.missing_inputs(stage)
        if missing:
            raise InputError(self.root, f"stage {stage_name} needs {', '.join(missing)}, "
                                        "which the session does not have")
        hashes = self._input_hashes(stage)
        inputs = self.gather_inputs(stage)
        started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        t0 = time.perf_counter()
        result: StageResult = stage().run(inputs, params, progress)
        duration = time.perf_counter() - t0
        return self.store_result(stage, params, result, hashes, started, duration)

    def store_result(self, stage: type, params: Any, result: StageResult,
                     hashes: dict[str, str] | None = None, started: str | None = None,
                     duration: float = 0.0) -> RunRecord:
        """Write a run's outputs, reports and record (atomically)."""
        outputs = {}
        for kind, obj in result.outputs.items():
            k = get_kind(kind)
            path = self.output_path(kind)
            if path is None or k.write is None:
                continue
            k.write(path, obj)
            outputs[kind] = {"path": str(path.relative_to(self.root)), "sha256": file_hash(path)}
            report = dict(result.report)
            atomic_write_text(path.with_suffix(".json"), json.dumps(_jsonable(report), indent=1))
        rec = RunRecord(stage.name, stage.version, _jsonable(params_dict(params)),
                        hashes if hashes is not None else self._input_hashes(stage), outputs,
                        started or time.strftime("%Y-%m-%dT%H:%M:%S%z"), duration,
                        _jsonable(result.report), [p.to_dict() for p in result.problems])
        atomic_write_text(self.out_dir / "runs" / f"{stage.name}.json",
                          json.dumps(_jsonable(rec.to_json()), indent=1))
        return rec

    def plan(self, stage_names: list[str] | None = None) -> tuple[list[type], dict[str, str]]:
        """Stages to run in dependency order, and why the others are skipped."""
        skipped: dict[str, str] = {}
        ordered = self.registry.ordered()
        if stage_names:
            unknown = [n for n in stage_names if n not in {s.name for s in ordered}]
            for n in unknown:
                try:
                    self.registry.get(n)
                except StageUnavailable as exc:
                    raise InputError(None, str(exc)) from None
            ordered = [s for s in ordered if s.name in stage_names]
        planned: set[str] = set()
        todo = []
        for s in ordered:
            missing = self.missing_inputs(s, planned)
            if missing:
                skipped[s.name] = f"needs {', '.join(missing)}"
                continue
            todo.append(s)
            planned.update(s.outputs)
        return todo, skipped

    def run_all(self, stage_names: list[str] | None = None,
                overrides: dict[str, dict[str, Any]] | None = None,
                on_progress: Callable[[str, float, str], None] | None = None,
                force: bool = False) -> tuple[list[RunRecord], dict[str, str]]:
        todo, skipped = self.plan(stage_names)
        records = []
        for s in todo:
            cb = (lambda f, m, _n=s.name: on_progress(_n, f, m)) if on_progress else None
            records.append(self.run_stage(s.name, (overrides or {}).get(s.name), Progress(cb), force))
        return records, skipped


def create_session(root: str | Path, inputs: dict[str, str], name: str = "", piece: str = "",
                   truth: dict[str, str] | None = None, params: dict | None = None,
                   extra: dict | None = None) -> Path:
    """Write a session.toml for files already placed in `root`."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    cfg: dict = {"session": {"name": name or root.name, "piece": piece}, "inputs": dict(inputs)}
    if truth:
        cfg["truth"] = dict(truth)
    if params:
        cfg["params"] = params
    if extra:
        cfg.update(extra)
    atomic_write_text(root / "session.toml", tomli_w.dumps(cfg))
    return root


def _jsonable(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating,)):
        v = float(obj)
        return None if v != v else v
    if isinstance(obj, float):
        return None if obj != obj else obj
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj
