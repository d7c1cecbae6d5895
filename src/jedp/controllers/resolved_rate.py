"""Resolved-rate control on an estimated tip Jacobian: ``a = gain * pinv(J^T) (target - tip)``.

``jacobian`` re-estimates J before every step from snapshot probes (an oracle: the probes are rewound,
so estimating costs no motion) with ridge 0 and the tip features: what the Jacobian alone buys without
learning. ``jacobian-physical`` does the same with the paper's physical-mode probes (they move the robot
and time runs on, as on a real endoscope): the non-oracle version. ``jacobian-multiplexed`` and
``jacobian-loop`` are realizable too, with the probing issue's schemes (``benchmarks/results/probing_schemes_*``):
probes of 0.2 / 0.3 instead of 0.05, read by least squares with a drift term, several DOFs per probe period
(multiplexed) or the paper's one-at-a-time moves (loop); both cost the paper's six probe periods. ``fixed-jacobian``
estimates J once, at the start pose of each episode (snapshot probes), and keeps it.

Every controller here knows the tip through the sensor (``EndoscopeEnv.read_tip_mm``): with ``tip_noise_mm``
its probes and its error see the noise, as a real endoscope's would.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from jedp.controllers.base import Controller, register_controller
from jedp.jacobian import JacobianExploration, estimate_jacobian, resolved_rate_action
from jedp.jacobian.estimator import DEFAULT_DELTA, RESOLVED_RATE_GAIN

#: The probing issue's larger probes (action units; the box is +-0.4; 1 unit = 1 mm of cable, 5 mm of insertion),
#: each the best of its probing in ``benchmarks/results/probing_schemes_noise0.md`` and ``..._noise014.md``:
#: the loop's tip-J cosine with the decision-level J is 0.87 / 0.72 at 0.3 (noise 0 / 0.14 mm), the multiplexed
#: one's 0.81 / 0.63 at 0.2 (at 0.3 its multi-DOF moves lose it: 0.76 / 0.60).
LOOP_PROBE = 0.3
MULTIPLEXED_PROBE = 0.2


class _ResolvedRate(Controller):
    """Resolved-rate control on a probed tip Jacobian: ``a = gain * pinv(J^T) (target - tip)``, clipped to the
    action box.

    ## Arguments
    | argument | default | meaning                                                        |
    |----------|---------|----------------------------------------------------------------|
    | ``env``  | -       | the env to act in (a ``JEDP/*`` env; the controller reads its tip and target) |
    | ``gain`` | 0.8     | the resolved-rate gain                                          |

    ## Observation and action
    It is called with the env's observation (unused: it reads the tip and target through the env) and returns
    an action in the env's Box [-0.4, 0.4]^5. The probes use ``JacobianExploration`` with ``features="tip"``
    and ridge 0, in the subclass's ``mode``.

    ## Version history
    - v2: ``jacobian-multiplexed`` and ``jacobian-loop`` (realizable probings of 0.2 and 0.3); the tip from the
      sensor.
    - v1: ``jacobian-physical`` added (physical probes, the non-oracle version).
    - v0: ``jacobian`` (re-probed every step, snapshot probes) and ``fixed-jacobian`` (one J per episode).
    """

    mode = "snapshot"
    ridge = 0.0
    #: ``JacobianExploration``'s probing and probe size (physical mode only for the non-default probings).
    probing = "sequential"
    delta = DEFAULT_DELTA

    def __init__(self, env: gym.Env, gain: float = RESOLVED_RATE_GAIN) -> None:
        super().__init__(env)
        self.gain = float(gain)
        self.probe = JacobianExploration(
            env, mode=self.mode, features="tip", ridge=self.ridge, probing=self.probing, delta=self.delta
        )
        self.jacobian: np.ndarray | None = None

    def estimate(self) -> np.ndarray | None:
        """The tip Jacobian (actions x 3) from probes at the current state; None if unstable."""
        d_obs, _, ok = self.probe.probe_observation_changes(self.base.observation())
        return estimate_jacobian(self.probe.d_actions, d_obs, self.ridge) if ok else None

    def step_toward_target(self, jac: np.ndarray) -> np.ndarray:
        err = self.base.target_mm - self.base.read_tip_mm()  # the tip sensor's reading (noisy where it is)
        return resolved_rate_action(jac, err, self.gain).astype(np.float32)


@register_controller("jacobian")
class JacobianController(_ResolvedRate):
    """Re-estimates J every step."""

    step_cost = 32 / 12  # the step's 12 substeps and 5 rewound probes of 4

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        jac = self.estimate()
        if jac is None:
            return np.zeros(self.env.action_space.shape, np.float32)
        return self.step_toward_target(jac)


@register_controller("jacobian-physical")
class PhysicalJacobianController(JacobianController):
    """Re-estimates J every step from probes executed on the robot (the paper's physical mode)."""

    mode = "physical"
    ridge = 0.0
    step_cost = 36 / 12  # as JEDP-RL's: the probes and the return move run on the robot


@register_controller("jacobian-multiplexed")
class MultiplexedJacobianController(PhysicalJacobianController):
    """Physical probes of 0.2, several DOFs per period (``probing="multiplexed"``), read with a drift term."""

    probing = "multiplexed"
    delta = MULTIPLEXED_PROBE


@register_controller("jacobian-loop")
class LoopJacobianController(PhysicalJacobianController):
    """The paper's sequential physical moves, of 0.3, read with a drift term (``probing="loop"``)."""

    probing = "loop"
    delta = LOOP_PROBE


@register_controller("fixed-jacobian")
class FixedJacobianController(_ResolvedRate):
    """One J per episode, estimated at the start pose."""

    def reset(self) -> None:
        self.jacobian = self.estimate()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.jacobian is None:
            return np.zeros(self.env.action_space.shape, np.float32)
        return self.step_toward_target(self.jacobian)
