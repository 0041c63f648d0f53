"""Options, argument checks and per-model constants shared by the IK solvers."""

from __future__ import annotations

import dataclasses
import math
import weakref
from dataclasses import dataclass

import numpy as np

from labarm._validate import as_float_array, check_finite, check_q, check_rigid
from labarm.errors import InputError
from labarm.ik import _kernels as K
from labarm.robot import RobotModel

__all__ = ["METHODS", "DAMPING_MODES", "IKOptions", "make_options", "model_constants", "check_target", "check_seed"]

METHODS = ("dls", "pinv", "transpose", "sdls", "adaptive")
METHOD_CODES = {"dls": K.DLS, "pinv": K.PINV, "transpose": K.TRANSPOSE, "sdls": K.SDLS, "adaptive": K.ADAPTIVE}
DAMPING_MODES = ("paper", "fixed")
STATUS_NAMES = {K.CONVERGED: "converged", K.LOCAL_MINIMUM: "local_minimum", K.TIME_BUDGET: "time_budget",
                K.MAX_ITERATIONS: "max_iterations"}


@dataclass(frozen=True)
class IKOptions:
    """Tunables of :func:`labarm.ik.solve` (all SI; defaults in brackets).

    Stopping criteria (paper §4, the four bullets):
        tol_position_m [1e-6]: converged when |p_target − p| ≤ this …
        tol_rotation_rad [1e-5]: … and the rotation angle of R_target Rᵀ ≤ this. Both are 10×
            tighter than the benchmark's check (1e-5 m, 1e-4 rad), so a converged result
            passes an independent FK check.
        stall_window [10], min_progress [0.05]: a *local minimum* is declared when the error
            norm |e| fell by less than ``min_progress`` (relative) over the last
            ``stall_window`` iterations; the solver then restarts from a random configuration
            uniform within the limits (the paper's "randomized pose vectors").
        restarts [200]: maximum number of random restarts.
        time_budget_s [0.005]: wall-clock budget per target (TRAC-IK's default timeout);
            ``math.inf`` disables it.
        budget_clock ["wall"]: "wall" (perf_counter, what a caller waits) or "cpu" (this
            thread's CPU time: a solve preempted by the OS on a loaded machine is not charged).
        max_iterations [2000]: iterations over all restarts.
    Step (eq. 48–50):
        max_step_rad [5° = 0.0873]: the threshold T of β_h = T / max(T, max|Δθ_i|).
        limit_clamping [True]: a joint at a limit that the step pushes further out is removed
            from J and the step recomputed (up to 3 passes), instead of only clipping θ.
    Damping (DLS, eq. 44 and the damping paragraph of §4):
        damping ["paper"]: "paper" → α = damping_gain · |e| + damping_constant each iteration
            (proportional to the size of the desired change plus a small constant); "fixed" →
            α = damping_constant.
        damping_gain [1.0]: the proportionality factor (1/m for the mixed m/rad error norm).
        damping_constant [None → chain_length_m / 100]: the paper's small constant.
        polish_below [1e-3]: once |e| is below this the constant is dropped (α = gain·|e|),
            so the final steps are Newton steps and converge quadratically even where J is
            ill-conditioned at the solution; None keeps the constant always (the paper
            literally; slower, see docs/ik.md).
    Other methods:
        pinv_cutoff [1e-9]: singular values at or below it are dropped by "pinv".
        sdls_gamma_max [π/4]: Buss & Kim's maximum joint change per iteration.
        adaptive_sigma [0.02], adaptive_lambda [0.02]: "adaptive" damps with
            λ² = λ_min² + λ_max²(1 − (σ_min/σ₀)²) only when σ_min < σ₀, with λ_min =
            ``adaptive_lambda_min`` [1e-4].
    Null space (redundancy resolution, never disturbing the primary task):
        q_rest [None], nullspace_gain [0.0]: pull toward a rest posture, projected by I − J⁺J.
        limit_gain [0.0]: push away from the joint limits (gradient of Liégeois' criterion).
    Randomness and diagnostics:
        rng [None]: numpy Generator for the restart configurations; None uses a fixed pool
            drawn once per model from ``default_rng(0)``, so results are reproducible.
        trace [False]: keep the configuration and error norm of every iteration in the result.
    """

    tol_position_m: float = 1e-6
    tol_rotation_rad: float = 1e-5
    max_iterations: int = 2000
    time_budget_s: float = 0.005
    budget_clock: str = "wall"
    max_step_rad: float = math.radians(5.0)
    limit_clamping: bool = True
    damping: str = "paper"
    damping_gain: float = 1.0
    damping_constant: float | None = None
    polish_below: float | None = 1e-3
    restarts: int = 200
    stall_window: int = 10
    min_progress: float = 0.05
    pinv_cutoff: float = 1e-9
    sdls_gamma_max: float = math.pi / 4
    adaptive_sigma: float = 0.02
    adaptive_lambda: float = 0.02
    adaptive_lambda_min: float = 1e-4
    q_rest: object = None
    nullspace_gain: float = 0.0
    limit_gain: float = 0.0
    rng: object = None
    trace: bool = False


