"""numba kernels of the core: the Newmark step with Newton iterations on the contact DOFs.

Two forms of the same recurrence (:mod:`rotor_twin.core.solver` builds their matrices):
``modal_segment`` advances the linear part in the eigenbasis of the Newmark propagator (constant
speed, the default), ``newmark_segment`` with a dense matrix product (speed ramps; reference).
Tested against a plain numpy Newmark and against each other in ``test/test_solver.py``.

The step-angle update, the contact Newton and the output accumulation are written out in both
kernels on purpose: moved into shared njit helpers (inlined or not, with or without the
kernel's fastmath flags) they measured 50-70 % slower per step (0.31 -> 0.47-0.52 us for the
reduced model). Change them in both places.
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import REDUCE, njit

# error codes returned by newmark_segment
OK, NON_FINITE, PENETRATION, NEWTON = 0, 1, 2, 3


@njit(inline="always")
def hertz_bearing(rx, ry, cc, sc, cos_a, sin_a, kb, r0, loads, out):
    """Force of one bearing on the shaft and its Jacobian, ball loads in ``loads``.

    rx, ry: journal minus outer race (m); cc, sc: cosine and sine of the cage angle; cos_a,
    sin_a: ball offsets. out[0:2] = (Fx, Fy) in N, out[2:5] = dFx/drx, dFx/dry (= dFy/drx),
    dFy/dry in N/m. Returns the largest ball deformation (m, may be negative).
    """
    fx = 0.0
    fy = 0.0
    jxx = 0.0
    jxy = 0.0
    jyy = 0.0
    dmax = -1e300
    for j in range(cos_a.shape[0]):
        c = cc * cos_a[j] - sc * sin_a[j]
        s = sc * cos_a[j] + cc * sin_a[j]
        d = rx * c + ry * s - r0
        if d > dmax:
            dmax = d
        if d > 0.0:
            sq = math.sqrt(d)
            q = kb * d * sq
            loads[j] = q
            fx -= q * c
            fy -= q * s
            dq = 1.5 * kb * sq
            jxx -= dq * c * c
            jxy -= dq * c * s
            jyy -= dq * s * s
        else:
            loads[j] = 0.0
    out[0] = fx
    out[1] = fy
    out[2] = jxx
    out[3] = jxy
    out[4] = jyy
    return dmax


@njit
def _small_rotation(a):
    """(cos a, sin a) by their Taylor series, for |a| < 1e-2 rad (error below 1e-18)."""
    a2 = a * a
    c = 1.0 - a2 / 2.0 * (1.0 - a2 / 12.0 * (1.0 - a2 / 30.0))
    s = a * (1.0 - a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0)))
    return c, s


@njit(inline="always")
def solve_small(A, b, x):
    """Solve A x = b in place for a small dense system (Gaussian elimination, partial pivoting).

    A and b are overwritten. Returns False if A is singular.
    """
    n = b.shape[0]
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        if big == 0.0:
            return False
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            b[k], b[p] = b[p], b[k]
        for i in range(k + 1, n):
            f = A[i, k] / A[k, k]
            for j in range(k, n):
                A[i, j] -= f * A[k, j]
            b[i] -= f * b[k]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= A[i, j] * x[j]
        x[i] = s / A[i, i]
    return True



@njit(inline="always")
def invert_small(A, Ainv):
    """Ainv = A^-1 for a small dense matrix (Gauss-Jordan, partial pivoting); A is overwritten."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            Ainv[i, j] = 1.0 if i == j else 0.0
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        if big == 0.0:
            return False
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
                Ainv[k, j], Ainv[p, j] = Ainv[p, j], Ainv[k, j]
        d = 1.0 / A[k, k]
        for j in range(n):
            A[k, j] *= d
            Ainv[k, j] *= d
        for i in range(n):
            if i != k:
                f = A[i, k]
                if f != 0.0:
                    for j in range(n):
                        A[i, j] -= f * A[k, j]
                        Ainv[i, j] -= f * Ainv[k, j]
    return True

