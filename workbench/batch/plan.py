"""What a batch will do for each session: its stages in dependency order, what each waits
for, and what its run records already serve.

Planning happens on the client with the same `Session.plan` as `pianocg run`. A stage is
served from its record here — never sent to a worker — when its record matches and every
stage it depends on in this batch is served too (an upstream re-run may change its
inputs, so then the worker decides). A resumed batch with nothing to do therefore costs
only the hashing of the inputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError, StageUnavailable
from ..session import Session


@dataclass
class StagePlan:
    """One stage of one session in the batch."""

    name: str
    deps: list[str]  # stages of the same session whose outputs this one reads
    served: bool  # up to date: served from its run record without a task


@dataclass
class SessionPlan:
    """One session of the batch: its stages in dependency order, or why it cannot run."""

    root: Path  # absolute: workers resolve it on the shared filesystem
    label: str
    stages: list[StagePlan] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)  # stage -> why not planned
    error: str | None = None  # the session cannot be planned (one line)

    @property
    def to_run(self) -> list[StagePlan]:
        return [s for s in self.stages if not s.served]


def plan_session(root: Path, label: str, stage_names: list[str] | None,
                 overrides: dict[str, dict[str, Any]], force: bool = False) -> SessionPlan:
    """Plan one session; a session that cannot be planned (a broken session.toml, a
    parameter out of range) carries its one-line error instead of raising."""
    plan = SessionPlan(Path(root).resolve(), label)
    try:
        session = Session(plan.root)
        todo, plan.skipped = session.plan(stage_names)
        producers = {k: s.name for s in todo for k in s.outputs}
        served: set[str] = set()
        for s in todo:
            session.stage_params(s.name, overrides.get(s.name))  # checked here, not on a worker
            deps = sorted({producers[k] for k in (*s.inputs, *s.optional_inputs)
                           if k in producers and producers[k] != s.name})
            ok = (not force and all(d in served for d in deps)
                  and session.is_current(s.name, overrides.get(s.name)))
            if ok:
                served.add(s.name)
            plan.stages.append(StagePlan(s.name, deps, ok))
    except (InputError, StageUnavailable) as exc:
        plan.error = str(exc)
    except ValueError as exc:
        plan.error = f"{plan.root / 'session.toml'}: {exc}"
    return plan
