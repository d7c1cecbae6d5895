"""The compiled robot + anatomy model and the operations a task needs on it.

``EndoscopePhysics`` owns one ``MjModel``/``MjData`` pair and knows the robot's elements by name. It
turns actuation (cable pulls and insertion depth in mm) into servo set-points, advances time with the
anatomy's wall motion and flow applied at every substep, reads the sensors, detects instability, and
saves/restores the full physics state. It knows nothing about targets or rewards.
"""

from __future__ import annotations

import contextlib
import functools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numpy as np

from jedp.sim.anatomy import Anatomy
from jedp.sim.robot import RobotConfig, add_robot, cable_targets
from jedp.sim.walls import pair_patches_with_robot

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
# What the open-loop substep controls set: servo controls and generalized forces (the walls' spring
# preloads), plus Cartesian forces on the links for anatomies that push on them (blood flow).
_CONTROLS = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED
_CONTROLS_XFRC = _CONTROLS | mujoco.mjtState.mjSTATE_XFRC_APPLIED


_SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG, "pgs": mujoco.mjtSolver.mjSOL_PGS}
_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
_JACOBIANS = {
    "auto": mujoco.mjtJacobian.mjJAC_AUTO,
    "dense": mujoco.mjtJacobian.mjJAC_DENSE,
    "sparse": mujoco.mjtJacobian.mjJAC_SPARSE,
}


@dataclass(frozen=True)
class SimConfig:
    """Time stepping of the simulation."""

    timestep_s: float = 0.005
    """MuJoCo time step. The ``discrete`` integrator is clean up to 5 ms at 15 kPa and diverges at 10 ms."""
    control_period_s: float = 0.06
    """Simulated time per RL step: the paper's 6 scene cycles of 10 ms."""
    gravity: bool = False
    """Gravity on the robot (off as in the authors' SOFA scene; a 15 kPa rod cannot carry its weight)."""
    solver_iterations: int = 30
    """Constraint solver iterations per step."""
    solver: str = "newton"
    """MuJoCo constraint solver: ``newton`` (v0), ``cg`` or ``pgs``. In contact-rich scenes PGS is about 2x
    faster per step at the same accuracy class (``benchmarks/solver_accuracy.py``)."""
    cone: str = "pyramidal"
    """Friction cone: ``pyramidal`` (MuJoCo's default) or ``elliptic``."""
    solver_tolerance: float = 1e-8
    """Early-termination tolerance of the constraint solver (MuJoCo's default)."""
    wall_pairs: bool = False
    """Detect robot-patch contacts through explicit geom pairs rather than MuJoCo's broadphase: the same
    simulation bit for bit (``jedp.sim.walls.pair_patches_with_robot``), and cheaper where many patch bodies
    meet a long robot (the v1 anatomies turn it on; ``benchmarks/results/substep_profile.md``). The pairs'
    contact parameters are fixed at compile time: randomise ``model.pair_*``, not ``model.geom_*``."""
    jacobian: str = "auto"
    """Storage of the constraint Jacobian: ``auto`` (MuJoCo's default: sparse from 60 DOFs on), ``dense`` or
    ``sparse``. The same equations, summed in another order (results move in the last bits). With a few dozen
    constraint rows on a 239-DOF model, dense is cheaper per contact step (Stomach-v2 uses it;
    ``benchmarks/results/v2_step_cost.md``)."""

    def __post_init__(self) -> None:
        if self.solver not in _SOLVERS:
            raise ValueError(f"SimConfig.solver must be one of {sorted(_SOLVERS)}, got {self.solver!r}")
        if self.cone not in _CONES:
            raise ValueError(f"SimConfig.cone must be one of {sorted(_CONES)}, got {self.cone!r}")
        if self.jacobian not in _JACOBIANS:
            raise ValueError(f"SimConfig.jacobian must be one of {sorted(_JACOBIANS)}, got {self.jacobian!r}")
        if not (0 < self.timestep_s <= 0.01):
            raise ValueError(f"SimConfig.timestep_s must lie in (0, 0.01], got {self.timestep_s!r}")
        if not (self.control_period_s >= self.timestep_s):
            raise ValueError(
                f"SimConfig.control_period_s must be >= timestep_s={self.timestep_s!r}, got {self.control_period_s!r}"
            )

    @functools.cached_property
    def substeps(self) -> int:
        return max(1, int(round(self.control_period_s / self.timestep_s)))  # cached: asked every step


@dataclass
class PhysicsState:
    """Everything needed to put the physics back exactly where it was."""

    mj_state: np.ndarray
    pulls_mm: np.ndarray
    insertion_mm: float
    setpoint_mm: np.ndarray
    time_offset_s: float
    tip_path_mm: float
    warnings: np.ndarray


