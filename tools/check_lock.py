"""Check that the running environment holds exactly the versions a lock file pins.

`make venv` runs it after installing from `requirements.lock`, so a fresh machine says
in its log that it installed the locked set; the test suite runs it too. Exit status 1
and one line per difference when a pinned package is missing or at another version.
"""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")


def pins(lock: Path) -> dict[str, str]:
    """Package name (normalised) → pinned version, from a pip-compile lock file."""
    out: dict[str, str] = {}
    for line in lock.read_text().splitlines():
        m = _PIN.match(line.strip())
        if m:
            out[_norm(m.group(1))] = m.group(2)
    return out


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def differences(lock: Path) -> list[str]:
    """One line per pinned package that is missing or installed at another version."""
    problems = []
    for name, want in sorted(pins(lock).items()):
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            problems.append(f"{name}: pinned {want}, not installed")
            continue
        if have != want:
            problems.append(f"{name}: pinned {want}, installed {have}")
    return problems


def main(argv: list[str]) -> int:
    lock = Path(argv[1] if len(argv) > 1 else "requirements.lock")
    problems = differences(lock)
    for p in problems:
        print(f"check_lock: {p}", file=sys.stderr)
    if not problems:
        print(f"check_lock: {len(pins(lock))} packages at exactly the versions in {lock.name}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
