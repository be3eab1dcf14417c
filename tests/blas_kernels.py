"""Running a script under two OpenBLAS kernels, for the tests that check a result does
not hang on BLAS rounding (Haswell fuses multiply-adds, Sandybridge does not). The kernel
is chosen when the library loads, so each run is a subprocess; each script prints the
kernels it ran on (comma-separated, empty when numpy's BLAS is not OpenBLAS) and then its
result's hashes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest


def cpu_has(flag: str) -> bool:
    """Whether this CPU reports `flag` (e.g. avx2) in /proc/cpuinfo."""
    try:
        return any(flag in line.split() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("flags"))
    except OSError:
        return False


def skip_unless_haswell_kernels_run() -> None:
    if not (cpu_has("avx2") and cpu_has("fma")):
        pytest.skip("this CPU cannot run OpenBLAS's Haswell kernels (no AVX2/FMA)")


def _run(script: str, args: tuple[str, ...], timeout_s: float, **env: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", script, *args], env=dict(os.environ, **env),
                         capture_output=True, text=True, timeout=timeout_s)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.split()


def hashes_under_two_kernels(script: str, *args: str, timeout_s: float = 600) -> tuple[list, list]:
    """The script's printed hashes under Haswell with two BLAS threads and under
    Sandybridge with one; skips where the kernels cannot be chosen, and checks that each
    run really ran on the kernel asked for."""
    pytest.importorskip("threadpoolctl")
    skip_unless_haswell_kernels_run()
    a = _run(script, args, timeout_s, OPENBLAS_CORETYPE="Haswell", OPENBLAS_NUM_THREADS="2")
    b = _run(script, args, timeout_s, OPENBLAS_CORETYPE="Sandybridge", OPENBLAS_NUM_THREADS="1")
    if a[0] == "" or b[0] == "":
        pytest.skip("numpy's BLAS is not OpenBLAS: OPENBLAS_CORETYPE chooses nothing")
    assert a[0] == "Haswell" and b[0] == "Sandybridge"  # each ran on the kernel asked for
    return a[1:], b[1:]
