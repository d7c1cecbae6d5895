"""JEDP/Stomach-v1: the shaft leans on the wall, targets sit on the mucosa and move with it, peristalsis is a force."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from jedp.anatomies import get_anatomy
from jedp.anatomies.stomach_v1 import StomachV1, StomachV1Config, make_stomach_v1
from jedp.controllers import make_controller
from jedp.envs.target_generation import nearest_patch
from jedp.envs.targets import load_target_lists
from jedp.evaluate.rollout import run_episode

V1 = "JEDP/Stomach-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(V1, target_list="B")
    yield e
    e.close()


def test_registered_with_a_longer_robot_whose_shaft_stays_passive():
    entry = get_anatomy("stomach_v1")
    robot = entry.robot_config()
    assert entry.env_id == V1 and entry.max_episode_steps == 150
    assert 1 - robot.n_bending_links / robot.n_links >= 0.85
    assert robot.length_mm > 250 and robot.insertion_max_mm >= 200


def test_pushing_in_slides_the_passive_shaft_along_the_greater_curvature(env):
    base = env.unwrapped
    env.reset(seed=0, options={"target_index": 0})
    n_passive = base.robot_cfg.n_links - base.robot_cfg.n_bending_links
    passive = set(base.physics.link_bodies[:n_passive].tolist())
    robot = set(base.physics.link_bodies.tolist())
    m, d = base.physics.model, base.physics.data
    touching = 0
    for _ in range(80):
        base.step(np.array([0, 0, 0, 0, 0.4], np.float32))
        pairs = [(m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]) for c in d.contact[: d.ncon]]
        touching += any((a in passive) != (b in passive) and not (a in robot and b in robot) for a, b in pairs)
    assert base.physics.insertion_mm > 150
    assert touching >= 40, f"a passive link touched the wall in only {touching} of 80 steps"
    # Past the body the tip has followed the J-bend round (the lumen turns towards +z).
    assert base.physics.tip_pos_mm[2] > 40.0


def test_targets_sit_on_the_mucosa_and_move_with_their_patch(env):
    base = env.unwrapped
    lists = load_target_lists(get_anatomy("stomach_v1").targets_path())
    assert all(t.patch for key in ("A", "B") for t in lists[key])
    for i in (0, 5):
        env.reset(seed=3, options={"target_index": i})
        rest = base.target_positions_mm[i]
        patch = lists["B"][i].patch
        q = base.physics.data.qpos[base.physics.model.joint(patch).qposadr[0]]
        # The target has moved with the wave, by its patch's travel.
        assert np.linalg.norm(base.target_mm - rest) == pytest.approx(abs(q) * 1e3, rel=1e-9)
        _, gap = nearest_patch(base.physics, base.target_mm)
        assert gap <= 2.5, f"target {i} lies {gap:.1f} mm off the wall"
        trail = []
        for _ in range(int(base.physics.anatomy.motion_period_s / 0.06)):
            base.step(np.zeros(5, np.float32))
            trail.append(base.target_mm.copy())
        assert np.linalg.norm(np.ptp(np.array(trail), axis=0)) >= 3.0, "peristalsis must move the target >= 3 mm"


def test_peristalsis_is_a_force_so_a_softer_wall_moves_more():
    anatomies = [StomachV1(StomachV1Config()), make_stomach_v1(tissue_young_modulus=1500.0)]
    anatomies.append(make_stomach_v1(peristalsis_scale=2.0))
    for a in anatomies:
        a.build(mujoco.MjSpec())
    # The two rows are the sin and cos parts of the travelling wave; their norm is each patch's amplitude.
    nominal, soft, doubled = (np.hypot(*a.wall_motion_basis_m()).max() for a in anatomies)
    assert nominal * 1e3 == pytest.approx(3.0)  # p h / E_t = 3 kPa x 3 mm / 3 kPa
    assert soft == pytest.approx(2 * nominal)
    assert doubled == pytest.approx(2 * nominal)


def test_the_resolved_rate_controller_reaches_the_targets_but_one_fixed_jacobian_does_not(env):
    def success_rate(name: str) -> float:
        policy = make_controller(name, env)
        return sum(run_episode(env, policy, target_index=i, seed=1000)[0].success for i in range(10)) / 10

    assert success_rate("jacobian") >= 0.8  # every target is reachable within the horizon
    assert success_rate("fixed-jacobian") < 0.9  # one Jacobian for the whole path is not enough


def test_the_robot_stays_inside_the_stomach_against_a_soft_moving_wall():
    """Pushed 190 mm in against half-stiff tissue under doubled peristalsis, the tip never gets between patches."""
    env = gym.make(V1, target_list="B", peristalsis_scale=2.0, tissue_young_modulus=1500.0)
    base = env.unwrapped
    env.reset(seed=7, options={"target_index": 0})
    anatomy = base.physics.anatomy
    arc = np.linspace(0.0, anatomy.cfg.length_mm, 400)
    centre = np.array([anatomy.centerline(s)[0] * 1e3 for s in arc])
    # To get out, the tip would have to pass the patches' axes, pushed out as far as they go; it may nestle
    # in the groove between two pushed-out patches, short of that.
    limit = anatomy.cfg.tissue.outward_travel_mm + anatomy.cfg.tissue.patch_radius_mm
    while base.physics.insertion_mm < 190.0:
        base.step(np.array([0, 0, 0, 0, 0.4], np.float32))
    for _ in range(70):
        base.step(np.zeros(5, np.float32))
        tip = base.physics.tip_pos_mm
        i = int(np.argmin(np.linalg.norm(centre - tip, axis=1)))
        assert np.linalg.norm(centre[i] - tip) <= anatomy.radius_mm(arc[i]) + limit
    env.close()
