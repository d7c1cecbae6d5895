"""Physics behaviour: bending, insertion, stiffness, contact, peristalsis, instability, configuration."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from conftest import STOMACH, action, make, run, settle
from jedp.anatomies import Stomach, StomachConfig, VesselConfig, get_anatomy
from jedp.sim import EndoscopePhysics, RobotConfig, SimConfig, TissueConfig, materials
from jedp.sim.physics import bend_angle_deg
from jedp.sim.robot import cable_targets

#: Unit lateral direction each cable bends the tip towards (C1 +y, C2 +z, C3 -y, C4 -z).
CABLE_DIRECTIONS = {0: (1, +1.0), 1: (2, +1.0), 2: (1, -1.0), 3: (2, -1.0)}


# ---------------------------------------------------------------- materials
def test_beam_formulas():
    r, ll, E, nu = 5e-3, 7.5e-3, 15000.0, 0.3
    inertia = math.pi * r**4 / 4
    assert materials.second_moment_of_area(r) == pytest.approx(inertia)
    assert materials.polar_moment_of_area(r) == pytest.approx(2 * inertia)
    assert materials.shear_modulus(E, nu) == pytest.approx(E / 2.6)
    assert materials.bending_stiffness(E, r, ll) == pytest.approx(E * inertia / ll)
    assert materials.torsional_stiffness(E, nu, r, ll) == pytest.approx(E / 2.6 * 2 * inertia / ll)
    # delta = F L^3 / (3 E I): 1 mN on 150 mm at 15 kPa.
    assert materials.cantilever_tip_deflection(1e-3, 0.15, E, r) == pytest.approx(1e-3 * 0.15**3 / (3 * E * inertia))


# ---------------------------------------------------------------- actuation
@pytest.mark.parametrize("cable", [0, 1, 2, 3], ids=["C1", "C2", "C3", "C4"])
def test_cable_bends_tip_towards_its_side(stomach_still, cable):
    env = stomach_still
    obs0, _ = env.reset(seed=0)
    a = np.zeros(5, np.float32)
    a[cable] = 0.4
    run(env, a, 5)  # 2 mm of pull
    obs = settle(env)
    assert obs[6 + cable] == pytest.approx(2.0)
    assert obs[14] == 0, "the clean bending test must stay clear of the walls"
    axis, sign = CABLE_DIRECTIONS[cable]
    other = 3 - axis  # the other lateral axis (y <-> z)
    lateral = sign * (obs[axis] - obs0[axis])
    assert lateral > 3.0, f"C{cable + 1} moved the tip {lateral:.2f} mm towards its side"
    assert abs(obs[other] - obs0[other]) < 0.05 * lateral, "a single cable bends in its own plane"
    assert bend_angle_deg(env.physics) > 10.0


def test_cables_are_symmetric(stomach_still):
    """The four cables are 90 degrees apart on a round robot: equal pulls give equal bends."""
    env = stomach_still
    angles, lateral = [], []
    for cable in range(4):
        obs0, _ = env.reset(seed=0)
        a = np.zeros(5, np.float32)
        a[cable] = 0.4
        run(env, a, 5)
        obs = settle(env)
        axis, sign = CABLE_DIRECTIONS[cable]
        angles.append(bend_angle_deg(env.physics))
        lateral.append(sign * (obs[axis] - obs0[axis]))
    assert np.ptp(angles) < 0.01 * np.mean(angles)
    assert np.ptp(lateral) < 0.01 * np.mean(lateral)


def test_antagonistic_pulls_cancel(stomach_still):
    env = stomach_still
    obs0, _ = env.reset(seed=0)
    run(env, action(C1=0.4, C3=0.4), 5)
    obs = settle(env)
    assert obs[6] == obs[8] == pytest.approx(2.0)
    np.testing.assert_allclose(obs[:3], obs0[:3], atol=0.05)
    assert bend_angle_deg(env.physics) < 0.5


def test_stronger_pull_bends_more(stomach_still):
    env = stomach_still
    bends = []
    for n in (2, 4, 6):
        env.reset(seed=0)
        run(env, action(C2=0.4), n)
        settle(env)
        bends.append(bend_angle_deg(env.physics))
    assert bends[0] + 2 < bends[1] < bends[2] - 2


@pytest.mark.parametrize("n_steps", [4, 20])
def test_insertion_advances_tip_by_commanded_depth(stomach_still, n_steps):
    env = stomach_still
    obs0, _ = env.reset(seed=0)
    run(env, action(M=0.4), n_steps)
    obs = settle(env, 20)
    depth = float(obs[10])
    assert depth == pytest.approx(n_steps * 0.4 * 2.5)  # insertion_gain_mm = 2.5 per unit action
    assert obs[14] == 0
    advance = obs[0] - obs0[0]
    assert advance == pytest.approx(depth, abs=max(0.5, 0.05 * depth))
    np.testing.assert_allclose(obs[1:3], obs0[1:3], atol=0.1)


def test_insertion_is_clipped_to_its_range(stomach_still):
    env = stomach_still
    env.reset(seed=0)
    obs = run(env, action(M=0.4), 60)  # 60 mm commanded, the stomach allows 50
    assert obs[10] == pytest.approx(env.robot_cfg.insertion_max_mm) == pytest.approx(50.0)
    obs = run(env, action(M=-0.4), 80)
    assert obs[10] == 0.0


# ---------------------------------------------------------------- material stiffness
@pytest.fixture(scope="module")
def stiffness_envs(stomach_still):
    """Still stomachs with three Young's moduli (the default 15 kPa one is the shared fixture)."""
    envs = {10000.0: make(STOMACH, peristalsis_scale=0.0, young_modulus=10000.0), 15000.0: stomach_still}
    envs[25000.0] = make(STOMACH, peristalsis_scale=0.0, young_modulus=25000.0)
    yield envs
    envs[10000.0].close()
    envs[25000.0].close()