_FIELDS = {f.name for f in dataclasses.fields(IKOptions)}
_POSITIVE = ("tol_position_m", "tol_rotation_rad", "max_step_rad", "time_budget_s", "sdls_gamma_max", "adaptive_sigma")
_NONNEG = ("damping_gain", "pinv_cutoff", "adaptive_lambda", "adaptive_lambda_min", "nullspace_gain", "limit_gain")


MAX_COUNT = 10_000_000  # max_iterations, restarts, stall_window (the kernels count in int64)
MAX_TRACE = 100_000  # iterations a trace may keep
_DEFAULT: IKOptions | None = None


def make_options(options: dict) -> IKOptions:
    """Validated :class:`IKOptions` from keyword options; unknown names raise `InputError`."""
    global _DEFAULT
    if not options:
        if _DEFAULT is None:
            _DEFAULT = _make_options({})
        return _DEFAULT
    # options of plain scalars (the common case) are validated once and cached
    if all(type(v) in _SCALARS for v in options.values()):
        key = tuple(sorted((k, type(v).__name__, v) for k, v in options.items()))
        o = _OPTION_CACHE.get(key)
        if o is None:
            o = _make_options(options)
            if len(_OPTION_CACHE) < 256:
                _OPTION_CACHE[key] = o
        return o
    return _make_options(options)


_SCALARS = {int, float, str, bool, type(None)}
_OPTION_CACHE: dict = {}


