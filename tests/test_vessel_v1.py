"""JEDP/Vessel-v1: Stomach-v1's robot in an aortic bifurcation scaled to it, targets on the wall of both iliacs."""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from jedp.anatomies import get_anatomy
from jedp.anatomies.stomach_v1 import ENV_KWARGS_V1, ROBOT_V1, SIM_V1
from jedp.anatomies.vessel_v1 import SCALE, VesselV1, VesselV1Config, make_vessel_v1
from jedp.controllers import make_controller
from jedp.envs.target_generation import nearest_patch
from jedp.envs.targets import load_target_lists
from jedp.evaluate.rollout import run_episode
from jedp.sim import SimConfig
from jedp.sim.anatomy import wall_geom_ids

V1 = "JEDP/Vessel-v1"
#: Passive-link contact with the vessel's own wall while inserting 150 mm with the tip steered into an iliac
#: (``_steered_insertion``): measured 32 (upper) and 31 (lower) of 80 steps, seed 0; in the straight vessel
#: before the bend, 8-12 of 80 for a straight insertion.
TOUCHING_STEPS = 24
#: The fixed-Jacobian controller on the first four targets of targetlist_B (two per iliac): measured 3 of 4.
FIXED_JACOBIAN_HITS = 3


@pytest.fixture(scope="module")
def env():
    e = gym.make(V1, target_list="B")
    yield e
    e.close()


def _passive_on_wall(base, wall: set[int]) -> bool:
    """Whether a link of the passive shaft touches the vessel's own wall (patches, carina; not the sheath)."""
    m, d = base.physics.model, base.physics.data
    n_passive = base.robot_cfg.n_links - base.robot_cfg.n_bending_links
    passive = set(base.physics.link_bodies[:n_passive].tolist())
    return any(
        (m.geom_bodyid[c.geom1] in passive and c.geom2 in wall)
        or (m.geom_bodyid[c.geom2] in passive and c.geom1 in wall)
        for c in d.contact[: d.ncon]
    )


def _steered_insertion(env, cable: int, steps: int = 80, seed: int = 0) -> int:
    """Insert at 2 mm per step to 150 mm, bending the tip 4 mm towards an iliac once 45 mm in; count the steps
    that end with a passive link on the vessel's wall."""
    base = env.unwrapped
    env.reset(seed=seed, options={"target_index": 0})
    wall = wall_geom_ids(base.physics)
    touching = 0
    for _ in range(steps):
        a = np.zeros(5, np.float32)
        a[4] = 0.4 if base.physics.insertion_mm < 150 else 0.0
        if base.physics.insertion_mm > 45 and base.physics.pulls_mm[cable] < 4.0:
            a[cable] = 0.4
        base.step(a)
        touching += _passive_on_wall(base, wall)
    return touching


def test_registered_with_the_stomach_v1_robot_and_a_geometry_scaled_to_it():
    entry, stomach = get_anatomy("vessel_v1"), get_anatomy("stomach_v1")
    assert entry.env_id == V1 and entry.branches == ("upper", "lower")
    # The same robot (the fine-tune needs it); only the drive's stroke stops before the iliacs' open ends.
    assert stomach.robot_config() == ROBOT_V1
    assert replace(entry.robot_config(), insertion_max_mm=ROBOT_V1.insertion_max_mm) == ROBOT_V1
    assert entry.robot_config().insertion_max_mm == 165.0
    assert ENV_KWARGS_V1 == {"insertion_gain_mm": 5.0}
    # Newton as v0 (not Stomach-v1's PGS), with the v1 anatomies' explicit wall pairs.
    assert dict(entry.env_kwargs) == {**ENV_KWARGS_V1, "sim": SimConfig(wall_pairs=True)}
    assert dict(stomach.env_kwargs) == {**ENV_KWARGS_V1, "sim": SIM_V1} and SIM_V1.solver == "pgs"
    assert entry.max_episode_steps == 150 and entry.targets_on_wall_mm == 2.0
    assert entry.hyperparams_key == "JEDP/Vessel-v0"
    c = VesselV1Config()
    # Human diameters (aorta 16.5 mm, common iliac 9.7 mm) times one scale: the ratio and the angle are kept.
    assert 2 * c.trunk_radius_mm == pytest.approx(16.5 * SCALE)
    assert 2 * c.branch_radius_mm == pytest.approx(9.7 * SCALE)
    assert 2 * c.branch_radius_mm > 2 * ROBOT_V1.radius_mm + 5.0  # the 10 mm robot fits an iliac with room to bend
    assert c.bifurcation_angle_deg == 35.0


def test_both_iliacs_hold_five_targets_per_list_on_the_wall_near_their_ends():
    anatomy = make_vessel_v1()
    lists = load_target_lists(get_anatomy("vessel_v1").targets_path())
    zones = {z.branch: z for z in anatomy.green_zones}
    for key in ("A", "B"):
        assert sorted(t.branch for t in lists[key]) == ["lower"] * 5 + ["upper"] * 5
        for t in lists[key]:
            p = np.array(t.position_mm)
            assert t.patch and t.patch.startswith(t.branch), f"{t} must sit on its own iliac's wall"
            assert anatomy.branch_of(p) == t.branch and zones[t.branch].contains(p)
            # Near the end: in the iliac's last 45 % (its green zone reaches 84 mm of 140 along the wall).
            assert anatomy.branch_arc_mm(p, t.branch) > 0.55 * anatomy.cfg.branch_length_mm