@njit
def newmark_segment(n_steps, z, e, A, s_g, s_ux, s_uy, Bg, gcols, W, H, ishaft, isc, dt, time_par, bear_par,
                    cos_a, sin_a, r_hist, newton_par, acc, acc_count, stage1, out, point_every,
                    step0, points, stats, loads_now):
    """Advance the Newmark average-acceleration scheme ``n_steps`` steps.

    Parameters
    ----------
    z : (3n,) state [q, v, a] in solver coordinates (m, m/s, m/s^2; rad for rotations), in/out.
    e : (n,) S^-1 times all forces at the current step (gravity, unbalance, contacts), in/out.
    A : (n, 2n) increment map on [q, v], S^-1 [-2 K, 4/dt M], the acceleration is eliminated
        with the equation of motion at the current step, ``M a = F - C v - K q``.
    s_g, s_ux, s_uy : (n,) S^-1 times the gravity load and the unit unbalance directions.
    Bg, gcols : (n, m) columns ``gcols`` of -S^-1 G (the coordinates G acts on), scaled by the
        spin-speed deviation from the factored speed; Bg is stored column-major.
    W : (n, 4) S^-1 P', H : (4, 4) P W, P maps coordinates to journal-minus-race displacements.
    ishaft, isc : (4,) int, coordinates of bearing x, y (bearing 1, bearing 2) and of the SC
        masses (-1: outer race fixed).
    time_par : (6,) [phi, W0, alpha, W_ref, m e, unbalance phase]; phi (rad) is updated in place
        (speed W0 + alpha t in the segment, rad/s and rad/s^2; W0 is updated to the last step).
    bear_par : (4,) [kb (N/m^1.5), r0 (m), cage ratio, max penetration (m)].
    r_hist : (3, 4) last three contact displacements (quadratic predictor), in/out.
    newton_par : (2,) [tolerance (m), max iterations].
    acc : (nch,) running stage-1 sum of output channels; acc_count (1,) int64, in/out.
    out : (rows, nch) stage-1 samples written here; points : (rows, 4) point samples
        [phi, W, loaded balls 1, loaded balls 2] every ``point_every`` steps.
    step0 : global index of the current step (the state in z).
    stats : (4,) in/out [Newton iterations summed, max per step, max ball deformation (m), steps].
    loads_now : (2 N,) scratch for the ball loads.

    Returns
    -------
    (n_out, n_points, code, step, where): samples written, error code (kernels.OK, NON_FINITE,
    PENETRATION, NEWTON), the global step of the error and the bearing (0/1) or -1.
    """
    n = s_g.shape[0]
    nb = cos_a.shape[0]
    nch = acc.shape[0]
    half = stage1 // 2
    c4 = 4.0 / (dt * dt)
    c3 = 4.0 / dt
    c2 = 2.0 / dt
    kb = bear_par[0]
    r0 = bear_par[1]
    ratio = bear_par[2]
    max_pen = bear_par[3]
    tol = newton_par[0]
    max_it = int(newton_par[1])
    phi = time_par[0]
    w0 = time_par[1]
    alpha = time_par[2]
    w_ref = time_par[3]
    me = time_par[4]
    uphase = time_par[5]
    has_sc = isc[0] >= 0

    ca = math.cos(phi + uphase)
    sa = math.sin(phi + uphase)
    cc = math.cos(ratio * phi)
    sc = math.sin(ratio * phi)
    countdown_pt = point_every - (step0 % point_every)
    countdown_s1 = stage1 - ((step0 - half) % stage1)
    acc_l = acc.copy()      # local copies: no aliasing with z, the loops vectorise
    dlin = np.empty(n)
    r_lin = np.empty(4)
    r = np.empty(4)
    F = np.empty(4)
    bout = np.empty(5)
    Jr = np.empty((4, 4))
    R = np.empty(4)
    dr = np.empty(4)
    Jf = np.zeros((4, 4))
    n_out = 0
    n_pts = 0
    w_prev = w0
    w_prev_step = w0
    loaded = np.zeros(2)
    dmax_b = np.zeros(2)
    for k in range(n_steps):
        s = step0 + k + 1
        w1 = w0 + alpha * (k + 1) * dt
        dphi = 0.5 * dt * (w_prev + w1)
        phi = phi + dphi
        w_prev = w1
        # cosines and sines by rotation through the (small) step angle; exact re-sync at every
        # point sample bounds the drift (|dphi| < 1e-2 rad: the 7th-order series is exact to 1e-18)
        countdown_pt -= 1
        if countdown_pt == 0:
            ca = math.cos(phi + uphase)
            sa = math.sin(phi + uphase)
            cc = math.cos(ratio * phi)
            sc = math.sin(ratio * phi)
        else:
            c1, s1 = _small_rotation(dphi)
            ca, sa = ca * c1 - sa * s1, sa * c1 + ca * s1
            c1, s1 = _small_rotation(ratio * dphi)
            cc, sc = cc * c1 - sc * s1, sc * c1 + cc * s1
        fx = me * (w1 * w1 * ca - alpha * sa)
        fy = me * (w1 * w1 * sa + alpha * ca)
        # linear part of the increment
        np.dot(A, z[:2 * n], dlin)
        for i in range(n):
            e_i = s_g[i] + fx * s_ux[i] + fy * s_uy[i]
            dlin[i] += e_i + e[i]
            e[i] = e_i        # completed with the contact forces below
        # spin-speed deviation from the factored speed at both ends of the step (v lagged)
        dw = (w1 - w_ref) + (w_prev_step - w_ref)
        w_prev_step = w1
        if dw != 0.0:
            for jj in range(gcols.shape[0]):
                vj = dw * z[n + gcols[jj]]
                for i in range(n):
                    dlin[i] += Bg[i, jj] * vj
        for i in range(4):
            r_lin[i] = z[ishaft[i]] + dlin[ishaft[i]]
            if has_sc:
                r_lin[i] -= z[isc[i]] + dlin[isc[i]]
            r[i] = 3.0 * r_hist[0, i] - 3.0 * r_hist[1, i] + r_hist[2, i]
        # Newton on the 4 journal-minus-race displacements
        it = 0
        converged = False
        while it < max_it:
            it += 1
            for b in range(2):
                dmax_b[b] = hertz_bearing(r[2 * b], r[2 * b + 1], cc, sc, cos_a, sin_a, kb, r0,
                                          loads_now[b * nb:(b + 1) * nb], bout)
                F[2 * b] = bout[0]
                F[2 * b + 1] = bout[1]
                Jf[2 * b, 2 * b] = bout[2]
                Jf[2 * b, 2 * b + 1] = bout[3]
                Jf[2 * b + 1, 2 * b] = bout[3]
                Jf[2 * b + 1, 2 * b + 1] = bout[4]
            for i in range(4):
                acc_i = r[i] - r_lin[i]
                for j in range(4):
                    acc_i -= H[i, j] * F[j]
                    jj = 0.0
                    for m in range(4):
                        jj += H[i, m] * Jf[m, j]
                    Jr[i, j] = (1.0 if i == j else 0.0) - jj
                R[i] = acc_i
            if not solve_small(Jr, R, dr):
                break
            step_max = 0.0
            for i in range(4):
                r[i] -= dr[i]
                if abs(dr[i]) > step_max:
                    step_max = abs(dr[i])
            if step_max < tol or not math.isfinite(step_max):
                converged = math.isfinite(step_max)
                break
        # forces at the converged displacements, from the last evaluation and its Jacobian (the
        # last correction is below the tolerance); ball loads are those of the last evaluation
        for i in range(4):
            F[i] -= Jf[i, 0] * dr[0] + Jf[i, 1] * dr[1] + Jf[i, 2] * dr[2] + Jf[i, 3] * dr[3]
        dmax = -1e300
        for b in range(2):
            cnt = 0.0
            for j in range(nb):
                if loads_now[b * nb + j] > 0.0:
                    cnt += 1.0
            loaded[b] = cnt
            d = dmax_b[b]
            if d > dmax:
                dmax = d
            if d > max_pen or not math.isfinite(d):
                time_par[0] = phi
                acc[:] = acc_l
                return n_out, n_pts, PENETRATION if math.isfinite(d) else NON_FINITE, s, b
        if not converged:
            time_par[0] = phi
            acc[:] = acc_l
            return n_out, n_pts, NEWTON, s, -1
        stats[0] += it
        if it > stats[1]:
            stats[1] = it
        if dmax > stats[2]:
            stats[2] = dmax
        stats[3] += 1
        # full increment and Newmark update
        total = 0.0
        for i in range(n):
            wf = W[i, 0] * F[0] + W[i, 1] * F[1] + W[i, 2] * F[2] + W[i, 3] * F[3]
            e[i] += wf
            d = dlin[i] + wf
            q0 = z[i]
            v0 = z[n + i]
            a0 = z[2 * n + i]
            z[i] = q0 + d
            z[2 * n + i] = c4 * d - c3 * v0 - a0
            z[n + i] = c2 * d - v0
            total += d
        if not math.isfinite(total):
            time_par[0] = phi
            acc[:] = acc_l
            return n_out, n_pts, NON_FINITE, s, -1
        for i in range(4):
            r_hist[2, i] = r_hist[1, i]
            r_hist[1, i] = r_hist[0, i]
            r_hist[0, i] = r[i]
        # outputs: stage-1 boxcar over steps centred on multiples of stage1, point samples
        for i in range(3 * n):
            acc_l[i] += z[i]
        for j in range(2 * nb):
            acc_l[3 * n + j] += loads_now[j]
        for j in range(4):
            acc_l[3 * n + 2 * nb + j] += F[j]
        acc_count[0] += 1
        countdown_s1 -= 1
        if countdown_s1 == 0:
            countdown_s1 = stage1
            inv = 1.0 / acc_count[0]
            for i in range(nch):
                out[n_out, i] = acc_l[i] * inv
                acc_l[i] = 0.0
            acc_count[0] = 0
            n_out += 1
        if countdown_pt == 0:
            countdown_pt = point_every
            points[n_pts, 0] = phi
            points[n_pts, 1] = w1
            points[n_pts, 2] = loaded[0]
            points[n_pts, 3] = loaded[1]
            n_pts += 1
    time_par[0] = phi
    time_par[1] = w_prev
    acc[:] = acc_l
    return n_out, n_pts, OK, step0 + n_steps, -1


