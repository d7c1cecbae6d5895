"""Issue 8: API errors name the field, the value and the rule; the Jacobian wrapper follows Gymnasium's conventions."""

from __future__ import annotations

import math
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env

import jedp  # noqa: F401
from jedp.anatomies import StomachConfig, VesselConfig
from jedp.envs.targets import resolve_target_list
from jedp.jacobian import JacobianExploration
from jedp.sim.physics import SimConfig
from jedp.sim.robot import RobotConfig
from jedp.sim.walls import TissueConfig

SHORT = 200


@pytest.fixture(scope="module")
def stomach():
    env = gym.make("JEDP/Stomach-v0")
    yield env
    env.close()


# ---------------------------------------------------------------- actions
@pytest.mark.parametrize("shape", [(5, 1), (1, 5), (4,), (6,), (), (5, 5)])
def test_action_of_wrong_shape_is_rejected(stomach, shape):
    stomach.reset(seed=0)
    with pytest.raises(ValueError, match=r"action") as exc:
        stomach.step(np.zeros(shape, np.float32))
    msg = str(exc.value)
    assert f"got shape {shape}" in msg and "(5,)" in msg
    with pytest.raises(ValueError, match=r"action"):
        stomach.unwrapped.probe(np.zeros(shape))


def test_action_of_shape_5_is_accepted(stomach):
    stomach.reset(seed=0)
    for a in (np.zeros(5, np.float32), [0.0] * 5, (0, 0, 0, 0, 0)):
        obs, *_ = stomach.step(a)
        assert obs.shape == (15,)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_action_names_the_value(stomach, bad):
    stomach.reset(seed=0)
    a = np.zeros(5, np.float32)
    a[3] = bad
    with pytest.raises(ValueError, match="finite") as exc:
        stomach.step(a)
    msg = str(exc.value)
    assert msg.startswith("action") and repr(float(bad)) in msg and "index [3]" in msg


# ---------------------------------------------------------------- configs
@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("young_modulus", -5.0),
        ("young_modulus", math.nan),
        ("poisson_ratio", 0.6),
        ("n_links", 3),
        ("bending_fraction", 0.5),
        ("tendon_offset_mm", 6.0),
        ("length_mm", 0.0),
        ("density", -1.0),
    ],
)
def test_robot_config_error_names_field_and_value(field, value):
    with pytest.raises(ValueError) as exc:
        RobotConfig(**{field: value})
    msg = str(exc.value)
    assert f"RobotConfig.{field}" in msg and repr(value) in msg
    assert len(msg) < SHORT and "RobotConfig(" not in msg


def test_robot_config_example_message():
    with pytest.raises(ValueError) as exc:
        RobotConfig(young_modulus=-5.0)
    assert str(exc.value) == "RobotConfig.young_modulus must be > 0 and finite, got -5.0"


def test_robot_config_reports_every_violated_field():
    with pytest.raises(ValueError) as exc:
        RobotConfig(young_modulus=-5.0, poisson_ratio=0.7)
    parts = str(exc.value).split("; ")
    assert len(parts) == 2
    assert "young_modulus" in parts[0] and "-5.0" in parts[0]
    assert "poisson_ratio" in parts[1] and "0.7" in parts[1]


def test_robot_config_empty_bending_section_is_short():
    with pytest.raises(ValueError) as exc:
        RobotConfig(n_links=5, bending_fraction=0.15)
    msg = str(exc.value)
    assert "bending_fraction" in msg and "0.15" in msg and "n_links" in msg and len(msg) < SHORT


@pytest.mark.parametrize(
    ("factory", "field", "value"),
    [
        (lambda: SimConfig(timestep_s=0.02), "SimConfig.timestep_s", "0.02"),
        (lambda: SimConfig(control_period_s=0.001), "SimConfig.control_period_s", "0.001"),
        (lambda: TissueConfig(young_modulus=-3000.0), "TissueConfig.young_modulus", "-3000.0"),
        (lambda: TissueConfig(damping_ratio=-1.0), "TissueConfig.damping_ratio", "-1.0"),
        (lambda: StomachConfig(peristalsis_scale=-1.0), "StomachConfig.peristalsis_scale", "-1.0"),
        (lambda: StomachConfig(n_rings=1), "StomachConfig.n_rings", "1"),
        (lambda: StomachConfig(n_around=4), "StomachConfig.n_around", "4"),
        (lambda: VesselConfig(branch_angle_deg=90.0), "VesselConfig.branch_angle_deg", "90.0"),
    ],
)
def test_sim_config_errors_name_field_and_value(factory, field, value):
    with pytest.raises(ValueError) as exc:
        factory()
    msg = str(exc.value)
    assert field in msg and f"got {value}" in msg and len(msg) < SHORT


# ---------------------------------------------------------------- target lists
def test_non_finite_target_list_is_named_not_a_shape_error():
    with pytest.raises(ValueError) as exc:
        resolve_target_list([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    msg = str(exc.value)
    assert "target_list" in msg and "finite" in msg and "row 1" in msg and "nan" in msg
    assert "shape" not in msg


def test_non_finite_target_list_via_gym_make():
    with pytest.raises(ValueError, match=r"target_list must be finite.*row 0: \[nan, 0\.0, 0\.0\]"):
        gym.make("JEDP/Stomach-v0", target_list=[[np.nan, 0, 0]])


@pytest.mark.parametrize("bad", [np.zeros((2, 2)), np.zeros(3), np.zeros((0, 3))])
def test_wrong_target_list_shape_still_names_the_shape(bad):
    with pytest.raises(ValueError, match=re.escape(f"got shape {bad.shape}")):
        resolve_target_list(bad)


# ---------------------------------------------------------------- Jacobian wrapper
@pytest.mark.parametrize("env_id", ["JEDP/Stomach-v0", "JEDP/Vessel-v0"])
def test_wrapped_env_passes_gymnasium_check_env(env_id):
    wrapped = JacobianExploration(gym.make(env_id), delta=0.05, features="tip")
    with warnings.catch_warnings():
        # check_env warns that it was given a wrapped env (that is the point here); any other warning fails.
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version", category=UserWarning)
        check_env(wrapped, skip_render_check=True)
    wrapped.close()


def test_wrapper_is_recreated_from_its_spec():
    wrapped = JacobianExploration(gym.make("JEDP/Stomach-v0"), delta=0.03, mode="snapshot", features="tip")
    spec = wrapped.spec
    assert spec is not None and spec.additional_wrappers[-1].name == "JacobianExploration"
    again = gym.make(spec)
    try:
        assert isinstance(again, JacobianExploration)
        for name in ("delta", "ridge", "mode", "features", "probe_contacts"):
            assert getattr(again, name) == getattr(wrapped, name)
        assert again.observation_space == wrapped.observation_space
        from_json = gym.make(EnvSpec.from_json(spec.to_json()))
        assert isinstance(from_json, JacobianExploration) and from_json.delta == 0.03
        from_json.close()
        o1, _ = wrapped.reset(seed=3)
        o2, _ = again.reset(seed=3)
        np.testing.assert_array_equal(o1, o2)
    finally:
        wrapped.close()
        again.close()