def test_stiffer_robot_bends_less(stiffness_envs):
    bend, lateral = {}, {}
    for E, env in stiffness_envs.items():
        obs0, _ = env.reset(seed=0)
        run(env, action(C2=0.4), 5)
        obs = settle(env, 20)
        bend[E] = bend_angle_deg(env.physics)
        lateral[E] = obs[2] - obs0[2]
    assert bend[25000.0] + 0.5 < bend[15000.0] < bend[10000.0] - 0.5, bend
    assert lateral[25000.0] < lateral[15000.0] < lateral[10000.0], lateral


def test_young_modulus_sets_joint_stiffness(stiffness_envs):
    per_E = {}
    for E, env in stiffness_envs.items():
        m = env.model
        cfg = env.robot_cfg
        assert cfg.young_modulus == E
        ids = [m.joint(n).id for n in env.physics.names.bending_joints]
        assert len(ids) == 2 * (cfg.n_links - 1)
        expected = materials.bending_stiffness(E, cfg.radius_m, cfg.link_length_m)
        np.testing.assert_allclose(m.jnt_stiffness[ids], expected, rtol=1e-12)
        # Kelvin-Voigt damping follows the stiffness.
        np.testing.assert_allclose(m.dof_damping[m.jnt_dofadr[ids]], cfg.viscous_time_s * expected, rtol=1e-12)
        per_E[E] = m.jnt_stiffness[ids[0]]
    # Linear in E: k(E) / E is one constant.
    ratios = [k / E for E, k in per_E.items()]
    assert max(ratios) == pytest.approx(min(ratios), rel=1e-12)
    assert per_E[25000.0] == pytest.approx(2.5 * per_E[10000.0], rel=1e-12)
    assert len({id(env.model) for env in stiffness_envs.values()}) == 3


def test_torsion_joints_follow_shear_modulus():
    cfg = RobotConfig(model_torsion=True, n_links=8, poisson_ratio=0.25)
    phys = EndoscopePhysics(cfg, Stomach(StomachConfig(peristalsis_scale=0.0)))
    m = phys.model
    twist = [m.joint(f"twist_{i}").id for i in range(1, cfg.n_links)]
    expected = materials.torsional_stiffness(cfg.young_modulus, 0.25, cfg.radius_m, cfg.link_length_m)
    np.testing.assert_allclose(m.jnt_stiffness[twist], expected, rtol=1e-12)
    assert phys.step()


