"""The bone solve does not depend on BLAS rounding (issue 16): the same short passage
solved in two subprocesses with other OpenBLAS kernels (`OPENBLAS_CORETYPE`: Haswell uses
fused multiply-adds, Sandybridge does not) gives the same motion figures — tip error max
within 0.1 mm, summed load within 2 %, the same penetration events and unreachable
keystrokes."""

from __future__ import annotations

import pytest

from blas_kernels import skip_unless_haswell_kernels_run

from pianocg_plugins.bone_solver.variant_check import VARIANT_TOL, compare, run_variants

# a few seconds of music: the exercise's opening (both hands, scales and a chord)
EVENTS = 28
KERNELS = ("Haswell", "Sandybridge")


def test_compare_sees_a_difference():
    """`compare` flags each figure beyond its tolerance, and nothing within it."""
    a = {"tip_error_max_mm": 1.0, "load": 100.0, "penetration_events": 0, "unreachable": 0,
         "keystrokes": 40}
    assert compare(a, dict(a)) == []
    near = dict(a, tip_error_max_mm=1.0 + 0.9 * VARIANT_TOL.tip_error_mm,
                load=100.0 * (1 + 0.9 * VARIANT_TOL.load_rel))
    assert compare(a, near) == []
    for k, v in (("tip_error_max_mm", 1.2), ("load", 103.0), ("penetration_events", 1),
                 ("unreachable", 1)):
        assert len(compare(a, dict(a, **{k: v}))) == 1


@pytest.mark.slow
def test_two_blas_kernels_give_the_same_motion():
    try:
        from threadpoolctl import threadpool_info
        import numpy  # noqa: F401
    except ImportError:  # pragma: no cover
        pytest.skip("threadpoolctl is not installed")
    if not any(i.get("internal_api") == "openblas" for i in threadpool_info()):
        pytest.skip("numpy's BLAS is not OpenBLAS: OPENBLAS_CORETYPE chooses nothing")
    skip_unless_haswell_kernels_run()
    figs = run_variants(KERNELS, "exercise", EVENTS)
    a, b = (figs[k] for k in KERNELS)
    # each subprocess ran on the kernels asked for
    assert set(a["blas"]) == {"Haswell"} and set(b["blas"]) == {"Sandybridge"}
    assert a["keystrokes"] == b["keystrokes"] >= 30
    assert compare(a, b) == [], figs