class _SensorReadings:
    """The observation's physical readings, from a sensor vector laid out as the model's ``sensordata``."""

    _sens: dict[str, tuple[int, int]]

    def _sensor(self, name: str) -> np.ndarray:
        raise NotImplementedError

    @property
    def tip_pos_mm(self) -> np.ndarray:
        return self._sensor("tip_pos") * 1e3

    @property
    def tip_vel_mm_s(self) -> np.ndarray:
        return self._sensor("tip_vel") * 1e3

    @property
    def contact_force_n(self) -> np.ndarray:
        """Net contact force exerted on the robot (the sensor reports the robot's force on the rest)."""
        return -self._sensor("contact")[1:4]

    @property
    def in_contact(self) -> bool:
        return self._sensor("contact")[0] > 0


class PeriodEnd(_SensorReadings):
    """What the physics read at the end of one period of :meth:`EndoscopePhysics.step_increments`: its
    sensors, simulated time, joint positions, commanded actuation and the trajectory length so far."""

    def __init__(
        self,
        sens: dict[str, tuple[int, int]],
        sensordata: np.ndarray,
        time: float,
        qpos: np.ndarray,
        actuation_mm: np.ndarray,
        tip_path_mm: float,
    ) -> None:
        self._sens = sens
        self.sensordata = sensordata
        self.time = time
        self.qpos = qpos
        self.pulls_mm = actuation_mm[:4]
        self.insertion_mm = float(actuation_mm[4])
        self.tip_path_mm = tip_path_mm

    def _sensor(self, name: str) -> np.ndarray:
        adr, dim = self._sens[name]
        return self.sensordata[adr : adr + dim]


