"""`pianocg warmup`: compile the bone solver's kernels into numba's on-disk cache.

`make` runs it after installing, so that a user's first `pianocg animate` loads the
compiled kernels instead of compiling them (see `pianocg_plugins.bone_solver.warmup`)."""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("warmup", help="compile the bone solver's kernels ahead of the first solve")
    return p


def run(args) -> int:
    from ..stages import registry

    registry().get("bone_solver")
    from pianocg_plugins.bone_solver.warmup import ready, warm_kernels

    dt = warm_kernels()
    print(f"warmup: {ready()} bone-solver kernels compiled or loaded from numba's cache "
          f"in {dt:.1f} s")
    return 0
