"""Adaptive KL constraint: the KL threshold delta follows the policy's entropy.

The paper constrains ``D_KL(pi_old || pi) <= delta`` with delta adapted from the policy entropy. Our
rule, applied before every PPO update: with ``H`` the entropy of the diagonal-Gaussian policy (d_a dims),

    delta_t = delta_0 * clip(exp((H_t - H_0) / d_a), min_ratio, max_ratio)

``exp((H_t - H_0) / d_a)`` is exactly the ratio of the geometric-mean action std now to at the start: as
the policy sharpens, the trust region shrinks in proportion, so late, precise policies move cautiously
and early, exploratory ones may move fast. delta_t is SB3's ``target_kl`` (early stopping of the epoch
loop once the approximate KL exceeds 1.5 delta_t) and is logged to TensorBoard as ``train/kl_target``.
"""

from __future__ import annotations

import math

from stable_baselines3.common.callbacks import BaseCallback


def policy_entropy(model) -> float:
    """Entropy of the state-independent diagonal Gaussian policy (nats)."""
    log_std = model.policy.log_std.detach().cpu().numpy()
    return float((0.5 * math.log(2.0 * math.pi * math.e) + log_std).sum())


class AdaptiveKL(BaseCallback):
    """Set PPO's ``target_kl`` from the policy entropy before every update."""

    def __init__(self, min_ratio: float = 0.2, max_ratio: float = 1.0, verbose: int = 0) -> None:
        super().__init__(verbose)
        if not 0 < min_ratio <= max_ratio:
            raise ValueError(f"need 0 < min_ratio <= max_ratio, got {min_ratio}, {max_ratio}")
        self.min_ratio = min_ratio
        self.max_ratio = max_ratio
        self.delta0: float | None = None
        self.h0: float | None = None

    def _on_training_start(self) -> None:
        # Stored on the model so that a resumed run keeps the same reference.
        ref = getattr(self.model, "_jedp_kl_reference", None)
        if ref is None:
            if self.model.target_kl is None:
                raise ValueError("AdaptiveKL needs an initial target_kl (delta_0) in the hyperparameters")
            ref = (float(self.model.target_kl), policy_entropy(self.model))
            self.model._jedp_kl_reference = ref
        self.delta0, self.h0 = ref

    @staticmethod
    def forget_reference(model) -> None:
        """Make the next training session take a new reference (a fine-tune starts a new schedule)."""
        model._jedp_kl_reference = None

    def ratio(self) -> float:
        d_a = self.model.action_space.shape[0]
        r = math.exp((policy_entropy(self.model) - self.h0) / d_a)
        return min(max(r, self.min_ratio), self.max_ratio)

    def _on_rollout_end(self) -> None:
        delta = self.delta0 * self.ratio()
        self.model.target_kl = delta
        self.logger.record("train/kl_target", delta)
        self.logger.record("train/policy_entropy", policy_entropy(self.model))

    def _on_step(self) -> bool:
        return True
