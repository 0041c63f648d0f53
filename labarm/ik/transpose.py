"""The Jacobian transpose step with Buss's step length (Buss 2004, eq. 7)."""

from __future__ import annotations

import numpy as np

from labarm.ik import _kernels as K
from labarm.ik._arrays import jac_err

__all__ = ["transpose_step"]


def transpose_step(J, e) -> np.ndarray:
    """Δθ = β Jᵀ e with β = ⟨e, JJᵀe⟩ / ⟨JJᵀe, JJᵀe⟩ (the β minimising |e − β JJᵀe|);
    J (6, n), e (6,) → (n,)."""
    J, e = jac_err(J, e)
    dq = np.empty(J.shape[1])
    K.transpose_dq(J, e, dq)
    return dq
