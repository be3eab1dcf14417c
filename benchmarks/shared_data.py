"""Where the real development sets live, for the benchmarks that measure on them.

The sets (`real_piano`, `real_mocap`, `fingering_pd`) are licensed for research use only:
they are read from the `shared/data` folder beside the project (or `$PIANOCG_SHARED_DATA`),
never copied into the repository. A benchmark whose set is absent says so and skips.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def data_root() -> Path:
    """The folder holding the development sets (it may not exist)."""
    env = os.environ.get("PIANOCG_SHARED_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data"


def dataset(name: str) -> Path | None:
    """The named set's folder, or None (with a one-line message on stderr) when absent."""
    path = data_root() / name
    if not path.is_dir():
        print(f"skipped: the development set {name!r} is not at {path} "
              "(set PIANOCG_SHARED_DATA to its parent folder)", file=sys.stderr)
        return None
    return path
