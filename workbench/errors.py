"""The one error type bad input raises, so every front end can show one clean line."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """Bad input: a file that is missing, corrupt, empty or does not match another input.

    `str(err)` is the one line shown to the user: it names the file and the problem.
    """

    def __init__(self, path: str | Path | None, problem: str) -> None:
        self.path = None if path is None else str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)

    def __reduce__(self):  # (pickled as its two arguments: it crosses process boundaries)
        return (type(self), (self.path, self.problem))


class StageUnavailable(Exception):
    """A stage that is registered but cannot be loaded (not built yet, or broken)."""


class Cancelled(Exception):
    """Raised inside a stage run when the user asked to cancel."""
