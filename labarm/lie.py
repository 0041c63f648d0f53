"""SO(3) and SE(3): pure functions over arrays with leading batch axes.

Conventions (labarm-wide):

* twists are 6-vectors ``(v, ω)`` — linear first, angular second, as the paper's eq. 14;
* ``T_a_b`` maps coordinates in frame *b* into frame *a*;
* quaternions are ``(w, x, y, z)`` (MuJoCo's order); ROS's ``(x, y, z, w)`` goes through
  :func:`quat_wxyz_from_xyzw` / :func:`quat_xyzw_from_wxyz`;
* roll-pitch-yaw is the URDF/ROS convention: fixed-axis X-Y-Z, i.e.
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``. The paper's eq. v7 is not a standard convention;
  labarm uses this one everywhere and prints degrees only in tables.

Every function accepts shapes ``(..., 3)``, ``(..., 3, 3)``, ``(..., 4, 4)`` or ``(..., 6)``
and broadcasts over the leading axes, so a batch of 10⁶ poses is the same call as one.
The logarithms are exact near θ = 0 (Taylor series) and near θ = π (through the quaternion,
which has no singularity there).
"""

from __future__ import annotations

import numpy as np

from labarm._validate import as_float_array, check_finite, check_rigid, check_trailing_shape
from labarm.errors import InputError

__all__ = [
    "skew",
    "unskew",
    "so3_exp",
    "so3_log",
    "se3_exp",
    "se3_log",
    "make_transform",
    "inverse",
    "adjoint",
    "pose_error",
    "rotation_angle",
    "rotation_distance",
    "project_to_so3",
    "rot_x",
    "rot_y",
    "rot_z",
    "quat_from_matrix",
    "matrix_from_quat",
    "rpy_from_matrix",
    "matrix_from_rpy",
    "quat_wxyz_from_xyzw",
    "quat_xyzw_from_wxyz",
    "transform_points",
    "interpolate",
]

_SMALL = 1e-6  # below this angle (rad) the closed forms switch to Taylor series


def _vec(name: str, x, n: int) -> np.ndarray:
    return check_finite(name, check_trailing_shape(name, as_float_array(name, x), (n,)))


def _mat(name: str, x, n: int) -> np.ndarray:
    return check_finite(name, check_trailing_shape(name, as_float_array(name, x), (n, n)))


def skew(w) -> np.ndarray:
    """[w]: (..., 3) → (..., 3, 3) with ``skew(w) @ u == cross(w, u)``."""
    w = _vec("w", w, 3)
    z = np.zeros(w.shape[:-1])
    x, y, zz = w[..., 0], w[..., 1], w[..., 2]
    return np.stack(
        [np.stack([z, -zz, y], -1), np.stack([zz, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def unskew(W) -> np.ndarray:
    """Inverse of :func:`skew` (antisymmetric part): (..., 3, 3) → (..., 3)."""
    W = _mat("W", W, 3)
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], -1
    )


def _exp_coeffs(theta: np.ndarray):
    """sin θ/θ, (1 − cos θ)/θ², (θ − sin θ)/θ³ with series near 0."""
    t2 = theta * theta
    small = theta < _SMALL
    ts = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(ts)) / (ts * ts))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (ts - np.sin(ts)) / (ts * ts * ts))
    return a, b, c