def _make_options(options: dict) -> IKOptions:
    unknown = set(options) - _FIELDS
    if unknown:
        raise InputError(f"options: unknown {sorted(unknown)}; allowed: {sorted(_FIELDS)}")
    o = IKOptions(**options)
    for name in _POSITIVE:
        x = getattr(o, name)
        if not isinstance(x, (int, float)) or isinstance(x, bool) or not (x > 0) or math.isnan(x):
            raise InputError(f"{name}: expected a number > 0, got {x!r}")
    for name in _NONNEG:
        x = getattr(o, name)
        if not isinstance(x, (int, float)) or isinstance(x, bool) or not (x >= 0) or not math.isfinite(x):
            raise InputError(f"{name}: expected a finite number ≥ 0, got {x!r}")
    for name in ("max_iterations", "restarts", "stall_window"):
        x = getattr(o, name)
        if not isinstance(x, (int, np.integer)) or isinstance(x, bool) or not 0 <= x <= MAX_COUNT:
            raise InputError(f"{name}: expected an integer in 0 … {MAX_COUNT}, got {x!r}")
    if not isinstance(o.trace, bool):
        raise InputError(f"trace: expected True or False, got {o.trace!r}")
    if o.trace and o.max_iterations > MAX_TRACE:
        raise InputError(f"max_iterations: at most {MAX_TRACE} with trace=True (every iteration is kept), got {o.max_iterations}")
    if not isinstance(o.budget_clock, str) or o.budget_clock not in ("wall", "cpu"):
        raise InputError(f"budget_clock: expected 'wall' or 'cpu', got {o.budget_clock!r}")
    if not isinstance(o.limit_clamping, bool):
        raise InputError(f"limit_clamping: expected True or False, got {o.limit_clamping!r}")
    if not isinstance(o.damping, str) or o.damping not in DAMPING_MODES:
        raise InputError(f"damping: expected one of {DAMPING_MODES}, got {o.damping!r}")
    if o.damping_constant is not None:
        x = o.damping_constant
        if not isinstance(x, (int, float)) or isinstance(x, bool) or not (x >= 0) or not math.isfinite(x):
            raise InputError(f"damping_constant: expected a finite number ≥ 0 or None, got {x!r}")
    if o.polish_below is not None:
        x = o.polish_below
        if not isinstance(x, (int, float)) or isinstance(x, bool) or not (x >= 0) or not math.isfinite(x):
            raise InputError(f"polish_below: expected a finite number ≥ 0 or None, got {x!r}")
    x = o.min_progress
    if not isinstance(x, (int, float, np.integer, np.floating)) or isinstance(x, bool) or not (0.0 <= x < 1.0):
        raise InputError(f"min_progress: expected 0 ≤ min_progress < 1, got {x!r}")
    if o.rng is not None and not isinstance(o.rng, np.random.Generator):
        raise InputError(f"rng: expected numpy.random.Generator or None, got {type(o.rng).__name__}")
    return o


@dataclass(frozen=True, eq=False)
class ModelConstants:
    """Contiguous arrays of a model the kernels need."""

    v: np.ndarray
    w: np.ndarray
    M: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    mid: np.ndarray
    half_range: np.ndarray
    qd_max: np.ndarray
    sample_lo: np.ndarray
    sample_hi: np.ndarray
    chain_length_m: float
    pool: np.ndarray  # (256, n) fixed restart configurations from default_rng(0)


_CACHE: weakref.WeakKeyDictionary[RobotModel, ModelConstants] = weakref.WeakKeyDictionary()
POOL_SIZE = 256


def model_constants(model: RobotModel) -> ModelConstants:
    """Per-model constants, computed once and cached (weakly) by model identity."""
    if not isinstance(model, RobotModel):
        raise InputError(f"robot: expected a labarm RobotModel, got {type(model).__name__}")
    c = _CACHE.get(model)
    if c is not None:
        return c
    S = model.screw_axes
    lo = np.ascontiguousarray(model.q_lower, dtype=np.float64)
    hi = np.ascontiguousarray(model.q_upper, dtype=np.float64)
    fin = np.isfinite(lo) & np.isfinite(hi)
    mid = np.where(fin, 0.5 * (np.where(fin, lo, 0) + np.where(fin, hi, 0)), 0.0)
    half = np.where(fin, 0.5 * (np.where(fin, hi, 1) - np.where(fin, lo, 0)), np.inf)
    s_lo = np.where(np.isfinite(lo), lo, -math.pi)
    s_hi = np.where(np.isfinite(hi), hi, math.pi)
    pool = np.random.default_rng(0).uniform(s_lo, s_hi, size=(POOL_SIZE, model.dof))
    c = ModelConstants(
        v=np.ascontiguousarray(S[:, :3]), w=np.ascontiguousarray(S[:, 3:]), M=np.ascontiguousarray(model.M),
        lo=lo, hi=hi, mid=np.ascontiguousarray(mid), half_range=np.ascontiguousarray(half),
        qd_max=np.ascontiguousarray(model.qd_max, dtype=np.float64), sample_lo=s_lo, sample_hi=s_hi,
        chain_length_m=float(model.chain_length_m), pool=np.ascontiguousarray(pool),
    )
    _CACHE[model] = c
    return c


