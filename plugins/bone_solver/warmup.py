"""Compile once: every compiled kernel of the bone solver made ready in one place.

numba compiles a kernel on its first call (or loads it from its on-disk cache, which takes
a fraction of that). Left to the solve, both hands' processes compiled the same kernels
at the same time — on an empty cache 70 s of a 72 s first solve of the Maple Leaf Rag.
`warm_kernels()` runs a short solve that calls every kernel with the argument types the
real solves use, once per process, before the hands fork (the forked hands inherit what
it compiled or loaded); `pianocg warmup` (which `make` runs after installing) fills the
on-disk cache so that a user's first solve only loads. The seconds it took are reported
apart from the solve's (`compile_s`).
"""

from __future__ import annotations

import time

# the short solve that reaches every kernel: the first WARM_EVENTS events of the
# scale-and-arpeggio exercise (both hands, scales, a chord, holds and free fingers)
WARM_EVENTS = 10

_WARM: dict[str, float] = {}


def kernels() -> dict:
    """The bone solver's compiled kernels (numba dispatchers), by (module, name), every
    module of the plugin imported."""
    import importlib
    import pkgutil
    import sys

    from numba.core.dispatcher import Dispatcher

    pkg = __name__.rsplit(".", 1)[0]
    for m in pkgutil.iter_modules(sys.modules[pkg].__path__):
        if m.name not in ("cli", "variant_check"):
            importlib.import_module(f"{pkg}.{m.name}")
    return {(m, n): o for m, mod in list(sys.modules.items()) if m.startswith(pkg + ".")
            for n, o in vars(mod).items() if isinstance(o, Dispatcher)}


def warm_kernels(force: bool = False) -> float:
    """Compile (or load from numba's cache) every kernel in this process; seconds it took
    (0.0 when this process already did it, unless `force`)."""
    if _WARM and not force:
        return 0.0
    t0 = time.perf_counter()
    from workbench.model import Fingering

    from .evaluate import summary
    from .exercises import scale_arpeggio_exercise
    from .pipeline import animate

    score, fing = scale_arpeggio_exercise()
    s = score.truncated(WARM_EVENTS)
    f = Fingering([n for n in fing.notes if n.event < WARM_EVENTS], source="warm-up")
    summary(animate(s, f, workers=1, compile_first=False), with_baseline=True)
    _unreached()
    dt = time.perf_counter() - t0
    _WARM["s"] = dt
    return dt


def _unreached() -> None:
    """The kernels longer pieces call from Python that the short solve does not (a chord
    search's segment check, a held finger's nudge with its tip kept), called once on small
    arguments of the types the solver passes."""
    import numpy as np

    from .keyframes import KeyboardSurface
    from .kinematics import surface_z
    from .small_linalg import matvec

    matvec(np.zeros((1, 1)), np.zeros(1))
    surface_z(0.0, 0.0, *KeyboardSurface().args(), 1.0)


def ready() -> int:
    """How many distinct kernels are compiled in this process (a kernel only ever called
    from other kernels is compiled into them and counts here as not compiled)."""
    seen = {id(d): d for d in kernels().values()}
    return sum(1 for d in seen.values() if d.signatures)
