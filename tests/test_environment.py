"""The installed environment and the files it writes: the lock holds, outputs are shareable."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from workbench.io.atomic import atomic_write_text, new_file_mode

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"


def test_lock_pins_every_runtime_dependency_with_hashes():
    text = LOCK.read_text()
    for name in ("numpy", "scipy", "numba", "llvmlite", "ezc3d", "distributed", "pyqt6", "pyvista"):
        assert f"\n{name}==" in text.lower(), f"{name} is not pinned in requirements.lock"
    pinned = [ln for ln in text.splitlines() if "==" in ln and not ln.startswith("#")]
    assert pinned and all(ln.rstrip().endswith("\\") for ln in pinned), "every pin carries hashes"


@pytest.mark.skipif(Path(sys.prefix).resolve() != (ROOT / ".venv").resolve(),
                    reason="runs only in the project's own venv, which `make venv` builds from the lock")
def test_the_venv_holds_the_locked_versions():
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "check_lock.py"), str(LOCK)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


def test_atomic_writes_get_the_umask_mode_not_a_private_one(tmp_path):
    old = os.umask(0o022)
    try:
        assert new_file_mode() == 0o644
        out = atomic_write_text(tmp_path / "note.txt", "x")
        assert out.stat().st_mode & 0o777 == 0o644
        os.umask(0o077)
        assert atomic_write_text(tmp_path / "private.txt", "x").stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)
