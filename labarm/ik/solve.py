"""``solve`` and ``solve_batch``: the iterative IK of paper §3.5/§4 with five step rules.

One iteration (numba, :func:`labarm.ik._kernels.solve_one`):

1. e = (p_t − p, log(R_t Rᵀ)) — eq. 24/47 with the orientation from the SO(3) log instead
   of Euler-angle differences; J = the point Jacobian (ṗ, ω) at q (see docs/ik.md for why
   this, and not J_s, is the Jacobian consistent with this error).
2. Δθ from the method: "dls" Jᵀ(JJᵀ + α²I)⁻¹e (eq. 44) with α = gain·|e| + L/100 ("paper")
   or a fixed α; "pinv" α = 0 (truncated SVD); "transpose" βJᵀe with Buss' step β;
   "sdls" Buss & Kim's selectively damped least squares; "adaptive" damping that rises only
   when σ_min(J) falls below a threshold.
3. Optional null-space term (I − J⁺J) z (rest posture, joint-range) — redundancy resolution.
4. β_h = T / max(T, max|Δθ_i|), T = 5° (eq. 49); θ ← clip(θ + β_hΔθ) (eq. 50).
5. Stop on the tolerance, a local minimum (→ random restart within limits while restarts
   remain), the time budget or the iteration count.
"""

from __future__ import annotations

import time

import numpy as np

from labarm._validate import as_float_array, check_rigid
from labarm.errors import InputError
from labarm.ik import _kernels as K
from labarm.ik.common import (
    METHOD_CODES,
    METHODS,
    STATUS_NAMES,
    check_seed,
    check_target,
    make_options,
    model_constants,
    param_vector,
)
from labarm.ik.result import IKBatchResult, IKResult
from labarm.robot import RobotModel

__all__ = ["solve", "solve_batch"]

_REASON_ARRAY = np.array([STATUS_NAMES[i] for i in range(4)], dtype=object)


def _method(method) -> int:
    code = METHOD_CODES.get(method) if isinstance(method, str) else None
    if code is None:
        raise InputError(f"method: expected one of {METHODS}, got {method!r}")
    return code


def _pool(o, c, n_needed: int) -> np.ndarray:
    if o.rng is None:
        return c.pool
    size = max(1, min(n_needed, 4096))
    return np.ascontiguousarray(o.rng.uniform(c.sample_lo, c.sample_hi, size=(size, c.lo.shape[0])))


def _rest(o, c, n):
    if o.q_rest is None:
        return np.zeros(n), False
    return check_seed("q_rest", o.q_rest, c, n, (n,)), o.nullspace_gain > 0


def solve(robot: RobotModel, T_target, q0=None, method: str = "dls", **options) -> IKResult:
    """Joint configuration reaching the end-effector pose ``T_target``.

    Args:
        robot: the arm (its end effector is the tool when one is attached, else the flange).
        T_target: (4, 4) desired pose T_base_ee (rigid, finite).
        q0: (n,) seed within the limits; None → the mid-range configuration ``robot.q_mid``.
        method: "dls" (paper, eq. 44), "pinv", "transpose", "sdls" or "adaptive".
        **options: see :class:`labarm.ik.IKOptions` (tolerances, max_iterations,
            time_budget_s, max_step_rad, damping, restarts, rng, null-space terms, trace).

    Returns:
        :class:`IKResult`; ``success=False`` with the closest configuration found and the
        stopping ``reason`` when the target is unreachable.

    Raises:
        InputError: NaN/inf or non-rigid target, q0 of the wrong shape or outside the limits,
            unknown method or option.
    """
    t0 = time.perf_counter()
    code = _method(method)
    o = make_options(options)
    c = model_constants(robot)
    n = c.lo.shape[0]
    Tt = check_target("T_target", T_target)
    q0 = c.mid.copy() if q0 is None else check_seed("q0", q0, c, n, (n,))
    q_rest, use_rest = _rest(o, c, n)
    prm = param_vector(o, c, use_rest)
    pool = _pool(o, c, o.restarts)
    q_out = np.empty(n)
    ntr = o.max_iterations + 1 if o.trace else 0
    trace_q = np.empty((ntr, n))
    trace_e = np.empty(ntr)
    status, it, rs, pe, re, nt = K.solve_one(q0, Tt, c.v, c.w, c.M, c.lo, c.hi, c.mid, c.half_range, q_rest, code, prm,
                                            o.max_iterations, o.restarts, pool, 0, q_out, trace_q, trace_e)
    return IKResult(
        q=q_out, success=status == K.CONVERGED, iterations=int(it), position_error_m=float(pe),
        rotation_error_rad=float(re), reason=STATUS_NAMES[status], restarts=int(rs),
        time_s=time.perf_counter() - t0, method=method,
        trace_q=trace_q[:nt] if o.trace else np.zeros((0, n)), trace_error=trace_e[:nt] if o.trace else np.zeros(0),
    )


def solve_batch(robot: RobotModel, T_targets, q0=None, method: str = "dls", **options) -> IKBatchResult:
    """:func:`solve` over N targets in one compiled loop (no Python per target).

    Args:
        T_targets: (N, 4, 4) rigid transforms.
        q0: None (mid-range for all), (n,) one seed for all, or (N, n) one seed per target.
        method, **options: as :func:`solve` (``trace`` is not available here); the time
            budget applies to each target.

    Returns:
        :class:`IKBatchResult` with arrays q (N, n), success, iterations, restarts,
        position_error_m, rotation_error_rad, reason (N,).
    """
    t0 = time.perf_counter()
    code = _method(method)
    o = make_options(options)
    if o.trace:
        raise InputError("trace: not available in solve_batch; use solve(..., trace=True) per target")
    c = model_constants(robot)
    n = c.lo.shape[0]
    with np.errstate(over="ignore", invalid="ignore"):
        Tts = check_rigid("T_targets", T_targets)
    if Tts.ndim != 3:
        raise InputError(f"T_targets: expected shape (N, 4, 4), got {Tts.shape}")
    N = Tts.shape[0]
    if q0 is None:
        q0s = np.broadcast_to(c.mid, (N, n))
    else:
        qa = as_float_array("q0", q0)
        if qa.ndim == 1:
            q0s = np.broadcast_to(check_seed("q0", qa, c, n, (n,)), (N, n))
        else:
            q0s = check_seed("q0", qa, c, n, (N, n))
    q0s = np.ascontiguousarray(q0s)
    Tts = np.ascontiguousarray(Tts)
    q_rest, use_rest = _rest(o, c, n)
    prm = param_vector(o, c, use_rest)
    pool = _pool(o, c, max(256, min(4096, N)))
    q_out = np.empty((N, n))
    status = np.empty(N, dtype=np.int64)
    iters = np.empty(N, dtype=np.int64)
    restarts = np.empty(N, dtype=np.int64)
    pe = np.empty(N)
    re = np.empty(N)
    if N:
        K.solve_many(q0s, Tts, c.v, c.w, c.M, c.lo, c.hi, c.mid, c.half_range, q_rest, code, prm,
                     o.max_iterations, o.restarts, pool, q_out, status, iters, restarts, pe, re)
    return IKBatchResult(
        q=q_out, success=status == K.CONVERGED, iterations=iters, position_error_m=pe, rotation_error_rad=re,
        reason=_REASON_ARRAY[status] if N else np.zeros(0, dtype=object), restarts=restarts,
        time_s=time.perf_counter() - t0, method=method,
    )
