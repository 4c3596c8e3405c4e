"""numba kernels of the batch plant (imported only by :mod:`sim_bus.batch`, when numba is installed).

:func:`advance` is one sample of :func:`~sim_bus.batch.simulate_batch`'s sub-step loop for every live run: the
rotors' geometry (eq (13)'s ``A`` and its derivatives), the truth's friction and ripple (:mod:`sim_bus.truth`'s
eq (4)-(6), LuGre and ripple, written again here on floats), the rotors' reaction on the links, the link side's
articulated-body algorithm (:func:`aba`, Featherstone's, in each joint's frame as pinocchio's ``aba``), the
motor side and the semi-implicit Euler update. The arithmetic is the numpy form's; a test holds the two
together to rounding (``tests/sim_bus/test_batch.py``) and :func:`aba` to pinocchio's.

Spatial vectors are ``(linear, angular)`` as pinocchio's; a joint's frame sits at its origin, its parent's
placement ``(R, p)`` maps child coordinates to parent ones (``x_parent = R x_child + p``). Compiled once per
machine and cached by numba beside this file (``__pycache__``).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["TRUTH_FIELDS", "aba", "aba_workspace", "advance"]

F64 = NDArray[np.float64]

# the rows of advance()'s `truth` argument: sim_bus.truth.PlantTruth's attributes (B, Fc, Fs at the sample's
# temperature)
TRUTH_FIELDS = (
    "B_t", "Fc_t", "Fs_t", "Ftau", "g1", "g2", "sigma0", "sigma1", "vs", "delta",
    "ripple_wg", "ripple_out", "phase_wg", "phase_out",
)  # fmt: skip

# no fastmath: a diverging run's inf and NaN must come out as they are (simulate_batch stops it on them)
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def _rotation(axis: F64, angle: float, out: F64) -> None:
    """Rodrigues: the rotation by ``angle`` [rad] about the unit ``axis``, into ``out`` (3, 3)."""
    x, y, z = axis[0], axis[1], axis[2]
    s, c = math.sin(angle), math.cos(angle)
    k = 1.0 - c
    out[0, 0] = c + k * x * x
    out[0, 1] = k * x * y - s * z
    out[0, 2] = k * x * z + s * y
    out[1, 0] = k * y * x + s * z
    out[1, 1] = c + k * y * y
    out[1, 2] = k * y * z - s * x
    out[2, 0] = k * z * x - s * y
    out[2, 1] = k * z * y + s * x
    out[2, 2] = c + k * z * z


@_jit
def _motion_to_child(R: F64, p: F64, m: F64, out: F64) -> None:
    """A motion ``(v, w)`` of the parent's frame in the child's: ``(R^T (v + w x p), R^T w)``."""
    v0 = m[0] + m[4] * p[2] - m[5] * p[1]
    v1 = m[1] + m[5] * p[0] - m[3] * p[2]
    v2 = m[2] + m[3] * p[1] - m[4] * p[0]
    for i in range(3):
        out[i] = R[0, i] * v0 + R[1, i] * v1 + R[2, i] * v2
        out[3 + i] = R[0, i] * m[3] + R[1, i] * m[4] + R[2, i] * m[5]


@_jit
def _to_parent(Ia: F64, R: F64, p: F64, M: F64, W: F64, out: F64) -> None:
    """``out += X^T Ia X``: a spatial inertia ``Ia`` (6, 6) of the child's frame in the parent's, ``X`` the motion
    transform of :func:`_motion_to_child`. With ``X = diag(R^T, R^T) [[1, -P], [0, 1]]``, ``P = [p]x``: first
    ``M = diag(R, R) Ia diag(R^T, R^T)`` block by block, then ``[[A, B - A P], [P A + B^T, C + P B - (P A + B^T) P]]``
    of ``M = [[A, B], [B^T, C]]``. ``M`` and ``W`` (6, 6) are workspace."""
    # W = diag(R, R) Ia
    for i in range(3):
        for k in range(6):
            W[i, k] = R[i, 0] * Ia[0, k] + R[i, 1] * Ia[1, k] + R[i, 2] * Ia[2, k]
            W[3 + i, k] = R[i, 0] * Ia[3, k] + R[i, 1] * Ia[4, k] + R[i, 2] * Ia[5, k]
    # M = W diag(R^T, R^T)
    for i in range(6):
        for k in range(3):
            M[i, k] = W[i, 0] * R[k, 0] + W[i, 1] * R[k, 1] + W[i, 2] * R[k, 2]
            M[i, 3 + k] = W[i, 3] * R[k, 0] + W[i, 4] * R[k, 1] + W[i, 5] * R[k, 2]
    # W's upper rows: A P and the lower: P A + B^T (P x = p x x column by column)
    p0, p1, p2 = p[0], p[1], p[2]
    for i in range(3):
        # row i of A P: (A P)[i, :] = a x ... with P e_x = (0, p2, -p1), P e_y = (-p2, 0, p0), P e_z = (p1, -p0, 0)
        a0, a1, a2 = M[i, 0], M[i, 1], M[i, 2]
        W[i, 0] = a1 * p2 - a2 * p1
        W[i, 1] = -a0 * p2 + a2 * p0
        W[i, 2] = a0 * p1 - a1 * p0
    for k in range(3):
        # column k of P A: p x A[:, k]; plus B^T[:, k] = B[k, :]
        c0, c1, c2 = M[0, k], M[1, k], M[2, k]
        W[3, k] = p1 * c2 - p2 * c1 + M[k, 3]
        W[4, k] = p2 * c0 - p0 * c2 + M[k, 4]
        W[5, k] = p0 * c1 - p1 * c0 + M[k, 5]
    for i in range(3):
        for k in range(3):
            out[i, k] += M[i, k]
            # B - A P
            out[i, 3 + k] += M[i, 3 + k] - W[i, k]
            # P A + B^T
            out[3 + i, k] += W[3 + i, k]
    for i in range(3):
        # row i of (P A + B^T) P, and of P B (column k: p x B[:, k])
        g0, g1, g2 = W[3 + i, 0], W[3 + i, 1], W[3 + i, 2]
        gp0 = g1 * p2 - g2 * p1
        gp1 = -g0 * p2 + g2 * p0
        gp2 = g0 * p1 - g1 * p0
        for k in range(3):
            b0, b1, b2 = M[0, 3 + k], M[1, 3 + k], M[2, 3 + k]
            if i == 0:
                pb = p1 * b2 - p2 * b1
            elif i == 1:
                pb = p2 * b0 - p0 * b2
            else:
                pb = p0 * b1 - p1 * b0
            gp = gp0 if k == 0 else (gp1 if k == 1 else gp2)
            out[3 + i, 3 + k] += M[3 + i, 3 + k] + pb - gp


@_jit
def aba_workspace(n: int) -> tuple[F64, F64, F64, F64, F64, F64, F64, F64, F64]:
    """The arrays :func:`aba` works in for ``n`` joints (made once, used for every call)."""
    six = np.zeros((n, 6))
    return (
        six, six.copy(), six.copy(), six.copy(), six.copy(),
        np.zeros((n + 2, 6, 6)), np.zeros((n + 2, 3, 3)), np.zeros((2, n)), np.zeros(6),
    )  # fmt: skip


@_jit
def aba(
    q: F64,
    qd: F64,
    tau: F64,
    R_place: F64,
    p_place: F64,
    axis: F64,
    inertia: F64,
    armature: F64,
    gravity: F64,
    qdd: F64,
    work: tuple[F64, F64, F64, F64, F64, F64, F64, F64, F64],
) -> None:
    """The link side's accelerations of a serial chain of revolute joints, ``H(q) qdd + C qd + g = tau``.

    Featherstone's articulated-body algorithm (three passes over the joints), as pinocchio's ``aba`` with its
    model's joint placements, axes, body inertias and armature.

    Args:
        q, qd, tau: joint angles [rad], velocities [rad/s], torques [Nm], each (n,).
        R_place, p_place: each joint's placement in its parent's frame, (n, 3, 3) and (n, 3) [m].
        axis: each joint's unit axis in its own frame (n, 3).
        inertia: each body's spatial inertia in its joint's frame (n, 6, 6) [kg, kg m, kg m^2].
        armature: each joint's armature (n,) [kg m^2] (0 for the plant's: its rotors are modelled apart).
        gravity: the gravity vector in the base frame (3,) [m/s^2].
        qdd: the accelerations out (n,) [rad/s^2].
        work: :func:`aba_workspace`'s arrays for ``n`` joints.
    """
    n = q.shape[0]
    v, c, pA, U, a, IA, Rs, small, tmp = work
    Dinv, u = small[0], small[1]
    Rj, Rq = Rs[n], Rs[n + 1]
    X, XI = IA[n], IA[n + 1]
    # pass 1, base to tip: each body's velocity v_j = X_j v_{j-1} + S_j qd_j, its bias c_j = v_j x S_j qd_j
    for j in range(n):
        _rotation(axis[j], q[j], Rq)
        for i in range(3):
            for k in range(3):
                Rj[i, k] = R_place[j, i, 0] * Rq[0, k] + R_place[j, i, 1] * Rq[1, k] + R_place[j, i, 2] * Rq[2, k]
        Rs[j] = Rj
        if j == 0:
            v[j, :] = 0.0
        else:
            _motion_to_child(Rj, p_place[j], v[j - 1], v[j])
        for i in range(3):
            v[j, 3 + i] += axis[j, i] * qd[j]
        # c = v x (0, S qd): (v_lin x S qd, w x S qd)
        sx, sy, sz = axis[j, 0] * qd[j], axis[j, 1] * qd[j], axis[j, 2] * qd[j]
        c[j, 0] = v[j, 1] * sz - v[j, 2] * sy
        c[j, 1] = v[j, 2] * sx - v[j, 0] * sz
        c[j, 2] = v[j, 0] * sy - v[j, 1] * sx
        c[j, 3] = v[j, 4] * sz - v[j, 5] * sy
        c[j, 4] = v[j, 5] * sx - v[j, 3] * sz
        c[j, 5] = v[j, 3] * sy - v[j, 4] * sx
        IA[j] = inertia[j]
        # pA = v x* (I v): (w x f, w x n + v_lin x f)
        for i in range(6):
            acc = 0.0
            for k in range(6):
                acc += inertia[j, i, k] * v[j, k]
            tmp[i] = acc
        w0, w1, w2 = v[j, 3], v[j, 4], v[j, 5]
        l0, l1, l2 = v[j, 0], v[j, 1], v[j, 2]
        pA[j, 0] = w1 * tmp[2] - w2 * tmp[1]
        pA[j, 1] = w2 * tmp[0] - w0 * tmp[2]
        pA[j, 2] = w0 * tmp[1] - w1 * tmp[0]
        pA[j, 3] = w1 * tmp[5] - w2 * tmp[4] + l1 * tmp[2] - l2 * tmp[1]
        pA[j, 4] = w2 * tmp[3] - w0 * tmp[5] + l2 * tmp[0] - l0 * tmp[2]
        pA[j, 5] = w0 * tmp[4] - w1 * tmp[3] + l0 * tmp[1] - l1 * tmp[0]
    # pass 2, tip to base: the articulated inertias, U = IA S, D = S^T U, u = tau - S^T pA
    for j in range(n - 1, -1, -1):
        for i in range(6):
            U[j, i] = IA[j, i, 3] * axis[j, 0] + IA[j, i, 4] * axis[j, 1] + IA[j, i, 5] * axis[j, 2]
        D = axis[j, 0] * U[j, 3] + axis[j, 1] * U[j, 4] + axis[j, 2] * U[j, 5] + armature[j]
        Dinv[j] = 1.0 / D
        u[j] = tau[j] - (axis[j, 0] * pA[j, 3] + axis[j, 1] * pA[j, 4] + axis[j, 2] * pA[j, 5])
        if j == 0:
            continue
        # Ia = IA - U U^T / D; pa = pA + Ia c + U u / D; to the parent: IA += X^T Ia X, pA += X^T pa
        for i in range(6):
            for k in range(6):
                IA[j, i, k] -= U[j, i] * U[j, k] * Dinv[j]
        for i in range(6):
            acc = pA[j, i] + U[j, i] * u[j] * Dinv[j]
            for k in range(6):
                acc += IA[j, i, k] * c[j, k]
            tmp[i] = acc
        _to_parent(IA[j], Rs[j], p_place[j], X, XI, IA[j - 1])
        # pA_parent += X^T pa: (R f, p x R f + R n)
        for i in range(3):
            X[0, i] = Rs[j, i, 0] * tmp[0] + Rs[j, i, 1] * tmp[1] + Rs[j, i, 2] * tmp[2]
            X[1, i] = Rs[j, i, 0] * tmp[3] + Rs[j, i, 1] * tmp[4] + Rs[j, i, 2] * tmp[5]
        pp = p_place[j]
        f0, f1, f2 = X[0, 0], X[0, 1], X[0, 2]
        pA[j - 1, 0] += f0
        pA[j - 1, 1] += f1
        pA[j - 1, 2] += f2
        pA[j - 1, 3] += X[1, 0] + pp[1] * f2 - pp[2] * f1
        pA[j - 1, 4] += X[1, 1] + pp[2] * f0 - pp[0] * f2
        pA[j - 1, 5] += X[1, 2] + pp[0] * f1 - pp[1] * f0
    # pass 3, base to tip: a_j = X_j a_{j-1} + c_j, qdd_j = (u_j - U_j^T a_j) / D_j, a_j += S_j qdd_j; a_0 = -g
    for i in range(3):
        tmp[i] = -gravity[i]
        tmp[3 + i] = 0.0
    for j in range(n):
        if j == 0:
            _motion_to_child(Rs[j], p_place[j], tmp, a[j])
        else:
            _motion_to_child(Rs[j], p_place[j], a[j - 1], a[j])
        acc = 0.0
        for i in range(6):
            a[j, i] += c[j, i]
            acc += U[j, i] * a[j, i]
        qdd[j] = Dinv[j] * (u[j] - acc)
        for i in range(3):
            a[j, 3 + i] += axis[j, i] * qdd[j]


@_jit
def _axes(q: F64, R_place: F64, axis: F64, Z: F64) -> None:
    """Each joint's axis in the base frame at ``q`` (pinocchio's joint Jacobian's angular rows), into ``Z`` (n, 3)."""
    n = q.shape[0]
    R0 = np.eye(3)
    Rn = np.empty((3, 3))
    Rq = np.empty((3, 3))
    for j in range(n):
        # z_j = R_0,j-1 R_place_j S_j (the joint's own rotation leaves its axis where it is)
        for i in range(3):
            for k in range(3):
                Rn[i, k] = R0[i, 0] * R_place[j, 0, k] + R0[i, 1] * R_place[j, 1, k] + R0[i, 2] * R_place[j, 2, k]
        for i in range(3):
            Z[j, i] = Rn[i, 0] * axis[j, 0] + Rn[i, 1] * axis[j, 1] + Rn[i, 2] * axis[j, 2]
        _rotation(axis[j], q[j], Rq)
        for i in range(3):
            for k in range(3):
                R0[i, k] = Rn[i, 0] * Rq[0, k] + Rn[i, 1] * Rq[1, k] + Rn[i, 2] * Rq[2, k]


