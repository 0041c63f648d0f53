"""Checks for the single-step functions: J (6, n) and e (6,)."""

from __future__ import annotations

import numpy as np

from labarm._validate import as_float_array, check_finite
from labarm.errors import InputError


def jac_err(J, e):
    J = check_finite("J", as_float_array("J", J))
    if J.ndim != 2 or J.shape[0] != 6:
        raise InputError(f"J: expected shape (6, n), got {J.shape}")
    e = check_finite("e", as_float_array("e", e))
    if e.shape != (6,):
        raise InputError(f"e: expected shape (6,), got {e.shape}")
    return np.ascontiguousarray(J), np.ascontiguousarray(e)


def nonneg(name: str, x) -> float:
    try:
        x = float(x)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number ≥ 0, got {x!r}") from None
    if not (x >= 0) or not np.isfinite(x):
        raise InputError(f"{name}: expected a finite number ≥ 0, got {x!r}")
    return x
