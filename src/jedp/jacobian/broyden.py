"""Broyden's rank-1 Jacobian update: correct J from one move and the displacement it caused.

Shared by the model-less controller (``jedp.controllers.model_less``) and the adaptive exploration of
:class:`jedp.jacobian.wrapper.JacobianExploration`, which both keep a probed Jacobian up to date from the
robot's own moves between probings.
"""

from __future__ import annotations

import numpy as np

#: Below this squared norm (action units^2) an applied action carries no information: no Broyden update.
MIN_STEP_SQ = 1e-8


def broyden_update(jac: np.ndarray, dq: np.ndarray, dx: np.ndarray, alpha: float) -> np.ndarray:
    """Rank-1 Broyden update ``J + alpha (dx - J dq) dq^T / (dq^T dq)``; J unchanged when dq is ~0.

    ``jac`` is (d_x x d_q), ``dq`` the action applied (d_q), ``dx`` the displacement it caused (d_x).
    """
    dq = np.asarray(dq, np.float64)
    norm_sq = float(dq @ dq)
    if norm_sq < MIN_STEP_SQ:
        return jac
    return jac + alpha * np.outer(np.asarray(dx, np.float64) - jac @ dq, dq) / norm_sq