def test_targets_sit_on_the_wall_and_move_with_their_patch(env):
    base = env.unwrapped
    lists = load_target_lists(get_anatomy("vessel_v1").targets_path())
    for i in (0, 5):
        env.reset(seed=3, options={"target_index": i})
        rest = base.target_positions_mm[i]
        q = base.physics.data.qpos[base.physics.model.joint(lists["B"][i].patch).qposadr[0]]
        assert np.linalg.norm(base.target_mm - rest) == pytest.approx(abs(q) * 1e3, rel=1e-9)
        _, gap = nearest_patch(base.physics, base.target_mm)
        assert gap <= 2.5, f"target {i} lies {gap:.1f} mm off the wall"
        trail = []
        for _ in range(int(base.physics.anatomy.motion_period_s / 0.06) + 1):
            base.step(np.zeros(5, np.float32))
            trail.append(base.target_mm.copy())
        # The pulse moves a free wall 0.4 mm; the target follows its patch.
        assert 0.15 <= np.linalg.norm(np.ptp(np.array(trail), axis=0)) <= 1.5


def test_pulsation_is_a_pressure_straining_the_wall_two_to_five_percent_per_beat():
    anatomies = [VesselV1(), make_vessel_v1(tissue_young_modulus=1500.0), make_vessel_v1(peristalsis_scale=2.0)]
    for a in anatomies:
        a.build(mujoco.MjSpec())
    nominal, soft, doubled = (np.abs(a.wall_motion_basis_m()).max() * 1e3 for a in anatomies)
    c = anatomies[0].cfg
    assert nominal == pytest.approx(c.pulse_pressure_pa * c.tissue.thickness_mm / c.tissue.young_modulus)
    for radius in (c.trunk_radius_mm, c.branch_radius_mm):
        assert 0.02 <= nominal / radius <= 0.05  # free diameter change over diameter
    assert soft == pytest.approx(2 * nominal) and doubled == pytest.approx(2 * nominal)
    # Systole only: the waveform peaks at 1 and is zero through diastole.
    t = np.linspace(0.0, anatomies[0].motion_period_s, 401)
    w = anatomies[0].pulse(t)
    assert w.max() == pytest.approx(1.0, abs=1e-3) and np.mean(w == 0.0) == pytest.approx(
        1 - c.systole_fraction, abs=0.01
    )


def test_flow_drag_is_skin_friction_along_a_link_and_cross_flow_drag_across_it():
    a = VesselV1()
    a.attach_robot(ROBOT_V1)
    peak = 0.5 * a.cfg.systole_fraction / a.cfg.heart_rate_hz  # mid-systole, w = 1
    # Before the bend (it starts 20 mm in) world and design coordinates coincide.
    along = np.array([a.inlet_mm + u * a.trunk_dir for u in (2.0, 8.0, 14.0)]) * 1e-3
    f_along = a.link_forces_n(peak, along)
    across = np.array([a.inlet_mm + 8.0 * a.trunk_dir + z * np.array([0, 0, 1.0]) for z in (-10.0, 0.0, 10.0)]) * 1e-3
    f_across = a.link_forces_n(peak, across)
    v, rho, r, ll = a.cfg.trunk_peak_velocity_m_s, a.cfg.blood_density, ROBOT_V1.radius_m, ROBOT_V1.link_length_m
    assert np.linalg.norm(f_along[0]) == pytest.approx(
        0.5 * rho * a.cfg.tangential_drag_coefficient * 2 * math.pi * r * ll * v * v
    )
    assert np.linalg.norm(f_across[0]) == pytest.approx(0.5 * rho * a.cfg.normal_drag_coefficient * 2 * r * ll * v * v)
    assert np.allclose(f_along[0] / np.linalg.norm(f_along[0]), a.trunk_dir)
    assert a.link_forces_n(0.9 * a.motion_period_s, along) == pytest.approx(np.zeros((3, 3)))  # diastole
    assert make_vessel_v1(peristalsis_scale=0.0).link_forces_n(peak, along) is None


