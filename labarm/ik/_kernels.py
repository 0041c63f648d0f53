"""Numba kernels of the IK solvers: one pass of FK + point Jacobian, the SO(3) log, the step
rule of every method, the solve loop with restarts, and the differential step.

Everything here works on plain arrays; the public functions in :mod:`labarm.ik` validate
input and wrap results. The FK below is the same product of exponentials as
:mod:`labarm.kinematics` (paper eq. 3–4, 17–19), specialised to one configuration and the
point Jacobian so that one IK iteration costs about a microsecond; the tests check it against
:func:`labarm.kinematics.fk_jacobian` and pinocchio.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit, objmode

from labarm.kinematics import chain_step, compose_into, space_column, space_to_point

# method codes
DLS, PINV, TRANSPOSE, SDLS, ADAPTIVE = 0, 1, 2, 3, 4
# status codes
CONVERGED, LOCAL_MINIMUM, TIME_BUDGET, MAX_ITERATIONS = 0, 1, 2, 3
# indices into the float parameter vector
P_TOL_POS, P_TOL_ROT, P_MAX_STEP, P_DAMP_GAIN, P_DAMP_CONST, P_DAMP_MODE = 0, 1, 2, 3, 4, 5
P_PINV_CUTOFF, P_SDLS_GAMMA, P_AD_SIGMA, P_AD_LAMBDA, P_NS_GAIN, P_LIM_GAIN = 6, 7, 8, 9, 10, 11
P_STALL_WINDOW, P_MIN_PROGRESS, P_TIME_BUDGET, P_USE_REST, P_AD_LMIN, P_POLISH = 12, 13, 14, 15, 16, 17
P_CLAMP, P_CLOCK = 18, 19
N_PARAMS = 20


@njit(cache=True, nogil=True)
def rigid_ok(T, atol):  # pragma: no cover - compiled
    """True when T (4, 4) is finite, R orthonormal within atol, det R > 0, last row 0 0 0 1
    (the fast path of :func:`labarm._validate.check_rigid`, which builds the message)."""
    for a in range(4):
        for b in range(4):
            if not math.isfinite(T[a, b]):
                return False
    if abs(T[3, 0]) > atol or abs(T[3, 1]) > atol or abs(T[3, 2]) > atol or abs(T[3, 3] - 1.0) > atol:
        return False
    for a in range(3):
        for b in range(3):
            s = T[0, a] * T[0, b] + T[1, a] * T[1, b] + T[2, a] * T[2, b]
            if abs(s - (1.0 if a == b else 0.0)) > atol:
                return False
    det = (T[0, 0] * (T[1, 1] * T[2, 2] - T[1, 2] * T[2, 1]) - T[0, 1] * (T[1, 0] * T[2, 2] - T[1, 2] * T[2, 0])
           + T[0, 2] * (T[1, 0] * T[2, 1] - T[1, 1] * T[2, 0]))
    return det > 0.0


@njit(cache=True, nogil=True)
def q_ok(q, lo, hi, tol):  # pragma: no cover - compiled
    """True when every q_i is finite and within [lo_i − tol, hi_i + tol]."""
    for j in range(q.shape[0]):
        x = q[j]
        if not math.isfinite(x) or x < lo[j] - tol or x > hi[j] + tol:
            return False
    return True


@njit(cache=True, nogil=True)
def fk_point(q, v, w, M, T, J):  # pragma: no cover - compiled
    """T (4, 4) ← pose of the end effector at q (n,); J (6, n) ← point Jacobian (ṗ, ω).

    v, w: (n, 3) linear and angular parts of the space screw axes; M (4, 4) home pose.
    The chain pass is :mod:`labarm.kinematics`' own compiled building blocks; T's top rows
    accumulate the product of exponentials (no allocation)."""
    n = q.shape[0]
    for a in range(3):
        for b in range(4):
            T[a, b] = 1.0 if a == b else 0.0
    for i in range(n):
        space_column(T, v[i], w[i], J, i)
        chain_step(T, q[i], v[i], w[i])
    compose_into(T, M, T)
    space_to_point(T, J, n)


@njit(cache=True, nogil=True)
def pose_error(T, Tt, e):  # pragma: no cover - compiled
    """e (6,) ← (p_t − p, log(R_t Rᵀ)) (the same as :func:`labarm.lie.pose_error`).

    Returns (|Δp| m, |log| rad). The log goes through the quaternion (Shepperd's method),
    exact near 0 and π."""
    # D = R_t Rᵀ
    D00 = Tt[0, 0] * T[0, 0] + Tt[0, 1] * T[0, 1] + Tt[0, 2] * T[0, 2]
    D01 = Tt[0, 0] * T[1, 0] + Tt[0, 1] * T[1, 1] + Tt[0, 2] * T[1, 2]
    D02 = Tt[0, 0] * T[2, 0] + Tt[0, 1] * T[2, 1] + Tt[0, 2] * T[2, 2]
    D10 = Tt[1, 0] * T[0, 0] + Tt[1, 1] * T[0, 1] + Tt[1, 2] * T[0, 2]
    D11 = Tt[1, 0] * T[1, 0] + Tt[1, 1] * T[1, 1] + Tt[1, 2] * T[1, 2]
    D12 = Tt[1, 0] * T[2, 0] + Tt[1, 1] * T[2, 1] + Tt[1, 2] * T[2, 2]
    D20 = Tt[2, 0] * T[0, 0] + Tt[2, 1] * T[0, 1] + Tt[2, 2] * T[0, 2]
    D21 = Tt[2, 0] * T[1, 0] + Tt[2, 1] * T[1, 1] + Tt[2, 2] * T[1, 2]
    D22 = Tt[2, 0] * T[2, 0] + Tt[2, 1] * T[2, 1] + Tt[2, 2] * T[2, 2]
    tr = D00 + D11 + D22
    if tr >= D00 and tr >= D11 and tr >= D22:
        s = 2.0 * math.sqrt(max(1.0 + tr, 1e-300))
        qw = 0.25 * s
        qx = (D21 - D12) / s
        qy = (D02 - D20) / s
        qz = (D10 - D01) / s
    elif D00 >= D11 and D00 >= D22:
        s = 2.0 * math.sqrt(max(1.0 + D00 - D11 - D22, 1e-300))
        qw = (D21 - D12) / s
        qx = 0.25 * s
        qy = (D01 + D10) / s
        qz = (D02 + D20) / s
    elif D11 >= D22:
        s = 2.0 * math.sqrt(max(1.0 + D11 - D00 - D22, 1e-300))
        qw = (D02 - D20) / s
        qx = (D01 + D10) / s
        qy = 0.25 * s
        qz = (D12 + D21) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 + D22 - D00 - D11, 1e-300))
        qw = (D10 - D01) / s
        qx = (D02 + D20) / s
        qy = (D12 + D21) / s
        qz = 0.25 * s
    if qw < 0.0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    vn = math.sqrt(qx * qx + qy * qy + qz * qz)
    if vn < 1e-12:
        f = 2.0 / max(qw, 1e-300)
    else:
        f = 2.0 * math.atan2(vn, qw) / vn
    e[0] = Tt[0, 3] - T[0, 3]
    e[1] = Tt[1, 3] - T[1, 3]
    e[2] = Tt[2, 3] - T[2, 3]
    e[3] = f * qx
    e[4] = f * qy
    e[5] = f * qz
    pos = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    rot = 2.0 * math.atan2(vn, qw)
    return pos, rot


@njit(cache=True, nogil=True)
def _chol_factor(A):  # pragma: no cover - compiled
    """In place: the lower triangle of A (m, m) ← its Cholesky factor L; False if A is not SPD."""
    m = A.shape[0]
    for i in range(m):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            if i == j:
                if s <= 1e-300:
                    return False
                A[i, i] = math.sqrt(s)
            else:
                A[i, j] = s / A[j, j]
    return True


@njit(cache=True, nogil=True)
def _chol_subst(L, b, x):  # pragma: no cover - compiled
    """x ← (L Lᵀ)⁻¹ b from the factor in the lower triangle of L (x may not alias b)."""
    m = L.shape[0]
    for i in range(m):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, m):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True, nogil=True)
def _chol_solve(A, b, x):  # pragma: no cover - compiled
    """x ← A⁻¹ b for a symmetric positive definite A (m, m), overwriting A with its factor;
    False if A is not SPD."""
    if not _chol_factor(A):
        return False
    _chol_subst(A, b, x)
    return True


@njit(cache=True, nogil=True)
def _jjt(J, lam2):  # pragma: no cover - compiled
    m, n = J.shape
    A = np.empty((m, m))
    for a in range(m):
        for b in range(a, m):
            s = 0.0
            for k in range(n):
                s += J[a, k] * J[b, k]
            A[a, b] = s
            A[b, a] = s
        A[a, a] += lam2
    return A


@njit(cache=True, nogil=True)
def svd_thin(J):  # pragma: no cover - compiled
    """Thin SVD of J (m, n), m ≤ n, by one-sided Jacobi (Hestenes) on Jᵀ: returns U (m, m),
    S (m,) (unsorted, ≥ 0) and Vt (m, n) with J = U diag(S) Vt; rows of Vt for S = 0 are 0.

    About 2 µs for 6×7, an order of magnitude below the LAPACK call from numba."""
    m, n = J.shape
    A = np.empty((n, m))  # A = Jᵀ, columns orthogonalised in place
    for i in range(m):
        for j in range(n):
            A[j, i] = J[i, j]
    U = np.eye(m)
    for _sweep in range(30):
        off = 0.0
        for p in range(m - 1):
            for q in range(p + 1, m):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for k in range(n):
                    ap = A[k, p]
                    aq = A[k, q]
                    alpha += ap * ap
                    beta += aq * aq
                    gamma += ap * aq
                if gamma == 0.0:
                    continue
                c_ = abs(gamma) / math.sqrt(alpha * beta) if alpha * beta > 0 else 0.0
                if c_ > off:
                    off = c_
                if c_ < 1e-13:
                    continue
                zeta = (beta - alpha) / (2.0 * gamma)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                cs = 1.0 / math.sqrt(1.0 + t * t)
                sn = cs * t
                for k in range(n):
                    ap = A[k, p]
                    aq = A[k, q]
                    A[k, p] = cs * ap - sn * aq
                    A[k, q] = sn * ap + cs * aq
                for k in range(m):
                    up = U[k, p]
                    uq = U[k, q]
                    U[k, p] = cs * up - sn * uq
                    U[k, q] = sn * up + cs * uq
        if off < 1e-13:
            break
    S = np.empty(m)
    Vt = np.zeros((m, n))
    for i in range(m):
        s2 = 0.0
        for k in range(n):
            s2 += A[k, i] * A[k, i]
        s = math.sqrt(s2)
        S[i] = s
        if s > 1e-300:
            for k in range(n):
                Vt[i, k] = A[k, i] / s
    return U, S, Vt


@njit(cache=True, nogil=True)
def _svd_damped(J, e, lam2, cutoff, dq):  # pragma: no cover - compiled
    """dq ← Σ σ_i/(σ_i² + λ²) (u_iᵀ e) v_i over σ_i > cutoff (the damped or, λ = 0, the
    truncated pseudoinverse). Returns σ_min."""
    U, S, Vt = svd_thin(J)
    m = S.shape[0]
    n = J.shape[1]
    for j in range(n):
        dq[j] = 0.0
    for i in range(m):
        if S[i] <= cutoff:
            continue
        a = 0.0
        for r in range(J.shape[0]):
            a += U[r, i] * e[r]
        c = a * S[i] / (S[i] * S[i] + lam2)
        for j in range(n):
            dq[j] += c * Vt[i, j]
    smin = S[0]
    for i in range(m):
        smin = min(smin, S[i])
    return smin


@njit(cache=True, nogil=True)
def dls_dq(J, e, alpha, dq):  # pragma: no cover - compiled
    """Paper eq. 44: dq ← Jᵀ (J Jᵀ + α² I)⁻¹ e."""
    A = _jjt(J, alpha * alpha)
    y = np.empty(J.shape[0])
    if not _chol_solve(A, e, y):
        _svd_damped(J, e, alpha * alpha, 1e-12, dq)
        return
    m, n = J.shape
    for j in range(n):
        s = 0.0
        for r in range(m):
            s += J[r, j] * y[r]
        dq[j] = s


@njit(cache=True, nogil=True)
def transpose_dq(J, e, dq):  # pragma: no cover - compiled
    """Jacobian transpose with Buss (2004) eq. 7 step: dq ← β Jᵀ e,
    β = ⟨e, J Jᵀ e⟩ / ⟨J Jᵀ e, J Jᵀ e⟩ (the step that minimises |e − β J Jᵀ e| to first order)."""
    m, n = J.shape
    for j in range(n):
        s = 0.0
        for r in range(m):
            s += J[r, j] * e[r]
        dq[j] = s
    num = 0.0
    den = 0.0
    for r in range(m):
        s = 0.0
        for j in range(n):
            s += J[r, j] * dq[j]
        num += e[r] * s
        den += s * s
    beta = num / den if den > 1e-300 else 0.0
    for j in range(n):
        dq[j] *= beta


@njit(cache=True, nogil=True)
def _clamp_max_abs(x, d):  # pragma: no cover - compiled
    mx = 0.0
    for j in range(x.shape[0]):
        mx = max(mx, abs(x[j]))
    if mx > d:
        f = d / mx
        for j in range(x.shape[0]):
            x[j] *= f


@njit(cache=True, nogil=True)
def sdls_dq(J, e, gamma_max, dq):  # pragma: no cover - compiled
    """Selectively damped least squares (Buss & Kim 2005) with two "end effectors": the
    position rows (0–2) and the orientation rows (3–5) of the point Jacobian."""
    U, S, Vt = svd_thin(J)
    m, n = J.shape
    rho = np.zeros(n)
    for j in range(n):
        rho[j] = math.sqrt(J[0, j] ** 2 + J[1, j] ** 2 + J[2, j] ** 2) + math.sqrt(J[3, j] ** 2 + J[4, j] ** 2 + J[5, j] ** 2)
    for j in range(n):
        dq[j] = 0.0
    phi = np.empty(n)
    for i in range(S.shape[0]):
        if S[i] <= 1e-12:
            continue
        a = 0.0
        for r in range(m):
            a += U[r, i] * e[r]
        Ni = math.sqrt(U[0, i] ** 2 + U[1, i] ** 2 + U[2, i] ** 2) + math.sqrt(U[3, i] ** 2 + U[4, i] ** 2 + U[5, i] ** 2)
        Mi = 0.0
        for j in range(n):
            Mi += abs(Vt[i, j]) * rho[j]
        Mi /= S[i]
        gi = gamma_max * min(1.0, Ni / Mi) if Mi > 0 else gamma_max
        for j in range(n):
            phi[j] = a / S[i] * Vt[i, j]
        _clamp_max_abs(phi, gi)
        for j in range(n):
            dq[j] += phi[j]
    _clamp_max_abs(dq, gamma_max)


@njit(cache=True, nogil=True)
def adaptive_dq(J, e, sigma0, lam_max, lam_min, dq):  # pragma: no cover - compiled
    """Damping that rises only near singularities (Nakamura & Hanafusa 1986, Chiaverini
    1997): λ² = λ_min² + λ_max² (1 − (σ_min/σ₀)²) when σ_min < σ₀, else λ_min²."""
    U, S, Vt = svd_thin(J)
    smin = S[0]
    for i in range(S.shape[0]):
        smin = min(smin, S[i])
    lam2 = lam_min * lam_min
    if smin < sigma0:
        r = smin / sigma0
        lam2 += lam_max * lam_max * (1.0 - r * r)
    m, n = J.shape
    for j in range(n):
        dq[j] = 0.0
    for i in range(S.shape[0]):
        a = 0.0
        for r_ in range(m):
            a += U[r_, i] * e[r_]
        d = S[i] * S[i] + lam2
        if d <= 1e-300:
            continue
        c = a * S[i] / d
        for j in range(n):
            dq[j] += c * Vt[i, j]
    return smin


@njit(cache=True, nogil=True)
def null_project(J, z, out):  # pragma: no cover - compiled
    """out ← (I − J⁺J) z, the component of z that J maps to zero: z − Jᵀ(JJᵀ + ε I)⁻¹ J z
    with ε = 1e-12 (so a singular J does not blow up), applied twice (one step of iterative
    refinement) so the residual |J out| is at round-off level even when J is ill-conditioned."""
    m, n = J.shape
    A = _jjt(J, 1e-12)
    Jz = np.empty(m)
    y = np.empty(m)
    for j in range(n):
        out[j] = z[j]
    if not _chol_factor(A):
        for j in range(n):
            out[j] = 0.0
        return
    for _ in range(2):
        for r in range(m):
            s = 0.0
            for j in range(n):
                s += J[r, j] * out[j]
            Jz[r] = s
        _chol_subst(A, Jz, y)
        for j in range(n):
            s = 0.0
            for r in range(m):
                s += J[r, j] * y[r]
            out[j] -= s


@njit(cache=True, nogil=True)
def secondary(q, q_rest, use_rest, rest_gain, mid, half_range, limit_gain, z):  # pragma: no cover - compiled
    """z ← rest_gain (q_rest − q) − limit_gain (q − mid)/half_range² (the gradient of
    Liégeois' joint-range criterion); unlimited joints have half_range = inf (no term)."""
    for j in range(q.shape[0]):
        s = 0.0
        if use_rest:
            s += rest_gain * (q_rest[j] - q[j])
        if limit_gain > 0.0 and math.isfinite(half_range[j]):
            s -= limit_gain * (q[j] - mid[j]) / (half_range[j] * half_range[j])
        z[j] = s


@njit(cache=True)
def _now(cpu):  # pragma: no cover - compiled
    """Wall-clock (perf_counter) or this thread's CPU time (thread_time), s."""
    if cpu:
        with objmode(t="float64"):
            t = time.thread_time()
    else:
        with objmode(t="float64"):
            t = time.perf_counter()
    return t


@njit(cache=True, nogil=True)
def _method_step(method, J, e, en, prm, dq):  # pragma: no cover - compiled
    if method == DLS:
        if prm[P_DAMP_MODE] == 0.0:
            # paper: α = gain·|e| + constant; inside the polish radius the constant is dropped
            # so the last steps are (nearly) undamped Newton steps
            alpha = prm[P_DAMP_GAIN] * en + (prm[P_DAMP_CONST] if en > prm[P_POLISH] else 1e-9)
        else:
            alpha = prm[P_DAMP_CONST]
        dls_dq(J, e, alpha, dq)
    elif method == PINV:
        _svd_damped(J, e, 0.0, prm[P_PINV_CUTOFF], dq)
    elif method == TRANSPOSE:
        transpose_dq(J, e, dq)
    elif method == SDLS:
        sdls_dq(J, e, prm[P_SDLS_GAMMA], dq)
    else:
        adaptive_dq(J, e, prm[P_AD_SIGMA], prm[P_AD_LAMBDA], prm[P_AD_LMIN], dq)


@njit(cache=True)
def solve_one(q0, Tt, v, w, M, lo, hi, mid, half_range, q_rest, method, prm, max_iter, max_restarts,
              pool, pool_start, q_out, trace_q, trace_e):  # pragma: no cover - compiled
    """The iteration of §4 for one target.

    Each iteration: e = pose error (eq. 47 with the SO(3) log); Δθ by ``method``
    (eq. 44 for DLS); β_h = T / max(T, max|Δθ_i|) (eq. 49); θ ← clip(θ + β_h Δθ) (eq. 50, the
    limits respected at every step). Stops on the tolerance, a local minimum (error reduced by
    less than ``min_progress`` over ``stall_window`` iterations: then a random restart from
    ``pool`` while restarts remain), the time budget or the iteration count (over all
    restarts). ``q_out`` receives the best configuration seen.

    Returns (status, iterations, restarts, position_error_m, rotation_error_rad, n_trace).
    """
    n = q0.shape[0]
    T = np.empty((4, 4))
    J = np.empty((6, n))
    e = np.empty(6)
    dq = np.empty(n)
    z = np.empty(n)
    nz = np.empty(n)
    q = q0.copy()
    tol_p = prm[P_TOL_POS]
    tol_r = prm[P_TOL_ROT]
    max_step = prm[P_MAX_STEP]
    window = int(prm[P_STALL_WINDOW])
    min_prog = prm[P_MIN_PROGRESS]
    budget = prm[P_TIME_BUDGET]
    use_ns = prm[P_NS_GAIN] > 0.0 or prm[P_LIM_GAIN] > 0.0
    use_rest = prm[P_USE_REST] > 0.0
    clamp_active = prm[P_CLAMP] > 0.0
    cpu_clock = prm[P_CLOCK] > 0.0
    Jw = np.empty((6, n))
    timed = math.isfinite(budget)
    deadline = _now(cpu_clock) + budget if timed else 0.0
    hist = np.empty(max(window, 1))
    best = np.inf
    best_p = np.inf
    best_r = np.inf
    for j in range(n):
        q_out[j] = q[j]
    ntrace = trace_q.shape[0]
    it = 0
    restarts = 0
    k = 0  # iteration within the current attempt
    status = MAX_ITERATIONS
    npool = pool.shape[0]
    while True:
        fk_point(q, v, w, M, T, J)
        pe, re = pose_error(T, Tt, e)
        en = 0.0
        for r in range(6):
            en += e[r] * e[r]
        en = math.sqrt(en)
        if it < ntrace:
            for j in range(n):
                trace_q[it, j] = q[j]
            trace_e[it] = en
        if en < best or (pe <= tol_p and re <= tol_r):
            best = en
            best_p = pe
            best_r = re
            for j in range(n):
                q_out[j] = q[j]
        if pe <= tol_p and re <= tol_r:
            status = CONVERGED
            best_p = pe
            best_r = re
            for j in range(n):
                q_out[j] = q[j]
            break
        if it >= max_iter:
            status = MAX_ITERATIONS
            break
        if timed and (it & 7) == 7 and _now(cpu_clock) > deadline:
            status = TIME_BUDGET
            break
        # local minimum: too little progress over the last `window` iterations
        if window > 0:
            if k >= window and en > (1.0 - min_prog) * hist[k % window]:
                if restarts >= max_restarts or npool == 0:
                    status = LOCAL_MINIMUM
                    break
                src = (pool_start + restarts) % npool
                for j in range(n):
                    q[j] = pool[src, j]
                restarts += 1
                k = 0
                continue
            hist[k % window] = en
        # step; joints at a limit that the step would push further out are taken out of J
        # and the step recomputed (active-set clamping), so the others take up the task
        if clamp_active:
            for j in range(n):
                for r in range(6):
                    Jw[r, j] = J[r, j]
        for _rep in range(3):
            _method_step(method, Jw if clamp_active else J, e, en, prm, dq)
            if use_ns:
                secondary(q, q_rest, use_rest, prm[P_NS_GAIN], mid, half_range, prm[P_LIM_GAIN], z)
                null_project(Jw if clamp_active else J, z, nz)
                for j in range(n):
                    dq[j] += nz[j]
            if not clamp_active:
                break
            blocked = False
            for j in range(n):
                if (q[j] <= lo[j] and dq[j] < 0.0) or (q[j] >= hi[j] and dq[j] > 0.0):
                    if Jw[0, j] != 0.0 or Jw[3, j] != 0.0 or Jw[1, j] != 0.0 or Jw[2, j] != 0.0 or Jw[4, j] != 0.0 or Jw[5, j] != 0.0:
                        blocked = True
                        for r in range(6):
                            Jw[r, j] = 0.0
                    dq[j] = 0.0
            if not blocked:
                break
        # eq. 49–50
        mx = 0.0
        for j in range(n):
            a = abs(dq[j])
            if a > mx:
                mx = a
        if not math.isfinite(mx):
            # cannot happen with finite input; treat as a stall rather than propagate NaN
            k = window
            it += 1
            continue
        beta = max_step / max(max_step, mx)
        for j in range(n):
            x = q[j] + beta * dq[j]
            if x < lo[j]:
                x = lo[j]
            elif x > hi[j]:
                x = hi[j]
            q[j] = x
        it += 1
        k += 1
    return status, it, restarts, best_p, best_r, min(it + 1, ntrace)


@njit(cache=True)
def solve_many(q0s, Tts, v, w, M, lo, hi, mid, half_range, q_rest, method, prm, max_iter, max_restarts,
               pool, q_out, status, iters, restarts, pos_err, rot_err):  # pragma: no cover - compiled
    """:func:`solve_one` over N targets (N, 4, 4) with seeds q0s (N, n); restart k of target
    i uses pool row (7·i + k) mod len(pool)."""
    N = Tts.shape[0]
    n = q0s.shape[1]
    tq = np.empty((0, n))
    te = np.empty(0)
    qo = np.empty(n)
    for i in range(N):
        s, it, rs, pe, re, _ = solve_one(q0s[i], Tts[i], v, w, M, lo, hi, mid, half_range, q_rest, method, prm,
                                         max_iter, max_restarts, pool, 7 * i, qo, tq, te)
        for j in range(n):
            q_out[i, j] = qo[j]
        status[i] = s
        iters[i] = it
        restarts[i] = rs
        pos_err[i] = pe
        rot_err[i] = re


@njit(cache=True, nogil=True)
def differential(q, twist, dt, v, w, M, lo, hi, qd_max, mid, half_range, q_rest, use_rest, rest_gain,
                 limit_gain, lam_min, lam_max, sigma0, margin, qd):  # pragma: no cover - compiled
    """qd (n,) ← joint velocity for the end-effector twist (6,) = (v, ω) (point Jacobian).

    1. Adaptive DLS: λ² = λ_min² + λ_max² (1 − (σ_min/σ₀)²) below σ₀.
    2. Null space: secondary velocity (rest posture, joint range) through I − J⁺J.
    3. Position limits: a joint whose velocity would leave [lo + margin, hi − margin] within
       dt (or move deeper into the margin) is saturated at its bound and the task is solved
       again with the remaining joints (saturation in the null space, Flacco et al. 2012).
    4. Velocity limits: uniform scaling s = min(1, min_i qd_max_i/|qd_i|), which keeps the
       direction, and keeps the position bounds because they contain 0.
    Returns (σ_min of the last Jacobian solved with, scale s applied, number saturated)."""
    n = q.shape[0]
    T = np.empty((4, 4))
    J = np.empty((6, n))
    fk_point(q, v, w, M, T, J)
    lower = np.empty(n)
    upper = np.empty(n)
    for j in range(n):
        a = (lo[j] + margin - q[j]) / dt
        b = (hi[j] - margin - q[j]) / dt
        lower[j] = min(a, 0.0)
        upper[j] = max(b, 0.0)
    sat = np.zeros(n, dtype=np.bool_)
    fixed = np.zeros(n)
    Jr = J.copy()
    tw = twist.copy()
    z = np.empty(n)
    nz = np.empty(n)
    smin = 0.0
    nsat = 0
    secondary(q, q_rest, use_rest, rest_gain, mid, half_range, limit_gain, z)
    use_ns = use_rest or limit_gain > 0.0
    for _ in range(n + 1):
        smin = adaptive_dq(Jr, tw, sigma0, lam_max, lam_min, qd)
        if use_ns:
            for j in range(n):
                if sat[j]:
                    z[j] = 0.0
            null_project(Jr, z, nz)
            for j in range(n):
                qd[j] += nz[j]
        for j in range(n):
            if sat[j]:
                qd[j] = fixed[j]
        worst = -1
        worst_v = 0.0
        for j in range(n):
            if sat[j]:
                continue
            over = 0.0
            if qd[j] < lower[j]:
                over = (lower[j] - qd[j])
            elif qd[j] > upper[j]:
                over = (qd[j] - upper[j])
            if over > worst_v:
                worst_v = over
                worst = j
        if worst < 0:
            break
        # saturate the worst offender and re-solve the task without it
        j = worst
        sat[j] = True
        nsat += 1
        fixed[j] = lower[j] if qd[j] < lower[j] else upper[j]
        for r in range(6):
            tw[r] -= J[r, j] * fixed[j]
            Jr[r, j] = 0.0
    # any joint still outside its position bound (all saturated): clip
    for j in range(n):
        if qd[j] < lower[j]:
            qd[j] = lower[j]
        elif qd[j] > upper[j]:
            qd[j] = upper[j]
    s = 1.0
    for j in range(n):
        a = abs(qd[j])
        if a * s > qd_max[j]:
            s = qd_max[j] / a
    for j in range(n):
        qd[j] *= s
    return smin, s, nsat
