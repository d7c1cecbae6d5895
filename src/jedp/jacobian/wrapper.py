"""``JacobianExploration``: probe the robot before every decision and append vec(J) to the observation.

At every decision point (after ``reset`` and after each ``step``) the wrapper makes one small exploratory
move per action DOF, ``dA = delta I`` (5 moves: C1..C4, M; signs flipped at upper limits, below), records
the observation change of each, estimates ``J`` with :func:`jedp.jacobian.estimator.estimate_jacobian`,
and returns ``[o_t, vec(J)]``.

Modes
-----
``physical`` (default, the paper's method; what a real endoscope can do)
    The probes are executed on the robot one after another, each lasting the env's ``probe_period_s``.
    Collision detection (``probe_contacts``): the paper skips it during probes, arguing that a small move
    rarely collides. The default ``"auto"`` does exactly that when the robot is free of contact at the
    start of the probes, and keeps collisions on when it already touches the anatomy: switching off a
    wall that holds a pre-stressed body releases its stored bending within the probes, and the body
    then sits inside the wall when contacts return (in the tight vessel this blew the simulation up).
    It also keeps them on in an anatomy that pushes on the links (blood flow): over the probes' 120 ms
    the flow carries a free shaft through a wall that is not there.
    ``False`` always skips collisions (the paper's literal rule), ``True`` never does.
    ``dO_i`` is the change caused by probe ``i`` from where probe ``i-1`` left the robot. Afterwards one
    return move of the same duration undoes the cumulative command (minus every probe applied), so the
    commanded actuation is what the policy set; the body itself ends where the dynamics take it.
    Simulated time runs during probes (the anatomy keeps moving) and their tip motion counts into the
    episode's trajectory length, and apart into ``info["probe_path_mm"]``.
``snapshot`` (an oracle and ablation: a real robot cannot rewind time)
    Each probe starts from a saved physics state that is restored after it, and the state (time
    included) is restored at the end: the rollout is exactly the plain env's with J added.

Probes at the actuator limits
-----------------------------
The env clips commands to the actuator range. A DOF whose ``+delta`` probe would be clipped (its command at
or within ``delta`` of the upper limit) is probed by ``-delta`` instead, in both modes: a clipped probe
would leave the command unchanged, its column of J would be pure drift, and the return move would pull the
command below the limit. ``d_actions`` holds the latest probe matrix (``delta I`` with those signs
flipped), which the estimator is given. (In a range narrower than one probe, the probe goes the roomier
way and its column is the move the clip allows.)

Features
--------
``all`` (paper): J over the full 15-D observation -> 5 x 15 = 75 values (90-D augmented observation).
``tip``: J of the tip position only -> 5 x 3 = 15 values (30-D observation).

During a collision-free probe no contact is computed, so the probe observation's contact entries are
held at their pre-probe values (they would otherwise read zero and fake a large dO).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from jedp.envs.layout import ACT_DIM, ACTION_LIMIT, CONTACT_GROUPS, OBS_LAYOUT, ObservationLayout
from jedp.jacobian.estimator import DEFAULT_DELTA, DEFAULT_RIDGE, estimate_jacobian

#: Which observation entries J is estimated over: every entry (the paper) or the tip position only.
FEATURES = ("all", "tip")
MODES = ("physical", "snapshot")
J_LIMIT = 1e6


def feature_slice(features: str, layout: ObservationLayout = OBS_LAYOUT) -> slice:
    return slice(0, layout.dim) if features == "all" else layout.slice("tip")


def contact_slice(layout: ObservationLayout = OBS_LAYOUT) -> slice:
    """The contact entries (force and flag), held during collision-free probes."""
    first, last = (layout.slice(g) for g in (CONTACT_GROUPS[0], CONTACT_GROUPS[-1]))
    return slice(first.start, last.stop)


class JacobianExploration(
    gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    gym.utils.RecordConstructorArgs,
):
    """Augment observations with the locally estimated deformation Jacobian (JEDP-RL phase 1).

    It records its constructor arguments (Gymnasium's wrapper convention), so ``env.spec`` lists it in
    ``additional_wrappers`` and ``gym.make(env.spec)`` rebuilds the same stack.
    """

    def __init__(
        self,
        env: gym.Env,
        delta: float = DEFAULT_DELTA,
        ridge: float = DEFAULT_RIDGE,
        mode: str = "physical",
        features: str = "all",
        probe_contacts: bool | str = "auto",
    ) -> None:
        gym.Wrapper.__init__(self, env)
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if features not in FEATURES:
            raise ValueError(f"features must be one of {tuple(FEATURES)}, got {features!r}")
        if probe_contacts not in (True, False, "auto"):
            raise ValueError(f"probe_contacts must be True, False or 'auto', got {probe_contacts!r}")
        if not (np.isfinite(delta) and 0 < delta <= ACTION_LIMIT):
            raise ValueError(f"delta must lie in (0, {ACTION_LIMIT}] (the action box), got {delta!r}")
        base = env.observation_space
        layout = getattr(env.unwrapped, "layout", OBS_LAYOUT)
        if not isinstance(base, spaces.Box) or base.shape != (layout.dim,):
            raise ValueError(f"JacobianExploration expects the {layout.dim}-D endoscope observation, got {base}")
        self.delta = float(delta)
        self.ridge = float(ridge)
        self.mode = mode
        self.features = features
        self.probe_contacts = probe_contacts
        # Recorded after validation, with the values the wrapper uses, so that the spec rebuilds it exactly.
        gym.utils.RecordConstructorArgs.__init__(
            self, delta=self.delta, ridge=self.ridge, mode=mode, features=features, probe_contacts=probe_contacts
        )
        self._feat = feature_slice(features, layout)
        self._contact = contact_slice(layout)
        self.d_a = env.action_space.shape[0]
        self.d_f = self._feat.stop - self._feat.start
        self._nominal = self.delta * np.eye(self.d_a)
        # The probe matrix of the latest probing: the nominal one, flipped at upper limits (see the module doc).
        self.d_actions = self._nominal
        n_j = self.d_a * self.d_f
        self.observation_space = spaces.Box(
            np.concatenate([base.low, np.full(n_j, -J_LIMIT, np.float32)]),
            np.concatenate([base.high, np.full(n_j, J_LIMIT, np.float32)]),
            dtype=np.float32,
        )
        self.last_jacobian = np.zeros((self.d_a, self.d_f), np.float32)
        self._contacts_now = False

    # ------------------------------------------------------------------ gym API
    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        aug, _ = self._augment(obs)
        info = dict(info)
        base = self.env.unwrapped
        info["probe_path_mm"] = base.probe_path_mm
        info["path_per_decision_mm"] = base.path_per_decision_mm
        return aug, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if info.get("sim_unstable"):
            return self._pack(obs, np.zeros_like(self.last_jacobian)), reward, terminated, truncated, info
        aug, ok = self._augment(obs)
        info = dict(info)
        base = self.env.unwrapped
        info["probe_path_mm"] = base.probe_path_mm
        info["path_length_mm"] = base.physics.tip_path_mm
        info["path_per_decision_mm"] = base.path_per_decision_mm  # probes are not decisions: unchanged by them
        if not ok:
            info["sim_unstable"] = True
            info["unstable_reason"] = base.physics.unstable_reason
            truncated = True
        return aug, reward, terminated, truncated, info

    # ------------------------------------------------------------------ probes
    def probe_actions(self) -> np.ndarray:
        """The probe matrix (d_a x d_a, action units) for the current command: ``delta I``, with ``-delta``
        for a DOF whose ``+delta`` would be clipped at its upper limit."""
        base = self.env.unwrapped
        low, high = base.actuation_limits_mm
        cmd = base.physics.actuation_mm
        step = self.delta * base.action_gains_mm
        # The env's own arithmetic (command + delta * gain, then clip): blocked means exactly 'would be clipped'.
        blocked = cmd + step > high
        if not blocked.any():
            return self._nominal  # the same matrix object: away from the limits nothing changes, bit for bit
        probes = self._nominal.copy()
        for i in np.flatnonzero(blocked):
            down = cmd[i] - step[i]
            if down >= low[i]:
                probes[i, i] = -self.delta
            else:  # range narrower than a probe: the roomier side, by what the clip lets through
                room_up, room_down = high[i] - cmd[i], cmd[i] - low[i]
                probes[i, i] = (room_up if room_up >= room_down else -room_down) / base.action_gains_mm[i]
        return probes

    def probe_observation_changes(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """Run the probes from observation ``obs``; return (dO (n x d_f), observation after, stable).

        The probe matrix used is left in ``d_actions`` (rows of dO are its columns' effects).
        """
        base = self.env.unwrapped
        n = self.d_a
        self.d_actions = probes = self.probe_actions()
        d_obs = np.zeros((n, self.d_f))
        ok = True
        contacts = self.probe_contacts
        if contacts == "auto":
            contacts = bool(base.physics.in_contact) or base.physics.anatomy.exerts_link_forces
        self._contacts_now = contacts
        if self.mode == "snapshot":
            snap = base.save_state()
            ref = obs.astype(np.float64)
            for i in range(n):
                o, ok = base.probe(probes[:, i], contacts=contacts)
                d_obs[i] = self._hold_contact(o, ref)[self._feat] - ref[self._feat]
                base.restore_state(snap)
                if not ok:
                    break
            return d_obs, obs, ok
        prev = obs.astype(np.float64)
        for i in range(n):
            o, ok = base.probe(probes[:, i], contacts=contacts)
            if not ok:
                return d_obs, prev.astype(np.float32), False
            o = self._hold_contact(o, prev)
            d_obs[i] = o[self._feat] - prev[self._feat]
            prev = o
        # Minus exactly what was applied (every probe stayed in range): the policy's command, to rounding.
        after, ok = base.probe(-probes.sum(axis=1), contacts=contacts)
        return d_obs, after, ok

    def _hold_contact(self, o: np.ndarray, ref: np.ndarray) -> np.ndarray:
        o = o.astype(np.float64)
        if not self._contacts_now:
            o[self._contact] = ref[self._contact]
        return o

    def _augment(self, obs: np.ndarray) -> tuple[np.ndarray, bool]:
        d_obs, current, ok = self.probe_observation_changes(obs)
        if ok:
            jac = estimate_jacobian(self.d_actions, d_obs, self.ridge)
            self.last_jacobian = np.clip(jac, -J_LIMIT, J_LIMIT).astype(np.float32)
        else:
            self.last_jacobian = np.zeros((self.d_a, self.d_f), np.float32)
        return self._pack(current, self.last_jacobian), ok

    def _pack(self, obs: np.ndarray, jac: np.ndarray) -> np.ndarray:
        return np.concatenate([np.asarray(obs, np.float32), jac.reshape(-1)]).astype(np.float32)


def augmented_dim(features: str = "all", layout: ObservationLayout = OBS_LAYOUT, d_a: int = ACT_DIM) -> int:
    """Size of the augmented observation: ``d_o + d_a * d_f``."""
    sl = feature_slice(features, layout)
    return layout.dim + d_a * (sl.stop - sl.start)


def describe(env: gym.Env) -> dict[str, Any]:
    """The wrapper settings found in an env stack (empty when it is not wrapped)."""
    while isinstance(env, gym.Wrapper):
        if isinstance(env, JacobianExploration):
            return {"delta": env.delta, "ridge": env.ridge, "mode": env.mode, "features": env.features}
        env = env.env
    return {}