def test_the_bend_carries_the_vessel_and_its_flow_rigidly_out_of_the_bifurcation_plane():
    a = VesselV1()
    c = a.cfg
    assert c.bend_angle_deg == 60.0 and c.bend_radius_mm == 60.0 and c.bend_start_mm == 20.0
    rng = np.random.default_rng(0)
    design = np.column_stack([rng.uniform(-10, 200, 200), rng.uniform(-10, 30, 200), rng.uniform(-60, 60, 200)])
    world = a.to_world_mm(design)
    assert np.allclose(a.to_design_mm(world), design, atol=1e-9)
    assert np.array_equal(world[:, 2], design[:, 2])  # the bend is about z: the bifurcation plane's z is kept
    # Lengths are kept on the sheath's axis line (the bend's neutral line), and past the bend the vessel heads
    # 60 deg off the insertion axis.
    x = np.linspace(0.0, 200.0, 2001)
    line = a.to_world_mm(np.column_stack([x, np.zeros_like(x), np.zeros_like(x)]))
    assert np.sum(np.linalg.norm(np.diff(line, axis=0), axis=1)) == pytest.approx(200.0, rel=1e-6)
    d = a.branch_centerline_mm("upper", 120.0) - a.branch_centerline_mm("upper", 110.0)
    assert math.degrees(math.atan2(d[1], d[0])) == pytest.approx(60.0 + c.entry_tilt_deg, abs=0.5)
    # The flow turns with the bent lumen: at a bent point of the aortic axis it runs along the axis' tangent
    # (within 2 deg: the flow turns with the cross-section, the 3 deg-tilted axis a little faster off y = 0).
    p = a.to_world_mm(a.inlet_mm + 28.0 * a.trunk_dir)  # in the bend, before the funnel
    tangent = a.to_world_mm(a.inlet_mm + 28.01 * a.trunk_dir) - p
    v = a.peak_flow_m_s(p[None])[0]
    assert np.linalg.norm(v) == pytest.approx(c.trunk_peak_velocity_m_s)
    assert v @ tangent / np.linalg.norm(v) / np.linalg.norm(tangent) > math.cos(math.radians(2.0))
    assert math.degrees(math.atan2(v[1], v[0])) > 10.0  # turned past the 3 deg tilt
    assert a.lumen_depth_mm(p) == pytest.approx(c.trunk_radius_mm, abs=1e-6)  # a cross-section is carried rigidly
    # A straight vessel (bend 0) is the identity map.
    flat = VesselV1(VesselV1Config(bend_angle_deg=0.0))
    assert np.array_equal(flat.to_world_mm(design), design)


def test_the_passive_shaft_rests_on_the_vessel_wall_through_the_bend_and_into_both_iliacs(env):
    for cable in (1, 3):  # C2 bends towards the upper iliac, C4 towards the lower
        touching = _steered_insertion(env, cable)
        assert env.unwrapped.physics.insertion_mm == pytest.approx(150.0)
        branch = env.unwrapped.physics.anatomy.branch_of(env.unwrapped.physics.tip_pos_mm)
        assert branch == ("upper" if cable == 1 else "lower")
        assert touching >= TOUCHING_STEPS, f"a passive link touched the vessel wall in only {touching} of 80 steps"


def test_the_pulse_moves_the_tip_at_fixed_actuation(env):
    """Held 130 mm in with the tip in an iliac, over one cardiac period: the flow and the wall move the tip."""
    ptp = {}
    for scale in (0.0, 1.0):
        e = gym.make(V1, target_list="B", peristalsis_scale=scale)
        base = e.unwrapped
        e.reset(seed=7, options={"target_index": 0})
        while base.physics.insertion_mm < 130.0:
            base.step(np.array([0, 0, 0, 0, 0.4], np.float32))
        tips = []
        for _ in range(int(np.ceil(base.physics.anatomy.motion_period_s / 0.06))):
            base.step(np.zeros(5, np.float32))
            tips.append(base.physics.tip_pos_mm.copy())
        ptp[scale] = float(np.linalg.norm(np.ptp(np.array(tips), axis=0)))
        e.close()
    assert ptp[0.0] < 1.0 and ptp[1.0] > 3.0, ptp


def test_the_robot_stays_inside_the_vessel_against_a_soft_pulsating_wall():
    """Pushed 150 mm in with the tip bent, against half-stiff tissue under doubled pulsation and flow."""
    env = gym.make(V1, target_list="B", peristalsis_scale=2.0, tissue_young_modulus=1500.0)
    base = env.unwrapped
    env.reset(seed=7, options={"target_index": 0})
    anatomy = base.physics.anatomy
    limit = anatomy.cfg.tissue.outward_travel_mm + 2.0  # the wall's outward travel, plus contact give
    worst = math.inf
    for k in range(110):
        action = np.array([0, 0.4 if k < 8 else 0, 0, 0, 0.4 if base.physics.insertion_mm < 150 else 0], np.float32)
        _, _, _, _, info = base.step(action)
        assert not info["sim_unstable"]
        for p in (*base.physics.link_positions_mm(), base.physics.tip_pos_mm):
            if anatomy.axial_mm(p) > 0:  # past the sheath
                worst = min(worst, anatomy.lumen_depth_mm(p))
    assert worst >= -limit, f"the robot reached {-worst:.1f} mm beyond the vessel's wall"
    env.close()


def test_the_fixed_jacobian_controller_reaches_both_iliacs(env):
    policy = make_controller("fixed-jacobian", env)
    hits = {"upper": 0, "lower": 0}
    for i in range(4):
        episode = run_episode(env, policy, target_index=i, seed=1000)[0]
        hits[episode.branch] += episode.success
    assert sum(hits.values()) >= FIXED_JACOBIAN_HITS and min(hits.values()) >= 1, hits
