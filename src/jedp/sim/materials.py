"""Beam theory for the robot backbone: section properties and joint stiffness.

The backbone is a solid elastic rod of radius ``r``. A chain of rigid links of length ``l`` joined by
rotational springs reproduces Euler-Bernoulli bending when each spring has ``k = E I / l``
(the bending moment ``M = E I kappa`` integrated over one link, ``kappa = theta / l``).

Units are SI (Pa, m, N·m/rad). The paper's SOFA scene uses mm·g·s units, in which the unit of stress is
g/(mm·s²) = 1 Pa, so the paper's "Young's modulus 15000" is 15000 Pa = 15 kPa here, the same number.

The chain's small-vibration dynamics (its mass matrix about the straight pose and its bending modes) are here
too: the robot's modal damping (``jedp.sim.robot``) is built from them.
"""

from __future__ import annotations

import math

import numpy as np


def second_moment_of_area(radius_m: float) -> float:
    """Area moment of inertia of a solid circular section, ``I = pi r^4 / 4`` (m^4)."""
    return math.pi * radius_m**4 / 4.0


def polar_moment_of_area(radius_m: float) -> float:
    """Polar moment of a solid circular section, ``J = pi r^4 / 2`` (m^4)."""
    return math.pi * radius_m**4 / 2.0


def shear_modulus(young_modulus_pa: float, poisson_ratio: float) -> float:
    """Isotropic shear modulus ``G = E / (2 (1 + nu))`` (Pa)."""
    return young_modulus_pa / (2.0 * (1.0 + poisson_ratio))


def bending_stiffness(young_modulus_pa: float, radius_m: float, link_length_m: float) -> float:
    """Rotational stiffness of one bending hinge, ``k = E I / l`` (N·m/rad)."""
    return young_modulus_pa * second_moment_of_area(radius_m) / link_length_m


def torsional_stiffness(young_modulus_pa: float, poisson_ratio: float, radius_m: float, link_length_m: float) -> float:
    """Rotational stiffness of one torsion hinge, ``k = G J / l`` (N·m/rad)."""
    return shear_modulus(young_modulus_pa, poisson_ratio) * polar_moment_of_area(radius_m) / link_length_m


def cantilever_tip_deflection(force_n: float, length_m: float, young_modulus_pa: float, radius_m: float) -> float:
    """Euler-Bernoulli tip deflection of a clamped-free beam under a tip load, ``F L^3 / (3 E I)`` (m)."""
    return force_n * length_m**3 / (3.0 * young_modulus_pa * second_moment_of_area(radius_m))


# ---------------------------------------------------------------- chain dynamics (the damping model's modes)
def capsule_transverse_inertia(mass_kg: float, radius_m: float, length_m: float) -> float:
    """Moment of inertia of a solid capsule about a transverse axis through its centre (kg·m²).

    The capsule is a cylinder of length ``l`` (between the cap centres) with hemispherical caps of radius ``r``
    and total mass ``m``, at uniform density: this is the inertia MuJoCo gives a capsule geom with an explicit
    mass. ``I = m_c (3 r² + l²) / 12 + m_s (2 r² / 5 + l² / 4 + 3 l r / 8)``, with the mass split between the
    cylinder (``m_c``) and the two caps (``m_s``) in proportion to their volumes.
    """
    r, h = radius_m, length_m
    v_cyl = math.pi * r * r * h
    v_caps = 4.0 / 3.0 * math.pi * r**3
    m_cyl = mass_kg * v_cyl / (v_cyl + v_caps)
    m_caps = mass_kg - m_cyl
    return m_cyl * (3 * r * r + h * h) / 12.0 + m_caps * (2 * r * r / 5.0 + h * h / 4.0 + 3.0 * h * r / 8.0)


def chain_mass_matrix(n_links: int, link_length_m: float, link_mass_kg: float, link_inertia_kgm2: float) -> np.ndarray:
    """Mass matrix of the straight, clamped chain in one bending plane, in its ``n_links - 1`` hinge angles.

    Link 0 is clamped (it has no hinge); hinge ``i`` (1-based) sits at ``x_i = i l`` and link ``j`` has its centre
    of mass at ``(j + 1/2) l``. For small angles the centre of link ``j`` moves sideways by
    ``y_j = sum_{i <= j} (j + 1/2 - i) l theta_i`` and the link turns by ``phi_j = sum_{i <= j} theta_i``, so
    ``M = m J_yᵀ J_y + I J_phiᵀ J_phi``. At the straight pose this is the bending block of MuJoCo's own mass
    matrix (the two bending planes and the insertion slide do not couple there).
    """
    j = np.arange(n_links)[:, None]
    i = np.arange(1, n_links)[None, :]
    inboard = i <= j
    jac_y = np.where(inboard, (j + 0.5 - i) * link_length_m, 0.0)
    jac_phi = inboard.astype(float)
    return link_mass_kg * jac_y.T @ jac_y + link_inertia_kgm2 * jac_phi.T @ jac_phi


def chain_bending_modes(mass_matrix: np.ndarray, hinge_stiffness: float) -> tuple[np.ndarray, np.ndarray]:
    """Undamped bending modes of ``M theta'' + k theta = 0`` (every hinge has stiffness ``k``).

    Returns the natural angular frequencies ``omega_n`` (rad/s, ascending) and the mode shapes ``phi_n`` as the
    columns of a matrix, mass-normalised: ``phiᵀ M phi = 1`` and ``phiᵀ K phi = diag(omega²)``.
    """
    # Symmetric form: with M = L Lᵀ, k L⁻¹ L⁻ᵀ v = omega² v and phi = L⁻ᵀ v.
    chol_inv = np.linalg.inv(np.linalg.cholesky(mass_matrix))
    omega2, vecs = np.linalg.eigh(hinge_stiffness * chol_inv @ chol_inv.T)
    return np.sqrt(omega2), chol_inv.T @ vecs
