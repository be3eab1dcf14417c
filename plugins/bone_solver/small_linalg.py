"""Small linear solves in plain compiled loops, the same bits on every CPU.

LAPACK's solves (`np.linalg.solve`, scipy's `solveh_banded`, numba's `np.linalg.solve`)
run on OpenBLAS, which picks its kernels by CPU: with or without FMA, other summation
orders. Their last bits then differ from one machine to the next, and a solver that
chains many solves (a keyframe warm-starts the next; the smoother's output feeds the
repair's decisions) carries those bits into its motion. The systems here are small (a
keyframe's 23 joints, a finger's 4, a banded smoother), so loops cost nothing and give
one result everywhere (numba compiles them without fastmath: no reordering, no fused
multiply-adds).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def lu_solve(A, b):
    """x with A x = b (A square, b a vector): Gaussian elimination with partial pivoting
    (ties in the pivot search: the lower row)."""
    n = A.shape[0]
    M = A.copy()
    x = b.copy()
    for k in range(n):
        p = k
        big = abs(M[k, k])
        for i in range(k + 1, n):
            if abs(M[i, k]) > big:
                big = abs(M[i, k])
                p = i
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            x[k], x[p] = x[p], x[k]
        piv = M[k, k]
        if piv == 0.0:
            piv = 1e-300
        for i in range(k + 1, n):
            m = M[i, k] / piv
            if m != 0.0:
                for j in range(k + 1, n):
                    M[i, j] -= m * M[k, j]
                x[i] -= m * x[k]
    for k in range(n - 1, -1, -1):
        s = x[k]
        for j in range(k + 1, n):
            s -= M[k, j] * x[j]
        piv = M[k, k]
        x[k] = s / (piv if piv != 0.0 else 1e-300)
    return x


@njit(cache=True, nogil=True)
def damped_pinv_stack(J, lam):
    """Per sample i, (J_iᵀ J_i + diag(lam))⁻¹ J_iᵀ (J: (n, r, c)) by Cholesky of the
    c×c SPD matrix: (n, c, r)."""
    n, r, c = J.shape
    out = np.zeros((n, c, r))
    A = np.zeros((c, c))
    for s in range(n):
        for a in range(c):
            for b in range(a + 1):
                v = 0.0
                for k in range(r):
                    v += J[s, k, a] * J[s, k, b]
                A[a, b] = v
        for a in range(c):
            A[a, a] += lam[a]
        # Cholesky, lower, in place
        for j in range(c):
            d = A[j, j]
            for k in range(j):
                d -= A[j, k] * A[j, k]
            d = np.sqrt(max(d, 1e-300))
            A[j, j] = d
            for i in range(j + 1, c):
                v = A[i, j]
                for k in range(j):
                    v -= A[i, k] * A[j, k]
                A[i, j] = v / d
        for col in range(r):
            y = np.zeros(c)
            for i in range(c):
                v = J[s, col, i]
                for k in range(i):
                    v -= A[i, k] * y[k]
                y[i] = v / A[i, i]
            for i in range(c - 1, -1, -1):
                v = y[i]
                for k in range(i + 1, c):
                    v -= A[k, i] * out[s, k, col]
                out[s, i, col] = v / A[i, i]
    return out


@njit(cache=True, nogil=True)
def banded_spd_solve(ab, y):
    """Solve the symmetric positive definite banded system in LAPACK's upper form `ab`
    ((u+1, n): ab[u + i - j, j] = A[i, j] for i <= j) for every column of y (n, m)."""
    u1, n = ab.shape
    u = u1 - 1
    # Cholesky A = UᵀU, U upper banded, the element (i, j) stored at U[u + i - j, j] (as in `ab`)
    U = np.zeros((u1, n))
    for j in range(n):
        for i in range(max(0, j - u), j + 1):
            v = ab[u + i - j, j]
            for k in range(max(0, j - u), i):
                if i - k <= u:
                    v -= U[u + k - i, i] * U[u + k - j, j]
            if i == j:
                U[u, j] = np.sqrt(max(v, 1e-300))
            else:
                U[u + i - j, j] = v / U[u, i]
    n_, m = y.shape
    x = np.zeros((n, m))
    for c in range(m):
        z = np.zeros(n)
        for j in range(n):            # Uᵀ z = y
            v = y[j, c]
            for k in range(max(0, j - u), j):
                v -= U[u + k - j, j] * z[k]
            z[j] = v / U[u, j]
        for j in range(n - 1, -1, -1):    # U x = z
            v = z[j]
            for k in range(j + 1, min(n, j + u + 1)):
                v -= U[u + j - k, k] * x[k, c]
            x[j, c] = v / U[u, j]
    return x


@njit(cache=True, nogil=True)
def dot(a, b):
    """Σ a_i b_i in index order."""
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@njit(cache=True, nogil=True)
def remove_rows_motion(Js, v, eps):
    """v − Jsᵀ (Js Jsᵀ + eps I)⁻¹ Js v: v without what moves the rows of Js (the joint
    velocity v with the striking fingertips' velocities taken out)."""
    r, c = Js.shape
    A = np.zeros((r, r))
    rhs = np.zeros(r)
    for i in range(r):
        for j in range(r):
            s = 0.0
            for k in range(c):
                s += Js[i, k] * Js[j, k]
            A[i, j] = s + (eps if i == j else 0.0)
        s = 0.0
        for k in range(c):
            s += Js[i, k] * v[k]
        rhs[i] = s
    lam = lu_solve(A, rhs)
    out = v.copy()
    for k in range(c):
        s = 0.0
        for i in range(r):
            s += Js[i, k] * lam[i]
        out[k] -= s
    return out


@njit(cache=True, nogil=True)
def matvec(A, x):
    """A x in index order."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(A.shape[1]):
            s += A[i, j] * x[j]
        out[i] = s
    return out


def norm(v) -> float:
    """The Euclidean length of a short vector, summed in index order (np.linalg.norm goes
    through BLAS's dot)."""
    return float(np.sqrt(sum(float(x) * float(x) for x in np.ravel(v))))
