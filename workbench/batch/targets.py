"""Session folders from `pianocg batch` arguments: folders and shell-style globs.

A glob is expanded here (quoted on the command line, or from a scheduler's shared
filesystem) so the same arguments work in every shell. A folder that is not a session,
or a glob that matches no session, is bad input: the batch does not start.
"""

from __future__ import annotations

import glob
from pathlib import Path

from ..errors import InputError

SESSION_FILE = "session.toml"
GLOB_CHARS = frozenset("*?[")


def is_glob(arg: str) -> bool:
    return any(c in GLOB_CHARS for c in arg)


def find_sessions(args: list[str]) -> list[Path]:
    """Session folders named by `args`, in argument order (a glob's matches sorted), each
    once. Raises `InputError` for a glob with no session among its matches, or a
    folder that does not exist or holds no `session.toml`."""
    if not args:
        raise InputError(None, "no session given")
    found: list[Path] = []
    seen: set[Path] = set()
    for arg in args:
        if is_glob(arg):
            matches = sorted(Path(m) for m in glob.glob(arg, recursive=True))
            sessions = [m for m in matches if (m / SESSION_FILE).is_file()]
            if not sessions:
                what = "nothing" if not matches else f"{len(matches)} path(s), none a session folder"
                raise InputError(arg, f"the pattern matches {what}")
        else:
            p = Path(arg)
            if not p.is_dir():
                raise InputError(p, "no such session folder")
            if not (p / SESSION_FILE).is_file():
                raise InputError(p, f"not a session folder (no {SESSION_FILE})")
            sessions = [p]
        for s in sessions:
            key = s.resolve()
            if key not in seen:
                seen.add(key)
                found.append(s)
    return found


def session_labels(roots: list[Path]) -> list[str]:
    """A short unique label per session for tables and progress lines: the folder name,
    with as many parent folders as it takes to tell two apart."""
    parts = [r.resolve().parts for r in roots]
    depth = 1
    while True:
        labels = ["/".join(p[-depth:]) for p in parts]
        if len(set(labels)) == len(labels) or depth >= max(len(p) for p in parts):
            return labels
        depth += 1
