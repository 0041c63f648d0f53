"""Selectively damped least squares (Buss & Kim 2005)."""

from __future__ import annotations

import math

import numpy as np

from labarm.ik import _kernels as K
from labarm.ik._arrays import jac_err, nonneg

__all__ = ["sdls_step"]


def sdls_step(J, e, gamma_max: float = math.pi / 4) -> np.ndarray:
    """SDLS step; J (6, n), e (6,) → (n,) rad.

    For each singular triple (σ_i, u_i, v_i): φ_i = ClampMaxAbs(σ_i⁻¹(u_iᵀe) v_i, γ_i) with
    γ_i = γ_max·min(1, N_i/M_i), N_i = Σ_l |u_i,l| and M_i = σ_i⁻¹ Σ_j |v_ij| Σ_l |J_l,j| over
    the two "end effectors" l = position rows, orientation rows; Δθ = ClampMaxAbs(Σφ_i, γ_max).
    Each mode is damped by how much joint motion it needs relative to the end-effector motion
    it produces, so only the near-singular directions are held back."""
    J, e = jac_err(J, e)
    dq = np.empty(J.shape[1])
    g = nonneg("gamma_max", gamma_max)
    K.sdls_dq(J, e, g, dq)
    return dq
