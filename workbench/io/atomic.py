"""Atomic writes: write beside the target, then rename, so a reader never sees half a file.

The file that lands gets the permissions the user's umask gives any new file (0644 under
the usual 022), not mkstemp's private 0600: outputs on a shared studio machine are meant
to be read by colleagues.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call `write(tmp_path)` for a temporary file with the same suffix next to `path`,
    then move it into place. The temporary file is removed if `write` fails."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.chmod(tmp_path, new_file_mode())
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    return path


def new_file_mode() -> int:
    """The mode `open(path, "w")` would give a new file under the current umask."""
    return 0o666 & ~_umask()


def _umask() -> int:
    # Linux reports the umask without changing it; setting it to read it back (the only
    # portable way) is not thread-safe, so it is the fallback.
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))
