"""The keyframe polish: a bounded limited-memory BFGS in compiled loops.

The keyframes were polished by scipy's L-BFGS-B, whose linear algebra runs on OpenBLAS:
its kernels differ by CPU (fused multiply-adds or not, summation orders), and with a
capped iteration count (a polish, not a full solve) those last bits moved each keyframe by
up to 1e-4 rad — carried through the warm starts into the next keyframes, where a restart
or a chord search then decided otherwise (another motion on another CPU). This is the
same method (a quasi-Newton step from the last `m` steps' curvature, joint ranges as
bounds) written as plain loops: one result on every machine.

Projected L-BFGS: the coordinates at a bound whose gradient pushes outward are held; the
two-loop recursion gives the step on the others; a weak-Wolfe line search (bisection and
extrapolation) along the projected path. Stops at `maxiter`, when the projected gradient is below `gtol`, or when
a step lowers f by less than `ftol` relative (scipy's `factr` test).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .kinematics import arch_objective, ik_objective

LBFGS_MEMORY = 10          # curvature pairs kept (scipy's default `maxcor`)
ARMIJO_C = 1e-4            # sufficient decrease of the line search
WOLFE_C = 0.9              # ... and the slope flattened to this fraction (weak Wolfe)
LINE_STEPS = 20            # line-search trials before the step is given up (scipy's maxls)
MAX_STEP = 1e3             # the line search extrapolates at most to this multiple of the step


class PolishResult(NamedTuple):
    x: np.ndarray
    fun: float
    nit: int
    nfev: int


@njit(cache=True, nogil=True, inline="always")
def _objective(q, use_arch, args, arch_args):
    if use_arch:
        return arch_objective(q, *args, *arch_args)
    return ik_objective(q, *args)


@njit(cache=True, nogil=True)
def keyframe_lbfgs(x0, lo, hi, maxiter, ftol, gtol, use_arch, args, arch_args):
    """Minimise the keyframe objective (`ik_objective(q, *args)`, or with `use_arch`
    `arch_objective(q, *args, *arch_args)`) over lo <= q <= hi from x0.
    Returns (q, f, iterations, evaluations)."""
    n = x0.shape[0]
    m = LBFGS_MEMORY
    x = np.empty(n)
    for i in range(n):
        x[i] = min(max(x0[i], lo[i]), hi[i])
    f, g = _objective(x, use_arch, args, arch_args)
    nfev = 1
    S = np.zeros((m, n))
    Y = np.zeros((m, n))
    rho = np.zeros(m)
    alph = np.zeros(m)
    free = np.ones(n)
    d = np.zeros(n)
    xn = np.zeros(n)
    xt = np.zeros(n)
    stored = 0
    head = 0                       # the slot the next pair goes to
    nit = 0
    for _ in range(maxiter):
        pg = 0.0
        for i in range(n):
            p = min(max(x[i] - g[i], lo[i]), hi[i]) - x[i]
            pg = max(pg, abs(p))
            free[i] = 0.0 if ((x[i] <= lo[i] and g[i] > 0.0) or (x[i] >= hi[i] and g[i] < 0.0)) \
                else 1.0
        if pg <= gtol:
            break
        # two-loop recursion on the free coordinates
        for i in range(n):
            d[i] = -g[i] * free[i]
        for k in range(stored):
            j = (head - 1 - k) % m
            a = 0.0
            for i in range(n):
                a += S[j, i] * free[i] * d[i]
            a *= rho[j]
            alph[j] = a
            for i in range(n):
                d[i] -= a * Y[j, i] * free[i]
        if stored > 0:
            j = (head - 1) % m
            sy = 0.0
            yy = 0.0
            for i in range(n):
                sy += S[j, i] * Y[j, i]
                yy += Y[j, i] * Y[j, i]
            gamma = sy / yy
        else:
            gn = 0.0
            for i in range(n):
                gn += d[i] * d[i]
            gamma = 1.0 / max(np.sqrt(gn), 1.0)
        for i in range(n):
            d[i] *= gamma
        for k in range(stored - 1, -1, -1):
            j = (head - 1 - k) % m
            b = 0.0
            for i in range(n):
                b += Y[j, i] * free[i] * d[i]
            b *= rho[j]
            for i in range(n):
                d[i] += S[j, i] * free[i] * (alph[j] - b)
        gd = 0.0
        for i in range(n):
            gd += g[i] * d[i]
        if gd >= 0.0:              # not a descent direction: the memory is dropped
            stored = 0
            gn = 0.0
            for i in range(n):
                d[i] = -g[i] * free[i]
                gn += d[i] * d[i]
            gd = -gn
            gamma = 1.0 / max(np.sqrt(gn), 1.0)
            for i in range(n):
                d[i] *= gamma
            gd *= gamma
            if gd >= 0.0:
                break
        # weak Wolfe line search along the projected path (bisection/extrapolation): the
        # step lowers f enough and leaves the slope flatter, so the curvature pair is
        # positive (a plain backtracking accepted steps too short to learn from)
        step = 1.0
        s_lo = 0.0
        s_hi = np.inf
        ok = False
        fn = f
        gnew = g
        for _ls in range(LINE_STEPS):
            dec = 0.0
            for i in range(n):
                xt[i] = min(max(x[i] + step * d[i], lo[i]), hi[i])
                dec += g[i] * (xt[i] - x[i])
            ft, gt = _objective(xt, use_arch, args, arch_args)
            nfev += 1
            if not (ft <= f + ARMIJO_C * dec and dec < 0.0):
                s_hi = step
            else:
                if not ok or ft < fn:          # the best acceptable point so far
                    ok = True
                    fn = ft
                    gnew = gt
                    for i in range(n):
                        xn[i] = xt[i]
                slope = 0.0           # (along the path: the coordinates not clipped)
                for i in range(n):
                    if lo[i] < xt[i] < hi[i]:
                        slope += gt[i] * d[i]
                if slope >= WOLFE_C * gd:
                    break
                s_lo = step
            if s_hi < np.inf:
                step = 0.5 * (s_lo + s_hi)
            else:
                step = 2.0 * step
                if step > MAX_STEP:
                    break
        if not ok:
            break
        sy = 0.0
        yy = 0.0
        for i in range(n):
            S[head, i] = xn[i] - x[i]
            Y[head, i] = gnew[i] - g[i]
            sy += S[head, i] * Y[head, i]
            yy += Y[head, i] * Y[head, i]
        if sy > 1e-10 * yy and sy > 0.0:
            rho[head] = 1.0 / sy
            head = (head + 1) % m
            stored = min(stored + 1, m)
        f_old = f
        for i in range(n):
            x[i] = xn[i]
        f = fn
        g = gnew
        nit += 1
        if f_old - f <= ftol * max(abs(f_old), abs(f), 1.0):
            break
    return x, f, nit, nfev