# ---------------------------------------------------------------- contact
def robot_contact_forces(env) -> tuple[np.ndarray, list[tuple[int, np.ndarray]]]:
    """Net contact force on the robot from ``mj_contactForce``, and each contact's (other body, force on robot).

    The contact normal (first row of the frame) points from geom1 to geom2, and the normal force pushes
    geom2 along it.
    """
    m, d = env.model, env.data
    robot = {m.geom(n).id for n in env.physics.names.link_geoms}
    total = np.zeros(3)
    patches = []
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        if (c.geom1 in robot) == (c.geom2 in robot):
            continue  # robot-robot (excluded by the filters anyway) or not the robot
        mujoco.mj_contactForce(m, d, i, f6)
        on_geom2 = c.frame.reshape(3, 3).T @ f6[:3]
        other = c.geom1 if c.geom2 in robot else c.geom2
        force = on_geom2 if c.geom2 in robot else -on_geom2
        total += force
        patches.append((int(m.geom_bodyid[other]), force))
    return total, patches


def assert_contact_observation_consistent(env, obs):
    total, patches = robot_contact_forces(env)
    np.testing.assert_allclose(obs[11:14], total, rtol=1e-4, atol=1e-9)
    assert obs[14] == (1.0 if patches else 0.0)
    # Each wall patch pushes the robot into the lumen: along the patch's inward slide axis.
    m = env.model
    for body, force in patches:
        if body == 0:
            continue  # the rigid guide tube (world body)
        jnt = m.body_jntadr[body]
        inward = m.jnt_axis[jnt]  # patch bodies are not rotated: the local axis is the world axis
        assert force @ inward >= -1e-9, "a wall must push the robot away from it"


def test_stomach_wall_contact_reports_force(stomach_still):
    env = stomach_still
    env.reset(seed=0)
    hit = None
    for i in range(100):
        obs, *_ = env.step(action(C2=0.4, M=0.4))  # bend hard towards the greater curvature while inserting
        assert_contact_observation_consistent(env, obs)
        if obs[14] == 1 and np.linalg.norm(obs[11:14]) > 0:
            hit = i
            break
    assert hit is not None, "bending hard while inserting never touched the stomach wall"
    assert env.physics.in_contact
    np.testing.assert_array_equal(obs[11:14], env.physics.contact_force_n.astype(np.float32))


def test_vessel_wall_contact_is_quick(vessel):
    env = vessel
    env.reset(seed=0)
    first_flag = first_force = None
    for i in range(30):
        obs, *_ = env.step(action(C2=0.4, M=0.4))
        assert_contact_observation_consistent(env, obs)
        if first_flag is None and obs[14] == 1:
            first_flag = i
        if first_force is None and obs[14] == 1 and np.linalg.norm(obs[11:14]) > 1e-6:
            first_force = i
    assert first_flag is not None and first_flag < 15, "a bent tip should touch a 9 mm vessel quickly"
    assert first_force is not None


def test_free_robot_reports_no_contact(stomach_still):
    env = stomach_still
    obs, _ = env.reset(seed=0)
    assert obs[14] == 0 and not obs[11:14].any()
    obs = settle(env, 5)
    assert obs[14] == 0 and not obs[11:14].any()