@_jit
def _geometry(Z: F64, A: F64, dA: F64) -> None:
    """Eq (13)'s ``A`` and ``dA`` from the axes ``Z`` (as :func:`sim_bus.chain.axes_geometry` for one chain)."""
    n = Z.shape[0]
    A[:] = 0.0
    dA[:] = 0.0
    for i in range(n):
        for j in range(i):
            A[i, j] = Z[i, 0] * Z[j, 0] + Z[i, 1] * Z[j, 1] + Z[i, 2] * Z[j, 2]
            for m in range(j + 1, i):
                # z_m . (z_i x z_j)
                dA[i, j, m] = (
                    Z[m, 0] * (Z[i, 1] * Z[j, 2] - Z[i, 2] * Z[j, 1])
                    + Z[m, 1] * (Z[i, 2] * Z[j, 0] - Z[i, 0] * Z[j, 2])
                    + Z[m, 2] * (Z[i, 0] * Z[j, 1] - Z[i, 1] * Z[j, 0])
                )


@_jit
def _rotor_torque(
    z: float,
    v: float,
    th: float,
    tau_s: float,
    h: float,
    B: float,
    Fc: float,
    Fs: float,
    Ftau: float,
    g1: float,
    g2: float,
    lugre: bool,
    sigma0: float,
    sigma1: float,
    vs: float,
    delta: float,
    gamma: float,
    r_wg: float,
    r_out: float,
    ph_wg: float,
    ph_out: float,
) -> tuple[float, float]:
    """One rotor's friction plus ripple over a sub-step [Nm] and LuGre's new ``z``: sim_bus.truth's ``lugre`` or
    ``friction_eq4``, plus its ``ripple``."""
    a = abs(tau_s)
    if lugre:
        av = abs(v)
        # s(v), the unloaded Stribeck curve, and the load's factor on it
        E = Fs * math.exp(-((av / vs) ** delta))
        s = Fc + E
        lam = (Fc * (1.0 + g1 * a + g2 * a * a) + E) / s
        z_ss = (1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)) * s / sigma0
        # dz/dt = v - sigma0 |v| z / s(v), exact over h at a held v
        z_new = z_ss + (z - z_ss) * math.exp(-sigma0 * av / s * h)
        F = lam * (sigma0 * z_new + sigma1 * math.exp(-((v / vs) ** 2)) * (z_new - z) / h) + B * v
    else:
        sg = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        # eq (4)-(6): B v + (Fc g_L(tau_s) + Fs exp(-Ftau v^2)) sgn(v)
        F = B * v + (Fc * (1.0 + g1 * a + g2 * a * a) + Fs * math.exp(-Ftau * v * v)) * sg
        z_new = z
    if r_wg != 0.0 or r_out != 0.0:
        F += r_wg * math.sin(2.0 * gamma * th + ph_wg) + r_out * math.sin(th + ph_out)
    return F, z_new


