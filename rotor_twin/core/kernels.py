"""numba kernels of the core: the Newmark step with Newton iterations on the contact DOFs.

Two forms of the same recurrence (:mod:`rotor_twin.core.solver` builds their matrices): the
modal kernel (``modal_kernel(stride, balls)`` compiles it for a table size) advances the linear
part in the eigenbasis of the Newmark propagator (constant speed, the default),
``newmark_segment`` with a dense matrix product (speed ramps; reference). Tested against a plain
numpy Newmark and against each other in ``test/test_solver.py``.

The two kernels do the same step-angle update, contact Newton and output accumulation, each
written for its own data layout: the modal kernel keeps the Newton in scalars and runs its loops
over modes and balls as whole vectors (0.24 -> 0.12 us per step for the reduced model), the
dense kernel is the plain reference. A change to the physics goes in both.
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


@njit(fastmath=REDUCE)
def fir_decimate(buf, h, base, step, nk, out):
    """out[k, :] = sum_i h[i] buf[base + step k + i, :] for k < nk (polyphase FIR decimation).

    Eight taps per pass over the channels: one load and store of the output row per 8 FMAs (the
    tap-by-tap form was bound by those loads and stores, 1.5-2x slower).
    """
    nch = buf.shape[1]
    nt = h.shape[0]
    for k in range(nk):
        r0 = base + step * k
        h0 = h[0]
        for c in range(nch):
            out[k, c] = h0 * buf[r0, c]
        i = 1
        while i + 8 <= nt:
            h0, h1, h2, h3, h4, h5, h6, h7 = h[i], h[i + 1], h[i + 2], h[i + 3], h[i + 4], h[i + 5], h[i + 6], h[i + 7]
            ra = r0 + i
            for c in range(nch):
                out[k, c] += (h0 * buf[ra, c] + h1 * buf[ra + 1, c] + h2 * buf[ra + 2, c] + h3 * buf[ra + 3, c]
                              + h4 * buf[ra + 4, c] + h5 * buf[ra + 5, c] + h6 * buf[ra + 6, c] + h7 * buf[ra + 7, c])
            i += 8
        while i < nt:
            hi = h[i]
            ra = r0 + i
            for c in range(nch):
                out[k, c] += hi * buf[ra, c]
            i += 1


@njit(inline="always")
def _hertz_balls(BL, NB, nbl, row, rx, ry, kb, kb15, r0, free_r2):
    """Hertz sum of one bearing over the ball table of the modal kernel (see there).

    rx, ry: journal minus outer race (m). Loads (N) go to row ``row`` of BL, deformations (m,
    >= 0) to row ``row + 2``. Returns Fx, Fy (N) and the Jacobian entries dFx/drx, dFx/dry
    (= dFy/drx), dFy/dry (N/m). With rx^2 + ry^2 < free_r2 no ball can be in contact (the bound
    is in the kernel) and the sum is skipped.
    """
    fx = 0.0
    fy = 0.0
    jxx = 0.0
    jxy = 0.0
    jyy = 0.0
    if rx * rx + ry * ry < free_r2:
        for j in range(nbl):
            BL[row * NB + j] = 0.0
            BL[(row + 2) * NB + j] = 0.0
    else:
        # every ball, branch-free (max(d, 0) gives the unloaded ones zero): vectorised
        for j in range(nbl):
            c = BL[j]
            sn = BL[NB + j]
            d = rx * c + ry * sn - r0
            dp = d if d > 0.0 else 0.0
            sq = math.sqrt(dp)
            q = kb * dp * sq
            BL[row * NB + j] = q
            BL[(row + 2) * NB + j] = dp
            fx -= q * c
            fy -= q * sn
            dq = kb15 * sq
            jxx -= dq * c * c
            jxy -= dq * c * sn
            jyy -= dq * sn * sn
    return fx, fy, jxx, jxy, jyy


# rows of the modal kernel's parameter table P (see modal_segment)
P_LAM, P_G, P_BU, P_BC, P_C = 0, 2, 4, 8, 16
P_ROWS = 24
# rows of its state table X
X_X, X_P, X_ACC = 0, 2, 4
X_ROWS = 6


def modal_stride(n: int) -> int:
    """Row stride of the modal kernel's tables for ``n`` modes (a few sizes: few compilations)."""
    return max(64, 1 << (max(n, 1) - 1).bit_length())