@njit
def fir_decimate(buf, h, base, step, nk, out):
    """out[k, :] = sum_i h[i] buf[base + step k + i, :] for k < nk (polyphase FIR decimation)."""
    nch = buf.shape[1]
    for k in range(nk):
        for c in range(nch):
            out[k, c] = 0.0
        r0 = base + step * k
        for i in range(h.shape[0]):
            hi = h[i]
            row = r0 + i
            for c in range(nch):
                out[k, c] += hi * buf[row, c]


@njit(fastmath=REDUCE)
def modal_segment(n_steps, xr, xi, lam_r, lam_i, B_r, B_i, C_r, C_i, H, u_prev, k0, dt, time_par, bear_par,
                  cos_a, sin_a, r_hist, newton_par, acc, acc_count, stage1, out, point_every, step0, points,
                  stats, loads_now, Jinv, jinv_age):
    """Advance the Newmark scheme ``n_steps`` steps in the eigenbasis of its linear propagator.

    The linear part of the average-acceleration recurrence, ``x' = Phi x + B (u + u')`` on the
    scaled state x = [q, v dt/2], is diagonal in the eigenvectors of Phi: each mode advances as
    ``xi' = lam xi + b . (u + u')`` (complex, one per conjugate pair). The inputs u are
    [1 (weight), Fx, Fy (unbalance), f1..f4 (contact forces plus k0 r, see below)]; the 4
    journal-minus-race displacements are ``r = Re(C xi)``. A linear spring k0 per contact
    direction sits in the linear part (removing its rigid-body modes) and is added back to the
    contact forces, so the physics is unchanged.

    Parameters
    ----------
    xr, xi : (m,) real and imaginary modal state, in/out.
    lam_r, lam_i : (m,) eigenvalues; B_r, B_i : (7, m) input map (transposed: the mode loops run
        along contiguous rows); C_r, C_i : (4, m) output map
        (conjugate pairs counted twice); H : (4, 4) = Re(C B[:, 3:]).
    u_prev : (7,) inputs at the current step, in/out.
    Jinv : (4, 4) inverse of the Newton Jacobian in use, and jinv_age : (1,) int64 steps since it
        was formed (in/out: a large age forces a new one).
    acc : (2 m + 7 + 2 N + 4,) stage-1 sums of [xr, xi, u, ball loads, bearing forces], in/out.
    Other arguments as :func:`newmark_segment`. The Newton iteration reuses the inverse of its
    4 x 4 Jacobian for up to 9 steps (modified Newton; refreshed at once when a step needs a second
    iteration): the contact stiffness changes little in 9 steps and the first correction is
    of order 1e-11 m, so the converged point is the same to far below the tolerance.

    Returns
    -------
    (n_out, n_points, code, step, where) as :func:`newmark_segment`.
    """
    m = xr.shape[0]
    nb = cos_a.shape[0]
    nch = acc.shape[0]
    half = stage1 // 2
    kb = bear_par[0]
    r0 = bear_par[1]
    ratio = bear_par[2]
    max_pen = bear_par[3]
    tol = newton_par[0]
    max_it = int(newton_par[1])
    phi = time_par[0]
    w0 = time_par[1]
    alpha = time_par[2]
    me = time_par[4]
    uphase = time_par[5]
    ca = math.cos(phi + uphase)
    sa = math.sin(phi + uphase)
    cc = math.cos(ratio * phi)
    sc = math.sin(ratio * phi)
    countdown_pt = point_every - (step0 % point_every)
    countdown_s1 = stage1 - ((step0 - half) % stage1)
    acc_l = acc.copy()
    pr = np.empty(m)
    pi = np.empty(m)
    r_lin = np.empty(4)
    r = np.empty(4)
    F = np.empty(4)
    ft = np.empty(4)
    bout = np.empty(5)
    Jr = np.empty((4, 4))
    R = np.empty(4)
    dr = np.empty(4)
    Jf = np.zeros((4, 4))
    dmax_b = np.zeros(2)
    loaded = np.zeros(2)
    uk = np.empty(7)
    age = jinv_age[0]
    n_out = 0
    n_pts = 0
    w_prev = w0
    for k in range(n_steps):
        s = step0 + k + 1
        w1 = w0 + alpha * (k + 1) * dt
        dphi = 0.5 * dt * (w_prev + w1)
        phi = phi + dphi
        w_prev = w1
        countdown_pt -= 1
        if countdown_pt == 0:
            ca = math.cos(phi + uphase)
            sa = math.sin(phi + uphase)
            cc = math.cos(ratio * phi)
            sc = math.sin(ratio * phi)
        else:
            c1, s1 = _small_rotation(dphi)
            ca, sa = ca * c1 - sa * s1, sa * c1 + ca * s1
            c1, s1 = _small_rotation(ratio * dphi)
            cc, sc = cc * c1 - sc * s1, sc * c1 + cc * s1
        fx = me * (w1 * w1 * ca - alpha * sa)
        fy = me * (w1 * w1 * sa + alpha * ca)
        # known inputs: weight at both ends of the step, unbalance at both ends, contacts now
        uk[0] = 2.0
        uk[1] = u_prev[1] + fx
        uk[2] = u_prev[2] + fy
        for j in range(4):
            uk[3 + j] = u_prev[3 + j]
        u0, u1, u2, u3, u4, u5, u6 = uk[0], uk[1], uk[2], uk[3], uk[4], uk[5], uk[6]
        rl0 = 0.0   # scalar accumulators: no aliasing doubts, the loop vectorises
        rl1 = 0.0
        rl2 = 0.0
        rl3 = 0.0
        for i in range(m):
            a_r = (lam_r[i] * xr[i] - lam_i[i] * xi[i] + B_r[0, i] * u0 + B_r[1, i] * u1 + B_r[2, i] * u2
                   + B_r[3, i] * u3 + B_r[4, i] * u4 + B_r[5, i] * u5 + B_r[6, i] * u6)
            a_i = (lam_r[i] * xi[i] + lam_i[i] * xr[i] + B_i[0, i] * u0 + B_i[1, i] * u1 + B_i[2, i] * u2
                   + B_i[3, i] * u3 + B_i[4, i] * u4 + B_i[5, i] * u5 + B_i[6, i] * u6)
            pr[i] = a_r
            pi[i] = a_i
            rl0 += C_r[0, i] * a_r - C_i[0, i] * a_i
            rl1 += C_r[1, i] * a_r - C_i[1, i] * a_i
            rl2 += C_r[2, i] * a_r - C_i[2, i] * a_i
            rl3 += C_r[3, i] * a_r - C_i[3, i] * a_i
        r_lin[0] = rl0
        r_lin[1] = rl1
        r_lin[2] = rl2
        r_lin[3] = rl3
        for c in range(4):
            r[c] = 3.0 * r_hist[0, c] - 3.0 * r_hist[1, c] + r_hist[2, c]
        it = 0
        converged = False
        while it < max_it:
            it += 1
            for b in range(2):
                dmax_b[b] = hertz_bearing(r[2 * b], r[2 * b + 1], cc, sc, cos_a, sin_a, kb, r0,
                                          loads_now[b * nb:(b + 1) * nb], bout)
                F[2 * b] = bout[0]
                F[2 * b + 1] = bout[1]
                Jf[2 * b, 2 * b] = bout[2] + k0
                Jf[2 * b, 2 * b + 1] = bout[3]
                Jf[2 * b + 1, 2 * b] = bout[3]
                Jf[2 * b + 1, 2 * b + 1] = bout[4] + k0
            for i in range(4):
                ft[i] = F[i] + k0 * r[i]
            for i in range(4):
                R[i] = r[i] - r_lin[i] - (H[i, 0] * ft[0] + H[i, 1] * ft[1] + H[i, 2] * ft[2] + H[i, 3] * ft[3])
            if age >= 9 or it > 1:
                for i in range(4):
                    for j in range(4):
                        b0 = 2 * (j // 2)
                        Jr[i, j] = (1.0 if i == j else 0.0) - (H[i, b0] * Jf[b0, j] + H[i, b0 + 1] * Jf[b0 + 1, j])
                if not invert_small(Jr, Jinv):
                    break
                age = 0
            for i in range(4):
                dr[i] = Jinv[i, 0] * R[0] + Jinv[i, 1] * R[1] + Jinv[i, 2] * R[2] + Jinv[i, 3] * R[3]
            step_max = 0.0
            for i in range(4):
                r[i] -= dr[i]
                if abs(dr[i]) > step_max:
                    step_max = abs(dr[i])
            if step_max < tol or not math.isfinite(step_max):
                converged = math.isfinite(step_max)
                break
        # forces at the converged point by the last linearisation (correction below tolerance)
        for i in range(4):
            corr = Jf[i, 0] * dr[0] + Jf[i, 1] * dr[1] + Jf[i, 2] * dr[2] + Jf[i, 3] * dr[3]
            ft[i] -= corr
            F[i] = ft[i] - k0 * r[i]
        dmax = -1e300
        for b in range(2):
            cnt = 0.0
            for j in range(nb):
                if loads_now[b * nb + j] > 0.0:
                    cnt += 1.0
            loaded[b] = cnt
            d = dmax_b[b]
            if d > dmax:
                dmax = d
            if d > max_pen or not math.isfinite(d):
                time_par[0] = phi
                acc[:] = acc_l
                return n_out, n_pts, PENETRATION if math.isfinite(d) else NON_FINITE, s, b
        if not converged:
            time_par[0] = phi
            acc[:] = acc_l
            return n_out, n_pts, NEWTON, s, -1
        age += 1
        jinv_age[0] = age
        stats[0] += it
        if it > stats[1]:
            stats[1] = it
        if dmax > stats[2]:
            stats[2] = dmax
        stats[3] += 1
        total = 0.0
        f0, f1, f2, f3 = ft[0], ft[1], ft[2], ft[3]
        for i in range(m):
            a_r = pr[i] + B_r[3, i] * f0 + B_r[4, i] * f1 + B_r[5, i] * f2 + B_r[6, i] * f3
            a_i = pi[i] + B_i[3, i] * f0 + B_i[4, i] * f1 + B_i[5, i] * f2 + B_i[6, i] * f3
            xr[i] = a_r
            xi[i] = a_i
            acc_l[i] += a_r
            acc_l[m + i] += a_i
            total += a_r
        if not math.isfinite(total):
            time_par[0] = phi
            acc[:] = acc_l
            return n_out, n_pts, NON_FINITE, s, -1
        u_prev[0] = 1.0
        u_prev[1] = fx
        u_prev[2] = fy
        for j in range(4):
            u_prev[3 + j] = ft[j]
            r_hist[2, j] = r_hist[1, j]
            r_hist[1, j] = r_hist[0, j]
            r_hist[0, j] = r[j]
        for j in range(7):
            acc_l[2 * m + j] += u_prev[j]
        for j in range(2 * nb):
            acc_l[2 * m + 7 + j] += loads_now[j]
        for j in range(4):
            acc_l[2 * m + 7 + 2 * nb + j] += F[j]
        acc_count[0] += 1
        countdown_s1 -= 1
        if countdown_s1 == 0:
            countdown_s1 = stage1
            inv = 1.0 / acc_count[0]
            for i in range(nch):
                out[n_out, i] = acc_l[i] * inv
                acc_l[i] = 0.0
            acc_count[0] = 0
            n_out += 1
        if countdown_pt == 0:
            countdown_pt = point_every
            points[n_pts, 0] = phi
            points[n_pts, 1] = w1
            points[n_pts, 2] = loaded[0]
            points[n_pts, 3] = loaded[1]
            n_pts += 1
    time_par[0] = phi
    time_par[1] = w_prev
    acc[:] = acc_l
    return n_out, n_pts, OK, step0 + n_steps, -1
