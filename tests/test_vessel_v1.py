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

V1 = "JEDP/Vessel-v1"
#: Passive-link contact with the vessel's wall during straight insertion: measured 12 of 80 steps (8-12 over
#: seeds 0-2), from when the shaft reaches the funnel; the flow keeps the soft shaft off the aortic wall.
TOUCHING_STEPS = 6
#: The resolved-rate controller on targetlist_B: measured 7 of 10 (5 lower, 2 upper); its misses end in the
#: other iliac, where the flow turned the tip at the carina.
JACOBIAN_HITS = 7


@pytest.fixture(scope="module")
def env():
    e = gym.make(V1, target_list="B")
    yield e
    e.close()


def _wall_geoms(model: mujoco.MjModel) -> set[int]:
    """The vessel's own wall: its patches and the carina (not the sheath or the plate around it)."""
    patches = ("trunk_", "upper_", "lower_")
    wall = {g for g in range(model.ngeom) if model.body(model.geom_bodyid[g]).name.startswith(patches)}
    return wall | {model.geom("carina").id}


def test_registered_with_the_stomach_v1_robot_and_a_geometry_scaled_to_it():
    entry, stomach = get_anatomy("vessel_v1"), get_anatomy("stomach_v1")
    assert entry.env_id == V1 and entry.branches == ("upper", "lower")
    # The same robot (the fine-tune needs it); only the drive's stroke stops before the iliacs' open ends.
    assert stomach.robot_config() == ROBOT_V1
    assert replace(entry.robot_config(), insertion_max_mm=ROBOT_V1.insertion_max_mm) == ROBOT_V1
    assert entry.robot_config().insertion_max_mm == 160.0
    assert dict(entry.env_kwargs) == ENV_KWARGS_V1 == {"insertion_gain_mm": 5.0}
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
            # Near the end: in the last 40 % of the iliac.
            s = float((p - anatomy.branch_origin_mm) @ anatomy.branch_dirs[t.branch])
            assert s > 0.6 * anatomy.cfg.branch_length_mm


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
    along = np.array([a.inlet_mm + u * a.trunk_dir for u in (10.0, 20.0, 30.0)]) * 1e-3
    f_along = a.link_forces_n(peak, along)
    across = np.array([a.inlet_mm + 20.0 * a.trunk_dir + z * np.array([0, 0, 1.0]) for z in (-10.0, 0.0, 10.0)]) * 1e-3
    f_across = a.link_forces_n(peak, across)
    v, rho, r, ll = a.cfg.trunk_peak_velocity_m_s, a.cfg.blood_density, ROBOT_V1.radius_m, ROBOT_V1.link_length_m
    assert np.linalg.norm(f_along[0]) == pytest.approx(
        0.5 * rho * a.cfg.tangential_drag_coefficient * 2 * math.pi * r * ll * v * v
    )
    assert np.linalg.norm(f_across[0]) == pytest.approx(0.5 * rho * a.cfg.normal_drag_coefficient * 2 * r * ll * v * v)
    assert np.allclose(f_along[0] / np.linalg.norm(f_along[0]), a.trunk_dir)
    assert a.link_forces_n(0.9 * a.motion_period_s, along) == pytest.approx(np.zeros((3, 3)))  # diastole
    assert make_vessel_v1(peristalsis_scale=0.0).link_forces_n(peak, along) is None


def test_the_shaft_touches_the_vessel_wall_with_a_passive_link_while_inserting(env):
    base = env.unwrapped
    env.reset(seed=0, options={"target_index": 0})
    n_passive = base.robot_cfg.n_links - base.robot_cfg.n_bending_links
    passive = set(base.physics.link_bodies[:n_passive].tolist())
    m, d = base.physics.model, base.physics.data
    wall = _wall_geoms(m)
    touching = 0
    for _ in range(80):
        base.step(np.array([0, 0, 0, 0, 0.4], np.float32))
        for c in d.contact[: d.ncon]:
            g1, g2 = (c.geom1, c.geom2) if m.geom_bodyid[c.geom1] in passive else (c.geom2, c.geom1)
            if m.geom_bodyid[g1] in passive and g2 in wall:
                touching += 1
                break
    assert base.physics.insertion_mm > 150
    assert touching >= TOUCHING_STEPS, f"a passive link touched the vessel wall in only {touching} of 80 steps"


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


def test_the_resolved_rate_controller_reaches_both_iliacs(env):
    policy = make_controller("jacobian", env)
    hits = {"upper": 0, "lower": 0}
    for i in range(10):
        episode = run_episode(env, policy, target_index=i, seed=1000)[0]
        hits[episode.branch] += episode.success
    assert sum(hits.values()) >= JACOBIAN_HITS and min(hits.values()) >= 1, hits