def ball_stride(n_balls: int) -> int:
    """Row stride of the kernel's ball table: the balls padded to whole vectors of 8."""
    return 8 * ((n_balls + 7) // 8)


_MODAL_KERNELS: dict = {}


def modal_kernel(stride: int, balls: int):
    """The modal kernel ``modal_segment`` for tables of row stride ``stride`` and ``balls`` balls.

    The row strides of its tables are compile-time constants of the kernel: with them LLVM sees
    that the rows never overlap and vectorises the loops over modes without runtime alias checks
    (with run-time strides it found "too many memory checks needed" and left them scalar, 2-3x
    slower). One compiled (and cached) kernel per (stride, ball stride).
    """
    key = (int(stride), ball_stride(balls))
    k = _MODAL_KERNELS.get(key)
    if k is None:
        k = _MODAL_KERNELS[key] = _make_modal_segment(*key)
    return k


def _make_modal_segment(MS, NB):
    @njit(fastmath=REDUCE)
    def modal_segment(n_steps, m, X, P, H, u_prev, k0, dt, time_par, bear_par, cos_a, sin_a, r_hist, newton_par,
                      acc_u, acc_count, stage1, out, point_every, step0, points, stats, loads_now, Jinv, jinv_age):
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
        m : number of modes (complex, conjugate pairs once).
        X : (X_ROWS * MS,) modal state table, rows of stride MS (the kernel's compile-time stride,
            >= m; columns from m on zero), in/out: rows X_X (2: real and imaginary part of xi),
            X_P (2: scratch, the known part of the next state), X_ACC (2: stage-1 sums of xi).
        P : (P_ROWS * MS,) the propagator, read only, rows: P_LAM (2: real, imaginary part of lam),
            P_G (2: 2 b_weight, the weight at both ends of the step), P_BU (4: b of Fx, Fy real,
            then imaginary), P_BC (8: b of f1..f4 real, then imaginary), P_C (8: rows of C real,
            then imaginary; conjugate pairs counted twice).
        H : (4, 4) = Re(C B[:, 3:]).
        u_prev : (7,) inputs at the current step, in/out.
        Jinv : (4, 4) inverse of the Newton Jacobian in use, and jinv_age : (1,) int64 steps since it
            was formed (in/out: a large age forces a new one).
        acc_u : (7 + 2 N + 4,) stage-1 sums of [u, ball loads, bearing forces], in/out.
        out : (rows, 2 m + 7 + 2 N + 4) stage-1 samples [xi real, xi imaginary, u, loads, forces].
        Other arguments as :func:`newmark_segment`; stats[2] collects the largest positive ball
        deformation (a deformation <= 0 counts as 0). The Newton iteration reuses the inverse of its
        4 x 4 Jacobian for up to 9 steps (modified Newton; refreshed at once when a step needs a
        second iteration): the contact stiffness changes little in 9 steps and the first correction
        is of order 1e-11 m, so the converged point is the same to far below the tolerance.

        Returns
        -------
        (n_out, n_points, code, step, where) as :func:`newmark_segment`.
        """
        nb = cos_a.shape[0]
        nu = acc_u.shape[0]
        # the mode loops run over whole vectors of 4 (no scalar remainder): the table columns from
        # m to mp are zero, modes that stay at zero and add zero to every sum
        mp = min(4 * ((m + 3) // 4), MS)
        half = stage1 // 2
        kb = bear_par[0]
        kb15 = 1.5 * kb
        r0 = bear_par[1]
        ratio = bear_par[2]
        max_pen = bear_par[3]
        # No ball of a bearing can touch while |r| < r0: ball j's deformation is
        # d_j = r . u_j - r0 <= |r| |u_j| - r0 (Cauchy-Schwarz), and |u_j| is 1 to better than 1e-9
        # (the cage rotation recurrence drifts by about 1e-16 a step and is re-synced at every
        # point sample), so |r|^2 < (1 - 1e-6) r0^2, i.e. |r| < (1 - 5e-7) r0, gives d_j < -4e-7 r0,
        # far beyond the rounding of d_j (1e-15 r0). Such a bearing is skipped with zero force,
        # Jacobian, loads and deformations: exactly what the sum over its balls gives.
        free_r2 = (1.0 - 1e-6) * r0 * r0
        tol = newton_par[0]
        max_it = int(newton_par[1])
        phi = time_par[0]
        w0 = time_par[1]
        alpha = time_par[2]
        me = time_par[4]
        uphase = time_par[5]
        # ball table, columns padded to a multiple of 8 with zero directions (deformation -r0: no
        # load), so that the ball loops run whole vectors: rows 0, 1 cosine and sine of each ball's
        # direction at this step, 2, 3 loads at bearing 1, 2, 4, 5 deformations (>= 0), 6, 7 ball
        # offsets, 8, 9 stage-1 sums of the loads
        BL = np.zeros(10 * NB)
        # the ball loops run to nbl (= NB, but not a compile-time constant: LLVM would unroll a
        # loop of 8 fully and leave it scalar; with a run-time count it vectorises it)
        nbl = 8 * ((nb + 7) // 8)
        for j in range(nb):
            BL[6 * NB + j] = cos_a[j]
            BL[7 * NB + j] = sin_a[j]
            BL[8 * NB + j] = acc_u[7 + j]
            BL[9 * NB + j] = acc_u[7 + nb + j]
        Jr = np.empty((4, 4))
        H00, H01, H02, H03 = H[0, 0], H[0, 1], H[0, 2], H[0, 3]
        H10, H11, H12, H13 = H[1, 0], H[1, 1], H[1, 2], H[1, 3]
        H20, H21, H22, H23 = H[2, 0], H[2, 1], H[2, 2], H[2, 3]
        H30, H31, H32, H33 = H[3, 0], H[3, 1], H[3, 2], H[3, 3]
        G00, G01, G02, G03 = Jinv[0, 0], Jinv[0, 1], Jinv[0, 2], Jinv[0, 3]
        G10, G11, G12, G13 = Jinv[1, 0], Jinv[1, 1], Jinv[1, 2], Jinv[1, 3]
        G20, G21, G22, G23 = Jinv[2, 0], Jinv[2, 1], Jinv[2, 2], Jinv[2, 3]
        G30, G31, G32, G33 = Jinv[3, 0], Jinv[3, 1], Jinv[3, 2], Jinv[3, 3]
        dr0 = dr1 = dr2 = dr3 = 0.0
        jxx0 = jxy0 = jyy0 = jxx1 = jxy1 = jyy1 = 0.0
        F0 = F1 = F2 = F3 = 0.0
        acc_l = acc_u.copy()
        h00, h01, h02, h03 = r_hist[0, 0], r_hist[0, 1], r_hist[0, 2], r_hist[0, 3]
        h10, h11, h12, h13 = r_hist[1, 0], r_hist[1, 1], r_hist[1, 2], r_hist[1, 3]
        h20, h21, h22, h23 = r_hist[2, 0], r_hist[2, 1], r_hist[2, 2], r_hist[2, 3]
        age = jinv_age[0]
        n_it = 0.0
        it_max = stats[1]
        d_max = stats[2]
        n_done = 0
        n_out = 0
        n_pts = 0
        n_acc = acc_count[0]
        countdown_pt = point_every - (step0 % point_every)
        countdown_s1 = stage1 - ((step0 - half) % stage1)
        # inputs of the current step (u_prev) and the angles of the first step
        fx_p = u_prev[1]
        fy_p = u_prev[2]
        ft0, ft1, ft2, ft3 = u_prev[3], u_prev[4], u_prev[5], u_prev[6]
        ca = math.cos(phi + uphase)
        sa = math.sin(phi + uphase)
        cc = math.cos(ratio * phi)
        sc = math.sin(ratio * phi)
        phi_done = phi
        w_prev = w0
        w1 = w0 + alpha * dt
        dphi = 0.5 * dt * (w_prev + w1)
        phi = phi + dphi
        # the rotations through the step angle (the same every step at constant speed)
        rc, rs = _small_rotation(dphi)
        gc, gs = _small_rotation(ratio * dphi)
        countdown_pt -= 1
        if countdown_pt == 0:
            ca = math.cos(phi + uphase)
            sa = math.sin(phi + uphase)
            cc = math.cos(ratio * phi)
            sc = math.sin(ratio * phi)
        else:
            # cosines and sines by rotation through the (small) step angle; exact re-sync at every
            # point sample bounds the drift (|dphi| < 1e-2 rad: the 7th-order series is exact to 1e-18)
            ca, sa = ca * rc - sa * rs, sa * rc + ca * rs
            cc, sc = cc * gc - sc * gs, sc * gc + cc * gs
        fx = me * (w1 * w1 * ca - alpha * sa)
        fy = me * (w1 * w1 * sa + alpha * ca)
        # known part of the first new state and its contact displacements
        e1 = fx_p + fx
        e2 = fy_p + fy
        f0, f1, f2, f3 = ft0, ft1, ft2, ft3
        rl0 = 0.0
        rl1 = 0.0
        rl2 = 0.0
        rl3 = 0.0
        for i in range(mp):
            xr_ = X[i]
            xi_ = X[MS + i]
            bc_r = P[8 * MS + i] * f0 + P[9 * MS + i] * f1 + P[10 * MS + i] * f2 + P[11 * MS + i] * f3
            bc_i = P[12 * MS + i] * f0 + P[13 * MS + i] * f1 + P[14 * MS + i] * f2 + P[15 * MS + i] * f3
            a_r = P[i] * xr_ - P[MS + i] * xi_ + P[2 * MS + i] + P[4 * MS + i] * e1 + P[5 * MS + i] * e2 + bc_r
            a_i = P[i] * xi_ + P[MS + i] * xr_ + P[3 * MS + i] + P[6 * MS + i] * e1 + P[7 * MS + i] * e2 + bc_i
            X[2 * MS + i] = a_r
            X[3 * MS + i] = a_i
            rl0 += P[16 * MS + i] * a_r - P[20 * MS + i] * a_i
            rl1 += P[17 * MS + i] * a_r - P[21 * MS + i] * a_i
            rl2 += P[18 * MS + i] * a_r - P[22 * MS + i] * a_i
            rl3 += P[19 * MS + i] * a_r - P[23 * MS + i] * a_i
        code = OK
        where = -1
        for k in range(n_steps):
            s = step0 + k + 1
            # ball directions at this step's cage angle (both bearings share it)
            for j in range(nbl):
                BL[j] = cc * BL[6 * NB + j] - sc * BL[7 * NB + j]
                BL[NB + j] = sc * BL[6 * NB + j] + cc * BL[7 * NB + j]
            # Newton on the 4 journal-minus-race displacements, in scalars (registers: the chain
            # displacement -> forces -> residual -> correction is the critical path of a step)
            q0 = 3.0 * h00 - 3.0 * h10 + h20
            q1 = 3.0 * h01 - 3.0 * h11 + h21
            q2 = 3.0 * h02 - 3.0 * h12 + h22
            q3 = 3.0 * h03 - 3.0 * h13 + h23
            it = 0
            converged = False
            while it < max_it:
                it += 1
                fx0, fy0, jxx0, jxy0, jyy0 = _hertz_balls(BL, NB, nbl, 2, q0, q1, kb, kb15, r0, free_r2)
                fx1, fy1, jxx1, jxy1, jyy1 = _hertz_balls(BL, NB, nbl, 3, q2, q3, kb, kb15, r0, free_r2)
                jxx0 += k0
                jyy0 += k0
                jxx1 += k0
                jyy1 += k0
                ft0 = fx0 + k0 * q0
                ft1 = fy0 + k0 * q1
                ft2 = fx1 + k0 * q2
                ft3 = fy1 + k0 * q3
                R0 = q0 - rl0 - (H00 * ft0 + H01 * ft1 + H02 * ft2 + H03 * ft3)
                R1 = q1 - rl1 - (H10 * ft0 + H11 * ft1 + H12 * ft2 + H13 * ft3)
                R2 = q2 - rl2 - (H20 * ft0 + H21 * ft1 + H22 * ft2 + H23 * ft3)
                R3 = q3 - rl3 - (H30 * ft0 + H31 * ft1 + H32 * ft2 + H33 * ft3)
                if age >= 9 or it > 1:
                    # Jacobian of the residual, I - H dF/dr (dF/dr block diagonal: one block a bearing)
                    for i in range(4):
                        Hi0, Hi1, Hi2, Hi3 = H[i, 0], H[i, 1], H[i, 2], H[i, 3]
                        Jr[i, 0] = (1.0 if i == 0 else 0.0) - (Hi0 * jxx0 + Hi1 * jxy0)
                        Jr[i, 1] = (1.0 if i == 1 else 0.0) - (Hi0 * jxy0 + Hi1 * jyy0)
                        Jr[i, 2] = (1.0 if i == 2 else 0.0) - (Hi2 * jxx1 + Hi3 * jxy1)
                        Jr[i, 3] = (1.0 if i == 3 else 0.0) - (Hi2 * jxy1 + Hi3 * jyy1)
                    if not invert_small(Jr, Jinv):
                        break
                    age = 0
                    G00, G01, G02, G03 = Jinv[0, 0], Jinv[0, 1], Jinv[0, 2], Jinv[0, 3]
                    G10, G11, G12, G13 = Jinv[1, 0], Jinv[1, 1], Jinv[1, 2], Jinv[1, 3]
                    G20, G21, G22, G23 = Jinv[2, 0], Jinv[2, 1], Jinv[2, 2], Jinv[2, 3]
                    G30, G31, G32, G33 = Jinv[3, 0], Jinv[3, 1], Jinv[3, 2], Jinv[3, 3]
                dr0 = G00 * R0 + G01 * R1 + G02 * R2 + G03 * R3
                dr1 = G10 * R0 + G11 * R1 + G12 * R2 + G13 * R3
                dr2 = G20 * R0 + G21 * R1 + G22 * R2 + G23 * R3
                dr3 = G30 * R0 + G31 * R1 + G32 * R2 + G33 * R3
                q0 -= dr0
                q1 -= dr1
                q2 -= dr2
                q3 -= dr3
                step_max = 0.0
                for a_ in (abs(dr0), abs(dr1), abs(dr2), abs(dr3)):
                    if a_ > step_max:
                        step_max = a_
                if step_max < tol or not math.isfinite(step_max):
                    converged = math.isfinite(step_max)
                    break
            # forces at the converged point by the last linearisation (correction below tolerance)
            ft0 -= jxx0 * dr0 + jxy0 * dr1
            ft1 -= jxy0 * dr0 + jyy0 * dr1
            ft2 -= jxx1 * dr2 + jxy1 * dr3
            ft3 -= jxy1 * dr2 + jyy1 * dr3
            F0 = ft0 - k0 * q0
            F1 = ft1 - k0 * q1
            F2 = ft2 - k0 * q2
            F3 = ft3 - k0 * q3
            # largest deformation of the last evaluation, per bearing (0 when no ball is loaded),
            # looked for only when some ball goes beyond the largest so far (or the limit): else it
            # can neither raise the maximum nor be a penetration
            lim = d_max if d_max < max_pen else max_pen
            n_above = 0.0
            for j in range(nbl):
                n_above += (1.0 if BL[4 * NB + j] > lim else 0.0) + (1.0 if BL[5 * NB + j] > lim else 0.0)
            if n_above > 0.0:
                for b in range(2):
                    d = 0.0
                    for j in range(nbl):
                        v = BL[(4 + b) * NB + j]
                        d = v if v > d else d
                    if d > max_pen or not math.isfinite(d):
                        code = PENETRATION if math.isfinite(d) else NON_FINITE
                        where = b
                        break
                    if d > d_max:
                        d_max = d
                if code != OK:
                    break
            if not converged:
                code = NEWTON
                break
            age += 1
            n_it += it
            if it > it_max:
                it_max = it
            n_done += 1
            h20, h21, h22, h23 = h10, h11, h12, h13
            h10, h11, h12, h13 = h00, h01, h02, h03
            h00, h01, h02, h03 = q0, q1, q2, q3
            # stage-1 sums of the inputs, ball loads and bearing forces of this step
            acc_l[0] += 1.0
            acc_l[1] += fx
            acc_l[2] += fy
            acc_l[3] += ft0
            acc_l[4] += ft1
            acc_l[5] += ft2
            acc_l[6] += ft3
            for j in range(nbl):
                BL[8 * NB + j] += BL[2 * NB + j]
                BL[9 * NB + j] += BL[3 * NB + j]
            acc_l[7 + 2 * nb] += F0
            acc_l[8 + 2 * nb] += F1
            acc_l[9 + 2 * nb] += F2
            acc_l[10 + 2 * nb] += F3
            n_acc += 1
            if countdown_pt == 0:
                countdown_pt = point_every
                points[n_pts, 0] = phi
                points[n_pts, 1] = w1
                for b in range(2):
                    cnt = 0.0
                    for j in range(nb):
                        if BL[(2 + b) * NB + j] > 0.0:
                            cnt += 1.0
                    points[n_pts, 2 + b] = cnt
                n_pts += 1
            # angles and unbalance of the next step
            w_prev = w1
            phi_prev = phi
            w1 = w0 + alpha * (k + 2) * dt
            dphi = 0.5 * dt * (w_prev + w1)
            phi = phi + dphi
            countdown_pt -= 1
            if countdown_pt == 0:
                ca = math.cos(phi + uphase)
                sa = math.sin(phi + uphase)
                cc = math.cos(ratio * phi)
                sc = math.sin(ratio * phi)
            else:
                if alpha != 0.0:
                    rc, rs = _small_rotation(dphi)
                    gc, gs = _small_rotation(ratio * dphi)
                ca, sa = ca * rc - sa * rs, sa * rc + ca * rs
                cc, sc = cc * gc - sc * gs, sc * gc + cc * gs
            fx_p = fx
            fy_p = fy
            fx = me * (w1 * w1 * ca - alpha * sa)
            fy = me * (w1 * w1 * sa + alpha * ca)
            # one pass over the modes: the new state (known part plus the contact response), its
            # stage-1 sum, and the known part of the next state with its contact displacements
            e1 = fx_p + fx
            e2 = fy_p + fy
            f0, f1, f2, f3 = ft0, ft1, ft2, ft3
            total = 0.0
            rl0 = 0.0
            rl1 = 0.0
            rl2 = 0.0
            rl3 = 0.0
            for i in range(mp):
                bc_r = P[8 * MS + i] * f0 + P[9 * MS + i] * f1 + P[10 * MS + i] * f2 + P[11 * MS + i] * f3
                bc_i = P[12 * MS + i] * f0 + P[13 * MS + i] * f1 + P[14 * MS + i] * f2 + P[15 * MS + i] * f3
                xr_ = X[2 * MS + i] + bc_r
                xi_ = X[3 * MS + i] + bc_i
                X[i] = xr_
                X[MS + i] = xi_
                X[4 * MS + i] += xr_
                X[5 * MS + i] += xi_
                total += xr_
                a_r = P[i] * xr_ - P[MS + i] * xi_ + P[2 * MS + i] + P[4 * MS + i] * e1 + P[5 * MS + i] * e2 + bc_r
                a_i = P[i] * xi_ + P[MS + i] * xr_ + P[3 * MS + i] + P[6 * MS + i] * e1 + P[7 * MS + i] * e2 + bc_i
                X[2 * MS + i] = a_r
                X[3 * MS + i] = a_i
                rl0 += P[16 * MS + i] * a_r - P[20 * MS + i] * a_i
                rl1 += P[17 * MS + i] * a_r - P[21 * MS + i] * a_i
                rl2 += P[18 * MS + i] * a_r - P[22 * MS + i] * a_i
                rl3 += P[19 * MS + i] * a_r - P[23 * MS + i] * a_i
            if not math.isfinite(total):
                phi = phi_prev
                code = NON_FINITE
                break
            phi_done = phi_prev
            countdown_s1 -= 1
            if countdown_s1 == 0:
                countdown_s1 = stage1
                inv = 1.0 / n_acc
                for i in range(m):
                    out[n_out, i] = X[4 * MS + i] * inv
                    out[n_out, m + i] = X[5 * MS + i] * inv
                    X[4 * MS + i] = 0.0
                    X[5 * MS + i] = 0.0
                for j in range(nb):
                    acc_l[7 + j] = BL[8 * NB + j]
                    acc_l[7 + nb + j] = BL[9 * NB + j]
                for j in range(nbl):
                    BL[8 * NB + j] = 0.0
                    BL[9 * NB + j] = 0.0
                for j in range(nu):
                    out[n_out, 2 * m + j] = acc_l[j] * inv
                    acc_l[j] = 0.0
                n_acc = 0
                n_out += 1
        # write back (after an error: time and outputs up to the failing step, inputs unchanged)
        if code == OK:
            time_par[0] = phi_done
            time_par[1] = w0 + alpha * n_steps * dt
            u_prev[0] = 1.0
            u_prev[1] = fx_p
            u_prev[2] = fy_p
            u_prev[3], u_prev[4], u_prev[5], u_prev[6] = ft0, ft1, ft2, ft3
        else:
            time_par[0] = phi
        for j in range(nb):
            acc_l[7 + j] = BL[8 * NB + j]
            acc_l[7 + nb + j] = BL[9 * NB + j]
        acc_u[:] = acc_l
        acc_count[0] = n_acc
        r_hist[0, 0], r_hist[0, 1], r_hist[0, 2], r_hist[0, 3] = h00, h01, h02, h03
        r_hist[1, 0], r_hist[1, 1], r_hist[1, 2], r_hist[1, 3] = h10, h11, h12, h13
        r_hist[2, 0], r_hist[2, 1], r_hist[2, 2], r_hist[2, 3] = h20, h21, h22, h23
        stats[0] += n_it
        stats[1] = it_max
        stats[2] = d_max
        stats[3] += n_done
        jinv_age[0] = age
        for j in range(nb):
            loads_now[j] = BL[2 * NB + j]
            loads_now[nb + j] = BL[3 * NB + j]
        if code != OK:
            return n_out, n_pts, code, s, where
        return n_out, n_pts, OK, step0 + n_steps, -1

    return modal_segment
