"""The labeller's result does not depend on BLAS rounding: the first seconds of the k545
sample session's raw capture, labelled under two OpenBLAS kernels (Haswell fuses
multiply-adds, Sandybridge does not) with one or two BLAS threads, give bit-identical
labelled points, slots and fill estimates — in subprocesses, since the kernel is chosen
when the library loads. (Its rigid fits use LAPACK's SVD and least squares.)"""

from __future__ import annotations

from pathlib import Path

import pytest

from blas_kernels import hashes_under_two_kernels

ROOT = Path(__file__).resolve().parents[1]
SESSION = ROOT / "sample_sessions" / "k545"

SCRIPT = r"""
import hashlib, sys, numpy as np
from threadpoolctl import threadpool_info
from workbench.io import read_c3d, read_markerset
from workbench.model import Capture
from pianocg_plugins.labeller.pipeline import label_capture
root = sys.argv[1]
raw = read_c3d(root + "/capture_raw.c3d")
n = 900
cap = Capture(raw.positions[:n], raw.names, raw.rate, raw.filled[:n], raw.residuals[:n])
out = label_capture(cap, read_markerset(root + "/model.toml"))
core = sorted({i.get("architecture") for i in threadpool_info() if i.get("internal_api") == "openblas"})
fe = out.fill_error if out.fill_error is not None else np.zeros(1)
print(",".join(map(str, core)), *(hashlib.sha1(np.ascontiguousarray(a).tobytes()).hexdigest()
                                   for a in (np.nan_to_num(out.capture.positions, nan=-1e9),
                                             out.slot, np.nan_to_num(fe, nan=-1.0))))
"""


def test_labelling_is_the_same_under_two_blas_kernels_and_thread_counts():
    if not (SESSION / "capture_raw.c3d").exists():
        pytest.skip("the k545 sample session is not built")
    a, b = hashes_under_two_kernels(SCRIPT, str(SESSION), timeout_s=900)
    assert a == b
