"""Phase 1 of JEDP-RL: the local deformation Jacobian from exploratory moves, by ridge regression.

Given ``n`` exploratory actions stacked as columns of ``dA`` (d_a x n) and the observation changes they
caused stacked as rows of ``dO`` (n x d_o), the paper estimates

    J = (dA dA^T + lambda I)^-1 dA dO          (d_a x d_o)

so that ``do ~= da^T J`` for a small move ``da``. With ``dA = delta I`` this is ``delta / (delta^2 + lambda)``
times ``dO``: the ridge shrinks the least-squares Jacobian by ``delta^2 / (delta^2 + lambda)``.
"""

from __future__ import annotations

import numpy as np

from jedp.envs.layout import ACTION_LIMIT

DEFAULT_RIDGE = 0.01
DEFAULT_DELTA = 0.05
#: The resolved-rate gain and pinv cut-off of the ``jacobian`` controllers and the J-using learners.
RESOLVED_RATE_GAIN = 0.8
RESOLVED_RATE_RCOND = 1e-3


def estimate_jacobian(d_actions: np.ndarray, d_observations: np.ndarray, ridge: float = DEFAULT_RIDGE) -> np.ndarray:
    """Ridge-regression Jacobian ``(dA dA^T + ridge I)^-1 dA dO``, batched over leading axes.

    Args:
        d_actions: ``(..., d_a, n)`` exploratory actions as columns.
        d_observations: ``(..., n, d_o)`` observation changes as rows.
        ridge: Tikhonov regularization ``lambda`` (>= 0; 0 requires ``dA`` of full row rank).

    Returns:
        ``(..., d_a, d_o)`` Jacobian in the dtype of the inputs' common float type.
    """
    da = np.asarray(d_actions)
    do = np.asarray(d_observations)
    if da.ndim < 2 or do.ndim < 2:
        raise ValueError(f"need dA (..., d_a, n) and dO (..., n, d_o), got shapes {da.shape} and {do.shape}")
    if da.shape[-1] != do.shape[-2]:
        raise ValueError(f"dA has {da.shape[-1]} exploratory moves but dO has {do.shape[-2]} rows")
    if not (np.isfinite(ridge) and ridge >= 0):
        raise ValueError(f"ridge must be finite and >= 0, got {ridge!r}")
    dtype = np.result_type(da.dtype, do.dtype, np.float32)
    d_a = da.shape[-2]
    gram = da @ np.swapaxes(da, -1, -2) + ridge * np.eye(d_a, dtype=dtype)
    return np.linalg.solve(gram, da @ do).astype(dtype, copy=False)


def shrinkage(delta: float, ridge: float = DEFAULT_RIDGE) -> float:
    """Factor ``delta^2 / (delta^2 + ridge)`` by which the ridge shrinks J for ``dA = delta I``."""
    return delta**2 / (delta**2 + ridge)


def resolved_rate_action(jac_tip: np.ndarray, error_mm: np.ndarray, gain: float = RESOLVED_RATE_GAIN) -> np.ndarray:
    """``clip(gain * pinv(J_tip^T) error)`` (float64) for a tip Jacobian ``jac_tip`` (actions x 3) and
    ``error = target - tip``: the resolved-rate step, clipped to the action box."""
    jac = np.asarray(jac_tip, np.float64)
    a = gain * (np.linalg.pinv(jac.T, rcond=RESOLVED_RATE_RCOND) @ np.asarray(error_mm, np.float64))
    return np.clip(a, -ACTION_LIMIT, ACTION_LIMIT)
