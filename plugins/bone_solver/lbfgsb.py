"""L-BFGS-B for the keyframe polish: scipy's own routine without its per-call wrappers.

`scipy.optimize.minimize(..., method="L-BFGS-B", jac=True)` drives the compiled
`setulb` routine through a reverse-communication loop, and wraps every evaluation of the
objective in several Python layers (MemoizeJac, ScalarFunction, copies, checks). The
keyframe objective is a compiled kernel of ~20 µs on 23 variables, so those layers cost
more than the objective itself. `minimize_lbfgsb` is the same loop as scipy's
`_minimize_lbfgsb` (same `setulb` calls with the same arguments, one evaluation per new
point, none for a point equal to the last one evaluated) with a plain call of the
objective: the iterates are bit for bit scipy's. It checks itself once against
`scipy.optimize.minimize` on a small bounded problem and uses `minimize` instead when
the two differ or scipy's private routine is not there (another scipy version).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize


@dataclass
class LbfgsbResult:
    x: np.ndarray
    fun: float
    nit: int
    nfev: int


try:  # scipy >= 1.15: the C port of L-BFGS-B with this reverse-communication interface
    from scipy.optimize import _lbfgsb as _lb
    _setulb = _lb.setulb
except (ImportError, AttributeError):  # pragma: no cover  (another scipy)
    _setulb = None

_OK: list[bool] = []


def _direct(fun_and_grad, x0, lo, hi, maxiter, ftol, gtol, maxcor=10, maxls=20):
    """scipy 1.15+'s `_minimize_lbfgsb` loop."""
    n = len(x0)
    x = np.clip(np.asarray(x0, dtype=np.float64).ravel(), lo, hi)
    # scipy evaluates at the start point when it sets up the objective
    last_x = x.copy()
    last_f, last_g = fun_and_grad(x.copy())
    nfev = 1
    # bound kinds as scipy sets them: 0 none, 1 lower, 2 both, 3 upper
    fl, fu = np.isfinite(lo), np.isfinite(hi)
    nbd = np.where(fl & fu, 2, np.where(fl, 1, np.where(fu, 3, 0))).astype(np.int32)
    low = np.where(fl, lo, 0.0).astype(np.float64)
    upp = np.where(fu, hi, 0.0).astype(np.float64)
    factr = ftol / np.finfo(float).eps
    f = np.array(0.0, dtype=np.float64)
    g = np.zeros((n,), dtype=np.float64)
    m = maxcor
    wa = np.zeros(2 * m * n + 5 * n + 11 * m * m + 8 * m, np.float64)
    iwa = np.zeros(3 * n, dtype=np.int32)
    task = np.zeros(2, dtype=np.int32)
    ln_task = np.zeros(2, dtype=np.int32)
    lsave = np.zeros(4, dtype=np.int32)
    isave = np.zeros(44, dtype=np.int32)
    dsave = np.zeros(29, dtype=np.float64)
    nit = 0
    while True:
        g = g.astype(np.float64)
        _setulb(m, x, low, upp, nbd, f, g, factr, gtol, wa, iwa, task, lsave, isave, dsave,
                maxls, ln_task)
        if task[0] == 3:
            # (np.array_equal for two arrays of one shape, without its checks)
            if not (x == last_x).all():
                last_x = x.copy()
                last_f, last_g = fun_and_grad(x.copy())
                nfev += 1
            f, g = last_f, last_g
        elif task[0] == 1:
            nit += 1
            if nit >= maxiter:
                task[0] = 5
                task[1] = 504
            elif nfev > 15000:
                task[0] = 5
                task[1] = 502
        else:
            break
    return LbfgsbResult(x, float(f), nit, nfev)


def _scipy(fun_and_grad, x0, lo, hi, maxiter, ftol, gtol):
    res = minimize(fun_and_grad, x0, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi)),
                   options={"maxiter": maxiter, "ftol": ftol, "gtol": gtol})
    return LbfgsbResult(res.x, float(res.fun), int(res.nit), int(res.nfev))


def _self_check() -> bool:
    """The direct loop gives scipy's iterates on a small bounded, curved problem."""
    if _setulb is None:
        return False
    rng = np.random.default_rng(3)
    M = rng.normal(size=(6, 6))
    A = M @ M.T + 0.5 * np.eye(6)
    b = rng.normal(size=6)

    def fg(x):
        r = np.sin(x) + x
        return float(0.5 * r @ A @ r - b @ x + 0.1 * np.sum(x ** 4)), \
            (A @ r) * (np.cos(x) + 1.0) - b + 0.4 * x ** 3
    lo, hi = np.full(6, -0.3), np.full(6, 0.8)
    lo[4], hi[5] = -np.inf, np.inf
    x0 = np.linspace(-0.2, 0.7, 6)
    try:
        for it, ft in ((3, 1e-9), (20, 1e-9), (50, 1e-12)):
            a = _direct(fg, x0, lo, hi, it, ft, 1e-6)
            s = _scipy(fg, x0, lo, hi, it, ft, 1e-6)
            if not (np.array_equal(a.x, s.x) and a.nit == s.nit and a.nfev == s.nfev):
                return False
    except Exception:  # pragma: no cover  (another interface)
        return False
    return True


def direct_available() -> bool:
    if not _OK:
        _OK.append(_self_check())
    return _OK[0]


def minimize_lbfgsb(fun_and_grad, x0, lo, hi, maxiter: int = 15000, ftol: float = 2.2e-9,
                    gtol: float = 1e-5) -> LbfgsbResult:
    """Minimise `fun_and_grad(x) -> (f, g)` within the bounds lo <= x <= hi by
    L-BFGS-B (scipy's routine), as `scipy.optimize.minimize(method="L-BFGS-B",
    jac=True)` would with these options."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    if direct_available():
        return _direct(fun_and_grad, x0, lo, hi, maxiter, ftol, gtol)
    return _scipy(fun_and_grad, x0, lo, hi, maxiter, ftol, gtol)
