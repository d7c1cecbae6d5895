"""Learners that use the probed J as the resolved-rate controllers do (the Jacobian-and-learners issue).

The ``jacobian`` controllers turn J into an action analytically, ``a_rr = gain * pinv(J_tip^T) (target - tip)``,
and succeed; PPO fed vec(J) must learn that inversion from 75 numbers. These wrappers hand it over:

- ``ResolvedRateFeature`` appends ``a_rr`` (5 values) to JEDP-RL's observation ``[o, vec(J)]``, or with
  ``jacobian_inputs=False`` (the registered learners) replaces vec(J) with it: ``[o, a_rr]``, 20 inputs;
- ``ResidualResolvedRate`` also adds ``a_rr`` to the policy's action: the env receives
  ``clip(a_policy + a_rr)``, so a policy that outputs zero is the resolved-rate controller on the same probes.

``a_rr`` is computed from what the robot observes: the tip block of the J in the observation (unshrunk: the
ridge estimate divided by its shrinkage ``delta^2 / (delta^2 + ridge)``, exact for the diagonal probe matrix)
and the observed tip - target. With the paper's physical probes (the registered ``jedp-rr`` and
``jedp-residual``) both learners stay realizable. A failed probing (J zero) gives ``a_rr = 0``.

Why the registered learners drop vec(J): ``benchmarks/results/input_width.md`` measured that 75 extra inputs
cost PPO most of its training SR on Stomach-v1 whatever they carry (75 N(0, 1) inputs: 25 % against PPO-RL's
75 %; the oracle J's 75: 23 %). Fed beside vec(J), ``a_rr`` would be tested under that width penalty; fed
alone it tests what the issue asks, whether J used as the controllers use it helps a learner.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from jedp.envs.layout import ACT_DIM, ACTION_LIMIT
from jedp.jacobian.estimator import RESOLVED_RATE_GAIN, resolved_rate_action, shrinkage
from jedp.jacobian.wrapper import JacobianExploration


class ResolvedRateFeature(gym.ObservationWrapper[np.ndarray, np.ndarray, np.ndarray]):
    """JEDP-RL's observation ``[o, vec(J)]`` with the resolved-rate action on its J appended.

    ## Observation
    | entries                   | meaning                                                                  |
    |---------------------------|--------------------------------------------------------------------------|
    | ``0 .. d + 5k - 1``       | ``JacobianExploration``'s ``[o_t, vec(J)]``                               |
    | ``d + 5k .. d + 5k + 4``  | ``a_rr = clip(gain * pinv(J_tip^T) (target - tip))``, in action units     |

    With ``jacobian_inputs=False``: ``0 .. d - 1`` the observation ``o_t``, ``d .. d + 4`` ``a_rr``.

    ## Arguments
    | argument          | default | meaning                                                              |
    |-------------------|---------|----------------------------------------------------------------------|
    | ``env``           | -       | a ``JacobianExploration`` (any mode and features)                     |
    | ``gain``          | 0.8     | the resolved-rate gain (the ``jacobian`` controllers')                |
    | ``jacobian_inputs`` | True  | keep vec(J) in the observation; False: ``[o_t, a_rr]`` (``d + 5``)     |
    """

    def __init__(self, env: gym.Env, gain: float = RESOLVED_RATE_GAIN, jacobian_inputs: bool = True) -> None:
        super().__init__(env)
        if not isinstance(env, JacobianExploration):
            raise ValueError(f"ResolvedRateFeature wraps a JacobianExploration, got {type(env).__name__}")
        if not (np.isfinite(gain) and gain > 0):
            raise ValueError(f"gain must be finite and > 0, got {gain!r}")
        self.gain = float(gain)
        layout = env.unwrapped.layout
        self._dim = layout.dim
        self._tip = layout.slice("tip")
        if getattr(env.unwrapped, "observation_mode", "relative") != "relative":
            raise ValueError("ResolvedRateFeature reads the relative (tip - target) observation")
        self._unshrink = 1.0 / shrinkage(env.delta, env.ridge)
        self._d_f = env.d_f
        self.jacobian_inputs = bool(jacobian_inputs)
        base = env.observation_space
        kept = slice(None) if self.jacobian_inputs else slice(0, self._dim)
        self.observation_space = spaces.Box(
            np.concatenate([base.low[kept], np.full(ACT_DIM, -ACTION_LIMIT, np.float32)]),
            np.concatenate([base.high[kept], np.full(ACT_DIM, ACTION_LIMIT, np.float32)]),
            dtype=np.float32,
        )
        self.last_resolved_rate = np.zeros(ACT_DIM)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        jac = observation[self._dim :].reshape(ACT_DIM, self._d_f).astype(np.float64) * self._unshrink
        # The J features start with the tip columns in both layouts of J ("all": the observation's order).
        error = -observation[self._tip].astype(np.float64)  # the observation's tip entries are tip - target
        self.last_resolved_rate = resolved_rate_action(jac[:, : self._tip.stop - self._tip.start], error, self.gain)
        kept = observation if self.jacobian_inputs else observation[: self._dim]
        return np.concatenate([kept, self.last_resolved_rate.astype(np.float32)])


class ResidualResolvedRate(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """A residual policy on the resolved-rate controller: the env receives ``clip(action + a_rr)``.

    The observation is ``ResolvedRateFeature``'s (it carries ``a_rr``, so the policy sees what it corrects);
    ``info["resolved_rate_action"]`` holds the ``a_rr`` the step added.

    ## Action
    Box [-0.4, 0.4]^5, the residual, added to ``a_rr`` of the current observation and clipped to the box.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        if not isinstance(env, ResolvedRateFeature):
            raise ValueError(f"ResidualResolvedRate wraps a ResolvedRateFeature, got {type(env).__name__}")
        self._feature = env

    def step(self, action):
        a = np.asarray(action, np.float64)
        if a.shape != (ACT_DIM,) or not np.isfinite(a).all():
            return self.env.step(action)  # the env's own clear error for a malformed action
        added = self._feature.last_resolved_rate.copy()
        obs, reward, terminated, truncated, info = self.env.step(np.clip(a + added, -ACTION_LIMIT, ACTION_LIMIT))
        info = dict(info)
        info["resolved_rate_action"] = added
        return obs, reward, terminated, truncated, info