class EndoscopePhysics(_SensorReadings):
    """Robot + anatomy, compiled, with named access to the parts a task uses."""

    #: Start a period with ``mj_step2`` where the previous closing ``mj_forward`` ran at the same state
    #: (``_run``): the same trajectory bit for bit, without recomputing the position and velocity stages.
    #: Off only to measure what it saves (``benchmarks/env_bound.py``).
    reuse_closing_forward: bool = True
    #: A period's closing forward pass skips the acceleration stage where nothing touches anything (``ncon ==
    #: 0``): the only acceleration-stage reading, the contact sensor, is then zero, and the next substep
    #: recomputes the stage with its own controls anyway (``_close_period``). Off only to measure it.
    lazy_closing_acceleration: bool = True

    def __init__(self, robot: RobotConfig, anatomy: Anatomy, sim: SimConfig | None = None) -> None:
        self.robot_cfg = robot
        self.anatomy = anatomy
        self.sim_cfg = sim or SimConfig()
        self.spec = self._build_spec()
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.tip_site = m.site("tip").id
        self.link_bodies = np.array([m.body(n).id for n in self.names.links])
        self.cable_actuators = np.array([m.actuator(n).id for n in self.names.cable_actuators])
        self.insertion_actuator = m.actuator(self.names.insertion_actuator).id
        self.insertion_qpos = m.jnt_qposadr[m.joint(self.names.insertion_joint).id]
        self._servo_actuators = np.append(self.cable_actuators, self.insertion_actuator)
        self.tendon_ids = np.array([m.tendon(n).id for n in self.names.tendons])
        wall_joints = [m.joint(n).id for n in anatomy.patches.joint_names]
        self.wall_qpos = m.jnt_qposadr[wall_joints]
        self.wall_dof = m.jnt_dofadr[wall_joints]
        # The anatomy is built before the robot, so its patch dofs are one block (a slice, not a gather).
        first = int(self.wall_dof[0])
        if not np.array_equal(self.wall_dof, np.arange(first, first + len(self.wall_dof))):
            raise RuntimeError("the wall patches' dofs must be contiguous (build the anatomy before the robot)")
        self._wall_dofs = slice(first, first + len(self.wall_dof))
        # Generalized force per unit wall-motion signal: k_j B_ij moves patch j's rest position by B_ij s_i.
        self.wall_k = np.asarray(anatomy.patches.stiffness)
        self._wall_load_basis = anatomy.wall_motion_basis_m() * self.wall_k
        self._sens = {
            n: (m.sensor_adr[m.sensor(n).id], m.sensor_dim[m.sensor(n).id]) for n in ("tip_pos", "tip_vel", "contact")
        }
        anatomy.attach_robot(robot)
        # Rest lengths of the cables with the robot straight.
        mujoco.mj_forward(m, self.data)
        self.cable_rest_m = self.data.ten_length[self.tendon_ids].copy()
        self.pulls_mm = np.zeros(4)
        self.insertion_mm = 0.0
        # Set-points the servos track: they slew towards the command at the motors' top speed.
        self.setpoint_mm = np.zeros(5)
        self._slewing = False
        dt = self.sim_cfg.timestep_s
        self._max_slew_mm = dt * np.array([robot.cable_speed_mm_s] * 4 + [robot.insertion_speed_mm_s])
        self.time_offset_s = 0.0
        self.tip_path_mm = 0.0
        self.unstable_reason: str | None = None
        # A control period runs as one open-loop ``mujoco.rollout`` call on the calling thread: the GIL is
        # released for all its substeps (ThreadVecEnv steps envs in parallel) and no Python runs between them.
        self._rollout = mujoco.rollout.Rollout(nthread=0)
        self._control_spec = int(_CONTROLS_XFRC if anatomy.exerts_link_forces else _CONTROLS)
        self._ncontrol = mujoco.mj_stateSize(m, self._control_spec)
        self._nstate = mujoco.mj_stateSize(m, _FULL)
        self._counts: dict[int, np.ndarray] = {}
        self._reach: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._offsets: dict[tuple[int, float], np.ndarray] = {}
        # No actuator activations, mocap bodies, user data or plugins: the physics state is (time, qpos, qvel).
        self._state_is_time_qpos_qvel = self._nstate == 1 + m.nq + m.nv
        self._derive_model_layout()
        # Where the last closing mj_forward ran (``_forward``); None: the next substep runs a full mj_step.
        self._forwarded: tuple[bytes, bytes, int, int] | None = None
        self._tip_sensor = slice(self._sens["tip_pos"][0], self._sens["tip_pos"][0] + 3)
        self.reset()

    # ---------------------------------------------------------------- build
    def _build_spec(self) -> mujoco.MjSpec:
        spec = mujoco.MjSpec()
        spec.modelname = f"jedp_{self.anatomy.name}"
        opt = spec.option
        opt.timestep = self.sim_cfg.timestep_s
        opt.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
        opt.gravity = [0.0, 0.0, -9.81] if self.sim_cfg.gravity else [0.0, 0.0, 0.0]
        opt.iterations = self.sim_cfg.solver_iterations
        opt.solver = _SOLVERS[self.sim_cfg.solver]
        opt.cone = _CONES[self.sim_cfg.cone]
        opt.tolerance = self.sim_cfg.solver_tolerance
        opt.jacobian = _JACOBIANS[self.sim_cfg.jacobian]
        spec.visual.global_.offwidth = 1920
        spec.visual.global_.offheight = 1080
        spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
        spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
        spec.stat.center = [0.04, 0.0, -0.01]
        spec.stat.extent = 0.12
        spec.worldbody.add_light(pos=[0.05, -0.2, 0.3], dir=[0, 0.5, -1], diffuse=[0.5, 0.5, 0.5])
        spec.worldbody.add_camera(name="side", pos=[0.045, -0.22, 0.0], xyaxes=[1, 0, 0, 0, 0, 1], fovy=45)
        spec.worldbody.add_camera(name="top", pos=[0.045, 0.0, 0.22], xyaxes=[1, 0, 0, 0, 1, 0], fovy=45)
        self.anatomy.build(spec)
        # Where the task's target is drawn (moved by the env; a site has no physical effect).
        spec.worldbody.add_site(name="target", pos=[0, 0, 0], size=[0.0015, 0, 0], rgba=[0.1, 0.9, 0.1, 1.0])
        tip_offset = self.robot_cfg.radius_mm
        base = self.anatomy.robot_base_pos_m(self.robot_cfg.length_mm, tip_offset)
        self.names = add_robot(spec, self.robot_cfg, base)
        if self.sim_cfg.wall_pairs:
            pair_patches_with_robot(spec, self.anatomy.patches.geom_names, self.names.link_geoms)
        s = spec.add_sensor(name="tip_pos", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_SITE)
        s.objname = "tip"
        s = spec.add_sensor(name="tip_vel", type=mujoco.mjtSensor.mjSENS_FRAMELINVEL, objtype=mujoco.mjtObj.mjOBJ_SITE)
        s.objname = "tip"
        # Net contact force between the robot (subtree of its first link) and everything else.
        s = spec.add_sensor(name="contact", type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=mujoco.mjtObj.mjOBJ_XBODY)
        s.objname = self.names.links[0]
        s.intprm = [3, 3, 1]  # data = found|force, reduce = netforce, num = 1
        return spec

    # ---------------------------------------------------------------- pickling
    def __getstate__(self) -> dict:
        # A pickled physics (exact training resume) needs the compiled model and data only: MjSpec cannot be
        # pickled and the rollout runner holds threads.
        state = dict(self.__dict__)
        state.pop("spec", None)
        state.pop("_rollout", None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.__dict__.setdefault("_offsets", {})  # pickled before the cache existed (older resume states)
        self.__dict__.setdefault("_reach", {})
        self._derive_model_layout()  # a state pickled before these existed lacks them
        # An unpickled MjData need not carry the forward pass's intermediate results: the next substep recomputes.
        self._forwarded = None
        self._rollout = mujoco.rollout.Rollout(nthread=0)

    def _only_acceleration_sensor_is_contact(self) -> bool:
        """Whether the contact sensor is the model's one acceleration-stage reading (no plugins, energy off):
        then a contact-free closing forward can leave the acceleration stage out (``_close_period``)."""
        m = self.model
        acc = np.flatnonzero(m.sensor_needstage == mujoco.mjtStage.mjSTAGE_ACC)
        energy = m.opt.enableflags & mujoco.mjtEnableBit.mjENBL_ENERGY
        contact = m.sensor("contact").id
        return list(acc) == [contact] and not energy and m.nplugin == 0

    def _derive_model_layout(self) -> None:
        """What the hot path reads from the compiled model, derived once (at construction and unpickling)."""
        m = self.model
        self._control_columns = _ControlColumns(
            nu=m.nu,
            servos=_as_slice(self._servo_actuators),
            wall_loads=slice(m.nu + self._wall_dofs.start, m.nu + self._wall_dofs.stop),
            has_xfrc=bool(self._control_spec & mujoco.mjtState.mjSTATE_XFRC_APPLIED),
        )
        adr, dim = self._sens["contact"]
        self._contact_sensor = slice(adr, adr + dim)
        self._lazy_acceleration_ok = self._only_acceleration_sensor_is_contact()

    # ---------------------------------------------------------------- state
    def reset(self, time_offset_s: float = 0.0) -> None:
        """Straight robot, zero actuation, walls at their prescribed position for ``time_offset_s``."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.time_offset_s = float(time_offset_s)
        self.pulls_mm[:] = 0.0
        self.insertion_mm = 0.0
        self.setpoint_mm[:] = 0.0
        self.tip_path_mm = 0.0
        self.unstable_reason = None
        self._slewing = False
        self._apply_setpoint()
        d.qpos[self.wall_qpos] = self.anatomy.wall_displacement_m(self.time_offset_s)
        # The loads of the first substep, so that the initial observation sees them (same plan as step).
        mujoco.mj_setState(m, d, self._plan_controls(1)[0], self._control_spec)
        self._forward()

    def save_state(self) -> PhysicsState:
        m, d = self.model, self.data
        buf = np.empty(mujoco.mj_stateSize(m, _STATE))
        mujoco.mj_getState(m, d, buf, _STATE)
        return PhysicsState(
            buf,
            self.pulls_mm.copy(),
            self.insertion_mm,
            self.setpoint_mm.copy(),
            self.time_offset_s,
            self.tip_path_mm,
            d.warning.number.copy(),
        )

    def restore_state(self, state: PhysicsState) -> None:
        m, d = self.model, self.data
        mujoco.mj_setState(m, d, state.mj_state, _STATE)
        self.pulls_mm[:] = state.pulls_mm
        self.insertion_mm = state.insertion_mm
        self.setpoint_mm[:] = state.setpoint_mm
        self._slewing = True
        self.time_offset_s = state.time_offset_s
        self.tip_path_mm = state.tip_path_mm
        d.warning.number[:] = state.warnings
        self._forward()

    # ---------------------------------------------------------------- actuation
    def set_actuation(self, pulls_mm: np.ndarray, insertion_mm: float) -> None:
        """Command cable pulls (mm, clipped to [0, cable_max_mm]) and insertion depth (mm, clipped).

        The servos' set-points then slew towards the command at the motors' top speeds during ``step``.
        """
        cfg = self.robot_cfg
        # minimum/maximum rather than np.clip: the same numbers, a fifth of the call overhead (every RL step).
        np.minimum(np.maximum(pulls_mm, 0.0), cfg.cable_max_mm, out=self.pulls_mm)
        self.insertion_mm = min(max(float(insertion_mm), 0.0), cfg.insertion_max_mm)
        self._slewing = True

    @property
    def actuation_mm(self) -> np.ndarray:
        """Commanded actuation: pulls of C1..C4 and insertion depth M, in mm."""
        return np.concatenate([self.pulls_mm, [self.insertion_mm]])

    def _servo_ctrl(self, setpoints_mm: np.ndarray) -> np.ndarray:
        """Controls of ``_servo_actuators`` for set-points ``(..., 5)`` (mm): cable lengths and insertion (m)."""
        ctrl = np.empty(setpoints_mm.shape)
        ctrl[..., :4] = cable_targets(self.cable_rest_m, setpoints_mm[..., :4], self.robot_cfg.cable_slack_mm)
        ctrl[..., 4] = setpoints_mm[..., 4] * 1e-3
        return ctrl

    def _apply_setpoint(self) -> None:
        self.data.ctrl[self._servo_actuators] = self._servo_ctrl(self.setpoint_mm)

    def _plan_slew(self, n: int) -> np.ndarray | None:
        """Servo controls for the next ``n`` substeps (rows), or None when the set-points have arrived.

        Each substep the set-points move towards the command by at most the motors' top speed times the
        time step, so after ``i`` substeps they have moved ``clip(command - start, +-i * max_step)``:
        the whole period is planned in one vectorized call instead of per substep.
        """
        if not self._slewing:
            return None
        err = self.actuation_mm - self.setpoint_mm
        reach, neg_reach = self._slew_reach(n)
        setpoints = self.setpoint_mm + np.minimum(np.maximum(err, neg_reach), reach)
        self.setpoint_mm = setpoints[-1].copy()
        self._slewing = bool((np.abs(err) > reach[-1]).any())
        return self._servo_ctrl(setpoints)

    # ---------------------------------------------------------------- time
    @property
    def time_s(self) -> float:
        """Anatomy clock: simulated time plus the episode's phase offset."""
        return self.data.time + self.time_offset_s

    def _plan_controls(self, n: int, start: tuple[float, np.ndarray] | None = None) -> np.ndarray:
        """Open-loop controls for the next ``n`` substeps, laid out as ``self._control_spec`` (one row each).

        They start from the current simulated time and ``ctrl``, or from ``start = (time, ctrl)`` where the
        period follows others planned but not yet run (``step_increments``).

        Servo set-points slew (``_plan_slew``), the walls' spring preloads ``k_j d_j(t)`` follow each
        substep's time, and a flow force follows the cardiac cycle at each substep's time along the flow
        direction at the links' positions at the start of the period (links move < 3 mm in 60 ms).

        Nothing else writes ``qfrc_applied``/``xfrc_applied``, so all other entries are zero. The arrays are
        filled a few substeps at a time: numpy releases the GIL for operations on more than 500 elements,
        and with envs stepping in threads every release can hand the GIL to another env mid-step.
        """
        time, ctrl0 = (self.data.time, self.data.ctrl) if start is None else start
        times = (time + self.time_offset_s) + self._substep_offsets(n)
        controls = np.zeros((n, self._ncontrol))
        cols = self._control_columns
        ctrl = controls[:, : cols.nu]
        ctrl[:] = ctrl0
        planned = self._plan_slew(n)
        if planned is not None:
            ctrl[:, cols.servos] = planned
        xfrc = None
        if cols.has_xfrc:
            m = self.model
            xfrc = controls[:, m.nu + m.nv :].reshape(n, m.nbody, 6)
            link_pos = self.data.xpos[self.link_bodies].copy()
        # The signals are a few numbers per substep (numpy keeps the GIL); their products with the basis are not.
        signals = self.anatomy.wall_motion_signals(times)
        for chunk in _row_chunks(n, len(self.wall_dof)):  # cached: a tuple of slices per (rows, width)
            controls[chunk, cols.wall_loads] = signals[chunk] @ self._wall_load_basis
        if xfrc is not None:
            for chunk in _row_chunks(n, 3 * len(self.link_bodies)):
                forces = self.anatomy.link_forces_n(times[chunk], link_pos)
                if forces is None:
                    break
                xfrc[chunk, self.link_bodies, :3] = forces
        return controls

    def _slew_reach(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """How far (mm, +-) each set-point can have moved after each of the next ``n`` substeps (cached)."""
        cached = self._reach.get(n)
        if cached is None:
            reach = self._substep_counts(n)[:, None] * self._max_slew_mm
            cached = self._reach[n] = (reach, -reach)
        return cached

    def _substep_counts(self, n: int) -> np.ndarray:
        """``[1, 2, ..., n]`` as floats (cached: np.arange releases the GIL)."""
        counts = self._counts.get(n)
        if counts is None:
            counts = self._counts[n] = np.arange(1.0, n + 1.0)
        return counts

    def _substep_offsets(self, n: int) -> np.ndarray:
        """Start times of the next ``n`` substeps relative to now (cached per time step)."""
        key = (n, float(self.model.opt.timestep))
        offsets = self._offsets.get(key)
        if offsets is None:
            offsets = self._offsets[key] = (self._substep_counts(n) - 1.0) * self.model.opt.timestep
        return offsets

    def step(self, n_substeps: int | None = None) -> bool:
        """Advance ``n_substeps`` MuJoCo steps (default: one control period). Return False if unstable.

        The tip's trajectory length is accumulated at every substep into ``tip_path_mm``.
        """
        n = self.sim_cfg.substeps if n_substeps is None else n_substeps
        d = self.data
        tip0 = d.site_xpos[self.tip_site].copy()
        sensordata = self._run(self._plan_controls(n), n)
        # Sensors are evaluated before each substep's integration: together with the start and the final
        # position they sample the tip's path at every substep.
        tips = np.empty((n + 2, 3))
        tips[0] = tip0
        tips[1:-1] = sensordata[:, self._tip_sensor]
        tips[-1] = d.site_xpos[self.tip_site]
        self.tip_path_mm += _path_length_mm(tips)
        return self._check_stable()

    def step_increments(self, increments_mm: np.ndarray, n_substeps: int) -> list[PeriodEnd] | None:
        """Run ``len(increments_mm)`` periods of ``n_substeps`` MuJoCo steps in one ``mujoco.rollout`` call.

        Period ``i`` commands the actuation reached so far plus ``increments_mm[i]`` (C1..C4, M, mm), as
        ``set_actuation(pulls_mm + inc[:4], insertion_mm + inc[4])`` then ``step(n_substeps)`` per period would,
        and the result is the same bit for bit (a test), minus the Python and the closing ``mj_forward``
        between periods: a period's end is read from the next period's first substep, whose sensors MuJoCo
        evaluates at that state before integrating it. Position and velocity readings do not depend on the
        controls; the contact sensor does (through the actuator forces), so the ends' contact readings are
        those of the periods' end states only with collisions off, where they are zero. Returns each period's
        end (the last one read after the closing ``mj_forward``), or None if the simulation went unstable
        somewhere (the state is then wherever it stopped; restore a snapshot to redo the periods one by one).
        """
        m, d = self.model, self.data
        if self._control_spec & mujoco.mjtState.mjSTATE_XFRC_APPLIED:
            # Flow forces are planned from the links' positions at each period's start, unknown ahead.
            raise ValueError("step_increments cannot plan an anatomy that pushes on the links (flow); use step")
        k, n = len(increments_mm), n_substeps
        controls = np.empty((k * n, self._ncontrol))
        commands = np.empty((k, 5))  # C1..C4, M
        time, ctrl = d.time, d.ctrl.copy()
        dt = m.opt.timestep
        for i, inc in enumerate(increments_mm):
            self.set_actuation(self.pulls_mm + inc[:4], self.insertion_mm + inc[4])
            commands[i] = self.actuation_mm
            planned = controls[i * n : (i + 1) * n] = self._plan_controls(n, (time, ctrl))
            ctrl = planned[-1, : m.nu]
            for _ in range(n):  # MuJoCo's own clock arithmetic, so each period starts at the same time
                time += dt
        tip0 = d.site_xpos[self.tip_site].copy()
        states = np.empty((1, k * n, self._nstate))
        sensordata = self._run(controls, k * n, states)
        if not self._check_stable() or not np.isfinite(states).all():
            return None
        ends = []
        path = self.tip_path_mm
        tips = np.empty((n + 2, 3))
        start = tip0
        for i in range(k):
            tips[0] = start
            tips[1:-1] = sensordata[i * n : (i + 1) * n, self._tip_sensor]
            last = i == k - 1
            end_sens = d.sensordata.copy() if last else sensordata[(i + 1) * n]
            tips[-1] = start = end_sens[self._tip_sensor]
            path += _path_length_mm(tips)
            state = states[0, (i + 1) * n - 1]  # after the period's last substep
            ends.append(PeriodEnd(self._sens, end_sens, float(state[0]), state[1 : 1 + m.nq], commands[i], path))
        self.tip_path_mm = path
        return ends

    def _forward(self) -> None:
        """``mj_forward`` at the current state, remembered so that the next period can skip recomputing it.

        What it remembers is the position and velocity it ran at (their bytes) and the option flags it ran
        with (the probes toggle them): ``_run`` reuses its position- and velocity-stage results only at exactly
        that state, so code that writes ``qpos``/``qvel`` (or the flags) in between gets a full ``mj_step``.
        A state outside MuJoCo's bounds is not remembered: ``mj_step`` checks the state before its first stage
        (``mj_checkPos`` / ``mj_checkVel``, which warn and reset), ``mj_step2`` does not.
        """
        mujoco.mj_forward(self.model, self.data)
        self._remember_forward()

    def _remember_forward(self) -> None:
        qpos, qvel = self.data.qpos, self.data.qvel
        reusable = self.reuse_closing_forward and self._state_is_time_qpos_qvel
        if reusable and _within_bounds(qpos) and _within_bounds(qvel):
            opt = self.model.opt
            self._forwarded = (qpos.tobytes(), qvel.tobytes(), opt.disableflags, opt.enableflags)
        else:
            self._forwarded = None

    def _close_period(self) -> None:
        """The forward pass at a period's end: ``_forward``, or, where the robot touches nothing, its position
        and velocity stages with their sensors only (``lazy_closing_acceleration``).

        The acceleration stage (actuator and constraint forces, ``qacc``) feeds one reading, the contact
        sensor, which is zero without contacts (what MuJoCo's sensor writes then; a test); the dynamics never
        read it, because the next substep's ``mj_step2`` / ``mj_step`` recomputes it with its own controls. So
        after a contact-free period ``qacc`` and the force arrays hold the last substep's values, not the end
        state's; everything a step returns is the same bit for bit (the reference-trajectory tests). Call
        ``forward()`` for a fully current ``MjData``.
        """
        if not (self.lazy_closing_acceleration and self._lazy_acceleration_ok):
            self._forward()
            return
        m, d = self.model, self.data
        # mj_forward's first two stages, as mj_forwardSkip runs them (energy off: checked at construction).
        mujoco.mj_fwdPosition(m, d)
        mujoco.mj_sensorPos(m, d)
        mujoco.mj_fwdVelocity(m, d)
        mujoco.mj_sensorVel(m, d)
        if d.ncon:
            mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_VEL, 0)
        else:
            d.sensordata[self._contact_sensor] = 0.0
        self._remember_forward()

    def forward(self) -> None:
        """``mj_forward`` at the current state: every ``MjData`` quantity current, the acceleration stage's too."""
        self._forward()

    def _forward_is_current(self) -> bool:
        """Whether the last ``_forward`` ran at this very position, velocity and option flags."""
        fwd = self._forwarded
        if fwd is None:
            return False
        opt, d = self.model.opt, self.data
        return (
            fwd[0] == d.qpos.tobytes()
            and fwd[1] == d.qvel.tobytes()
            and fwd[2] == opt.disableflags
            and fwd[3] == opt.enableflags
        )

    def _run(self, controls: np.ndarray, n: int, states: np.ndarray | None = None) -> np.ndarray:
        """Roll ``n`` substeps out from the current state; return the sensors of each substep (n x nsensor).

        The first substep reuses the closing ``mj_forward`` of the previous period (or of a reset / restore)
        when it ran at this state (``_forward_is_current``): ``mj_step`` is ``mj_forward`` then the
        integrator, and the forward pass's position and velocity stages depend on the state only, not on the
        controls, so setting the new controls and running ``mj_step2`` (the acceleration stage, its sensors,
        the integrator) gives ``mj_step``'s result bit for bit (the reference-trajectory tests) at about half
        its cost. The remaining substeps run in one ``mujoco.rollout`` call, as the whole period does otherwise.
        """
        m, d = self.model, self.data
        sensordata = np.empty((1, n, m.nsensordata))
        first = 0
        if n > 0 and self._forward_is_current():
            warnings = d.warning.number  # a view of MjData's counters
            warnings[:] = 0  # as the rollout does before its first substep
            mujoco.mj_setState(m, d, controls[0], self._control_spec)
            mujoco.mj_step2(m, d)
            sensordata[0, 0] = d.sensordata
            if states is not None:
                mujoco.mj_getState(m, d, states[0, 0], _FULL)
            first = 1
            if warnings.any():  # the rollout stops here too: the rest repeat the last outputs
                sensordata[0, 1:] = d.sensordata
                if states is not None:
                    states[0, 1:] = states[0, 0]
                first = n
        if first < n:
            self._rollout_from_here(controls[first:], n - first, sensordata[:, first:], states, first)
        # Bring kinematics, contacts and sensors up to the integrated state: observations are current,
        # and a restored snapshot (which recomputes them) continues exactly like an uninterrupted run.
        self._close_period()
        return sensordata[0]

    def _rollout_from_here(
        self, controls: np.ndarray, n: int, sensordata: np.ndarray, states: np.ndarray | None, first: int
    ) -> None:
        """``n`` substeps in one ``mujoco.rollout`` call from the current state and warm start, writing into
        ``sensordata`` and ``states[:, first:]`` (views of the caller's arrays)."""
        m, d = self.model, self.data
        state0 = np.empty((1, self._nstate))
        if self._state_is_time_qpos_qvel:  # numpy copies of small arrays keep the GIL (mj_getState drops it)
            state0[0, 0] = d.time
            state0[0, 1 : 1 + m.nq] = d.qpos
            state0[0, 1 + m.nq :] = d.qvel
        else:
            mujoco.mj_getState(m, d, state0[0], _FULL)
        # Clears the warning counters first and stops at the first warning (divergence: MuJoCo auto-resets).
        # The output views are C-contiguous (their leading axis has length 1), so the rollout writes through.
        self._rollout.rollout(
            [m],
            [d],
            state0,
            controls[None],
            control_spec=self._control_spec,
            skip_checks=True,
            nstep=n,
            initial_warmstart=d.qacc_warmstart[None].copy(),
            state=None if states is None else states[:, first:],
            sensordata=sensordata,
        )

    def _check_stable(self) -> bool:
        """False (with ``unstable_reason`` set) after a MuJoCo warning or with a non-finite state."""
        d = self.data
        if d.warning.number.any():
            raised = np.flatnonzero(d.warning.number)
            names = ", ".join(mujoco.mjtWarning(int(i)).name for i in raised)
            self.unstable_reason = f"MuJoCo warning {names} at t={d.time:.3f}s"
            return False
        if not _all_finite(d.qpos, d.qvel):
            self.unstable_reason = f"non-finite state at t={d.time:.3f}s"
            return False
        return True

    @contextlib.contextmanager
    def contacts_disabled(self) -> Iterator[None]:
        """Skip collision detection (the paper's probes run without collision checking)."""
        opt = self.model.opt
        old = opt.disableflags
        opt.disableflags = old | mujoco.mjtDisableBit.mjDSBL_CONTACT
        try:
            yield
        finally:
            opt.disableflags = old

    # ---------------------------------------------------------------- sensing
    def _sensor(self, name: str) -> np.ndarray:
        adr, dim = self._sens[name]
        return self.data.sensordata[adr : adr + dim]

    def link_positions_mm(self) -> np.ndarray:
        return self.data.xpos[self.link_bodies] * 1e3

    def wall_positions_m(self) -> np.ndarray:
        """Radial displacement of every wall patch (m, inward positive)."""
        return self.data.qpos[self.wall_qpos].copy()


_MAXVAL_SQ = mujoco.mjMAXVAL * mujoco.mjMAXVAL


def _within_bounds(x: np.ndarray) -> bool:
    """Every entry finite and within +-mjMAXVAL (MuJoCo's ``mju_isBad`` false), as ``mj_checkPos`` asks.

    ``x @ x <= mjMAXVAL**2`` implies it (and fails on NaN) at a fraction of an elementwise check's cost; only
    a vector that fails it is checked entry by entry.
    """
    return float(x @ x) <= _MAXVAL_SQ or bool(np.abs(x).max() <= mujoco.mjMAXVAL)


def _all_finite(qpos: np.ndarray, qvel: np.ndarray) -> bool:
    """``np.isfinite(x).all()`` for both: a finite ``x @ x`` implies it (NaN and inf propagate), and only an
    array whose square sum is not finite (non-finite, or overflowing) is checked entry by entry."""
    return (math.isfinite(float(qpos @ qpos)) or bool(np.isfinite(qpos).all())) and (
        math.isfinite(float(qvel @ qvel)) or bool(np.isfinite(qvel).all())
    )


@dataclass(frozen=True)
class _ControlColumns:
    """Where a control row (``mj_stateSize(model, control_spec)``) holds what ``_plan_controls`` writes."""

    nu: int
    servos: slice | np.ndarray
    """The servo actuators' columns among ``ctrl``'s (a slice where they are contiguous, as in every model)."""
    wall_loads: slice
    """The wall patches' ``qfrc_applied`` columns (their dofs are one block)."""
    has_xfrc: bool


def _as_slice(ids: np.ndarray) -> slice | np.ndarray:
    """``ids`` as a slice where they are consecutive (basic indexing: no fancy-index copy), else as they are."""
    first = int(ids[0])
    if np.array_equal(ids, np.arange(first, first + len(ids))):
        return slice(first, first + len(ids))
    return ids


def _path_length_mm(tips: np.ndarray) -> float:
    """Length (mm) of the polyline through ``tips`` (m, one point per row)."""
    seg = tips[1:] - tips[:-1]
    return float(np.sqrt((seg * seg).sum(axis=1)).sum()) * 1e3


@functools.cache
def _row_chunks(n_rows: int, row_width: int, max_elements: int = 480) -> tuple[slice, ...]:
    """Slices of at most ``max_elements`` elements over ``n_rows`` rows (numpy keeps the GIL below 500)."""
    rows = max(1, max_elements // max(row_width, 1))
    return tuple(slice(i, min(n_rows, i + rows)) for i in range(0, n_rows, rows))


def bend_angle_deg(physics: EndoscopePhysics) -> float:
    """Angle between the tip link's axis and the entry axis (+x), in degrees."""
    xmat = physics.data.xmat[physics.link_bodies[-1]].reshape(3, 3)
    return math.degrees(math.acos(float(np.clip(xmat[0, 0], -1.0, 1.0))))
