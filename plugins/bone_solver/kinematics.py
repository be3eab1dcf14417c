"""Forward kinematics, fingertip Jacobians, gravity torques and the keyframe objective.

Compiled with numba (the hot loops of the solver): one pose costs a few microseconds,
a batch of poses is a loop over them. Gradients are analytic: for a revolute axis `a`
through pivot `p`, a distal point `x` moves by `a × (x − p)` per radian, and the gravity
torque about an axis changes as derived in `load.py`'s docstring.

Conventions: joints in parent-before-child order; `offsets[j]` is joint j's zero-pose
offset from its parent (the shoulder's is its world position); joint j's world rotation
is R_parent · Π_k Rot(axis_k, theta_k) over its axes in order.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .small_linalg import lu_solve

from .anatomy import ArmModel

FRONT_ZONE_MM = 25.0
G_MM = 9.81e-3  # N per kg, times 1e-3 so torques from kg·mm come out in N·m


@njit(cache=True)
def _rot(ax, ang, out):
    c = np.cos(ang)
    s = np.sin(ang)
    t = 1.0 - c
    x, y, z = ax[0], ax[1], ax[2]
    out[0, 0] = t * x * x + c
    out[0, 1] = t * x * y - s * z
    out[0, 2] = t * x * z + s * y
    out[1, 0] = t * x * y + s * z
    out[1, 1] = t * y * y + c
    out[1, 2] = t * y * z - s * x
    out[2, 0] = t * x * z - s * y
    out[2, 1] = t * y * z + s * x
    out[2, 2] = t * z * z + c


@njit(cache=True)
def _mm(a, b, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=True, inline="always")
def _axis_step(cur, ax, ang) -> bool:
    """cur ← cur · Rot(ax, ang) in place when ax is ±x, ±y or ±z (all but the thumb's
    axes): the two columns the rotation mixes, with the products `_rot` and `_mm` would
    form, in their order, so the result is bit for bit theirs. False (cur untouched) for
    any other axis."""
    x, y, z = ax[0], ax[1], ax[2]
    # the axis column k, the two it mixes (i < j), and the sign of sin in column i's sum
    if y == 0.0 and z == 0.0 and (x == 1.0 or x == -1.0):
        k, i, j, sg = 0, 1, 2, x
    elif x == 0.0 and z == 0.0 and (y == 1.0 or y == -1.0):
        k, i, j, sg = 1, 0, 2, -y
    elif x == 0.0 and y == 0.0 and (z == 1.0 or z == -1.0):
        k, i, j, sg = 2, 0, 1, z
    else:
        return False
    c = np.cos(ang)
    s = np.sin(ang) * sg
    d = (1.0 - c) + c            # `_rot`'s t·a·a + c on the axis itself (1 within an ulp)
    for a in range(3):
        xi = cur[a, i]
        xj = cur[a, j]
        cur[a, k] = cur[a, k] * d
        cur[a, i] = xi * c + xj * s
        cur[a, j] = xi * (-s) + xj * c
    return True


@njit(cache=True)
def _fk(theta, parents, offsets, dof_start, dof_count, dof_axis, Rw, P, A, Loc, want_loc=True,
        j0=0):
    """Fill world rotations Rw (J,3,3), positions P (J,3), world axes A (T,3) and local
    rotations Loc (J,3,3) for one pose (Loc left alone unless `want_loc`); from joint j0
    on only (the joints before it, and their axes, already hold this pose's values)."""
    J = parents.shape[0]
    tmp = np.empty((3, 3))
    r = np.empty((3, 3))
    cur = np.empty((3, 3))
    for j in range(j0, J):
        p = parents[j]
        if p < 0:
            for a in range(3):
                P[j, a] = offsets[j, a]
                for b in range(3):
                    cur[a, b] = 1.0 if a == b else 0.0
        else:
            for a in range(3):
                P[j, a] = P[p, a] + Rw[p, a, 0] * offsets[j, 0] + Rw[p, a, 1] * offsets[j, 1] \
                    + Rw[p, a, 2] * offsets[j, 2]
                for b in range(3):
                    cur[a, b] = Rw[p, a, b]
        if want_loc:
            for a in range(3):
                for b in range(3):
                    Loc[j, a, b] = 1.0 if a == b else 0.0
        for k in range(dof_start[j], dof_start[j] + dof_count[j]):
            ax = dof_axis[k]
            for a in range(3):
                A[k, a] = cur[a, 0] * ax[0] + cur[a, 1] * ax[1] + cur[a, 2] * ax[2]
            if not want_loc and _axis_step(cur, ax, theta[k]):
                continue
            _rot(ax, theta[k], r)
            _mm(cur, r, tmp)
            cur[:, :] = tmp
            if want_loc:
                _mm(Loc[j], r, tmp)
                Loc[j, :, :] = tmp
        Rw[j, :, :] = cur


@njit(cache=True)
def _pose(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count, dof_axis):
    """World positions, rotations and joint axes for the parameters q (each joint angle
    is a scaled copy of one parameter); the fourth array (local rotations) is not filled:
    no caller of one pose needs it."""
    T = theta_src.shape[0]
    J = parents.shape[0]
    theta = np.empty(T)
    for k in range(T):
        theta[k] = q[theta_src[k]] * theta_scale[k]
    P = np.empty((J, 3))
    Rw = np.empty((J, 3, 3))
    Loc = np.empty((J, 3, 3))
    A = np.empty((T, 3))
    _fk(theta, parents, offsets, dof_start, dof_count, dof_axis, Rw, P, A, Loc, False)
    return P, Rw, A, Loc


@njit(cache=True)
def fk_batch_kernel(thetas, parents, offsets, dof_start, dof_count, dof_axis):
    n = thetas.shape[0]
    J = parents.shape[0]
    T = dof_axis.shape[0]
    P = np.empty((n, J, 3))
    Rw = np.empty((n, J, 3, 3))
    Loc = np.empty((n, J, 3, 3))
    A = np.empty((T, 3))
    for i in range(n):
        _fk(thetas[i], parents, offsets, dof_start, dof_count, dof_axis, Rw[i], P[i], A, Loc[i])
    return P, Rw, Loc


@njit(cache=True, nogil=True)
def fk_batch_kernel_nogil(thetas, parents, offsets, dof_start, dof_count, dof_axis):
    """`fk_batch_kernel` without the GIL, for long batches (the other hand's thread runs
    meanwhile; a short call would only make this one wait to get the GIL back)."""
    return fk_batch_kernel(thetas, parents, offsets, dof_start, dof_count, dof_axis)


@njit(cache=True, nogil=True)
def points_batch_kernel(thetas, parents, offsets, dof_start, dof_count, dof_axis):
    """Joint positions only (n, J, 3): `fk_batch_kernel`'s P without the two rotation
    arrays (most callers need the points, and a long batch of rotations is mostly memory
    traffic)."""
    n = thetas.shape[0]
    J = parents.shape[0]
    T = dof_axis.shape[0]
    out = np.empty((n, J, 3))
    Rw = np.empty((J, 3, 3))
    Loc = np.empty((J, 3, 3))
    A = np.empty((T, 3))
    for i in range(n):
        _fk(thetas[i], parents, offsets, dof_start, dof_count, dof_axis, Rw, out[i], A, Loc,
            False)
    return out


# batches at least this long run without the GIL
NOGIL_BATCH = 512


@njit(cache=True)
def tips_batch_kernel(thetas, parents, offsets, dof_start, dof_count, dof_axis, tips):
    """Fingertip positions only (n, 5, 3)."""
    n = thetas.shape[0]
    J = parents.shape[0]
    T = dof_axis.shape[0]
    out = np.empty((n, tips.shape[0], 3))
    P = np.empty((J, 3))
    Rw = np.empty((J, 3, 3))
    Loc = np.empty((J, 3, 3))
    A = np.empty((T, 3))
    for i in range(n):
        _fk(thetas[i], parents, offsets, dof_start, dof_count, dof_axis, Rw, P, A, Loc, False)
        for f in range(tips.shape[0]):
            out[i, f] = P[tips[f]]
    return out


@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def _moments(P, Rw, seg_mass, seg_com, parents, mu):
    """mu[j] = sum over the subtree of j of m_s (c_s − p_j), kg·mm."""
    J = parents.shape[0]
    S = np.zeros((J, 3))
    M = np.zeros(J)
    for j in range(J):
        m = seg_mass[j]
        for a in range(3):
            c = P[j, a] + Rw[j, a, 0] * seg_com[j, 0] + Rw[j, a, 1] * seg_com[j, 1] \
                + Rw[j, a, 2] * seg_com[j, 2]
            S[j, a] = m * c
        M[j] = m
    for j in range(J - 1, 0, -1):
        p = parents[j]
        if p >= 0:
            for a in range(3):
                S[p, a] += S[j, a]
            M[p] += M[j]
    for j in range(J):
        for a in range(3):
            mu[j, a] = S[j, a] - M[j] * P[j, a]


@njit(cache=True, nogil=True)
def gravity_batch_kernel(thetas, parents, offsets, dof_start, dof_count, dof_axis, dof_joint,
                         seg_mass, seg_com):
    """Gravity torque about every axis (n, T), N·m (positive = gravity turns the joint
    in its positive direction)."""
    n = thetas.shape[0]
    J = parents.shape[0]
    T = dof_axis.shape[0]
    out = np.empty((n, T))
    P = np.empty((J, 3))
    Rw = np.empty((J, 3, 3))
    Loc = np.empty((J, 3, 3))
    A = np.empty((T, 3))
    mu = np.empty((J, 3))
    c = np.empty(3)
    for i in range(n):
        _fk(thetas[i], parents, offsets, dof_start, dof_count, dof_axis, Rw, P, A, Loc, False)
        _moments(P, Rw, seg_mass, seg_com, parents, mu)
        for k in range(T):
            _cross(A[k], mu[dof_joint[k]], c)
            out[i, k] = -G_MM * c[2]
    return out


@njit(cache=True)
def surface_z(x, y, bx0, bx1, by0, btop, wx0, wtop, margin):
    """Top of the key surface under (x, y): a black key's top if (x, y) is over one
    (grown by `margin`), else the white key's; in the 25 mm in front of the keys the
    white top too (a fingertip there must not hang below the keys it will move over);
    far below elsewhere."""
    if y < -FRONT_ZONE_MM or y > 150.0:
        return -30.0
    if y < 0.0:
        w = int((x - wx0[0]) / 23.5)
        return wtop[0] if 0 <= w < wx0.shape[0] else -30.0
    for b in range(bx0.shape[0]):
        if bx0[b] - margin <= x <= bx1[b] + margin and y >= by0[b] - margin:
            return btop[b]
    # white keys are contiguous from wx0[0]
    w = int((x - wx0[0]) / 23.5)
    if w < 0 or w >= wx0.shape[0]:
        return -30.0
    return wtop[w]


@njit(cache=True, inline="always")
def _nonzero_columns(M, r0, out) -> int:
    """The columns of M with a nonzero entry in rows r0 and after, into out; their count."""
    n = 0
    for i in range(M.shape[1]):
        for r in range(r0, M.shape[0]):
            if M[r, i] != 0.0:
                out[n] = i
                n += 1
                break
    return n


@njit(cache=True)
def _ik_terms(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count, dof_axis,
              dof_joint, anc, tips, seg_mass, seg_com, strength,
              targets, w_tip, w_clear, clear_margin, bx0, bx1, by0, btop, wx0, wtop,
              q_prev, w_prev, relaxed, pscale, w_post, w_grav, want_h, w_seg=0.0,
              seg_margin=0.0):
    """Keyframe objective f, its gradient g and (if `want_h`) a Gauss-Newton Hessian H.

    f = Σ_f w_tip[f] |tip_f − target_f|²                       (contact, mm²)
      + Σ_f w_clear[f] max(0, surface(tip_f) + margin − z_f)²    (other fingers above the keys)
      + Σ_q w_prev[q] (q − q_prev)²                              (change from the previous keyframe)
      + w_post Σ_q ((q − relaxed) / scale)²                      (posture)
      + w_grav Σ_k (τ_k / strength_k)²                           (gravity torques)
      + w_seg Σ_f Σ_p max(0, surface(p) + seg_margin − z_p)²     (segments above the keys)

    The segment points p of every finger are its DIP joint (thumb: IP), the middle of its
    distal segment and its PIP joint (thumb: MCP), against the key tops at rest of *every*
    key, the finger's own included: a fingertip in its key with the DIP above the key top
    is a finger striking with its pad, not a claw whose DIP leads it into the key.
    """
    T = theta_src.shape[0]
    Q = q.shape[0]
    J = parents.shape[0]
    P, Rw, A, Loc = _pose(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count,
                          dof_axis)
    f = 0.0
    g = np.zeros(Q)
    H = np.zeros((Q, Q)) if want_h else np.zeros((1, 1))
    c = np.empty(3)
    r = np.empty(3)
    gvec = np.empty(3)
    Jq = np.zeros((3, Q))
    nz = np.empty(Q, dtype=np.int64)
    for fi in range(tips.shape[0]):
        tj = tips[fi]
        active = False
        wz = 0.0
        wxyz = 0.0
        for a in range(3):
            gvec[a] = 0.0
        if w_tip[fi] > 0.0:
            for a in range(3):
                e = P[tj, a] - targets[fi, a]
                f += w_tip[fi] * e * e
                gvec[a] += 2.0 * w_tip[fi] * e
            active = True
            wxyz = w_tip[fi]
        if w_clear[fi] > 0.0:
            s = surface_z(P[tj, 0], P[tj, 1], bx0, bx1, by0, btop, wx0, wtop, 1.0)
            h = s + clear_margin - P[tj, 2]
            if h > 0.0:
                f += w_clear[fi] * h * h
                gvec[2] += -2.0 * w_clear[fi] * h
                active = True
                wz = w_clear[fi]
        if active:
            Jq[:, :] = 0.0
            for k in range(T):
                jk = dof_joint[k]
                if anc[jk, tj]:
                    for a in range(3):
                        r[a] = P[tj, a] - P[jk, a]
                    _cross(A[k], r, c)
                    for a in range(3):
                        Jq[a, theta_src[k]] += c[a] * theta_scale[k]
            for i in range(Q):
                g[i] += gvec[0] * Jq[0, i] + gvec[1] * Jq[1, i] + gvec[2] * Jq[2, i]
            if want_h:
                # (a column of Jq that is all zero adds exactly 0: only the others)
                nnz = _nonzero_columns(Jq, 0, nz)
                for ii in range(nnz):
                    i = nz[ii]
                    for jj in range(nnz):
                        j = nz[jj]
                        H[i, j] += 2.0 * (wxyz * (Jq[0, i] * Jq[0, j] + Jq[1, i] * Jq[1, j])
                                          + (wxyz + wz) * Jq[2, i] * Jq[2, j])
    if w_seg > 0.0:
        pt = np.empty(3)
        for fi in range(1, tips.shape[0]):   # fingers 2-5 (the thumb strikes with its side)
            tj = tips[fi]
            dj = parents[tj]
            pj = parents[dj]
            for p in range(3):
                if p == 0:
                    ja, jb, wb = dj, dj, 0.0
                elif p == 1:
                    ja, jb, wb = dj, tj, 0.5
                else:
                    ja, jb, wb = pj, pj, 0.0
                for a in range(3):
                    pt[a] = (1.0 - wb) * P[ja, a] + wb * P[jb, a]
                s = surface_z(pt[0], pt[1], bx0, bx1, by0, btop, wx0, wtop, 1.0)
                h = s + seg_margin - pt[2]
                if s < -20.0 or h <= 0.0:
                    continue
                f += w_seg * h * h
                Jq[2, :] = 0.0
                for k in range(T):
                    jk = dof_joint[k]
                    for hh in range(2):
                        jj = ja if hh == 0 else jb
                        ww = 1.0 - wb if hh == 0 else wb
                        if ww == 0.0 or not anc[jk, jj]:
                            continue
                        a0 = A[k, 0]
                        a1 = A[k, 1]
                        Jq[2, theta_src[k]] += ww * theta_scale[k] * (
                            a0 * (P[jj, 1] - P[jk, 1]) - a1 * (P[jj, 0] - P[jk, 0]))
                for i in range(Q):
                    g[i] += -2.0 * w_seg * h * Jq[2, i]
                if want_h:
                    nnz = _nonzero_columns(Jq, 2, nz)
                    for ii in range(nnz):
                        i = nz[ii]
                        for jj in range(nnz):
                            j = nz[jj]
                            H[i, j] += 2.0 * w_seg * Jq[2, i] * Jq[2, j]
    # gravity torques and their gradient
    if w_grav > 0.0:
        mu = np.empty((J, 3))
        _moments(P, Rw, seg_mass, seg_com, parents, mu)
        tau = np.empty(T)
        for k in range(T):
            _cross(A[k], mu[dof_joint[k]], c)
            tau[k] = -G_MM * c[2]
            f += w_grav * (tau[k] / strength[k]) ** 2
        dtau = np.zeros(Q)
        for k in range(T):
            coef = 2.0 * w_grav * tau[k] / (strength[k] * strength[k])
            jk = dof_joint[k]
            dtau[:] = 0.0
            # only the z of a x (b x m) is needed: the x and y of b x m, written out as
            # `_cross` computes them (the same products, so the same numbers)
            ak0, ak1, ak2 = A[k, 0], A[k, 1], A[k, 2]
            m0, m1, m2 = mu[jk, 0], mu[jk, 1], mu[jk, 2]
            kx = ak1 * m2 - ak2 * m1          # (A[k] x mu[jk]) x, y
            ky = ak2 * m0 - ak0 * m2
            for l in range(T):
                il = dof_joint[l]
                if anc[il, jk]:
                    if il == jk and l > k:
                        i0 = A[l, 1] * m2 - A[l, 2] * m1
                        i1 = A[l, 2] * m0 - A[l, 0] * m2
                        cz = ak0 * i1 - ak1 * i0
                    else:
                        cz = A[l, 0] * ky - A[l, 1] * kx
                elif anc[jk, il]:
                    i0 = A[l, 1] * mu[il, 2] - A[l, 2] * mu[il, 1]
                    i1 = A[l, 2] * mu[il, 0] - A[l, 0] * mu[il, 2]
                    cz = ak0 * i1 - ak1 * i0
                else:
                    continue
                dtau[theta_src[l]] += -G_MM * cz * theta_scale[l]
            for i in range(Q):
                g[i] += coef * dtau[i]
            if want_h:
                wk = 2.0 * w_grav / (strength[k] * strength[k])
                for i in range(Q):
                    if dtau[i] != 0.0:
                        for j in range(Q):
                            if dtau[j] != 0.0:     # (a zero term would add nothing)
                                H[i, j] += wk * dtau[i] * dtau[j]
    for i in range(Q):
        d = q[i] - q_prev[i]
        f += w_prev[i] * d * d
        g[i] += 2.0 * w_prev[i] * d
        e = (q[i] - relaxed[i]) / pscale[i]
        f += w_post * e * e
        g[i] += 2.0 * w_post * e / pscale[i]
        if want_h:
            H[i, i] += 2.0 * w_prev[i] + 2.0 * w_post / (pscale[i] * pscale[i])
    return f, g, H


@njit(cache=True)
def ik_objective(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count, dof_axis,
                 dof_joint, anc, tips, seg_mass, seg_com, strength,
                 targets, w_tip, w_clear, clear_margin, bx0, bx1, by0, btop, wx0, wtop,
                 q_prev, w_prev, relaxed, pscale, w_post, w_grav, w_seg=0.0, seg_margin=0.0):
    """The keyframe objective and its gradient (see `_ik_terms`)."""
    f, g, _ = _ik_terms(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count,
                        dof_axis, dof_joint, anc, tips, seg_mass, seg_com, strength, targets,
                        w_tip, w_clear, clear_margin, bx0, bx1, by0, btop, wx0, wtop, q_prev,
                        w_prev, relaxed, pscale, w_post, w_grav, False, w_seg, seg_margin)
    return f, g


@njit(cache=True)
def _arch_terms(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count, dof_axis,
                dof_joint, anc, tips, w_f, arch, xlo, xhi, w_lat, want_h):
    """Σ_f w_f max(0, z_tip + arch − z_DIP)² plus w_lat Σ_f (how far the DIP and the
    distal middle of finger f lie outside [xlo_f, xhi_f], across its key)², its gradient
    and (if `want_h`) its Gauss-Newton Hessian: a finger on its key keeps its DIP `arch`
    mm above its fingertip (an arched finger) and over its own key. A flat or collapsed
    distal phalanx has the DIP as low as the tip, or lower: beside the tip over the key
    next to it, which the key's travel then takes the DIP into (and before the strike,
    into its own key ahead of the tip)."""
    Q = q.shape[0]
    T = theta_src.shape[0]
    P, Rw, A, Loc = _pose(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count,
                          dof_axis)
    f = 0.0
    g = np.zeros(Q)
    H = np.zeros((Q, Q)) if want_h else np.zeros((1, 1))
    jz = np.zeros(Q)
    for fi in range(tips.shape[0]):
        tj = tips[fi]
        dj = parents[tj]
        for p in range(3):
            # p 0: the arch (z_tip + arch − z_DIP); p 1, 2: the DIP and the distal middle
            # across the key (x beyond xhi / below xlo)
            if p == 0:
                if w_f[fi] <= 0.0:
                    continue
                h = P[tj, 2] + arch - P[dj, 2]
                w = w_f[fi]
            else:
                if w_lat <= 0.0 or xlo[fi] >= xhi[fi]:
                    continue
                x = P[dj, 0] if p == 1 else 0.5 * (P[dj, 0] + P[tj, 0])
                sgn = 1.0 if x > xhi[fi] else -1.0
                h = x - xhi[fi] if sgn > 0.0 else xlo[fi] - x
                w = w_lat
            if h <= 0.0:
                continue
            f += w * h * h
            jz[:] = 0.0
            for k in range(T):
                jk = dof_joint[k]
                dz = 0.0
                if p == 0:
                    # dh/dθ_k: the z-rate of the tip minus that of the DIP
                    if anc[jk, tj]:
                        dz += A[k, 0] * (P[tj, 1] - P[jk, 1]) - A[k, 1] * (P[tj, 0] - P[jk, 0])
                    if anc[jk, dj]:
                        dz -= A[k, 0] * (P[dj, 1] - P[jk, 1]) - A[k, 1] * (P[dj, 0] - P[jk, 0])
                else:
                    # the x-rate of the point (the DIP, or the mean of the DIP and the tip)
                    for hh in range(2):
                        jj = dj if hh == 0 else tj
                        ww = 1.0 if p == 1 else 0.5
                        if hh == 1 and p == 1:
                            continue
                        if anc[jk, jj]:
                            dz += sgn * ww * (A[k, 1] * (P[jj, 2] - P[jk, 2])
                                              - A[k, 2] * (P[jj, 1] - P[jk, 1]))
                jz[theta_src[k]] += dz * theta_scale[k]
            for i in range(Q):
                g[i] += 2.0 * w * h * jz[i]
            if want_h:
                for i in range(Q):
                    if jz[i] != 0.0:
                        for j in range(Q):
                            H[i, j] += 2.0 * w * jz[i] * jz[j]
    return f, g, H


@njit(cache=True)
def arch_objective(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count,
                   dof_axis, dof_joint, anc, tips, seg_mass, seg_com, strength, targets,
                   w_tip, w_clear, clear_margin, bx0, bx1, by0, btop, wx0, wtop, q_prev,
                   w_prev, relaxed, pscale, w_post, w_grav, w_seg, seg_margin, w_arch, arch,
                   xlo, xhi, w_lat):
    """The keyframe objective (`ik_objective`) plus the fingers' arch (`_arch_terms`)."""
    f, g = ik_objective(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count,
                        dof_axis, dof_joint, anc, tips, seg_mass, seg_com, strength, targets,
                        w_tip, w_clear, clear_margin, bx0, bx1, by0, btop, wx0, wtop, q_prev,
                        w_prev, relaxed, pscale, w_post, w_grav, w_seg, seg_margin)
    fa, ga, _ = _arch_terms(q, theta_src, theta_scale, parents, offsets, dof_start,
                            dof_count, dof_axis, dof_joint, anc, tips, w_arch, arch, xlo, xhi,
                            w_lat, False)
    return f + fa, g + ga


@njit(cache=True, nogil=True)
def ik_gauss_newton(q0, lo, hi, iters, theta_src, theta_scale, parents, offsets, dof_start,
                    dof_count, dof_axis, dof_joint, anc, tips, seg_mass, seg_com, strength,
                    targets, w_tip, w_clear, clear_margin, bx0, bx1, by0, btop, wx0, wtop,
                    q_prev, w_prev, relaxed, pscale, w_post, w_grav, w_seg, seg_margin, w_arch,
                    arch, xlo, xhi, w_lat):
    """Damped, bound-projected Gauss-Newton on the keyframe objective (with the fingers'
    arch, `_arch_terms`, where its weights are not 0): a fast warm start that the
    bounded L-BFGS then polishes (few iterations instead of hundreds)."""
    use_arch = w_lat > 0.0 and np.any(xhi > xlo) or np.any(w_arch > 0.0)
    Q = q0.shape[0]
    q = q0.copy()
    for i in range(Q):
        q[i] = min(max(q[i], lo[i]), hi[i])
    f, g, H = _ik_terms(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count,
                        dof_axis, dof_joint, anc, tips, seg_mass, seg_com, strength, targets,
                        w_tip, w_clear, clear_margin, bx0, bx1, by0, btop, wx0, wtop, q_prev,
                        w_prev, relaxed, pscale, w_post, w_grav, True, w_seg, seg_margin)
    if use_arch:
        fa, ga, Ha = _arch_terms(q, theta_src, theta_scale, parents, offsets, dof_start,
                                 dof_count, dof_axis, dof_joint, anc, tips, w_arch, arch, xlo,
                                 xhi, w_lat, True)
        f, g, H = f + fa, g + ga, H + Ha
    lam = 1e-3
    for it in range(iters):
        Hd = H.copy()
        for i in range(Q):
            Hd[i, i] += lam * (H[i, i] + 1e-6)
        step = lu_solve(Hd, -g)      # (not LAPACK: the same bits on every CPU)
        qn = q + step
        for i in range(Q):
            qn[i] = min(max(qn[i], lo[i]), hi[i])
        fn, gn, Hn = _ik_terms(qn, theta_src, theta_scale, parents, offsets, dof_start,
                               dof_count, dof_axis, dof_joint, anc, tips, seg_mass, seg_com,
                               strength, targets, w_tip, w_clear, clear_margin, bx0, bx1, by0,
                               btop, wx0, wtop, q_prev, w_prev, relaxed, pscale, w_post,
                               w_grav, True, w_seg, seg_margin)
        if use_arch:
            fa, ga, Ha = _arch_terms(qn, theta_src, theta_scale, parents, offsets, dof_start,
                                     dof_count, dof_axis, dof_joint, anc, tips, w_arch, arch,
                                     xlo, xhi, w_lat, True)
            fn, gn, Hn = fn + fa, gn + ga, Hn + Ha
        if fn < f:
            small = f - fn < 1e-7 * (1.0 + f)
            q, f, g, H = qn, fn, gn, Hn
            lam = max(lam * 0.3, 1e-7)
            if small:
                break
        else:
            lam *= 10.0
            if lam > 1e6:
                break
    return q, f


@njit(cache=True)
def tip_jacobian_kernel(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count,
                        dof_axis, dof_joint, anc, tips):
    """Fingertip positions (5, 3) and Jacobians (5, 3, Q) with respect to q."""
    T = theta_src.shape[0]
    Q = q.shape[0]
    J = parents.shape[0]
    P, Rw, A, Loc = _pose(q, theta_src, theta_scale, parents, offsets, dof_start, dof_count,
                          dof_axis)
    Jac = np.zeros((tips.shape[0], 3, Q))
    pos = np.empty((tips.shape[0], 3))
    c = np.empty(3)
    r = np.empty(3)
    for fi in range(tips.shape[0]):
        tj = tips[fi]
        pos[fi] = P[tj]
        for k in range(T):
            jk = dof_joint[k]
            if anc[jk, tj]:
                for a in range(3):
                    r[a] = P[tj, a] - P[jk, a]
                _cross(A[k], r, c)
                for a in range(3):
                    Jac[fi, a, theta_src[k]] += c[a] * theta_scale[k]
    return pos, Jac


class Kinematics:
    """Python face of the compiled kernels for one `ArmModel`."""

    def __init__(self, arm: ArmModel) -> None:
        self.arm = arm
        self._geom = (np.ascontiguousarray(arm.parents, dtype=np.int64),
                      np.ascontiguousarray(arm.offsets, dtype=float),
                      np.ascontiguousarray(arm.dof_start, dtype=np.int64),
                      np.ascontiguousarray(arm.dof_count, dtype=np.int64),
                      np.ascontiguousarray(arm.dof_axis, dtype=float))
        self.theta_src = np.ascontiguousarray(arm.theta_src, dtype=np.int64)
        self.theta_scale = np.ascontiguousarray(arm.theta_scale, dtype=float)
        self.dof_joint = np.ascontiguousarray(arm.dof_joint, dtype=np.int64)
        self.anc = np.ascontiguousarray(arm.anc)
        self.tips = np.ascontiguousarray(arm.tips, dtype=np.int64)
        self.seg_mass = np.ascontiguousarray(arm.seg_mass, dtype=float)
        self.seg_com = np.ascontiguousarray(arm.seg_com, dtype=float)
        self.strength = np.ascontiguousarray(arm.strength, dtype=float)

    def thetas(self, q: np.ndarray) -> np.ndarray:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        return np.ascontiguousarray(q[:, self.theta_src] * self.theta_scale)

    def fk(self, q: np.ndarray):
        """Positions (n, J, 3), world rotations (n, J, 3, 3), local rotations (n, J, 3, 3)."""
        th = self.thetas(q)
        kernel = fk_batch_kernel_nogil if len(th) >= NOGIL_BATCH else fk_batch_kernel
        return kernel(th, *self._geom)

    def points(self, q: np.ndarray) -> np.ndarray:
        """Joint positions (n, J, 3), the same as `fk(q)[0]`."""
        return points_batch_kernel(self.thetas(q), *self._geom)

    def tips_of(self, q: np.ndarray) -> np.ndarray:
        """Fingertips (n, 5, 3), thumb..little."""
        return tips_batch_kernel(self.thetas(q), *self._geom, self.tips)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return gravity_batch_kernel(self.thetas(q), *self._geom, self.dof_joint, self.seg_mass,
                                    self.seg_com)

    def tip_jacobian(self, q: np.ndarray):
        return tip_jacobian_kernel(np.ascontiguousarray(q, dtype=float), self.theta_src,
                                   self.theta_scale, *self._geom, self.dof_joint, self.anc,
                                   self.tips)

    def objective_args(self):
        return (self.theta_src, self.theta_scale, *self._geom, self.dof_joint, self.anc,
                self.tips, self.seg_mass, self.seg_com, self.strength)
