"""JEDP/Vessel-v2: v1's bifurcation at the paper's 4 Hz, started in the aorta, targets at the closed iliac ends."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import jedp  # noqa: F401  (registers the envs)
from jedp.anatomies import get_anatomy
from jedp.anatomies.vessel_v1 import BRANCHES
from jedp.anatomies.vessel_v2 import START_VESSEL_V2, VesselV2, VesselV2Config
from jedp.envs.layout import ACTION_LIMIT
from jedp.jacobian import JacobianExploration
from jedp.sim.anatomy import wall_geom_ids

ENV = "JEDP/Vessel-v2"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV, target_list="B")
    yield e
    e.close()


def test_the_papers_clock_and_v1s_speeds(env):
    base = env.unwrapped
    v1 = gym.make("JEDP/Vessel-v1").unwrapped
    assert base.dt == 0.25 and base.metadata["render_fps"] == 4
    # the drive's and cables' mm per second stay v1's
    np.testing.assert_allclose(base.action_gains_mm / base.dt, v1.action_gains_mm / v1.dt)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(5, np.float32))
    assert info["decision_s"] == pytest.approx(0.25, abs=1e-9)


def test_jedp_probes_lie_inside_the_decision_with_collisions_on():
    env = JacobianExploration(gym.make(ENV))
    base = env.unwrapped
    env.reset(seed=1)
    for _ in range(2):
        _, _, _, _, info = env.step(np.full(5, 0.1, np.float32))
        assert info["decision_s"] == pytest.approx(0.25, abs=1e-9)
    # the flow pushes on the links, so the probes keep collisions on ("auto")
    assert base.physics.anatomy.exerts_link_forces
    env.close()


def test_episodes_start_in_the_aorta_before_the_carina(env):
    base = env.unwrapped
    anatomy = base.physics.anatomy
    seen = set()
    for seed in range(80):  # every stored start: none may already be in a branch
        _, info = env.reset(seed=seed)
        if info["start_index"] in seen:
            continue
        seen.add(info["start_index"])
        lo, hi = START_VESSEL_V2.depth_mm
        assert lo - 1e-6 <= base.physics.insertion_mm <= hi + 1e-6
        tip = info["tip_mm"]
        assert anatomy.branch_of(tip) is None  # still in the parent vessel
        assert anatomy.lumen_depth_mm(tip) > 0.0
        assert anatomy.axial_mm(tip) < anatomy.cfg.trunk_length_mm
    assert len(seen) == START_VESSEL_V2.count


def test_targets_lie_at_the_ends_of_both_branches_five_per_list():
    entry = get_anatomy("vessel_v2")
    anatomy = VesselV2()
    for key in ("A", "B"):
        env = gym.make(ENV, target_list=key)
        base = env.unwrapped
        assert sorted(base.target_branches) == sorted([*BRANCHES] * 5)
        for p, branch in zip(base.target_positions_mm, base.target_branches, strict=True):
            assert anatomy.branch_of(p) == branch
            # in the last ~43 mm of the iliac (its centreline's arc), on its wall
            arc = anatomy.branch_arc_mm(p, branch)
            assert anatomy.cfg.branch_length_mm - 46.0 <= arc <= anatomy.cfg.branch_length_mm
        env.close()
    assert entry.scripted_from_start


def test_closed_ends_stop_a_straight_insertion_inside_the_vessel():
    """Inserted at full speed to the drive's stop, steered into a branch: the tip stays in the lumen, at its end."""
    env = gym.make(ENV, target_list="B", max_episode_steps=40)
    base = env.unwrapped
    anatomy = base.physics.anatomy
    caps = {base.physics.model.geom(f"end_cap_{b}").id for b in BRANCHES}
    assert caps <= wall_geom_ids(base.physics)  # the caps are the anatomy's wall
    env.reset(seed=3)
    a = np.zeros(5, np.float32)
    a[1], a[4] = 0.1, ACTION_LIMIT  # C2: towards the upper iliac
    for _ in range(30):
        *_, info = env.step(a)
        assert not info["sim_unstable"]
    tip = info["tip_mm"]
    assert anatomy.branch_of(tip) == "upper"
    assert anatomy.branch_arc_mm(tip, "upper") > anatomy.cfg.branch_length_mm - 20.0
    assert anatomy.lumen_depth_mm(tip) > -anatomy.cfg.tissue.outward_travel_mm
    env.close()


