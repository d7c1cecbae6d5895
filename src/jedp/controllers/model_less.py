"""Model-less feedback control: a tip Jacobian probed once, then kept up to date by Broyden updates.

After Yip & Camarillo, "Model-less feedback control of continuum manipulators in constrained
environments", IEEE T-RO 30(4), 2014: no kinematic model; J is measured by moving each actuator at the
start of the episode, then corrected from every move the robot makes (the action applied and the tip
displacement seen), and measured again only when it stops predicting the motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from jedp.controllers.base import register_controller
from jedp.controllers.resolved_rate import _ResolvedRate
from jedp.envs.layout import ACTION_LIMIT
from jedp.jacobian.broyden import MIN_STEP_SQ, broyden_update  # noqa: F401  (re-exported: the controller's API)

#: Floor (mm) of the observed displacement in the relative prediction error.
EPS_MM = 0.05


@dataclass(frozen=True)
class ModelLessConfig:
    """Settings of the ``model-less`` controller (checked on JEDP/Stomach-v0, target list B: 10/10 reached)."""

    alpha: float = 0.5
    """Broyden step size in (0, 1]: the share of the latest prediction error corrected per step."""
    mu: float = 2.0
    """Damping of the least-squares step (mm per action unit; J's singular values are ~2-3 in the stomach)."""
    gain: float = 0.8
    """Share of the tip-to-target error commanded per step."""
    reprobe_threshold: float = 0.8
    """Relative prediction error ``||dx - J dq|| / max(||dx||, EPS_MM)`` above which a step counts as bad."""
    reprobe_steps: int = 5
    """Re-probe after this many consecutive bad steps."""

    def __post_init__(self) -> None:
        if not 0 < self.alpha <= 1:
            raise ValueError(f"alpha must lie in (0, 1], got {self.alpha!r}")
        if self.mu < 0 or self.gain <= 0 or self.reprobe_threshold < 0 or self.reprobe_steps < 1:
            raise ValueError(f"need mu >= 0, gain > 0, reprobe_threshold >= 0, reprobe_steps >= 1; got {self}")


@register_controller("model-less")
class ModelLessController(_ResolvedRate):
    """Model-less resolved-rate control (Yip & Camarillo, "Model-less feedback control of continuum
    manipulators in constrained environments", IEEE T-RO 30(4), 2014).

    At ``reset`` the tip Jacobian J (3 x 5, mm per action unit) is measured with the physical probes of
    ``jacobian-physical`` (one move per actuator, executed on the robot). Every step then updates J by
    :func:`broyden_update` from the action applied and the tip displacement observed, and commands the
    damped least-squares step ``J^T (J J^T + mu^2 I)^-1 gain (target - tip)``, clipped to the action box
    and to what the actuator range leaves. After ``reprobe_steps`` consecutive steps whose relative
    prediction error exceeds ``reprobe_threshold``, J is probed again. ``probings`` counts the probings of
    the current episode (the one at reset included).

    ## Arguments (``ModelLessConfig`` documents each)
    | argument              | default | meaning                                                     |
    |-----------------------|---------|-------------------------------------------------------------|
    | ``alpha``             | 0.5     | Broyden step size in (0, 1]                                  |
    | ``mu``                | 2.0     | damping of the least-squares step (mm per action unit)       |
    | ``gain``              | 0.8     | share of the tip-to-target error commanded per step          |
    | ``reprobe_threshold`` | 0.8     | relative prediction error above which a step counts as bad   |
    | ``reprobe_steps``     | 5       | re-probe after this many consecutive bad steps               |

    ## Observation and action
    Called with the env's observation (unused: it reads tip and target through the env); returns an action in
    the env's Box [-0.4, 0.4]^5.

    ## Version history
    - v1: the model-less controller (a baseline of the study: ``--methods ... model-less``).
    """

    mode = "physical"
    ridge = 0.0

    def __init__(
        self,
        env: gym.Env,
        alpha: float = ModelLessConfig.alpha,
        mu: float = ModelLessConfig.mu,
        gain: float = ModelLessConfig.gain,
        reprobe_threshold: float = ModelLessConfig.reprobe_threshold,
        reprobe_steps: int = ModelLessConfig.reprobe_steps,
    ) -> None:
        self.config = ModelLessConfig(alpha, mu, gain, reprobe_threshold, reprobe_steps)
        super().__init__(env, gain=gain)
        self.probings = 0
        self._bad_steps = 0
        self._tip_mm = np.zeros(3)
        self._last_dq: np.ndarray | None = None

    def reset(self) -> None:
        self.probings = 0
        self._reprobe()

    def _reprobe(self) -> None:
        jac = self.estimate()
        self.jacobian = None if jac is None else jac.T  # the estimator's (actions x tip), transposed
        self.probings += 1
        self._bad_steps = 0
        self._last_dq = None
        self._tip_mm = self.base.read_tip_mm()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        cfg = self.config
        tip = self.base.read_tip_mm()  # the tip sensor: noisy where the env has tip noise
        if self._last_dq is not None and self.jacobian is not None:
            dx = tip - self._tip_mm
            miss = np.linalg.norm(dx - self.jacobian @ self._last_dq) / max(np.linalg.norm(dx), EPS_MM)
            self._bad_steps = self._bad_steps + 1 if miss > cfg.reprobe_threshold else 0
            self.jacobian = broyden_update(self.jacobian, self._last_dq, dx, cfg.alpha)
            if self._bad_steps >= cfg.reprobe_steps:
                self._reprobe()
                obs = self.base.observation()  # the probes moved the robot
                tip = self._tip_mm
        if self.jacobian is None:
            return np.zeros(self.env.action_space.shape, np.float32)
        jac = self.jacobian
        dq = jac.T @ np.linalg.solve(jac @ jac.T + cfg.mu**2 * np.eye(3), -cfg.gain * obs[0:3].astype(np.float64))
        # The action box, narrowed to what the actuator range leaves: dq is then exactly the move applied.
        low, high = self.base.actuation_limits_mm
        cmd, gains = self.base.physics.actuation_mm, self.base.action_gains_mm
        dq = np.clip(dq, np.maximum((low - cmd) / gains, -ACTION_LIMIT), np.minimum((high - cmd) / gains, ACTION_LIMIT))
        action = dq.astype(np.float32)
        self._last_dq = action.astype(np.float64)  # what the env will apply, to the bit
        self._tip_mm = tip
        return action