def so3_exp(rotvec) -> np.ndarray:
    """Rodrigues (paper eq. 1): rotation vector ω̂θ (..., 3) → R (..., 3, 3)."""
    rotvec = _vec("rotvec", rotvec, 3)
    theta = np.linalg.norm(rotvec, axis=-1)
    a, b, _ = _exp_coeffs(theta)
    K = skew(rotvec)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def quat_from_matrix(R) -> np.ndarray:
    """Rotation matrix (..., 3, 3) → unit quaternion (w, x, y, z) with w ≥ 0 (Shepperd's method)."""
    R = _mat("R", R, 3)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    # 4·(candidate component)² for w, x, y, z; pick the largest for stability
    cand = np.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    k = np.argmax(cand, axis=-1)
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], -1)[..., 0], 1e-300))
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    s21, s02, s10 = R[..., 2, 1] + R[..., 1, 2], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 0] + R[..., 0, 1]
    q0 = np.stack([s / 4, d21 / s, d02 / s, d10 / s], -1)
    q1 = np.stack([d21 / s, s / 4, s10 / s, s02 / s], -1)
    q2 = np.stack([d02 / s, s10 / s, s / 4, s21 / s], -1)
    q3 = np.stack([d10 / s, s02 / s, s21 / s, s / 4], -1)
    q = np.choose(k[..., None], [q0, q1, q2, q3])
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def matrix_from_quat(q) -> np.ndarray:
    """Quaternion (w, x, y, z) (..., 4), normalized first → rotation matrix (..., 3, 3)."""
    q = _vec("quat_wxyz", q, 4)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise InputError("quat_wxyz: zero-norm quaternion; expected a non-zero (w, x, y, z)")
    w, x, y, z = np.moveaxis(q / n, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def so3_log(R) -> np.ndarray:
    """R (..., 3, 3) → rotation vector ω̂θ (..., 3) with θ ∈ [0, π]; exact near 0 and π."""
    q = quat_from_matrix(R)
    w = q[..., 0]
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    # θ = 2 atan2(|v|, w); factor θ/|v| → 2/w as |v| → 0 (no cancellation either way)
    small = s < 1e-12
    factor = np.where(small, 2.0 / np.where(small, w, 1.0), 2.0 * np.arctan2(s, w) / np.where(small, 1.0, s))
    return factor[..., None] * v


def rotation_angle(R) -> np.ndarray:
    """Angle θ ∈ [0, π] of a rotation (..., 3, 3)."""
    q = quat_from_matrix(R)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), q[..., 0])


def rotation_distance(R_a, R_b) -> np.ndarray:
    """Geodesic angle between two rotations, rad."""
    R_a, R_b = _mat("R_a", R_a, 3), _mat("R_b", R_b, 3)
    return rotation_angle(np.swapaxes(R_a, -1, -2) @ R_b)


def make_transform(R=None, p=None) -> np.ndarray:
    """Assemble (..., 4, 4) from R (..., 3, 3) and p (..., 3); either may be omitted."""
    R = np.eye(3) if R is None else _mat("R", R, 3)
    p = np.zeros(3) if p is None else _vec("p", p, 3)
    batch = np.broadcast_shapes(R.shape[:-2], p.shape[:-1])
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def se3_exp(xi) -> np.ndarray:
    """Twist ξθ = (v, ω) (..., 6) → T (..., 4, 4) (Modern Robotics eq. 3.88; the paper's eq. 2
    misprints the bracket: the translation is (Iθ + (1 − cos θ)[ω] + (θ − sin θ)[ω]²) v)."""
    xi = _vec("xi", xi, 6)
    v, w = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(w, axis=-1)
    a, b, c = _exp_coeffs(theta)
    K = skew(w)
    K2 = K @ K
    R = np.eye(3) + a[..., None, None] * K + b[..., None, None] * K2
    V = np.eye(3) + b[..., None, None] * K + c[..., None, None] * K2
    return make_transform(R, (V @ v[..., None])[..., 0])


def se3_log(T) -> np.ndarray:
    """T (..., 4, 4) → twist (v, ω) (..., 6) with |ω| ∈ [0, π]."""
    T = check_rigid("T", T)
    w = so3_log(T[..., :3, :3])
    theta = np.linalg.norm(w, axis=-1)
    small = theta < 1e-4
    ts = np.where(small, 1.0, theta)
    # V⁻¹ = I − ½[φ] + β[φ]², β = (1 − (θ/2)·cot(θ/2)) / θ²  → 1/12 + θ²/720 near 0
    half = ts / 2.0
    beta = np.where(small, 1.0 / 12.0 + theta**2 / 720.0, (1.0 - half * np.cos(half) / np.sin(half)) / (ts * ts))
    K = skew(w)
    Vinv = np.eye(3) - 0.5 * K + beta[..., None, None] * (K @ K)
    v = (Vinv @ T[..., :3, 3:4])[..., 0]
    return np.concatenate([v, w], -1)


