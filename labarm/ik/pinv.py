"""The pseudoinverse step (α = 0 in eq. 44), by truncated SVD."""

from __future__ import annotations

import numpy as np

from labarm.ik import _kernels as K
from labarm.ik._arrays import jac_err, nonneg

__all__ = ["pinv_step"]


def pinv_step(J, e, cutoff: float = 1e-9) -> np.ndarray:
    """Δθ = J⁺ e with J⁺ = Σ_{σ_i > cutoff} σ_i⁻¹ v_i u_iᵀ; J (6, n), e (6,) → (n,)."""
    J, e = jac_err(J, e)
    dq = np.empty(J.shape[1])
    K._svd_damped(J, e, 0.0, nonneg("cutoff", cutoff), dq)
    return dq
