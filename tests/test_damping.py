"""The robot's damping models: v0's Kelvin-Voigt damping unchanged by default, and the modal damping floor.

The ring-downs use ``benchmarks/ring_down.py``'s simulation and fit, so the tests measure what the benchmark
reports (a shorter record: 12 s instead of 20 s).
"""

from __future__ import annotations

import importlib.util
import math
import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from jedp.anatomies import Stomach, StomachConfig
from jedp.sim import EndoscopePhysics, RobotConfig, materials


def _load_benchmark():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "ring_down.py"
    spec = importlib.util.spec_from_file_location("ring_down_benchmark", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the file executes
    spec.loader.exec_module(module)
    return module


ring = _load_benchmark()
RECORD_S = 12.0


def physics(cfg: RobotConfig) -> EndoscopePhysics:
    return EndoscopePhysics(cfg, Stomach(StomachConfig(peristalsis_scale=0.0)))


def bending_dofs(phys: EndoscopePhysics, axis: str) -> np.ndarray:
    m = phys.model
    return np.array([m.jnt_dofadr[m.joint(f"bend{axis}_{i}").id] for i in range(1, phys.robot_cfg.n_links)])


def plane_matrices(phys: EndoscopePhysics, axis: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MuJoCo's own mass, stiffness and damping matrices of one bending plane at the straight pose."""
    m, d = phys.model, phys.data
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    dofs = bending_dofs(phys, axis)
    mass = full[np.ix_(dofs, dofs)]
    stiffness = np.diag(m.jnt_stiffness[m.dof_jntid[dofs]])
    damping = np.diag(m.dof_damping[dofs])
    col = {int(dof): k for k, dof in enumerate(dofs)}
    for t in range(m.ntendon):
        if m.tendon_damping[t] == 0.0:
            continue
        coef = np.zeros(len(dofs))
        for w in range(m.tendon_adr[t], m.tendon_adr[t] + m.tendon_num[t]):
            assert m.wrap_type[w] == mujoco.mjtWrap.mjWRAP_JOINT
            dof = int(m.jnt_dofadr[m.wrap_objid[w]])
            if dof in col:
                coef[col[dof]] = m.wrap_prm[w]
        damping += m.tendon_damping[t] * np.outer(coef, coef)
    return mass, stiffness, damping


# ---------------------------------------------------------------- v0 unchanged
@pytest.mark.parametrize("torsion", [False, True], ids=["bending", "torsion"])
def test_default_is_v0_kelvin_voigt(torsion):
    cfg = RobotConfig(model_torsion=torsion)
    assert cfg.damping_model == "kelvin_voigt"
    phys = physics(cfg)
    m = phys.model
    robot_joints = [m.joint(n).id for n in phys.names.bending_joints]
    if torsion:
        robot_joints += [m.joint(f"twist_{i}").id for i in range(1, cfg.n_links)]
    dofs = m.jnt_dofadr[robot_joints]
    # Exactly v0's values (the same expression, bit for bit), and no extra element.
    np.testing.assert_array_equal(m.dof_damping[dofs], cfg.viscous_time_s * m.jnt_stiffness[robot_joints])
    assert m.dof_damping[bending_dofs(phys, "y")][0] == cfg.viscous_time_s * cfg.bending_k
    assert phys.names.damping_tendons == ()
    assert (m.ntendon, m.nu) == (4, 5)
    assert not m.tendon_damping.any()
    assert not cfg.modal_damping_rates().any()
    # The floor's parameter is inert under Kelvin-Voigt: the very same model.
    other = physics(replace(cfg, modal_damping_ratio=0.2))
    assert other.spec.to_xml() == phys.spec.to_xml()


# ---------------------------------------------------------------- modal construction
def test_chain_mass_matrix_is_mujocos():
    cfg = RobotConfig()
    phys = physics(cfg)
    _, _, mass = cfg.bending_modes()
    for axis in ("y", "z"):
        np.testing.assert_allclose(plane_matrices(phys, axis)[0], mass, rtol=1e-10, atol=0.0)
    m = phys.model
    inertia = m.body_inertia[m.body("link_5").id]
    assert materials.capsule_transverse_inertia(cfg.link_mass_kg, cfg.radius_m, cfg.link_length_m) == pytest.approx(
        inertia.max(), rel=1e-12
    )


@pytest.mark.parametrize(("E", "zeta", "n_lifted"), [(15000.0, 0.05, 1), (10000.0, 0.1, 2)])
def test_modal_floor_sets_each_modes_ratio(E, zeta, n_lifted):
    """With MuJoCo's own M, K and C: zeta_n = max(zeta, tau omega_n / 2), and C stays classical (modal)."""
    cfg = RobotConfig(young_modulus=E).with_target_damping(zeta)
    phys = physics(cfg)
    assert len(phys.names.damping_tendons) == 2 * n_lifted
    design = cfg.bending_damping_ratios()
    omega, _, _ = cfg.bending_modes()
    np.testing.assert_allclose(design, np.maximum(zeta, cfg.viscous_time_s * omega / 2), rtol=1e-12)
    for axis in ("y", "z"):
        mass, stiffness, damping = plane_matrices(phys, axis)
        w, phi = materials.chain_bending_modes(mass, float(stiffness[0, 0]))
        modal = phi.T @ damping @ phi
        np.testing.assert_allclose(np.diag(modal) / (2 * w), design, rtol=1e-8)
        off = modal - np.diag(np.diag(modal))
        assert np.abs(off).max() < 1e-8 * np.abs(np.diag(modal)).max()
    # The walls, the contacts and the cables are left as they are.
    v0 = physics(RobotConfig(young_modulus=E))
    np.testing.assert_array_equal(phys.model.geom_friction, v0.model.geom_friction)
    np.testing.assert_array_equal(phys.model.dof_damping, v0.model.dof_damping)
    np.testing.assert_array_equal(phys.model.tendon_damping[:4], v0.model.tendon_damping)


def test_with_target_damping_and_validation():
    cfg = RobotConfig(young_modulus=25000.0).with_target_damping(0.08)
    assert (cfg.damping_model, cfg.modal_damping_ratio, cfg.young_modulus) == ("modal", 0.08, 25000.0)
    # The modes follow the config's own stiffness, so changing E later keeps the floor.
    softer = replace(cfg, young_modulus=10000.0)
    assert softer.bending_damping_ratios()[0] == pytest.approx(0.08)
    with pytest.raises(ValueError, match=r"RobotConfig\.damping_model must be one of"):
        RobotConfig(damping_model="rayleigh")
    for bad in (0.0, 1.0, math.nan):
        with pytest.raises(ValueError, match=r"RobotConfig\.modal_damping_ratio must lie in"):
            RobotConfig(modal_damping_ratio=bad)


# ---------------------------------------------------------------- ring-downs
@pytest.fixture(scope="module")
def free_ring_downs() -> dict[tuple[str, float], object]:
    out = {}
    for model, E in (("v0", 15000.0), ("modal", 15000.0), ("modal", 10000.0), ("modal", 25000.0)):
        cfg = RobotConfig(young_modulus=E)
        if model == "modal":
            cfg = cfg.with_target_damping()
        out[model, E] = ring.ring_down(cfg, ring.SCENARIOS[0], RECORD_S)
    return out


def test_modal_first_mode_damping_ratio_in_range(free_ring_downs):
    rd = free_ring_downs["modal", 15000.0]
    assert rd.contact_fraction == 0.0, "the free ring-down must stay clear of the walls"
    assert rd.fit.rings
    assert 0.03 <= rd.fit.zeta <= 0.1
    cfg = RobotConfig(young_modulus=15000.0).with_target_damping()
    omega_1 = cfg.bending_modes()[0][0]
    # Design value plus the discrete integrator's numerical damping omega_1 h / 2.
    assert rd.fit.zeta == pytest.approx(cfg.bending_damping_ratios()[0] + omega_1 * 0.005 / 2, abs=0.003)
    assert rd.fit.period_s == pytest.approx(2 * math.pi / omega_1, rel=0.01)
    # v0's problem, for contrast: stiffness-proportional damping leaves the first mode near 0.02.
    v0 = free_ring_downs["v0", 15000.0]
    assert v0.fit.rings and v0.fit.zeta < 0.03
    assert rd.amplitude_after(8.0) < 0.75 * v0.amplitude_after(8.0)


def test_stiffer_robot_rings_faster(free_ring_downs):
    soft, stiff = free_ring_downs["modal", 10000.0], free_ring_downs["modal", 25000.0]
    assert soft.fit.rings and stiff.fit.rings
    assert stiff.fit.period_s < soft.fit.period_s
    # Beam theory: the period scales as 1 / sqrt(E).
    assert soft.fit.period_s / stiff.fit.period_s == pytest.approx(math.sqrt(2.5), rel=0.03)


def test_modal_floor_keeps_the_fast_cable_response():
    """What a 20 ms Jacobian probe sees is v0's response: the floor only acts on the slow modes."""
    v0 = ring.probe_response_um(RobotConfig())
    modal = ring.probe_response_um(RobotConfig().with_target_damping())
    np.testing.assert_allclose(modal, v0, rtol=0.01)
