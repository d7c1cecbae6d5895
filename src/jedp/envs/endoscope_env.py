"""Gymnasium environments: steer the endoscope's tip to a target in a moving, compliant lumen."""

from __future__ import annotations

import math
import os
import sys
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from jedp.anatomies import get_anatomy
from jedp.envs.layout import ACT_DIM, ACTION_LIMIT, OBS_LAYOUT, OBSERVATION_LAYOUTS
from jedp.envs.targets import resolve_target_list, target_patches
from jedp.sim import EndoscopePhysics, PeriodEnd, RobotConfig, SimConfig
from jedp.sim.anatomy import Anatomy
from jedp.sim.start_states import StartState, StartStates, start_states

OBS_DIM = OBS_LAYOUT.dim
OBS_NAMES = OBS_LAYOUT.names

_OBS_HIGH = np.array([500.0] * 3 + [1e4] * 3 + [500.0] * 5 + [100.0] * 3 + [1.0], np.float32)
_OBS_LOW = np.concatenate([-_OBS_HIGH[:6], np.zeros(5, np.float32), -_OBS_HIGH[11:14], [0.0]]).astype(np.float32)
#: Bounds of the absolute tip and target positions (world mm; every anatomy lies well within +-1000 mm).
_ABS_POS_MM = np.full(6, 1000.0, np.float32)
#: ``observation`` option -> (low, high) of its ``observation_space``.
_OBS_BOUNDS = {
    "relative": (_OBS_LOW, _OBS_HIGH),
    "absolute": (
        np.concatenate([-_ABS_POS_MM, _OBS_LOW[3:]]).astype(np.float32),
        np.concatenate([_ABS_POS_MM, _OBS_HIGH[3:]]).astype(np.float32),
    ),
}


FRAMING_CAMERA = "frame"
"""``render_rgb``'s default view: a free camera that frames the whole scene (the model's ``side`` and ``top``
cameras are fixed and crop the larger v1 stomach)."""
#: Mixed into the tip sensor's seed, so its noise is a stream of its own (``EndoscopeEnv._seed_noise``).
_NOISE_STREAM = 0x71D5