@pytest.mark.parametrize("kwargs", [{"end_cap_thickness_mm": 0.0}, {"end_zone_mm": -1.0}, {"end_zone_radius_mm": 0}])
def test_bad_config_values_get_a_clear_error(kwargs):
    with pytest.raises(ValueError, match="VesselV2Config"):
        VesselV2Config(**kwargs)


@pytest.mark.parametrize("wrapped", [True, False])
def test_check_env(wrapped):
    env = gym.make(ENV)
    check_env(env if wrapped else env.unwrapped, skip_render_check=True)
    env.close()


def test_same_seed_same_episode():
    runs = []
    for _ in range(2):
        env = gym.make(ENV, target_list="A")
        obs, _ = env.reset(seed=5)
        trace = [obs]
        for k in range(4):
            obs, *_ = env.step(np.full(5, 0.05 * (k % 3), np.float32))
            trace.append(obs)
        runs.append(np.array(trace))
        env.close()
    np.testing.assert_array_equal(runs[0], runs[1])


# ---------------------------------------------------------------- the route the model-based controllers follow
def test_the_route_runs_inside_the_lumen_from_the_inlet_into_the_targets_branch():
    base = gym.make(ENV).unwrapped
    base.reset(seed=0)
    anatomy = base.physics.anatomy
    for idx, branch in enumerate(base.target_branches):
        base._select_target(idx)
        route = base.target_route_mm
        assert route is not None and route is base.target_route_mm  # built once per target
        assert min(anatomy.lumen_depth_mm(p) for p in route) > 0.9 * anatomy.cfg.branch_radius_mm
        assert np.linalg.norm(np.diff(route, axis=0), axis=1).max() < 6.0
        assert anatomy.branch_of(route[-1]) == branch
        # it ends on the target's arc along its iliac, the target lying on the wall beside it
        arc = anatomy.branch_arc_mm(base.target_positions_mm[idx], branch)
        assert anatomy.branch_arc_mm(route[-1], branch) == pytest.approx(arc, abs=1e-6)
    for other in ("JEDP/Stomach-v2", "JEDP/Vessel-v1"):  # no route where a straight line is the way (or was)
        e = gym.make(other).unwrapped
        e.reset(seed=0)
        assert e.target_route_mm is None


def test_backtracking_starts_past_the_carina_in_the_other_iliac():
    anatomy = gym.make(ENV).unwrapped.physics.anatomy
    apex = anatomy.cfg.branch_radius_mm / np.tan(anatomy.half_angle)
    parting = anatomy.to_world_mm(anatomy.branch_origin_mm)
    for branch, other in (("lower", "upper"), ("upper", "lower")):
        deep_other = anatomy.branch_centerline_mm(other, apex + 20.0)
        np.testing.assert_allclose(anatomy.backtrack_mm(deep_other, branch), parting)
        assert anatomy.backtrack_mm(anatomy.branch_centerline_mm(other, apex - 5.0), branch) is None  # the funnel
        assert anatomy.backtrack_mm(anatomy.branch_centerline_mm(branch, apex + 20.0), branch) is None
        assert anatomy.backtrack_mm(anatomy.trunk_section(40.0)[0], branch) is None


def test_the_jacobian_controller_backs_out_of_the_wrong_iliac():
    """An episode the straight-line controller lost (start 13, a lower target: it went up the upper iliac and
    kept inserting): steering along the route, the controller enters the upper iliac, backs out, and reaches
    the target in the lower one."""
    from jedp.controllers import make_controller

    env = gym.make(ENV)
    base = env.unwrapped
    anatomy = base.physics.anatomy
    policy = make_controller("jacobian", env)
    obs, info = env.reset(seed=0, options={"target_index": 3})
    assert base.target_branches[3] == "lower" and info["start_index"] == 13
    policy.reset()
    backed_out = False
    for _ in range(gym.spec(ENV).max_episode_steps):
        backed_out |= anatomy.backtrack_mm(base.read_tip_mm(), "lower") is not None
        obs, _, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            break
    assert info["is_success"], info["distance_mm"]
    assert anatomy.branch_of(info["tip_mm"]) == "lower"
    assert backed_out, "the episode never needed to back out (the case no longer tests it)"