def inverse(T) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4): [Rᵀ, −Rᵀp]."""
    T = _mat("T", T, 4)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_transform(Rt, -(Rt @ T[..., :3, 3:4])[..., 0])


def adjoint(T) -> np.ndarray:
    """Adjoint (..., 6, 6) for twists ordered (v, ω): Ad_T = [[R, [p]R], [0, R]]."""
    T = _mat("T", T, 4)
    R = T[..., :3, :3]
    A = np.zeros(T.shape[:-2] + (6, 6))
    A[..., :3, :3] = R
    A[..., 3:, 3:] = R
    A[..., :3, 3:] = skew(T[..., :3, 3]) @ R
    return A


def pose_error(T_current, T_target) -> np.ndarray:
    """6-D error (..., 6) = (p_target − p_current, log(R_target R_currentᵀ)), both in the base
    frame: the error a world-aligned point Jacobian maps joint steps onto (paper eq. 24/47,
    with orientation from the SO(3) log instead of Euler-angle differences)."""
    T_current = _mat("T_current", T_current, 4)
    T_target = _mat("T_target", T_target, 4)
    dp = T_target[..., :3, 3] - T_current[..., :3, 3]
    dR = T_target[..., :3, :3] @ np.swapaxes(T_current[..., :3, :3], -1, -2)
    return np.concatenate([dp, so3_log(dR)], -1)


def project_to_so3(M) -> np.ndarray:
    """Nearest rotation (Frobenius) to a (..., 3, 3) matrix, via SVD with det fixed to +1."""
    M = _mat("M", M, 3)
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones(M.shape[:-2] + (3,))
    D[..., 2] = np.where(d == 0, 1.0, d)
    return (U * D[..., None, :]) @ Vt


def _rot(axis: int, angle) -> np.ndarray:
    a = check_finite("angle", as_float_array("angle", angle))
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    if axis == 0:
        rows = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == 1:
        rows = [[c, z, s], [z, o, z], [-s, z, c]]
    else:
        rows = [[c, -s, z], [s, c, z], [z, z, o]]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def rot_x(angle) -> np.ndarray:
    """Rotation about x by ``angle`` rad; broadcasts over the shape of ``angle``."""
    return _rot(0, angle)


def rot_y(angle) -> np.ndarray:
    """Rotation about y by ``angle`` rad."""
    return _rot(1, angle)


def rot_z(angle) -> np.ndarray:
    """Rotation about z by ``angle`` rad."""
    return _rot(2, angle)


def matrix_from_rpy(rpy) -> np.ndarray:
    """(roll, pitch, yaw) rad (..., 3) → R = Rz(yaw) Ry(pitch) Rx(roll) (URDF convention)."""
    rpy = _vec("rpy", rpy, 3)
    return rot_z(rpy[..., 2]) @ rot_y(rpy[..., 1]) @ rot_x(rpy[..., 0])


def rpy_from_matrix(R) -> np.ndarray:
    """R (..., 3, 3) → (roll, pitch, yaw) rad with pitch ∈ [−π/2, π/2]; at gimbal lock
    (|pitch| = π/2) roll is set to 0 and yaw carries the whole rotation about z."""
    R = _mat("R", R, 3)
    sp = np.clip(-R[..., 2, 0], -1.0, 1.0)
    pitch = np.arcsin(sp)
    cp = np.hypot(R[..., 0, 0], R[..., 1, 0])
    lock = cp < 1e-9
    roll = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    return np.stack([roll, pitch, yaw], -1)


def quat_wxyz_from_xyzw(q_xyzw) -> np.ndarray:
    """ROS order (x, y, z, w) → labarm/MuJoCo order (w, x, y, z)."""
    q = _vec("q_xyzw", q_xyzw, 4)
    return np.concatenate([q[..., 3:], q[..., :3]], -1)


def quat_xyzw_from_wxyz(q_wxyz) -> np.ndarray:
    """labarm/MuJoCo order (w, x, y, z) → ROS order (x, y, z, w)."""
    q = _vec("q_wxyz", q_wxyz, 4)
    return np.concatenate([q[..., 1:], q[..., :1]], -1)


def transform_points(T_a_b, p_b) -> np.ndarray:
    """Map points (..., 3) given in frame b into frame a."""
    T_a_b = _mat("T_a_b", T_a_b, 4)
    p_b = _vec("p_b", p_b, 3)
    return (T_a_b[..., :3, :3] @ p_b[..., None])[..., 0] + T_a_b[..., :3, 3]


def interpolate(T_a, T_b, s) -> np.ndarray:
    """Geodesic interpolation on SE(3) (rotation slerp, linear translation); s ∈ [0, 1]."""
    T_a, T_b = _mat("T_a", T_a, 4), _mat("T_b", T_b, 4)
    s = check_finite("s", as_float_array("s", s))
    R_a = T_a[..., :3, :3]
    dw = so3_log(np.swapaxes(R_a, -1, -2) @ T_b[..., :3, :3])
    R = R_a @ so3_exp(s[..., None] * dw)
    p = (1 - s)[..., None] * T_a[..., :3, 3] + s[..., None] * T_b[..., :3, 3]
    return make_transform(R, p)
