"""The Stage contract and the stage registry.

A stage declares what it reads and writes (artefact kinds, see `workbench.artifacts`),
its parameters (a dataclass whose fields are `Annotated` with `Param`), and a `run`.
The host builds parameter panels and command-line `--set` parsing from those
declarations, the way Vamp hosts and ParaView build theirs. A stage may split the
expensive `prepare` (cached) from a cheap `solve` re-run when a *live* parameter
changes (the onset DP's noise coefficient).

Stages are found through the entry-point group `pianocg.stages`, built-in and
third-party alike. `register_stage` is the documented hook for stages defined in tests
or notebooks; the environment variable `PIANOCG_STAGES` ("module:Class,module:Class")
does the same for a subprocess.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import threading
import typing
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Annotated, Callable, ClassVar

from .errors import Cancelled, StageUnavailable

ENTRY_POINT_GROUP = "pianocg.stages"


# ----------------------------------------------------------------------------- params
@dataclass(frozen=True)
class Param:
    """Metadata of one parameter, attached with `typing.Annotated[type, Param(...)]`."""

    help: str = ""
    unit: str = ""
    min: float | None = None
    max: float | None = None
    step: float | None = None
    choices: tuple | None = None
    live: bool = False  # a change re-runs only `solve`, cheap enough for a slider
    log: bool = False  # a slider over this range should be logarithmic
    # one of the stage's main parameters: shown first; the others go under "Advanced"
    # in the app's panel (when a stage marks none, all show)
    main: bool = False


@dataclass(frozen=True)
class ParamSpec:
    name: str
    type: type
    default: Any
    meta: Param

    def parse(self, text: str) -> Any:
        """Value from a command-line string, checked against type, range and choices."""
        t = self.type
        try:
            if t is bool:
                low = text.strip().lower()
                if low not in {"1", "0", "true", "false", "yes", "no", "on", "off"}:
                    raise ValueError(text)
                value: Any = low in {"1", "true", "yes", "on"}
            elif t in (int, float, str):
                value = t(text)
            else:
                value = text
        except ValueError:
            raise ValueError(f"parameter {self.name}: {text!r} is not a valid {t.__name__}") from None
        self.check(value)
        return value

    def check(self, value: Any) -> None:
        m = self.meta
        if m.choices is not None and value not in m.choices:
            raise ValueError(f"parameter {self.name}: {value!r} is not one of {list(m.choices)}")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if m.min is not None and value < m.min:
                raise ValueError(f"parameter {self.name}: {value} is below its minimum {m.min}")
            if m.max is not None and value > m.max:
                raise ValueError(f"parameter {self.name}: {value} is above its maximum {m.max}")


def param_specs(params_cls: type) -> list[ParamSpec]:
    """The declared parameters of a `Params` dataclass, in field order."""
    hints = typing.get_type_hints(params_cls, include_extras=True)
    specs = []
    for f in dataclasses.fields(params_cls):
        hint = hints[f.name]
        meta = Param()
        base = hint
        if typing.get_origin(hint) is Annotated:
            base, *extra = typing.get_args(hint)
            for e in extra:
                if isinstance(e, Param):
                    meta = e
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        specs.append(ParamSpec(f.name, base, default, meta))
    return specs


def make_params(params_cls: type, values: dict[str, Any] | None = None) -> Any:
    """A `Params` instance from defaults overridden by `values` (strings are parsed)."""
    values = dict(values or {})
    specs = {s.name: s for s in param_specs(params_cls)}
    unknown = set(values) - set(specs)
    if unknown:
        raise ValueError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
    kw = {}
    for name, v in values.items():
        spec = specs[name]
        if isinstance(v, str) and spec.type is not str:
            v = spec.parse(v)
        else:
            if spec.type is float and isinstance(v, int) and not isinstance(v, bool):
                v = float(v)
            spec.check(v)
        kw[name] = v
    return params_cls(**kw)


def params_dict(params: Any) -> dict[str, Any]:
    return dataclasses.asdict(params) if dataclasses.is_dataclass(params) else {}


@dataclass
class NoParams:
    """A stage without parameters."""


# --------------------------------------------------------------------------- progress
class Progress:
    """Progress reporting and cancellation for one run.

    A stage calls `progress(fraction, message)` now and then; the call raises
    `Cancelled` once `cancel()` was called (from any thread). `sub(lo, hi)` maps a part
    of the work onto a sub-range.
    """

    def __init__(self, callback: Callable[[float, str], None] | None = None,
                 _cancel: threading.Event | None = None, _lo: float = 0.0, _hi: float = 1.0):
        self._callback = callback
        self._cancel = _cancel or threading.Event()
        self._lo, self._hi = _lo, _hi

    def __call__(self, fraction: float, message: str = "") -> None:
        if self._cancel.is_set():
            raise Cancelled()
        if self._callback is not None:
            f = self._lo + (self._hi - self._lo) * min(max(float(fraction), 0.0), 1.0)
            self._callback(f, message)

    def sub(self, lo: float, hi: float) -> "Progress":
        span = self._hi - self._lo
        return Progress(self._callback, self._cancel, self._lo + span * lo, self._lo + span * hi)

    def cancel(self) -> None:
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()


# ---------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Problem:
    """One finding of a stage, for the Problems list: where, what, how bad.

    `kind` is one of: gap, fill, swap, ghost, low_confidence, skipped, costly_transition,
    impossible, unreachable, error. Times are in the clock of `clock` ("audio" or
    "capture"); frames index the capture.
    """

    stage: str
    kind: str
    message: str
    clock: str = "audio"
    time_s: float | None = None
    end_s: float | None = None
    frame: int | None = None
    end_frame: int | None = None
    marker: str | None = None
    event: int | None = None
    severity: str = "warning"  # info, warning, error

    def to_dict(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclass
class StageResult:
    """What a run produced: artefacts by kind, the report (JSON-able) and problems."""

    outputs: dict[str, Any]
    report: dict = field(default_factory=dict)
    problems: list[Problem] = field(default_factory=list)


# ------------------------------------------------------------------------------ stage
class Stage:
    """Base class of every stage. Subclasses set the class attributes and `run`."""

    name: ClassVar[str] = ""
    title: ClassVar[str] = ""
    version: ClassVar[str] = "1"
    inputs: ClassVar[tuple[str, ...]] = ()
    optional_inputs: ClassVar[tuple[str, ...]] = ()
    outputs: ClassVar[tuple[str, ...]] = ()
    Params: ClassVar[type] = NoParams

    def run(self, inputs: dict[str, Any], params: Any, progress: Progress) -> StageResult:
        if self.supports_resolve():
            state = self.prepare(inputs, params, progress.sub(0.0, 0.9))
            return self.solve(state, params, progress.sub(0.9, 1.0))
        raise NotImplementedError

    # Optional fast re-run. `prepare` depends on inputs and the non-live parameters only.
    def prepare(self, inputs: dict[str, Any], params: Any, progress: Progress) -> Any:
        raise NotImplementedError

    def solve(self, prepared: Any, params: Any, progress: Progress) -> StageResult:
        raise NotImplementedError

    @classmethod
    def supports_resolve(cls) -> bool:
        return cls.prepare is not Stage.prepare and cls.solve is not Stage.solve

    @classmethod
    def param_specs(cls) -> list[ParamSpec]:
        return param_specs(cls.Params)

    @classmethod
    def live_params(cls) -> set[str]:
        return {s.name for s in cls.param_specs() if s.meta.live}

    @classmethod
    def help(cls) -> str:
        return (cls.__doc__ or cls.title or cls.name).strip()


# --------------------------------------------------------------------------- registry
class Registry:
    """The registered stages, loaded lazily; a stage that fails to load is reported
    (`errors`), never allowed to break the host."""

    def __init__(self, use_entry_points: bool = True) -> None:
        self._specs: dict[str, str | type] = {}
        self._loaded: dict[str, type] = {}
        self.errors: dict[str, str] = {}
        if use_entry_points:
            for ep in entry_points(group=ENTRY_POINT_GROUP):
                self._specs[ep.name] = ep.value
            for item in filter(None, os.environ.get("PIANOCG_STAGES", "").split(",")):
                self._specs[item.rsplit(":", 1)[-1].lower()] = item.strip()

    def register(self, stage_cls: type) -> type:
        if not (isinstance(stage_cls, type) and issubclass(stage_cls, Stage) and stage_cls.name):
            raise TypeError("register a Stage subclass with a name")
        self._specs[stage_cls.name] = stage_cls
        self._loaded[stage_cls.name] = stage_cls
        self.errors.pop(stage_cls.name, None)
        return stage_cls

    def unregister(self, name: str) -> None:
        self._specs.pop(name, None)
        self._loaded.pop(name, None)
        self.errors.pop(name, None)

    def declared(self) -> list[str]:
        return list(self._specs)

    def get(self, name: str) -> type:
        if name in self._loaded:
            return self._loaded[name]
        spec = self._specs.get(name)
        if spec is None:
            raise StageUnavailable(f"no stage named '{name}' is registered")
        try:
            if isinstance(spec, type):
                cls = spec
            else:
                mod, _, attr = spec.partition(":")
                cls = getattr(importlib.import_module(mod), attr)
            if not (isinstance(cls, type) and issubclass(cls, Stage)):
                raise TypeError(f"{spec} is not a Stage")
        except (ImportError, AttributeError, TypeError) as exc:
            self.errors[name] = f"stage '{name}' is not built yet or failed to load ({exc})"
            raise StageUnavailable(self.errors[name]) from None
        if cls.name != name:
            # the entry-point name is the public one
            cls = type(cls.__name__, (cls,), {"name": name})
        self._loaded[name] = cls
        return cls

    def available(self) -> list[type]:
        out = []
        for name in self.declared():
            try:
                out.append(self.get(name))
            except StageUnavailable:
                pass
        return out

    def ordered(self) -> list[type]:
        """Available stages in dependency order (a producer before its consumers)."""
        stages = self.available()
        producers = {o: s.name for s in stages for o in s.outputs}
        order: list[type] = []
        seen: set[str] = set()
        by_name = {s.name: s for s in stages}

        def visit(s: type, stack: tuple = ()) -> None:
            if s.name in seen or s.name in stack:
                return
            for kind in (*s.inputs, *s.optional_inputs):
                p = producers.get(kind)
                if p and p != s.name:
                    visit(by_name[p], stack + (s.name,))
            seen.add(s.name)
            order.append(s)

        for s in stages:
            visit(s)
        return order


_REGISTRY: Registry | None = None


def registry() -> Registry:
    """The process-wide registry."""
    global _REGISTRY
    if _REGISTRY is None:
        _REGISTRY = Registry()
    return _REGISTRY


def register_stage(stage_cls: type) -> type:
    """Test/notebook hook: add a stage to the process-wide registry (usable as a decorator)."""
    return registry().register(stage_cls)
