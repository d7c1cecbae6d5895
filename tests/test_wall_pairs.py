"""Explicit robot-patch pairs (``SimConfig.wall_pairs``) are a faster path with the same semantics: the
simulation must equal MuJoCo's broadphase bit for bit, in contact with the compliant wall."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import jedp  # noqa: F401  (registers the envs)
from jedp.anatomies.registry import anatomy_of_env
from jedp.sim import TissueConfig
from jedp.sim.walls import PatchSet, add_ring_patches, pair_patches_with_robot


def _make(env_id: str, wall_pairs: bool) -> gym.Env:
    sim = anatomy_of_env(env_id).sim_config()
    return gym.make(env_id, sim=dataclasses.replace(sim, wall_pairs=wall_pairs)).unwrapped


def _patch_contacts(env) -> int:
    m, d = env.physics.model, env.physics.data
    patch_bodies = {int(m.jnt_bodyid[m.joint(n).id]) for n in env.physics.anatomy.patches.joint_names}
    return sum(
        int(m.geom_bodyid[d.contact[i].geom1]) in patch_bodies or int(m.geom_bodyid[d.contact[i].geom2]) in patch_bodies
        for i in range(d.ncon)
    )


@pytest.mark.parametrize(
    ("env_id", "cable", "insert"),
    # v0's stomach is touched only at its cardia, by bending without inserting (env_throughput's contact case).
    [("JEDP/Stomach-v1", 0, 0.4), ("JEDP/Vessel-v1", 1, 0.4), ("JEDP/Stomach-v0", 0, 0.0), ("JEDP/Vessel-v0", 1, 0.4)],
)
def test_explicit_pairs_give_the_broadphase_simulation_bit_for_bit(env_id, cable, insert):
    envs = [_make(env_id, True), _make(env_id, False)]
    assert envs[0].physics.model.npair > 0 and envs[1].physics.model.npair == 0
    steps = 70
    rng = np.random.default_rng(0)
    # Bend into the wall while inserting, then jiggle there: contact with the compliant patches.
    actions = np.zeros((steps, 5), np.float32)
    actions[:, cable] = 0.4
    actions[:, 4] = insert
    actions[steps // 2 :] += rng.uniform(-0.1, 0.1, (steps - steps // 2, 5)).astype(np.float32)
    obs = [env.reset(seed=3)[0] for env in envs]
    np.testing.assert_array_equal(obs[0], obs[1])
    touched = 0
    for a in actions:
        out = [env.step(a) for env in envs]
        np.testing.assert_array_equal(out[0][0], out[1][0])
        assert out[0][1] == out[1][1]
        c = [_patch_contacts(env) for env in envs]
        assert c[0] == c[1]
        touched += c[0] > 0
    assert touched >= 5, f"the robot touched the patches in only {touched} steps: the test checks nothing"
    for f in ("qpos", "qvel", "qacc_warmstart"):
        np.testing.assert_array_equal(getattr(envs[0].physics.data, f), getattr(envs[1].physics.data, f))


def test_only_the_v1_anatomies_pair_by_default():
    assert {e: anatomy_of_env(e).sim_config().wall_pairs for e in ("JEDP/Stomach-v0", "JEDP/Vessel-v0")} == {
        "JEDP/Stomach-v0": False,
        "JEDP/Vessel-v0": False,
    }
    assert gym.make("JEDP/Stomach-v1").unwrapped.physics.model.npair > 0
    assert gym.make("JEDP/Vessel-v1").unwrapped.physics.model.npair > 0


def _ring_and_robot() -> tuple[mujoco.MjSpec, PatchSet, mujoco.MjsGeom]:
    """A spec with one ring of 4 wall patches and a one-geom 'robot' on a slide joint."""
    spec = mujoco.MjSpec()
    patches = PatchSet()
    add_ring_patches(
        spec,
        patches,
        TissueConfig(),
        prefix="p",
        center_m=np.zeros(3),
        tangent=np.array([1.0, 0.0, 0.0]),
        outward=np.array([0.0, 0.0, 1.0]),
        radius_fn=lambda ang: 10.0,
        n_around=4,
        arc_mm=0.0,
        spacing_mm=5.0,
    )
    body = spec.worldbody.add_body(name="b")
    body.add_joint(type=mujoco.mjtJoint.mjJNT_SLIDE)
    robot = body.add_geom(name="robot", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.002, 0, 0], contype=1, conaffinity=2)
    return spec, patches, robot


def test_pairs_refuse_a_geom_other_than_the_robot_that_collides_with_the_wall():
    spec, patches, _ = _ring_and_robot()
    spec.worldbody.add_geom(name="stray", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.002, 0, 0], contype=1)
    with pytest.raises(ValueError, match="stray"):
        pair_patches_with_robot(spec, patches.geom_names, ["robot"])


def test_pairs_refuse_parameters_they_cannot_mix_exactly():
    spec, patches, robot = _ring_and_robot()
    robot.margin = spec.geom(patches.geom_names[0]).margin = 0.001
    with pytest.raises(ValueError, match="margin"):
        pair_patches_with_robot(spec, patches.geom_names, ["robot"])
