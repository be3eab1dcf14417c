"""onset_dp's features do not depend on BLAS rounding: the same recording's per-set band
rise w, outside-band noise n and fine rise are bit-identical when computed under two
OpenBLAS kernels (Haswell fuses multiply-adds, Sandybridge does not) and with one or two
BLAS threads — in subprocesses, since the kernel is chosen when the library loads."""

from __future__ import annotations

from blas_kernels import hashes_under_two_kernels

SCRIPT = r"""
import hashlib, numpy as np
from threadpoolctl import threadpool_info
from pianocg_plugins.onset_dp.features import compute_features
rng = np.random.default_rng(0)
sr = 22050
t = np.arange(sr * 6) / sr
y = 0.05 * rng.standard_normal(t.size)
for k, (f, t0) in enumerate([(261.6, 0.5), (440.0, 1.7), (329.6, 2.9), (110.0, 4.1)]):
    on = t >= t0
    y = y + on * np.exp(-(t - t0).clip(0) * 2.5) * np.sin(2 * np.pi * f * t) * (0.3 + 0.1 * k)
ev = [(60, 64, 67), (69,), (57, 60, 64, 69), (45, 52)] * 3
f = compute_features(y.astype(np.float32), sr, ev)
core = sorted({i.get("architecture") for i in threadpool_info() if i.get("internal_api") == "openblas"})
print(",".join(map(str, core)), *(hashlib.sha1(np.ascontiguousarray(a).tobytes()).hexdigest()
                                   for a in (f.w, f.n, f.g_fine)))
"""


def test_features_are_the_same_under_two_blas_kernels_and_thread_counts():
    a, b = hashes_under_two_kernels(SCRIPT)
    assert a == b
