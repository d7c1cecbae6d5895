"""Phase 1 of JEDP-RL: local Jacobian estimation from exploratory moves."""

from jedp.jacobian.estimator import estimate_jacobian, resolved_rate_action, shrinkage
from jedp.jacobian.wrapper import JacobianExploration, augmented_dim

__all__ = ["JacobianExploration", "augmented_dim", "estimate_jacobian", "resolved_rate_action", "shrinkage"]