def check_target(name: str, T) -> np.ndarray:
    """A single rigid transform (4, 4), finite, as a contiguous float64 array."""
    if isinstance(T, np.ndarray) and T.shape == (4, 4) and T.dtype == np.float64:
        T = np.ascontiguousarray(T)
        if K.rigid_ok(T, 1e-6):  # fast path (~1 µs); the slow path below words the error
            return T
    with np.errstate(over="ignore", invalid="ignore"):  # huge entries: a clear InputError, no warning
        T = check_rigid(name, T)
    if T.shape != (4, 4):
        raise InputError(f"{name}: expected shape (4, 4), got {T.shape}")
    return np.ascontiguousarray(T)


def check_seed(name: str, q, c: ModelConstants, n: int, shape: tuple[int, ...]) -> np.ndarray:
    """A joint vector (or stack) of exactly ``shape``, finite and within the limits."""
    if isinstance(q, np.ndarray) and q.shape == shape and q.ndim == 1 and q.dtype == np.float64:
        if K.q_ok(q, c.lo, c.hi, 0.0):  # fast path; the slow path below words the error
            return np.ascontiguousarray(q)
    q = check_q(name, q, n)
    if q.shape != shape:
        raise InputError(f"{name}: expected shape {shape}, got {q.shape}")
    tol = 1e-9
    bad = (q < c.lo - tol) | (q > c.hi + tol)
    if bad.any():
        idx = np.argwhere(bad)[0]
        j = int(idx[-1])
        raise InputError(
            f"{name}: joint {j} = {float(q[tuple(idx)]):.6g} rad is outside its limits "
            f"[{c.lo[j]:.6g}, {c.hi[j]:.6g}]; every seed must lie within the joint limits"
        )
    return np.ascontiguousarray(np.clip(q, c.lo, c.hi))


def check_vector(name: str, x, n: int) -> np.ndarray:
    a = check_finite(name, as_float_array(name, x))
    if a.shape != (n,):
        raise InputError(f"{name}: expected shape ({n},), got {a.shape}")
    return np.ascontiguousarray(a)


def param_vector(o: IKOptions, c: ModelConstants, use_rest: bool) -> np.ndarray:
    p = np.zeros(K.N_PARAMS)
    p[K.P_TOL_POS] = o.tol_position_m
    p[K.P_TOL_ROT] = o.tol_rotation_rad
    p[K.P_MAX_STEP] = o.max_step_rad
    p[K.P_DAMP_GAIN] = o.damping_gain
    p[K.P_DAMP_CONST] = (c.chain_length_m / 100.0) if o.damping_constant is None else o.damping_constant
    p[K.P_DAMP_MODE] = 0.0 if o.damping == "paper" else 1.0
    p[K.P_PINV_CUTOFF] = o.pinv_cutoff
    p[K.P_SDLS_GAMMA] = o.sdls_gamma_max
    p[K.P_AD_SIGMA] = o.adaptive_sigma
    p[K.P_AD_LAMBDA] = o.adaptive_lambda
    p[K.P_NS_GAIN] = o.nullspace_gain if use_rest else 0.0
    p[K.P_LIM_GAIN] = o.limit_gain
    p[K.P_STALL_WINDOW] = o.stall_window
    p[K.P_MIN_PROGRESS] = o.min_progress
    p[K.P_TIME_BUDGET] = o.time_budget_s
    p[K.P_USE_REST] = 1.0 if use_rest else 0.0
    p[K.P_AD_LMIN] = o.adaptive_lambda_min
    p[K.P_POLISH] = -1.0 if o.polish_below is None else o.polish_below
    p[K.P_CLAMP] = 1.0 if o.limit_clamping else 0.0
    p[K.P_CLOCK] = 1.0 if o.budget_clock == "cpu" else 0.0
    return p
