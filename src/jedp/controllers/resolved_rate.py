"""Resolved-rate control on an estimated tip Jacobian: ``a = gain * pinv(J^T) (goal - tip)``.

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
#: How far ahead along a branching lumen's route the resolved-rate step aims (mm): about an iliac's diameter
#: (Vessel-v2's 19 mm), so the goal turns into the target's branch while the tip is still in the aorta.
ROUTE_LOOKAHEAD_MM = 20.0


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

    ## Goal
    The error is ``goal - tip``: the target itself, except in a branching lumen (an anatomy with a route,
    ``EndoscopeEnv.target_route_mm``: Vessel-v2), where the goal is ``ROUTE_LOOKAHEAD_MM`` ahead along the
    lumen's centreline to the target, and the branches' parting point while the tip is past the carina in the
    other branch (``goal_mm``). The learners get no route: their observation is the paper's.

    ## Version history
    - v3: the route in branching lumens (Vessel-v2 only; every other env's goal is the target, as before).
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
        tip = self.base.read_tip_mm()  # the tip sensor's reading (noisy where it is)
        err = self.goal_mm(tip) - tip
        return resolved_rate_action(jac, err, self.gain).astype(np.float32)

    def goal_mm(self, tip_mm: np.ndarray) -> np.ndarray:
        """Where this step steers: the target, or in a branching lumen (``EndoscopeEnv.target_route_mm``) the
        point ``ROUTE_LOOKAHEAD_MM`` along the route past the route point nearest the tip, until the target is
        that close along it. Steering straight at a target in the other branch is a local minimum: in the
        wrong iliac, going deeper first brings the tip closer to the target, so a resolved-rate step never
        backs out; along the route the error points into the right branch, and from inside the wrong one
        (``Anatomy.backtrack_mm``) back to where the branches part."""
        target = self.base.target_mm
        route = self.base.target_route_mm
        if route is None:
            return target
        back = self.base.physics.anatomy.backtrack_mm(tip_mm, self.base.target_branches[self.base.target_index])
        if back is not None:  # in the other branch past the carina: back out to where the branches part
            return back
        arc = self._route_arc(route)
        i = int(np.argmin(((route - tip_mm) ** 2).sum(axis=1)))
        j = int(np.searchsorted(arc, arc[i] + ROUTE_LOOKAHEAD_MM))
        return target if j >= len(route) else route[j]

    def _route_arc(self, route: np.ndarray) -> np.ndarray:
        """Arc length along ``route`` at each of its points (mm; cached per route)."""
        cached = getattr(self, "_arc", None)
        if cached is None or cached[0] is not route:
            arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
            self._arc = cached = (route, arc)
        return cached[1]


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