# ---------------------------------------------------------------- anatomy motion
def wall_trace(env, seed: int, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    env.reset(seed=seed)
    times, walls = [], []
    zero = np.zeros(5, np.float32)
    for _ in range(n_steps):
        obs, *_ = env.step(zero)
        assert obs[14] == 0, "the straight robot must stay clear of the walls"
        times.append(env.physics.time_s)
        walls.append(env.physics.wall_positions_m())
    return np.array(times), np.array(walls)


def dominant_period(t: np.ndarray, x: np.ndarray) -> float:
    """Mean spacing of upward zero crossings (linearly interpolated)."""
    x = x - x.mean()
    up = np.where((x[:-1] < 0) & (x[1:] >= 0))[0]
    assert len(up) >= 3, "need at least two full periods"
    crossings = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    return float(np.mean(np.diff(crossings)))


@pytest.fixture(scope="module")
def stomach_double_peristalsis():
    env = make(STOMACH, peristalsis_scale=2.0)
    yield env
    env.close()


def test_peristalsis_period_and_scale(stomach, stomach_double_peristalsis, stomach_still):
    period = StomachConfig().peristalsis_period_s
    n = round(4.5 * period / env_control_period(stomach))
    t1, w1 = wall_trace(stomach, seed=3, n_steps=n)
    t2, w2 = wall_trace(stomach_double_peristalsis, seed=3, n_steps=n)
    np.testing.assert_array_equal(t1, t2)
    moving = np.ptp(w1, axis=0) > 0.5e-3  # patches the wave drives (it fades on the lateral walls)
    assert moving.sum() >= 10
    j = int(np.argmax(np.ptp(w1, axis=0)))
    assert dominant_period(t1, w1[:, j]) == pytest.approx(period, rel=0.10)
    # Amplitude ~ 3 mm * |cos(angle)| for scale 1, twice that for scale 2.
    assert np.ptp(w1[:, j]) / 2 == pytest.approx(StomachConfig().peristalsis_amplitude_mm * 1e-3, rel=0.15)
    ratio = np.ptp(w2, axis=0)[moving] / np.ptp(w1, axis=0)[moving]
    np.testing.assert_allclose(ratio, 2.0, rtol=0.15)
    # Without peristalsis the walls stay put.
    _, w0 = wall_trace(stomach_still, seed=3, n_steps=20)
    assert np.ptp(w0, axis=0).max() < 1e-6


def env_control_period(env) -> float:
    return env.physics.sim_cfg.substeps * env.physics.sim_cfg.timestep_s


def test_vessel_pulsates_outward_at_heart_rate(vessel):
    cfg = VesselConfig()
    n = round(4.5 / cfg.heart_rate_hz / env_control_period(vessel))
    t, w = wall_trace(vessel, seed=0, n_steps=n)
    assert w.max() < 1e-4, "the vessel wall only moves outward (negative inward displacement)"
    assert w.min() == pytest.approx(-cfg.pulsation_amplitude_mm * 1e-3, rel=0.15)
    assert dominant_period(t, w[:, 0]) == pytest.approx(1.0 / cfg.heart_rate_hz, rel=0.10)


def test_vessel_flow_drags_the_robot():
    """Pulsatile flow pushes links downstream (+x); with the flow off there is no load."""
    vessel = get_anatomy("vessel").make()
    pos = np.array([[-0.01, 0.0, 0.0], [0.02, 0.0, 0.0], [0.08, 0.0, 0.01], [0.08, 0.0, -0.01]])
    vessel.link_area_m2 = 1e-4
    f = vessel.link_forces_n(0.0, pos)
    assert not f[0].any(), "inside the sheath there is no flow"
    assert f[1, 0] > 0 and f[1, 1:].tolist() == [0.0, 0.0]
    assert f[2, 2] > 0 > f[3, 2], "past the bifurcation the flow follows the nearer branch"
    assert get_anatomy("vessel").make(peristalsis_scale=0.0).link_forces_n(0.0, pos) is None


def test_stomach_wave_basis_is_the_travelling_wave():
    """``s(t) @ B`` is exactly ``A |cos(angle)| sin(2 pi t / T - 2 pi arc / lambda)``, for one and many times."""
    stomach = get_anatomy("stomach").make(peristalsis_scale=2.0)
    stomach.build(mujoco.MjSpec())
    c, a = stomach.cfg, stomach.arrays
    times = np.array([0.0, 0.3, 1.7])
    phase = 2 * np.pi * times[:, None] / c.peristalsis_period_s - 2 * np.pi * a["arc_mm"] / c.peristalsis_wavelength_mm
    expected = 2.0 * c.peristalsis_amplitude_mm * 1e-3 * np.abs(np.cos(a["angle"])) * np.sin(phase)
    np.testing.assert_allclose(stomach.wall_displacement_m(times), expected, atol=1e-15)
    np.testing.assert_allclose(stomach.wall_displacement_m(0.3), expected[1], atol=1e-15)


@pytest.mark.parametrize("env_id", ["JEDP/Stomach-v0", "JEDP/Vessel-v0"])
def test_control_period_matches_a_substep_by_substep_reference(env_id):
    """One ``mujoco.rollout`` call per control period (planned controls) equals the plain rule applied at
    every substep: set-points slew by at most the top speed per substep, the walls get their spring
    preload ``k d(t)`` at each substep's time, the flow force its magnitude at each substep's time (along
    the directions at the period's start), then ``mj_step``; the tip path sums the substep segments."""
    fast, ref = make(env_id), make(env_id)
    fast.reset(seed=4)
    ref.reset(seed=4)
    p = ref.physics
    m, d = p.model, p.data
    rng = np.random.default_rng(0)
    path = 0.0
    for _ in range(40):
        a = rng.uniform(-0.4, 0.4, 5)
        fast.step(a)
        delta = a * ref.action_gains_mm
        p.set_actuation(p.pulls_mm + delta[:4], p.insertion_mm + delta[4])
        link_pos = d.xpos[p.link_bodies].copy()
        last = d.site_xpos[p.tip_site].copy()
        for _ in range(p.sim_cfg.substeps):
            p.setpoint_mm += np.clip(p.actuation_mm - p.setpoint_mm, -p._max_slew_mm, p._max_slew_mm)
            d.ctrl[p.cable_actuators] = cable_targets(p.cable_rest_m, p.setpoint_mm[:4], p.robot_cfg.cable_slack_mm)
            d.ctrl[p.insertion_actuator] = p.setpoint_mm[4] * 1e-3
            t = d.time + p.time_offset_s
            d.qfrc_applied[p.wall_dof] = p.wall_k * p.anatomy.wall_displacement_m(t)
            forces = p.anatomy.link_forces_n(t, link_pos)
            if forces is not None:
                d.xfrc_applied[p.link_bodies, :3] = forces
            mujoco.mj_step(m, d)
            path += float(np.linalg.norm(d.site_xpos[p.tip_site] - last))
            last = d.site_xpos[p.tip_site].copy()
        mujoco.mj_forward(m, d)
        path += float(np.linalg.norm(d.site_xpos[p.tip_site] - last))
    np.testing.assert_allclose(fast.data.qpos, d.qpos, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.data.qvel, d.qvel, rtol=0, atol=1e-7)
    assert fast.physics.tip_path_mm == pytest.approx(path * 1e3, rel=1e-9)
    assert fast.data.time == pytest.approx(d.time)


# ---------------------------------------------------------------- instability
@pytest.mark.parametrize("corrupt", ["qvel", "qpos"])
def test_physics_reports_divergence(stomach, corrupt, mujoco_warnings):
    phys = stomach.physics
    stomach.reset(seed=0)
    assert phys.step()
    getattr(phys.data, corrupt)[:] = 1e30 if corrupt == "qvel" else np.nan
    assert phys.step() is False
    assert phys.unstable_reason and "mjWARN_BAD" in phys.unstable_reason
    assert mujoco_warnings, "MuJoCo itself flagged the divergence"
    phys.reset()
    assert phys.unstable_reason is None
    assert phys.step()


def test_second_divergence_in_an_episode_is_reported(stomach, mujoco_warnings):
    """MuJoCo auto-resets the data on a divergence and resets the warning counters with it, so a second
    divergence leaves the counter at 1: comparing counters before/after a step must still see it."""
    phys = stomach.physics
    stomach.reset(seed=0)
    phys.data.qvel[:] = 1e30
    assert phys.step() is False
    # No reset in between (e.g. a Jacobian probe diverged and the caller steps on).
    phys.data.qvel[:] = 1e30
    assert phys.step() is False, "the second divergence went unreported"


# ---------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    "bad",
    [
        dict(poisson_ratio=0.6),
        dict(poisson_ratio=-0.1),
        dict(young_modulus=-1.0),
        dict(young_modulus=0.0),
        dict(young_modulus=float("nan")),
        dict(n_links=3),
        dict(bending_fraction=0.5),
        dict(tendon_offset_mm=6.0),
        dict(length_mm=0.0),
        dict(n_links=5, bending_fraction=0.15),  # no link left in the bending section
    ],
)
def test_invalid_robot_config(bad):
    with pytest.raises(ValueError):
        RobotConfig(**bad)


@pytest.mark.parametrize(
    "factory",
    [
        lambda: StomachConfig(peristalsis_scale=-1.0),
        lambda: StomachConfig(peristalsis_scale=float("inf")),
        lambda: StomachConfig(peristalsis_period_s=0.0),
        lambda: StomachConfig(n_rings=1),
        lambda: VesselConfig(peristalsis_scale=-1.0),
        lambda: VesselConfig(branch_angle_deg=90.0),
        lambda: TissueConfig(young_modulus=-3000.0),
        lambda: TissueConfig(thickness_mm=0.0),
        lambda: TissueConfig(damping_ratio=-1.0),
        lambda: SimConfig(timestep_s=0.0),
        lambda: SimConfig(timestep_s=0.02),
        lambda: SimConfig(control_period_s=0.001),
    ],
)
def test_invalid_anatomy_and_sim_config(factory):
    with pytest.raises(ValueError):
        factory()


def test_valid_config_is_accepted():
    assert RobotConfig(poisson_ratio=0.49, young_modulus=1e6).n_bending_links == 3
    assert SimConfig(timestep_s=0.01, control_period_s=0.06).substeps == 6
