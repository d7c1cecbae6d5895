"""``JacobianExploration``: probe the robot before every decision and append vec(J) to the observation.

At every decision point (after ``reset`` and after each ``step``) the wrapper makes one small exploratory
move per action DOF, ``dA = delta I`` (5 moves: C1..C4, M; signs flipped at upper limits, below), records
the observation change of each, estimates ``J`` with :func:`jedp.jacobian.estimator.estimate_jacobian`,
and returns ``[o_t, vec(J)]``.

Modes
-----
``physical`` (default, the paper's method; what a real endoscope can do)
    The probes are executed on the robot one after another, each lasting the env's ``probe_period_s``
    (``EndoscopeEnv.probe_sequence`` runs a collision-free probing as one ``mujoco.rollout`` call: the same
    numbers as probe by probe, bit for bit).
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

Drift correction (``drift_correction=True``; default False: the paper's probes, bit for bit)
------------------------------------------------------------------------------------------
While the probes run, the body does not stand still: the anatomy moves (peristalsis, pulsation) and the
robot is still ringing from the last step's command change. A probe's ``dO`` is then its action's effect
plus this ongoing motion, and the motion lands in J as if the DOF had caused it. With drift correction
the probing starts with one zero-action reference probe of the same duration (same collision setting);
its observation change, the drift over one probe period, is subtracted from every probe's ``dO``, so J
is the actions' effect, to the extent that the drift stays the same over the next probes. In physical
mode the reference probe runs on the robot (one more probe period of simulated time and tip path, so
``probe_path_mm`` grows by it; the return move is unchanged: the reference commands nothing). In
snapshot mode it runs from the saved state like every probe, so each ``dO`` is exactly the change the
action makes against the same instant's unperturbed motion: snapshot mode with drift correction is the
drift-free oracle J (a finite difference at a frozen instant); plain snapshot mode is not drift-free.
``last_drift`` holds the latest reference change (over the J features; zeros while off).

The reference assumes the drift over the next probes is the drift over the reference probe. It is for
a steady motion: with a target gliding at constant speed in front of the resting robot the corrected J is
the drift-free one (``tests/test_ablations.py``). It is not for a decaying one. Measured (tip J,
Frobenius distance to the oracle at the same states, 6 decisions at rest): in ``JEDP/Stomach-v1`` with a
free robot (its former 25 deg / 8 mm-cardia entry) plain 0.67-0.75, corrected 0.26; the remainder is
the sequential probes' own dynamics, 0.17 in the motionless ``JEDP/Stomach-v0``, where the correction
changes nothing. With the shaft leaning on the wall (the 45 deg / 6 mm-cardia entry) the contact makes
the motion uneven and the correction does harm (plain 2.1, corrected 2.8 for two of three seeds; 0.47
and 0.23 for the third, whose robot was free), as it does right after moves, where the robot's decaying
response to its new command dominates (12 random actions in the free v1: plain 0.80, corrected 1.46).

Realizable probings (``probing``; default ``"sequential"``: the paper's, bit for bit)
------------------------------------------------------------------------------------
Physical mode only, the same probing cost as the paper's (six probe periods: five moves and the return), and
no rewinding: what a real endoscope can do. Both read the probing as one linear model over its six periods,
``dO_k = du_k^T J + c`` (``du_k`` the command change of period ``k``, ``c`` the ongoing motion per period,
assumed steady over the probing), solved exactly by least squares (six equations, six unknowns per feature):

- ``"loop"``: the paper's moves; because they return the command to where it started, the drift term is the
  mean of the six observed changes, and each probe's ``dO`` is its change minus that mean (no reference probe:
  ``drift_correction``'s extra period is not needed).
- ``"multiplexed"``: several DOFs move in each period (``MULTIPLEX_DESIGN``: each DOF at ``0`` or its probe
  offset, signs flipped at the upper limits as above), which halves the estimate's variance under sensor noise
  (see ``tip_noise_mm``) at the same cost.

``d_actions`` stays the paper's ``delta I`` (with flips): the estimate is the ridge J that probes of that
matrix would give had they observed the least-squares J (``estimate_jacobian(dA, dA^T J_ls)``, as adaptive
exploration does), so J keeps the paper's scale. ``last_drift`` holds the fitted ``c``.

Adaptive exploration (``exploration="adaptive"``; default ``"every_step"``: probe at every decision)
------------------------------------------------------------------------------------------------
The paper's future work: probe only when the current J stops predicting the robot. At each decision after
the episode's first, the tip motion of the step just taken (the observation's tip entries, from the
previous decision's observation) is predicted as ``da^T J_tip`` from the step's applied action change
``da`` (the change of the commanded actuation divided by the gains: the action after the box and
actuator-range clips, in action units). If the prediction missed the observed motion by at least
``threshold_mm`` (Euclidean, mm), the wrapper probes as usual; otherwise it does not probe and updates J
by Broyden's rule (:func:`jedp.jacobian.broyden.broyden_update`, step ``broyden_alpha``) from ``da`` and
the observed change of every J feature (the tip only for ``features="tip"``, all 15 / 18 rows for
``"all"``). ``threshold_mm=0`` probes at every decision: observations, rewards and physics are exactly
the every-step wrapper's. The first decision of an episode, and the one after a failed probing, always
probe.

The ridge shrinks the estimated J (by ``delta^2 / (delta^2 + ridge)``, 0.2 at the defaults), so the
estimate itself under-predicts a move. Prediction and update therefore use the unshrunk least-squares
Jacobian of the same probes (``dA^T`` solved for ``dO``: what the probes measured per action unit); the
observation carries the ridge estimate those probes would have given had the robot moved as that
Jacobian says (``estimate_jacobian(dA, dA^T J_ls)``), so J keeps one scale whether it was probed or
updated. ``info["probed"]`` says whether this decision probed (always True for ``"every_step"``),
``info["probe_share"]`` the share of the episode's decisions that did, and ``info["prediction_miss_mm"]``
the last miss (absent where there was none to compute: a NaN would make two identical steps' infos
unequal); ``probe_path_mm`` only grows by real probes.

Features
--------
``all`` (paper): J over the full 15-D observation -> 5 x 15 = 75 values (90-D augmented observation).
``tip``: J of the tip position only -> 5 x 3 = 15 values (30-D observation).

During a collision-free probe no contact is computed, so the probe observation's contact entries are
held at their pre-probe values (they would otherwise read zero and fake a large dO).

Observation layouts
-------------------
The wrapper reads the env's layout (``env.unwrapped.layout``): the default relative one (tip - target),
or the absolute one (``EndoscopeEnv(observation="absolute")``, 18-D: tip, target, then the rest), where
``all`` gives 5 x 18 = 90 values (108-D) and ``tip`` J over the absolute tip position. J over the
relative tip is J over the absolute tip minus J over the target: the two are the same where the target
does not move during the probes (the fixed targets of the v0 anatomies). A target on the wall (the v1
anatomies) moves with its patch, by peristalsis (drift, which drift correction
removes from both) and where the robot pushes that patch; ``all`` over the absolute layout keeps that
motion apart in the target rows.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from jedp.envs.layout import ACT_DIM, ACTION_LIMIT, CONTACT_GROUPS, OBS_LAYOUT, ObservationLayout
from jedp.jacobian.broyden import broyden_update
from jedp.jacobian.estimator import DEFAULT_DELTA, DEFAULT_RIDGE, estimate_jacobian

#: Which observation entries J is estimated over: every entry (the paper) or the tip position only.
FEATURES = ("all", "tip")
MODES = ("physical", "snapshot")
#: How physical probes are scheduled and read (see the module doc): the paper's one-DOF-at-a-time moves read
#: one by one, the same moves read by least squares with a drift term, or multiplexed moves read the same way.
PROBINGS = ("sequential", "loop", "multiplexed")
#: The multiplexed probing's design: row k says which DOFs stand at their probe offset in probe period k (the
#: sixth period returns every DOF to the policy's command). Of all 0/1 designs of five periods it minimises the
#: summed variance of the five J columns under i.i.d. noise on the observed changes (2.17 against 4.17 for the
#: paper's moves with the same drift term, in units of the noise variance per delta^2).
MULTIPLEX_DESIGN = np.array(
    [[0, 0, 0, 1, 1], [0, 1, 1, 0, 1], [0, 1, 1, 1, 0], [1, 0, 1, 1, 0], [1, 1, 0, 0, 0]], dtype=np.float64
)
#: The loop probing's design: the paper's moves, as offsets (DOF i stays at its offset from period i on).
LOOP_DESIGN = np.tril(np.ones((ACT_DIM, ACT_DIM)))
#: When to probe: at every decision (the paper), or only when J stops predicting the tip (see the module doc).
EXPLORATIONS = ("every_step", "adaptive")
#: Default miss (mm) of the predicted tip motion at which adaptive exploration probes again (the choice of
#: 0.5 mm is justified where ``jedp-adaptive`` is registered, ``jedp.methods.registry``).
DEFAULT_THRESHOLD_MM = 0.5
#: Broyden step of the adaptive update: half of the latest miss corrected per step (as the model-less
#: controller's default), which damps the peristaltic drift that the step's observed motion contains.
DEFAULT_BROYDEN_ALPHA = 0.5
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

    Before every decision the wrapper makes one exploratory move of ``delta`` per action DOF (5 moves:
    cables C1..C4 and insertion M), records how the observation changed, estimates
    ``J = (dA dA^T + ridge I)^-1 dA dO`` and returns ``[o_t, vec(J)]``. The module docstring explains the
    modes, the probes at the actuator limits, drift correction and adaptive exploration in full.

    ## Observation
    | entries              | meaning                                                                    |
    |----------------------|----------------------------------------------------------------------------|
    | ``0 .. d-1``         | the wrapped env's ``o_t`` (d = 15; 18 with ``observation="absolute"``)      |
    | ``d .. d + 5k - 1``  | vec(J), row-major 5 x k: each feature's change per unit of each action DOF |

    k = d features for ``features="all"``, 3 (the tip position) for ``"tip"``.

    ## Action
    The wrapped env's: Box [-0.4, 0.4]^5 (four cable-pull increments, one insertion increment), unchanged.

    ## Reward
    The wrapped env's, unchanged (its terms in ``info["reward_terms"]``). The probes' own tip motion counts into
    the episode's trajectory length and apart into ``info["probe_path_mm"]``.

    ## Arguments
    | argument             | default          | meaning                                                  |
    |----------------------|------------------|----------------------------------------------------------|
    | ``delta``            | 0.05             | probe size, ``dA = delta I`` (the paper's); in (0, 0.4]   |
    | ``ridge``            | 0.01             | ridge lambda of the estimate (the paper's)                |
    | ``mode``             | ``"physical"``   | probes on the robot (the paper's); ``"snapshot"``: rewound (oracle) |
    | ``features``         | ``"all"``        | J over every observation entry, or ``"tip"`` only         |
    | ``probe_contacts``   | ``"auto"``       | collisions off in probes that start free (the paper), on in contact |
    | ``drift_correction`` | False            | subtract a zero-action reference probe's drift            |
    | ``probing``          | ``"sequential"`` | physical: the paper's; ``"loop"`` / ``"multiplexed"`` fit a drift term |
    | ``exploration``      | ``"every_step"`` | or ``"adaptive"``: re-probe only when J mispredicts       |
    | ``threshold_mm``     | 0.5              | adaptive: the tip misprediction that triggers a re-probe  |
    | ``broyden_alpha``    | 0.5              | adaptive: the Broyden update's step between probings      |

    ## Info
    ``probed`` (whether this decision probed), ``probe_share``, ``probe_path_mm``, ``path_per_decision_mm``,
    ``prediction_miss_mm`` (adaptive), ``sim_unstable`` / ``unstable_reason`` where a probe destabilized the
    simulation (the episode then truncates cleanly).

    ## Version history
    - ``probing`` (the probing issue): ``loop`` and ``multiplexed``, realizable probings read with a drift term;
      the default ``sequential`` is the paper's, bit for bit.
    - v1 (with ``JEDP/Stomach-v1`` and ``JEDP/Vessel-v1``): collision-free probings batched into one
      ``mujoco.rollout`` call (the same numbers), drift correction, adaptive exploration.
    - v0: the paper's sequential physical probes and the snapshot ablation.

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
        drift_correction: bool = False,
        exploration: str = "every_step",
        threshold_mm: float = DEFAULT_THRESHOLD_MM,
        broyden_alpha: float = DEFAULT_BROYDEN_ALPHA,
        probing: str = "sequential",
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
        if drift_correction not in (True, False):
            raise ValueError(f"drift_correction must be True or False, got {drift_correction!r}")
        if exploration not in EXPLORATIONS:
            raise ValueError(f"exploration must be one of {EXPLORATIONS}, got {exploration!r}")
        if not (np.isfinite(threshold_mm) and threshold_mm >= 0):
            raise ValueError(f"threshold_mm must be finite and >= 0, got {threshold_mm!r}")
        if not (np.isfinite(broyden_alpha) and 0 < broyden_alpha <= 1):
            raise ValueError(f"broyden_alpha must lie in (0, 1], got {broyden_alpha!r}")
        if probing not in PROBINGS:
            raise ValueError(f"probing must be one of {PROBINGS}, got {probing!r}")
        if probing != "sequential" and (mode != "physical" or drift_correction):
            raise ValueError(
                f"probing={probing!r} is a physical probing that fits its own drift term: it takes mode='physical' "
                f"and drift_correction=False, got mode={mode!r}, drift_correction={drift_correction!r}"
            )
        base = env.observation_space
        layout = getattr(env.unwrapped, "layout", OBS_LAYOUT)
        if not isinstance(base, spaces.Box) or base.shape != (layout.dim,):
            raise ValueError(f"JacobianExploration expects the {layout.dim}-D endoscope observation, got {base}")
        self.delta = float(delta)
        self.ridge = float(ridge)
        self.mode = mode
        self.features = features
        self.probe_contacts = probe_contacts
        self.drift_correction = bool(drift_correction)
        self.exploration = exploration
        self.threshold_mm = float(threshold_mm)
        self.broyden_alpha = float(broyden_alpha)
        self.probing = probing
        # Recorded after validation, with the values the wrapper uses, so that the spec rebuilds it exactly.
        gym.utils.RecordConstructorArgs.__init__(
            self,
            delta=self.delta,
            ridge=self.ridge,
            mode=mode,
            features=features,
            probe_contacts=probe_contacts,
            drift_correction=self.drift_correction,
            exploration=exploration,
            threshold_mm=self.threshold_mm,
            broyden_alpha=self.broyden_alpha,
            probing=probing,
        )
        self._feat = feature_slice(features, layout)
        # The tip rows within the J features (the adaptive prediction's rows).
        tip = layout.slice("tip")
        self._tip = slice(tip.start - self._feat.start, tip.stop - self._feat.start)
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
        self.last_drift = np.zeros(self.d_f)
        self._contacts_now = False
        self._reset_adaptive()

    # Defaults for a wrapper pickled before these existed (exact training resume): the plain wrapper.
    drift_correction = False
    exploration = "every_step"
    threshold_mm = DEFAULT_THRESHOLD_MM
    broyden_alpha = DEFAULT_BROYDEN_ALPHA
    probing = "sequential"
    last_miss_mm = float("nan")
    decisions = 0
    probings = 0
    #: The unshrunk (least-squares) J that adaptive exploration predicts with and updates; None: probe next.
    _j_ls: np.ndarray | None = None
    #: The latest decision's observation (float64) and commanded actuation (mm): where the next step starts.
    _decision_obs: np.ndarray | None = None
    _decision_cmd: np.ndarray | None = None

    def _reset_adaptive(self) -> None:
        self._j_ls = None
        self._decision_obs = None
        self._decision_cmd = None
        self.last_miss_mm = float("nan")
        self.decisions = 0
        self.probings = 0

    # ------------------------------------------------------------------ gym API
    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._reset_adaptive()
        aug, _ = self._augment(obs)
        info = dict(info)
        base = self.env.unwrapped
        info["probe_path_mm"] = base.probe_path_mm
        info["path_per_decision_mm"] = base.path_per_decision_mm
        self._decide(aug, info, probed=True)
        return aug, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if info.get("sim_unstable"):
            self._j_ls = None
            info = dict(info)
            info["probed"] = False
            info["probe_share"] = self.probings / max(self.decisions, 1)
            return self._pack(obs, np.zeros_like(self.last_jacobian)), reward, terminated, truncated, info
        if self._broyden_step(obs):
            aug, ok, probed = self._pack(obs, self.last_jacobian), True, False
        else:
            (aug, ok), probed = self._augment(obs), True
        info = dict(info)
        base = self.env.unwrapped
        self._decide(aug, info, probed)
        info["probe_path_mm"] = base.probe_path_mm
        info["path_length_mm"] = base.physics.tip_path_mm
        info["path_per_decision_mm"] = base.path_per_decision_mm  # probes are not decisions: unchanged by them
        if not ok:
            info["sim_unstable"] = True
            info["unstable_reason"] = base.physics.unstable_reason
            truncated = True
        return aug, reward, terminated, truncated, info

    # ------------------------------------------------------------------ adaptive exploration
    def _decide(self, aug: np.ndarray, info: dict, probed: bool) -> None:
        """Book a decision: remember its observation and command (the next step's start), report it."""
        self.decisions += 1
        self.probings += int(probed)
        self._decision_obs = aug[: self.env.unwrapped.layout.dim].astype(np.float64)
        self._decision_cmd = self.env.unwrapped.physics.actuation_mm.copy()
        info["probed"] = bool(probed)
        info["probe_share"] = self.probings / self.decisions
        if np.isfinite(self.last_miss_mm):
            info["prediction_miss_mm"] = self.last_miss_mm

    def _broyden_step(self, obs: np.ndarray) -> bool:
        """Adaptive exploration: predict the last step's tip motion with J; when it missed by less than
        ``threshold_mm``, update J by Broyden's rule and return True (no probing this decision)."""
        self.last_miss_mm = float("nan")
        if self.exploration != "adaptive" or self._j_ls is None or self._decision_obs is None:
            return False
        base = self.env.unwrapped
        # The action the step applied: the command's change (after both clips), in action units.
        d_a = (base.physics.actuation_mm - self._decision_cmd) / base.action_gains_mm
        d_o = obs[self._feat].astype(np.float64) - self._decision_obs[self._feat]
        miss = float(np.linalg.norm(d_o[self._tip] - d_a @ self._j_ls[:, self._tip]))
        self.last_miss_mm = miss
        if not miss < self.threshold_mm:  # threshold 0 (or a NaN miss): probe
            return False
        # J maps actions to changes as do = da^T J, i.e. J^T is broyden_update's (d_x x d_q) Jacobian.
        self._j_ls = broyden_update(self._j_ls.T, d_a, d_o, self.broyden_alpha).T
        jac = estimate_jacobian(self.d_actions, self.d_actions.T @ self._j_ls, self.ridge)
        self.last_jacobian = np.clip(jac, -J_LIMIT, J_LIMIT).astype(np.float32)
        return True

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
        drift = np.zeros(self.d_f)
        if self.mode == "snapshot":
            snap = base.save_state()
            ref = obs.astype(np.float64)
            if self.drift_correction:  # the unperturbed motion over one probe period, from the same state
                o, ok = base.probe(np.zeros(n), contacts=contacts)
                drift = self._hold_contact(o, ref)[self._feat] - ref[self._feat]
                base.restore_state(snap)
                if not ok:
                    return d_obs, obs, False
            self.last_drift = drift
            for i in range(n):
                o, ok = base.probe(probes[:, i], contacts=contacts)
                d_obs[i] = self._hold_contact(o, ref)[self._feat] - ref[self._feat] - drift
                base.restore_state(snap)
                if not ok:
                    break
            return d_obs, obs, ok
        if self.probing != "sequential":
            return self._probe_fitted(obs, probes, contacts)
        # The whole sequence at once (one rollout where it can; it stops at the first unstable probe): the
        # reference probe if drift-corrected, the probes, and the return move, which subtracts exactly what
        # was applied (every probe stayed in range), so the command is the policy's again, to rounding.
        moves = [probes[:, i] for i in range(n)] + [-probes.sum(axis=1)]
        if self.drift_correction:  # the reference probe: commands nothing, observes the ongoing motion
            moves.insert(0, np.zeros(n))
        results = iter(base.probe_sequence(np.array(moves), contacts=contacts))
        prev = obs.astype(np.float64)
        if self.drift_correction:
            o, ok = next(results)
            if not ok:
                return d_obs, prev.astype(np.float32), False
            o = self._hold_contact(o, prev)
            drift = o[self._feat] - prev[self._feat]
            prev = o
        self.last_drift = drift
        for i in range(n):
            o, ok = next(results)
            if not ok:
                return d_obs, prev.astype(np.float32), False
            o = self._hold_contact(o, prev)
            d_obs[i] = o[self._feat] - prev[self._feat] - drift
            prev = o
        after, ok = next(results)
        return d_obs, after, ok

    def _probe_fitted(self, obs: np.ndarray, probes: np.ndarray, contacts: bool) -> tuple[np.ndarray, np.ndarray, bool]:
        """The ``loop`` / ``multiplexed`` probings: the design's periods on the robot, then the return, read by
        least squares with a drift term (module doc); dO as ``delta I`` probes would see the fitted J."""
        design = LOOP_DESIGN if self.probing == "loop" else MULTIPLEX_DESIGN
        offsets = design @ probes.T  # period k: every DOF's offset from the policy's command (action units)
        n = self.d_a
        moves = np.diff(np.vstack([np.zeros(n), offsets, np.zeros(n)]), axis=0)
        prev = obs.astype(np.float64)
        changes = []
        for o, ok in self.env.unwrapped.probe_sequence(moves, contacts=contacts):
            if not ok:
                return np.zeros((n, self.d_f)), prev.astype(np.float32), False
            o = self._hold_contact(o, prev)
            changes.append(o[self._feat] - prev[self._feat])
            prev = o
        if len(changes) < len(moves):  # the sequence stopped early without saying why: treat as failed
            return np.zeros((n, self.d_f)), prev.astype(np.float32), False
        theta = np.linalg.solve(np.hstack([moves, np.ones((len(moves), 1))]), np.array(changes))
        self.last_drift = theta[n]
        return probes.T @ theta[:n], prev.astype(np.float32), True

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
            if self.exploration == "adaptive":  # what the probes measured per action unit (no ridge)
                self._j_ls = np.linalg.lstsq(self.d_actions.T, d_obs, rcond=None)[0]
        else:
            self.last_jacobian = np.zeros((self.d_a, self.d_f), np.float32)
            self._j_ls = None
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
            out = {"delta": env.delta, "ridge": env.ridge, "mode": env.mode, "features": env.features}
            if env.drift_correction:
                out["drift_correction"] = True
            if env.exploration != "every_step":
                out.update(exploration=env.exploration, threshold_mm=env.threshold_mm)
            return out
        env = env.env
    return {}