class EndoscopeEnv(gym.Env):
    """Navigate a tendon-driven deformable endoscope's tip to a target inside moving anatomy.

    One implementation serves every anatomy (``jedp.anatomies``): the anatomy is passed in.

    ## Action space
    ``Box(-0.4, 0.4, (5,), float32)``; out-of-box actions are clipped, non-finite ones raise ``ValueError``.

    | idx | name | meaning                                                                      |
    |-----|------|------------------------------------------------------------------------------|
    | 0-3 | C1-C4| cable pull increment, ``tendon_gain_mm`` mm per unit; integrated, clipped to [0, 6] mm   |
    | 4   | M    | insertion increment, ``insertion_gain_mm`` mm per unit; integrated, clipped to [0, max] |

    C1 lies on +y, C2 on +z, C3 on -y, C4 on -z; pulling a cable bends the tip towards its side. Opposite
    cables form an antagonistic pair: the net pull of the pair bends the robot, the other cable is slack.

    ## Observation space
    ``observation="relative"`` (default): ``Box((15,), float32)`` in mm, mm/s and N, in this order. The tip
    position is measured from the target (as an endoscopic camera that sees the target would): without it
    a policy could not tell which of the 10 targets it is steering to. The absolute tip position is in
    ``info["tip_mm"]``.

    | idx   | observation                                                        |
    |-------|--------------------------------------------------------------------|
    | 0-2   | tip position relative to the target (world axes): tip - target     |
    | 3-5   | tip velocity                                                       |
    | 6-10  | previous actuation: commanded C1..C4 pulls and insertion depth (mm)|
    | 11-13 | net contact force on the robot (N)                                 |
    | 14    | contact flag (1 when any robot link touches the anatomy)           |

    ``observation="absolute"`` (the paper's literal state, an ablation): ``Box((18,), float32)``, the
    absolute tip position and the target's position in world coordinates (mm) in place of their
    difference, then the same 12 entries (layout ``jedp.envs.layout.ABSOLUTE_OBS_LAYOUT``):

    | idx   | observation                                                        |
    |-------|--------------------------------------------------------------------|
    | 0-2   | tip position (world, mm): ``info["tip_mm"]``                       |
    | 3-5   | target position (world, mm): ``info["target_mm"]`` (moves with its wall patch) |
    | 6-17  | entries 3-14 of the relative observation (velocity, actuation, contact) |

    ``layout`` holds the env's layout. The controllers (``jedp.controllers``) read the relative one.

    ## Rewards (each term in ``info["reward_terms"]``)
    ``progress_weight * (d_prev - d)`` (dense progress, mm) ``- step_penalty``
    ``- path_weight * tip path this step (mm)`` ``- contact_weight * |F_contact| (N)``
    ``+ success_bonus`` when the tip is within ``success_radius_mm`` (3 mm) of the target, which terminates.

    ## Trajectory length (two samplings, both in ``info``)
    ``path_length_mm``: the tip's path summed over every 5 ms MuJoCo substep, probes included (what TL
    reports). ``path_per_decision_mm``: the polyline through the tip's position at reset and after each
    ``step`` (one sample per RL decision, the sampling the paper's TL values fit); probes are not
    decisions, so their motion only enters as the net displacement it leaves at the next decision.

    ## Episode
    Starts with a straight robot at zero actuation, its tip ``initial_tip_x_mm`` ahead of the entry guide,
    a target from the selected list (``options={"target_index": i}`` picks one, otherwise
    ``np_random``), and the anatomy's motion at a random phase drawn from ``np_random``. With ``start`` (the
    v2 anatomies) it starts instead at one of a small set of stored poses inside the organ, drawn from
    ``np_random`` (``info["start_index"]``; ``jedp.sim.start_states``), each at its own phase. One step
    commands the action and advances ``dt = control_period_s`` of simulated time (v0 / v1: 0.06 s; v2: 0.25 s,
    the paper's 4 Hz) in ``control_period_s / timestep_s`` MuJoCo steps. With ``probes_in_decision`` (v2) the
    probes a JEDP wrapper ran since the last step are part of that period, so the action holds for the rest
    and every method's decision lasts ``dt``; without it (v0 / v1) they add to it. ``info["decision_s"]``
    is the last decision's simulated time, probes included; ``info["episode_time_s"]`` the episode's so far.
    Unstable physics (a MuJoCo divergence warning or a non-finite state) ends the episode with
    ``truncated=True`` and ``info["sim_unstable"]=True``; the observation stays finite.

    ## Arguments
    | kwarg               | default   | meaning                                                   |
    |---------------------|-----------|-----------------------------------------------------------|
    | ``anatomy``         | -         | an ``Anatomy`` instance (the registered ids pass one in)  |
    | ``young_modulus``   | 15000     | robot Young's modulus (Pa = SOFA mm·g·s units); None keeps ``robot``'s |
    | ``poisson_ratio``   | 0.3       | robot Poisson ratio; None keeps ``robot``'s               |
    | ``target_list``     | ``"A"``   | ``"A"`` (training), ``"B"`` (evaluation) or an (n, 3) array |
    | ``targets_file``    | None      | the file holding lists A and B (registered ids pass theirs) |
    | ``robot``           | default   | a ``RobotConfig`` (E and nu above override its fields)    |
    | ``sim``             | default   | a ``SimConfig`` (time step, control period)               |
    | ``tendon_gain_mm``  | 1.0       | cable pull per unit action                                |
    | ``insertion_gain_mm``| 2.5      | insertion per unit action                                 |
    | ``probe_period_s``  | 0.02      | duration of one exploratory probe (``probe``)             |
    | ``observation``     | ``"relative"`` | ``"relative"`` (15-D, tip - target) or ``"absolute"`` (18-D: tip, target) |
    | ``tip_noise_mm``    | 0         | tip-sensor noise: Gaussian SD per axis (mm) on every observed tip position |
    | ``start``           | None      | a ``StartStates``: episodes start at stored poses inside the organ (v2) |
    | ``probes_in_decision`` | False  | probes lie inside the decision period (v2) instead of adding to it |
    | ``render_mode``     | None      | ``"rgb_array"`` or ``"human"``                            |
    | ``camera``          | ``"frame"`` | ``"frame"`` (frames the anatomy and target), ``"side"`` or ``"top"`` |

    ``tip_noise_mm`` models an electromagnetic tip tracker's jitter: independent Gaussian noise on the tip
    position of every observation (the policy's and every probe's; the tip velocity is the simulator's), never
    on the physics, the reward or success; its generator is seeded from the reset's seed as a stream apart from
    the env's own draws. 0 (the default) is the paper's noise-free sensor, bit for bit. The controllers of
    ``jedp.controllers`` read the tip from the physics and do not see it. ``docs/environments.md`` gives the
    measured jitter of commercial trackers.

    ## Version history
    | id                   | what changed                                                              |
    |----------------------|---------------------------------------------------------------------------|
    | ``JEDP/Stomach-v2``  | v1's stomach at the paper's 4 Hz (probes inside the decision), starts in the body |
    | ``JEDP/Vessel-v2``   | v1's vessel at 4 Hz, starts in the aorta, targets at the closed ends of both iliacs |
    | ``JEDP/Stomach-v1``  | contact-rich: a J-shaped stomach of sprung wall patches, an oesophageal overtube |
    | ``JEDP/Vessel-v1``   | contact-rich: a bifurcating vessel with pulsatile flow and a 60 degree bend |
    | ``JEDP/*-v0``        | the first anatomies, frozen so that the v0 study's numbers stay reproducible |

    The anatomies page of the documentation gives every dimension and its source.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 17}
    _frame_cam = None  # the framing camera of the current episode (``render_rgb``); class-level: pickles predate it
    # Class-level defaults: an env pickled before these existed (exact training resume) still steps.
    path_per_decision_mm: float = 0.0
    _decision_tip_mm: np.ndarray | None = None
    observation_mode: str = "relative"
    _obs_low, _obs_high = _OBS_BOUNDS["relative"]
    #: ``probe_sequence`` runs collision-free probes as one rollout (False: one by one; the same numbers).
    batch_probes: bool = True
    tip_noise_mm: float = 0.0
    _noise_rng: np.random.Generator | None = None
    start: StartStates | None = None
    start_index: int | None = None
    _start_states: tuple[StartState, ...] | None = None
    probes_in_decision: bool = False
    _episode_start_s: float = 0.0
    _decision_time_s: float = 0.0
    _decision_s: float = 0.0

    def __init__(
        self,
        anatomy: Anatomy,
        *,
        young_modulus: float | None = None,
        poisson_ratio: float | None = None,
        target_list: str | np.ndarray = "A",
        targets_file: str | os.PathLike | None = None,
        robot: RobotConfig | None = None,
        sim: SimConfig | None = None,
        tendon_gain_mm: float = 1.0,
        insertion_gain_mm: float = 2.5,
        probe_period_s: float = 0.02,
        observation: str = "relative",
        tip_noise_mm: float = 0.0,
        start: StartStates | None = None,
        probes_in_decision: bool = False,
        success_radius_mm: float = 3.0,
        progress_weight: float = 1.0,
        step_penalty: float = 0.05,
        path_weight: float = 0.02,
        contact_weight: float = 5.0,
        success_bonus: float = 10.0,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        camera: str = FRAMING_CAMERA,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if not isinstance(observation, str) or observation not in OBSERVATION_LAYOUTS:
            raise ValueError(
                f"observation must be one of {tuple(OBSERVATION_LAYOUTS)} (tip - target, 15-D; or the absolute tip "
                f"and target positions, 18-D), got {observation!r}"
            )
        for name, value in (
            ("tendon_gain_mm", tendon_gain_mm),
            ("insertion_gain_mm", insertion_gain_mm),
            ("probe_period_s", probe_period_s),
            ("success_radius_mm", success_radius_mm),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (isinstance(tip_noise_mm, int | float) and math.isfinite(tip_noise_mm) and tip_noise_mm >= 0):
            raise ValueError(f"tip_noise_mm must be a finite number >= 0 (mm, SD per axis), got {tip_noise_mm!r}")
        self.tip_noise_mm = float(tip_noise_mm)
        if start is not None and not isinstance(start, StartStates):
            raise ValueError(f"start must be a jedp.sim.start_states.StartStates or None, got {start!r}")
        if probes_in_decision not in (True, False):
            raise ValueError(f"probes_in_decision must be True or False, got {probes_in_decision!r}")
        self.start = start
        self.probes_in_decision = bool(probes_in_decision)
        robot = robot or RobotConfig()
        overrides = {
            k: float(v)
            for k, v in (("young_modulus", young_modulus), ("poisson_ratio", poisson_ratio))
            if v is not None
        }
        self.robot_cfg = replace(robot, **overrides)
        self.physics = EndoscopePhysics(self.robot_cfg, anatomy, sim)
        # Frames are rendered once per decision: one frame per dt of simulated time.
        self.metadata = {**type(self).metadata, "render_fps": max(1, int(round(1.0 / self.dt)))}
        self.observation_mode = observation
        self.layout = OBSERVATION_LAYOUTS[observation]
        self._obs_low, self._obs_high = _OBS_BOUNDS[observation]
        self.target_positions_mm, self.target_branches = resolve_target_list(target_list, targets_file)
        # A target on the mucosa moves with its wall patch: (qpos address, mm of motion per m of travel).
        self._target_anchors = [self._patch_anchor(p) for p in target_patches(target_list, targets_file)]
        self.action_gains_mm = np.array([tendon_gain_mm] * 4 + [insertion_gain_mm])
        self.probe_substeps = max(1, int(round(probe_period_s / self.physics.sim_cfg.timestep_s)))
        self.success_radius_mm = success_radius_mm
        self.weights = {
            "progress": progress_weight,
            "step": step_penalty,
            "path": path_weight,
            "contact": contact_weight,
            "success": success_bonus,
        }
        self.action_space = spaces.Box(-ACTION_LIMIT, ACTION_LIMIT, (ACT_DIM,), np.float32)
        self.observation_space = spaces.Box(self._obs_low, self._obs_high, dtype=np.float32)
        self.render_mode = render_mode
        self._render_size = (height, width)
        self._camera = camera
        self._renderer = None
        self._viewer = None
        self._warned_no_display = False
        self._target_site = self.physics.model.site("target").id
        self.target_index = 0
        self._target = self.target_positions_mm[0]
        self._anchor = self._target_anchors[0]
        self._distance = 0.0
        self._last_obs = np.zeros(self.layout.dim, np.float32)
        self.probe_path_mm = 0.0
        self.path_per_decision_mm = 0.0
        self._decision_tip_mm = None
        self._start_states: tuple[StartState, ...] | None = None
        self.start_index: int | None = None

    # ------------------------------------------------------------ Gymnasium API
    @property
    def dt(self) -> float:
        """Simulated seconds per decision (``SimConfig.control_period_s``). With ``probes_in_decision`` a JEDP
        decision's probes lie inside it; otherwise they add to it (v0 and v1)."""
        return float(self.physics.sim_cfg.control_period_s)

    @property
    def model(self):
        return self.physics.model

    @property
    def data(self):
        return self.physics.data

    @property
    def target_mm(self) -> np.ndarray:
        """Where the target is now (a target on the wall moves with its patch)."""
        return self._target

    @property
    def target_route_mm(self) -> np.ndarray | None:
        """The lumen's centreline from the entry to the current target (``Anatomy.route_mm``: mm, ~2 mm apart),
        or None where the anatomy has no branches to choose between. For model-based controllers (the map a
        real navigation plans on); the observation does not contain it."""
        routes = self.__dict__.setdefault("_routes", {})  # per target index (an env pickled before has none)
        idx = self.target_index
        if idx not in routes:
            routes[idx] = self.physics.anatomy.route_mm(self.target_positions_mm[idx], self.target_branches[idx])
        return routes[idx]

    def _patch_anchor(self, joint: str | None) -> tuple[int, np.ndarray] | None:
        if joint is None:
            return None
        m, d = self.physics.model, self.physics.data
        j = m.joint(joint).id
        axis = d.xmat[m.jnt_bodyid[j]].reshape(3, 3) @ m.jnt_axis[j]
        return int(m.jnt_qposadr[j]), axis * 1e3

    def _select_target(self, idx: int) -> None:
        self.target_index = idx
        self._anchor = self._target_anchors[idx]
        self._update_target()

    def _update_target(self, end: PeriodEnd | None = None) -> None:
        """The target's current position: its rest position plus its patch's travel (if on the wall), now
        or at a probe period's ``end`` (``probe_sequence``)."""
        rest = self.target_positions_mm[self.target_index]
        if self._anchor is None:
            if self._target is not rest:
                self._target = rest
                self.physics.model.site_pos[self._target_site] = rest * 1e-3
            return
        adr, axis_mm = self._anchor
        self._target = rest + axis_mm * (self.physics.data.qpos if end is None else end.qpos)[adr]
        self.physics.model.site_pos[self._target_site] = self._target * 1e-3

    @property
    def actuation_limits_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limits of the commanded C1..C4 pulls and insertion depth (mm): the clip range."""
        cfg = self.physics.robot_cfg
        return np.zeros(ACT_DIM), np.array([cfg.cable_max_mm] * 4 + [cfg.insertion_max_mm])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if self.tip_noise_mm > 0:
            self._seed_noise(seed)
        self._frame_cam = None  # re-framed at the episode's first frame
        options = options or {}
        n = len(self.target_positions_mm)
        if "target_index" in options:
            idx = int(options["target_index"])
            if not 0 <= idx < n:
                raise ValueError(f"target_index must lie in [0, {n}), got {idx}")
        else:
            idx = int(self.np_random.integers(n))
        self._target = None
        self._select_target(idx)  # before the reset's mj_forward, which places the target site
        if self.start is None:
            phase = float(self.np_random.uniform(0.0, self.physics.anatomy.motion_period_s))
            self.physics.reset(time_offset_s=phase)
        else:  # a stored start inside the anatomy, at its own wall-motion phase (``jedp.sim.start_states``)
            if self._start_states is None:
                self._start_states = start_states(self.physics, self.start)
            self.start_index = int(self.np_random.integers(len(self._start_states)))
            self.physics.restore_state(self._start_states[self.start_index].physics)
            self.physics.tip_path_mm = 0.0
        self._episode_start_s = self._decision_time_s = float(self.physics.data.time)
        self._decision_s = 0.0
        self._update_target()  # a target on the wall follows its patch to the reset pose
        self.probe_path_mm = 0.0
        self.path_per_decision_mm = 0.0
        self._decision_tip_mm = self.physics.tip_pos_mm.copy()
        self._distance = self._distance_to_target()
        obs = self._observe()
        return obs, self._info(success=False, unstable=False, terms={})

    def step(self, action):
        delta = self._check_action(action, clip=True) * self.action_gains_mm
        phys = self.physics
        path_before = phys.tip_path_mm
        prev_d = self._distance
        phys.set_actuation(phys.pulls_mm + delta[:4], phys.insertion_mm + delta[4])
        if self.probes_in_decision:  # the decision's probes took part of its period: the action gets the rest
            spent = int(round((phys.data.time - self._decision_time_s) / phys.sim_cfg.timestep_s))
            stable = phys.step(max(1, phys.sim_cfg.substeps - spent))
        else:
            stable = phys.step()
        self._decision_s = float(phys.data.time) - self._decision_time_s
        self._decision_time_s = float(phys.data.time)
        if not stable:
            info = self._info(success=False, unstable=True, terms={})
            return self._last_obs.copy(), 0.0, False, True, info
        tip = phys.tip_pos_mm  # read once: the observation, the path, the distance and the info share it
        force = phys.contact_force_n
        obs = self._observe(tip=tip, force=force)
        self._sample_decision_tip(tip)
        d = self._distance = self._distance_to_target(tip)
        success = d <= self.success_radius_mm
        w = self.weights
        terms = {
            "progress": w["progress"] * (prev_d - d),
            "step": -w["step"],
            "path": -w["path"] * (phys.tip_path_mm - path_before),
            "contact": -w["contact"] * _norm(force),
            "success": w["success"] if success else 0.0,
        }
        reward = float(sum(terms.values()))
        if self.render_mode == "human":
            self.render()
        return obs, reward, bool(success), False, self._info(success=success, unstable=False, terms=terms, tip=tip)

    # ------------------------------------------------------------ model-level interface (Jacobian probes)
    def probe(self, action_delta: np.ndarray, *, contacts: bool = False) -> tuple[np.ndarray, bool]:
        """Apply a small actuation increment (action units) for ``probe_period_s`` and observe.

        Collision detection is off during the probe unless ``contacts`` is True (the paper skips collision
        checking for its small exploratory moves). Simulated time passes (the anatomy keeps moving) and
        the tip's motion counts into the trajectory length, and apart into ``probe_path_mm``.
        Returns (observation, stable).
        """
        delta = self._check_action(action_delta, clip=False) * self.action_gains_mm
        phys = self.physics
        before = phys.tip_path_mm
        phys.set_actuation(phys.pulls_mm + delta[:4], phys.insertion_mm + delta[4])
        if contacts:
            stable = phys.step(self.probe_substeps)
        else:
            with phys.contacts_disabled():
                stable = phys.step(self.probe_substeps)
        self.probe_path_mm += phys.tip_path_mm - before
        if not stable:
            return self._last_obs.copy(), False
        self._distance = self._distance_to_target()
        return self._observe(), True

    def probe_sequence(self, action_deltas: np.ndarray, *, contacts: bool = False) -> list[tuple[np.ndarray, bool]]:
        """``probe`` each row of ``action_deltas`` in turn, up to the first unstable one; its (observation,
        stable) pairs.

        Collision-free probes in an anatomy that does not push on the links run as one ``mujoco.rollout``
        call (``EndoscopePhysics.step_increments``), the same as probing row by row bit for bit (a test), at
        less Python and one ``mj_forward`` per sequence. If that call goes unstable, the state before it is
        restored and the rows are probed one by one, so a failure reads as ``probe``'s own.
        """
        deltas = [self._check_action(a, clip=False) * self.action_gains_mm for a in action_deltas]
        phys = self.physics
        if not (self.batch_probes and len(deltas) > 1 and not contacts and not phys.anatomy.exerts_link_forces):
            return self._probe_one_by_one(action_deltas, contacts)
        snapshot = self.save_state()
        before = phys.tip_path_mm
        with phys.contacts_disabled():
            ends = phys.step_increments(np.array(deltas), self.probe_substeps)
        if ends is None:
            self.restore_state(snapshot)
            return self._probe_one_by_one(action_deltas, contacts)
        results = []
        for end in ends:
            self.probe_path_mm += end.tip_path_mm - before
            before = end.tip_path_mm
            results.append((self._observe(end), True))
        self._distance = self._distance_to_target()
        return results

    def _probe_one_by_one(self, action_deltas: np.ndarray, contacts: bool) -> list[tuple[np.ndarray, bool]]:
        results = []
        for a in action_deltas:
            results.append(self.probe(a, contacts=contacts))
            if not results[-1][1]:
                break
        return results

    def save_state(self):
        """Snapshot of the full physics state (and the episode bookkeeping that depends on it)."""
        tip = None if self._decision_tip_mm is None else self._decision_tip_mm.copy()
        return (
            self.physics.save_state(),
            self._distance,
            self.probe_path_mm,
            self._last_obs.copy(),
            self.target_index,
            self.path_per_decision_mm,
            tip,
            (self._episode_start_s, self._decision_time_s, self._decision_s),
        )

    def restore_state(self, snapshot) -> None:
        state, self._distance, self.probe_path_mm, last, self.target_index, self.path_per_decision_mm, tip, clock = (
            snapshot
        )
        # The decision clock (``probes_in_decision``): where the episode and the current decision started.
        self._episode_start_s, self._decision_time_s, self._decision_s = clock
        self._decision_tip_mm = None if tip is None else tip.copy()
        self.physics.restore_state(state)
        self._target = None
        self._select_target(self.target_index)
        self._last_obs = last.copy()

    def observation(self) -> np.ndarray:
        """The current observation without stepping."""
        return self._observe()

    def read_tip_mm(self) -> np.ndarray:
        """The tip sensor's reading now (mm, float64): the true tip plus a fresh draw of its noise, as every
        observation's tip carries; exactly the true tip at ``tip_noise_mm=0``. What a controller that steers by
        the tip may know (never ``physics.tip_pos_mm`` itself, which no sensor gives)."""
        tip = self.physics.tip_pos_mm.copy()
        if self.tip_noise_mm > 0:
            if self._noise_rng is None:
                self._seed_noise(None)
            tip += self._noise_rng.normal(0.0, self.tip_noise_mm, 3)
        return tip

    # ------------------------------------------------------------ helpers
    def _check_action(self, action, clip: bool) -> np.ndarray:
        """Validate an action (shape, finiteness) and optionally clip it to the box; action units."""
        shape = np.shape(action)
        if shape != (ACT_DIM,):
            raise ValueError(f"action must have shape ({ACT_DIM},) (C1..C4, M), got shape {shape}")
        a = np.asarray(action, dtype=np.float64)
        if not (math.isfinite(float(a.sum())) or np.isfinite(a).all()):  # a finite sum: every entry finite
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            raise ValueError(
                f"action must be finite, got {a.tolist()} (non-finite at index {bad}; NaN/inf in the policy output?)"
            )
        # minimum/maximum: np.clip's numbers at a fraction of its call overhead (every step).
        return np.minimum(np.maximum(a, -ACTION_LIMIT), ACTION_LIMIT) if clip else a

    def _seed_noise(self, seed: int | None) -> None:
        """The tip sensor's own generator: from the reset's seed (a stream apart from the env's, so the noise
        never shifts the targets or phases it draws), or once from the env's generator when reset unseeded."""
        if seed is not None:
            self._noise_rng = np.random.default_rng([int(seed), _NOISE_STREAM])
        elif self._noise_rng is None:
            self._noise_rng = np.random.default_rng([int(self.np_random.integers(2**63)), _NOISE_STREAM])

    def _sample_decision_tip(self, tip: np.ndarray | None = None) -> None:
        """Add the tip's displacement since the previous decision to ``path_per_decision_mm`` (``tip``: the
        physics' tip now, where the caller has read it)."""
        tip = (self.physics.tip_pos_mm if tip is None else tip).copy()
        if self._decision_tip_mm is not None:  # None only in an env unpickled from before this existed
            self.path_per_decision_mm += _norm(tip - self._decision_tip_mm)
        self._decision_tip_mm = tip

    def _distance_to_target(self, tip: np.ndarray | None = None) -> float:
        if self._anchor is not None:
            self._update_target()
        return _norm((self.physics.tip_pos_mm if tip is None else tip) - self._target)

    def _observe(
        self, end: PeriodEnd | None = None, *, tip: np.ndarray | None = None, force: np.ndarray | None = None
    ) -> np.ndarray:
        """The observation now, or at a period's ``end`` read by ``EndoscopePhysics.step_increments``
        (``tip``, ``force``: the physics' tip position and contact force now, where the caller has read them)."""
        p = self.physics if end is None else end
        obs = np.empty(self.layout.dim, np.float32)
        if self._anchor is not None:
            self._update_target(end)
        if tip is None:
            tip = p.tip_pos_mm
        if self.observation_mode == "absolute":
            obs[0:3] = tip
            obs[3:6] = self._target
            k = 6
        else:
            obs[0:3] = tip - self._target
            k = 3
        obs[k : k + 3] = p.tip_vel_mm_s
        obs[k + 3 : k + 7] = p.pulls_mm
        obs[k + 7] = p.insertion_mm
        obs[k + 8 : k + 11] = p.contact_force_n if force is None else force
        obs[k + 11] = 1.0 if p.in_contact else 0.0
        if self.tip_noise_mm > 0:  # the tip sensor: every observed tip position, never the physics
            if self._noise_rng is None:
                self._seed_noise(None)
            obs[0:3] += self._noise_rng.normal(0.0, self.tip_noise_mm, 3)
        if not (math.isfinite(float(obs.sum())) or np.isfinite(obs).all()):  # a finite sum: all finite
            np.nan_to_num(obs, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        np.minimum(np.maximum(obs, self._obs_low, out=obs), self._obs_high, out=obs)  # np.clip's numbers
        self._last_obs = obs
        return obs.copy()

    def _info(
        self, *, success: bool, unstable: bool, terms: dict[str, float], tip: np.ndarray | None = None
    ) -> dict[str, Any]:
        p = self.physics
        info: dict[str, Any] = {
            "is_success": bool(success),
            "distance_mm": self._distance,
            "path_length_mm": p.tip_path_mm,
            "path_per_decision_mm": self.path_per_decision_mm,
            "probe_path_mm": self.probe_path_mm,
            "target_index": self.target_index,
            "target_mm": self._target.copy(),
            "tip_mm": p.tip_pos_mm if tip is None else tip.copy(),  # the property returns a fresh array
            "branch": self.target_branches[self.target_index],
            "sim_unstable": bool(unstable),
            "sim_time_s": float(p.data.time),
            "episode_time_s": float(p.data.time) - self._episode_start_s,
            "decision_s": self._decision_s,
            "reward_terms": terms,
        }
        if self.start_index is not None:
            info["start_index"] = self.start_index
        for k, v in terms.items():
            info[f"reward_{k}"] = v
        if unstable:
            info["unstable_reason"] = p.unstable_reason
        return info

    def __getstate__(self) -> dict:
        # Renderers and viewers hold GL contexts; a pickled env (exact training resume) makes new ones lazily.
        state = dict(self.__dict__)
        state["_renderer"] = state["_viewer"] = None
        return state

    # ------------------------------------------------------------ rendering
    def render(self):
        if self.render_mode == "rgb_array":
            return self.render_rgb()
        if self.render_mode == "human":
            if self._viewer is None:
                if not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
                    if not self._warned_no_display:
                        gym.logger.warn("render_mode='human' needs a display; none found, so nothing is shown")
                        self._warned_no_display = True
                    return None
                import mujoco.viewer

                self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
            self._viewer.sync()
        return None

    def render_rgb(self, camera: str | None = None) -> np.ndarray:
        import mujoco

        if self._renderer is None:
            h, w = self._render_size
            _ensure_headless_gl()
            try:
                self._renderer = mujoco.Renderer(self.model, height=h, width=w)
            except Exception as exc:
                raise RuntimeError(
                    f"cannot create an offscreen MuJoCo renderer ({exc}). Headless machines need "
                    "MUJOCO_GL=egl (or osmesa) set before mujoco is first imported: set it in the environment, "
                    "or import jedp before mujoco"
                ) from exc
        opt = mujoco.MjvOption()
        opt.sitegroup[3] = 1
        name = camera or self._camera
        view = self._framing_camera() if name == FRAMING_CAMERA else name
        self._renderer.update_scene(self.data, camera=view, scene_option=opt)
        return self._renderer.render()

    def _framing_camera(self):
        """A free camera looking from the side camera's direction that frames the anatomy's wall and the target
        (every geom where an anatomy has no moving wall), fixed for the episode: computed at its first frame."""
        import mujoco

        if self._frame_cam is None:
            m, d = self.model, self.data
            # The anatomy's moving wall: geoms of bodies other than the world (guide tubes, sheaths, inlets) and
            # the robot's tree (its carriage and links).
            robot = m.body_rootid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "carriage")]
            body = m.geom_bodyid
            keep = (body != 0) & (m.body_rootid[body] != robot) & (m.geom_rbound > 0)
            if not keep.any():
                keep = m.geom_rbound > 0  # planes have no bound
            radius = m.geom_rbound[keep][:, None]
            points = np.vstack([d.geom_xpos[keep] - radius, d.geom_xpos[keep] + radius])
            target = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "target")
            if target >= 0:
                points = np.vstack([points, d.site_xpos[target]])
            lo, hi = points.min(axis=0), points.max(axis=0)
            h, w = self._render_size
            half_fov = np.radians(m.vis.global_.fovy) / 2
            need = max((hi[2] - lo[2]) / 2, (hi[0] - lo[0]) / 2 * h / w) / np.tan(half_fov)
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = (lo + hi) / 2
            cam.azimuth, cam.elevation = 90.0, -10.0
            cam.distance = 1.08 * need + (hi[1] - lo[1]) / 2
            self._frame_cam = cam
        return self._frame_cam

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def _ensure_headless_gl() -> None:
    """Switch MuJoCo's renderer to EGL when there is no display and mujoco picked GLFW at import.

    MuJoCo chooses its GL backend from ``MUJOCO_GL`` when it is first imported; ``import jedp`` sets EGL,
    but a script may have imported mujoco first. While PyOpenGL is not loaded yet, the choice can still
    be changed.
    """
    if os.environ.get("DISPLAY") or not sys.platform.startswith("linux"):
        return
    from mujoco.rendering.classic import gl_context

    ctx = getattr(gl_context, "GLContext", None)
    if ctx is None or "glfw" not in ctx.__module__ or "OpenGL" in sys.modules:
        return
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from mujoco import egl

    gl_context.GLContext = egl.GLContext


class AnatomyEnv(EndoscopeEnv):
    """A registered env: ``EndoscopeEnv`` in a registered anatomy (``jedp.anatomies``), by name.

    The anatomy's entry gives the robot's insertion range and the target-list file; ``peristalsis_scale``
    and ``tissue_young_modulus`` are the two anatomy knobs the study varies.
    """

    def __init__(
        self,
        anatomy_name: str,
        peristalsis_scale: float = 1.0,
        tissue_young_modulus: float | None = None,
        **kwargs: Any,
    ) -> None:
        entry = get_anatomy(anatomy_name)
        kwargs = {**entry.env_kwargs, **kwargs}
        kwargs.setdefault("robot", entry.robot_config())
        kwargs.setdefault("targets_file", entry.targets_path())
        anatomy = entry.make(peristalsis_scale=peristalsis_scale, tissue_young_modulus=tissue_young_modulus)
        super().__init__(anatomy, **kwargs)


def _norm(v: np.ndarray) -> float:
    """``float(np.linalg.norm(v))`` for a float64 vector, bit for bit (numpy computes ``sqrt(v @ v)``), without
    its call overhead (three per step)."""
    return math.sqrt(float(v.dot(v)))
