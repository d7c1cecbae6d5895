"""Beam theory for the robot backbone: section properties and joint stiffness.

The backbone is a solid elastic rod of radius ``r``. A chain of rigid links of length ``l`` joined by
rotational springs reproduces Euler-Bernoulli bending when each spring has ``k = E I / l``
(the bending moment ``M = E I kappa`` integrated over one link, ``kappa = theta / l``).

Units are SI (Pa, m, N·m/rad). The paper's SOFA scene uses mm·g·s units, in which the unit of stress is
g/(mm·s²) = 1 Pa, so the paper's "Young's modulus 15000" is 15000 Pa = 15 kPa here, the same number.
"""

from __future__ import annotations

import math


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