@_jit
def advance(
    S: int,
    h: float,
    alive: NDArray[np.bool_],
    q: F64,
    qd: F64,
    th: F64,
    thd: F64,
    z: F64,
    a: F64,
    u: F64,
    K: F64,
    D: F64,
    Im: F64,
    gamma: F64,
    truth: F64,
    lugre: NDArray[np.bool_],
    with_friction: bool,
    fixed: bool,
    A_fixed: F64,
    dA_fixed: F64,
    use_dA: bool,
    R_place: F64,
    p_place: F64,
    axis: F64,
    inertia: F64,
    armature: F64,
    gravity: F64,
) -> None:
    """One sample of every live run: ``S`` semi-implicit Euler sub-steps of ``h`` [s] with ``u`` held.

    State ``q, qd, th, thd`` (R, n) [rad, rad/s] and LuGre's ``z`` advance in place; ``a`` (R, n) comes in as
    the motor accelerations the first sub-step's friction is predicted from and leaves as the last sub-step's.

    Args:
        alive: the runs to advance (R,); the others are left as they are.
        u: what each actuator delivers (R, n) [Nm, rotor side].
        K, D, Im, gamma: sensor stiffness [Nm/rad] and damping [Nm s/rad], rotor inertia [kg m^2], gear ratio.
        truth: (14, R, n): B, Fc, Fs at the sample's temperature, Ftau, g1, g2, sigma0, sigma1, vs, delta, the
            ripple's wave-generator and output amplitudes [Nm] and their phases [rad] (:data:`TRUTH_FIELDS`).
        lugre: where the friction is LuGre (R, n); elsewhere eq (4)-(6).
        with_friction: the friction on (off only to check energy conservation).
        fixed: the geometry ``A_fixed`` (n, n), ``dA_fixed`` (n, n, n) holds for every run and ``q``; else each
            run's is computed at its ``q``. use_dA: the velocity terms of non-parallel axes are there.
        R_place, p_place, axis, inertia, armature: each run's link model (R, n, ...), as :func:`aba` takes them.
        gravity: (3,) [m/s^2].
    """
    R, n = q.shape
    work = aba_workspace(n)
    Z = np.empty((n, 3))
    A = np.empty((n, n))
    dA = np.empty((n, n, n))
    Adot = np.zeros((n, n))
    tau_s = np.empty(n)
    spin = np.empty(n)
    tau_link = np.empty(n)
    Adot_qd = np.zeros(n)
    qdd = np.empty(n)
    for r in range(R):
        if not alive[r]:
            continue
        # the rotors' geometry, once per sample (ChainPlant.advance)
        if fixed:
            A[:] = A_fixed
            dA[:] = dA_fixed
        else:
            _axes(q[r], R_place[r], axis[r], Z)
            _geometry(Z, A, dA)
        for _ in range(S):
            for i in range(n):
                tau_s[i] = K[r, i] * (th[r, i] - q[r, i]) + D[r, i] * (thd[r, i] - qd[r, i])
            for i in range(n):
                # I_m w_dot = u - F - tau_s / gamma, the friction at the midpoint velocity thd + h/2 thdd
                if with_friction:
                    F, z[r, i] = _rotor_torque(
                        z[r, i], thd[r, i] + 0.5 * h * a[r, i], th[r, i], tau_s[i], h,
                        truth[0, r, i], truth[1, r, i], truth[2, r, i], truth[3, r, i], truth[4, r, i],
                        truth[5, r, i], lugre[r, i], truth[6, r, i], truth[7, r, i], truth[8, r, i],
                        truth[9, r, i], gamma[r, i], truth[10, r, i], truth[11, r, i], truth[12, r, i],
                        truth[13, r, i],
                    )  # fmt: skip
                    spin[i] = u[r, i] - F - tau_s[i] / gamma[r, i]
                else:
                    spin[i] = u[r, i] - tau_s[i] / gamma[r, i]
            # the rotors' reaction on the links, -A^T (I_m w_dot)
            for j in range(n):
                acc = tau_s[j]
                for i in range(j + 1, n):
                    acc -= A[i, j] * spin[i]
                tau_link[j] = acc
            if use_dA:
                # A_dot[i, j] = sum_m dA[i, j, m] qd_m; I_m w = I_m (gamma thd + A qd). dA[i, j, m] is 0 but for
                # j < m < i (axes_geometry), and so is A_dot[i, j] but for j < i - 1
                for i in range(n):
                    Aqd = 0.0
                    for j in range(i):
                        acc = 0.0
                        for m in range(j + 1, i):
                            acc += dA[i, j, m] * qd[r, m]
                        Adot[i, j] = acc
                        Aqd += A[i, j] * qd[r, j]
                    Iw = Im[r, i] * (gamma[r, i] * thd[r, i] + Aqd)
                    # -A_dot^T (I_m w) + dT_rot/dq, dT_rot/dq_m = sum_ij I_mi w_i dA[i, j, m] qd_j
                    for m in range(i):
                        acc = -Iw * Adot[i, m]
                        for j in range(m):
                            acc += Iw * qd[r, j] * dA[i, j, m]
                        tau_link[m] += acc
                for i in range(n):
                    acc = 0.0
                    for j in range(i):
                        acc += Adot[i, j] * qd[r, j]
                    Adot_qd[i] = acc
            # link side: H(q) qdd + C(q, qd) qd + g(q) = tau_s + tau_r
            aba(q[r], qd[r], tau_link, R_place[r], p_place[r], axis[r], inertia[r], armature[r], gravity, qdd, work)
            for i in range(n):
                # motor side, eq (1)-(3), (13): gamma thdd = w_dot - A qdd - A_dot qd
                acc = spin[i] / Im[r, i] - Adot_qd[i]
                for j in range(i):
                    acc -= A[i, j] * qdd[j]
                a[r, i] = acc / gamma[r, i]
            for i in range(n):
                # semi-implicit Euler: velocities first, positions with the new velocities
                qd[r, i] += h * qdd[i]
                thd[r, i] += h * a[r, i]
                q[r, i] += h * qd[r, i]
                th[r, i] += h * thd[r, i]
