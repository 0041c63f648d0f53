"""Damped least squares (paper eq. 41–44) and its damping rules."""

from __future__ import annotations

import numpy as np

from labarm.ik import _kernels as K
from labarm.ik._arrays import jac_err, nonneg

__all__ = ["dls_step", "paper_damping", "adaptive_damping"]


def dls_step(J, e, damping: float) -> np.ndarray:
    """Δθ = Jᵀ(J Jᵀ + α² I)⁻¹ e (eq. 44); J (6, n), e (6,), α = ``damping`` ≥ 0 → (n,).

    With α = 0 this is the (right) pseudoinverse when J has full row rank."""
    J, e = jac_err(J, e)
    dq = np.empty(J.shape[1])
    K.dls_dq(J, e, nonneg("damping", damping), dq)
    return dq


def paper_damping(error_norm: float, chain_length_m: float, gain: float = 1.0) -> float:
    """The damping constant of §4: proportional to the size of the desired change |e| plus a
    small constant, 1/100 of the total length of the chain: α = gain·|e| + L/100."""
    return nonneg("gain", gain) * nonneg("error_norm", error_norm) + nonneg("chain_length_m", chain_length_m) / 100.0


def adaptive_damping(sigma_min: float, sigma_threshold: float, lambda_max: float, lambda_min: float = 0.0) -> float:
    """Manipulability-adaptive damping λ (Nakamura & Hanafusa 1986; Chiaverini 1997):
    λ² = λ_min² + λ_max² (1 − (σ_min/σ₀)²) for σ_min < σ₀, else λ_min² — zero damping away
    from singularities, rising smoothly to λ_max at σ_min = 0."""
    s = nonneg("sigma_min", sigma_min)
    s0 = nonneg("sigma_threshold", sigma_threshold)
    lam2 = nonneg("lambda_min", lambda_min) ** 2
    if s < s0:
        lam2 += nonneg("lambda_max", lambda_max) ** 2 * (1.0 - (s / s0) ** 2)
    return float(np.sqrt(lam2))
