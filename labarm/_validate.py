"""Argument checks shared by every module: shapes, finiteness, rigid transforms.

These are cheap (a few microseconds) so the hot paths can afford them.
"""

from __future__ import annotations

import math
import numbers
from pathlib import Path

import numpy as np

from labarm.errors import InputError, LabarmError

__all__ = ["as_float_array", "check_trailing_shape", "check_finite", "check_rigid", "check_q", "read_text", "check_number", "check_int", "check_bool"]


def as_float_array(name: str, x) -> np.ndarray:
    """``x`` as a float64 array, or an `InputError` naming ``name``."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:  # OverflowError: an int beyond float range
        raise InputError(f"{name}: expected a numeric array, got {type(x).__name__} ({exc})") from None
    return a


def check_trailing_shape(name: str, a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Require ``a.shape`` to end with ``shape``; leading batch axes are allowed."""
    k = len(shape)
    if a.ndim < k or tuple(a.shape[a.ndim - k:]) != tuple(shape):
        want = "(..., " + ", ".join(str(s) for s in shape) + ")"
        raise InputError(f"{name}: expected shape {want}, got {a.shape}")
    return a


def check_finite(name: str, a: np.ndarray) -> np.ndarray:
    if not np.isfinite(a).all():
        bad = int(np.size(a) - np.count_nonzero(np.isfinite(a)))
        raise InputError(f"{name}: contains {bad} NaN/inf value(s); all entries must be finite")
    return a


def check_rigid(name: str, T, atol: float = 1e-6) -> np.ndarray:
    """A (..., 4, 4) homogeneous rigid transform: orthonormal rotation, det +1, last row 0 0 0 1."""
    T = check_finite(name, check_trailing_shape(name, as_float_array(name, T), (4, 4)))
    R = T[..., :3, :3]
    with np.errstate(over="ignore", invalid="ignore"):  # huge entries: the check fails, quietly
        err_orth = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(initial=0.0)
        det = np.linalg.det(R)
    bottom = np.abs(T[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(initial=0.0)
    if not np.isfinite(err_orth):
        err_orth = np.inf
    if err_orth > atol or np.any(det <= 0) or bottom > atol:
        raise InputError(
            f"{name}: not a rigid transform (|RᵀR − I| = {err_orth:.2e}, det R min = "
            f"{np.min(det):.3g}, bottom-row error = {bottom:.2e}); expected R ∈ SO(3) and "
            "last row [0, 0, 0, 1]"
        )
    return T


def check_q(name: str, q, n: int) -> np.ndarray:
    """Joint vector(s) of shape (n,) or (..., n), finite."""
    q = as_float_array(name, q)
    if q.ndim == 0 or q.shape[-1] != n:
        raise InputError(f"{name}: expected shape ({n},) or (..., {n}) for a {n}-joint robot, got {q.shape}")
    return check_finite(name, q)


def read_text(path, what: str, error: type[LabarmError] = InputError) -> str:
    """The UTF-8 text of the file ``path``, or ``error`` naming ``what`` and why it cannot be read.

    Missing files, folders, unreadable files and bytes that are not UTF-8 all become one clear
    exception of the caller's family (``InputError``, ``ModelError``, ``ScenarioError``) instead
    of ``FileNotFoundError`` or ``UnicodeDecodeError``.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise error(f"{what}: {p} does not exist") from None
    except IsADirectoryError:
        raise error(f"{what}: {p} is a folder, not a file") from None
    except OSError as exc:
        raise error(f"{what}: cannot read {p} ({exc.strerror or exc})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what}: {p} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})") from None


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    def fmt(v: float) -> str:
        return "∞" if v == math.inf else "−∞" if v == -math.inf else f"{v:g}"

    return f"{'(' if lo_open or lo == -math.inf else '['}{fmt(lo)}, {fmt(hi)}{')' if hi_open or hi == math.inf else ']'}"


def check_number(name: str, x, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False, hi_open: bool = False, unit: str = "", allow_inf: bool = False) -> float:
    """A real scalar (Python or numpy, not bool) in the interval lo … hi as a float, or an
    `InputError` naming ``name`` and the allowed interval. NaN is never allowed; ±inf only
    with ``allow_inf`` (and then only if the interval holds it)."""
    unit_s = f" {unit}" if unit else ""
    iv = _interval(lo, hi, lo_open, hi_open)
    if allow_inf and hi == math.inf and not hi_open:
        iv = iv[:-1] + "]"
    want = f"a {'' if allow_inf else 'finite '}number in {iv}{unit_s}"
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (numbers.Real, np.floating, np.integer)):
        raise InputError(f"{name}: expected {want}, got {type(x).__name__} {x!r}")
    try:
        v = float(x)
    except OverflowError:  # an int beyond float range
        v = math.inf if x > 0 else -math.inf
    ok = not math.isnan(v) and (allow_inf or math.isfinite(v))
    ok = ok and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        raise InputError(f"{name}: expected {want}, got {x!r}")
    return v


def check_int(name: str, x, lo: int | None = None, hi: int | None = None) -> int:
    """An integer (Python or numpy, not bool) in lo … hi, or an `InputError` naming ``name``
    and the allowed range."""
    rng = f"{'−∞' if lo is None else lo} … {'∞' if hi is None else hi}"
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (numbers.Integral, np.integer)):
        raise InputError(f"{name}: expected an integer in {rng}, got {type(x).__name__} {x!r}")
    v = int(x)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise InputError(f"{name}: expected an integer in {rng}, got {v}")
    return v


def check_bool(name: str, x) -> bool:
    """True or False (Python or numpy bool), or an `InputError` naming ``name``."""
    if not isinstance(x, (bool, np.bool_)):
        raise InputError(f"{name}: expected True or False, got {type(x).__name__} {x!r}")
    return bool(x)
