"""Static tip deflection of the robot's backbone vs Euler-Bernoulli cantilever theory.

The robot alone (``jedp.sim.robot.add_robot`` in a fresh ``MjSpec``: discrete integrator, gravity off) is
clamped at its carriage: the insertion slide and all actuators are deleted, so the backbone is a bare
chain of rigid links joined by hinges of stiffness ``k = E I / l`` (``jedp.sim.materials``). A small
lateral dead load ``F`` (along +y, world frame) acts at the free end of the last link, i.e. at distance
``L = length_mm`` from the clamped end of link 0, applied through ``data.xfrc_applied`` as a force at
the last link's centre of mass plus the moment that moves it to the link's end. The model runs until the
velocities vanish, and the static deflection is compared with

* ``delta_theory = F L^3 / (3 E I)`` (continuous Euler-Bernoulli beam), and
* ``delta_chain = (F l / E I) * sum_{i=1}^{N-1} (L - i l)^2``, the exact small-deflection answer of the
  discrete chain itself: link 0 is rigid (it has no hinge) and the hinges sit at ``x_i = i l``.

``delta_chain / delta_theory = (N-1)(2N-1) / (2 N^2) = 1 - 3/(2N) + O(1/N^2)``: a chain with hinges at the
link joints is stiffer than the beam by ~1.5/N (the lumped chain's "effective length" is shorter than L).
So "sim vs theory" is the discretization error, which shrinks as O(1/N), and "sim vs chain" checks that
MuJoCo reproduces the statics of the model it was given.

Static equilibrium does not depend on damping or mass. The robot's own Kelvin-Voigt damping
(``viscous_time_s`` = 20 ms) leaves the first bending mode of a 10-15 kPa rod with a damping ratio near
0.01, which would take minutes of simulated time to settle, so the joint damping is scaled by
``--damping-scale`` (default 50) for the settling run. Use ``--damping-scale 1`` to run the model as is
(slow).

Run: ``PYTHONPATH=src python benchmarks/beam_validation.py``
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import mujoco
import numpy as np

from jedp.runs.machine import machine_info, machine_line
from jedp.sim import materials
from jedp.sim.physics import SimConfig
from jedp.sim.robot import RobotConfig, add_robot

RESULTS = Path(__file__).resolve().parent / "results" / "beam_validation.md"


def build_clamped_robot(cfg: RobotConfig, timestep_s: float) -> tuple[mujoco.MjModel, list[str]]:
    """The robot alone, clamped at the carriage (no insertion slide, no actuators)."""
    spec = mujoco.MjSpec()
    spec.modelname = "beam_validation"
    spec.option.timestep = timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
    spec.option.gravity = [0.0, 0.0, 0.0]
    names = add_robot(spec, cfg, np.zeros(3))
    # A bare backbone: the cable servos would add stiffness (a stretched cable pulls back) and the insertion
    # slide is the carriage's only degree of freedom, so deleting it welds the carriage to the world.
    for act in [*names.cable_actuators, names.insertion_actuator]:
        spec.delete(spec.actuator(act))
    for ten in names.tendons:
        spec.delete(spec.tendon(ten))
    spec.delete(spec.joint(names.insertion_joint))
    return spec.compile(), list(names.links)


def static_tip_deflection(
    cfg: RobotConfig,
    force_n: float,
    *,
    timestep_s: float,
    damping_scale: float,
    vel_tol: float = 1e-9,
    max_time_s: float = 2000.0,
) -> tuple[float, float, int]:
    """Static lateral deflection (m) of the last link's free end under a lateral end load.

    Returns (deflection_m, simulated_time_s, mj_steps).
    """
    model, links = build_clamped_robot(cfg, timestep_s)
    model.dof_damping[:] *= damping_scale
    data = mujoco.MjData(model)
    last = model.body(links[-1]).id
    ll = cfg.link_length_m
    force = np.array([0.0, force_n, 0.0])
    mujoco.mj_forward(model, data)

    def end_point() -> np.ndarray:
        # The free end of the last link: its local +x axis, one link length from its origin.
        return data.xpos[last] + data.xmat[last].reshape(3, 3)[:, 0] * ll

    steps = 0
    chunk = 200
    prev = end_point()[1]
    while data.time < max_time_s:
        for _ in range(chunk):
            # Dead load at the end point = force at the COM + the moment that transports it there.
            data.xfrc_applied[last, :3] = force
            data.xfrc_applied[last, 3:] = np.cross(end_point() - data.xipos[last], force)
            mujoco.mj_step(model, data)
        steps += chunk
        mujoco.mj_forward(model, data)
        y = end_point()[1]
        settled = np.abs(data.qvel).max() < vel_tol and abs(y - prev) < 1e-12
        prev = y
        if settled:
            break
    else:
        raise RuntimeError(
            f"no static equilibrium within {max_time_s} s (n_links={cfg.n_links}, E={cfg.young_modulus})"
        )
    return float(prev), float(data.time), steps


def chain_tip_deflection(force_n: float, cfg: RobotConfig) -> float:
    """Exact small-deflection tip deflection of the discrete chain (hinges at i*l, i = 1..N-1)."""
    n, ll = cfg.n_links, cfg.link_length_m
    L = n * ll
    ei = cfg.young_modulus * materials.second_moment_of_area(cfg.radius_m)
    return force_n * ll / ei * sum((L - i * ll) ** 2 for i in range(1, n))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moduli", type=float, nargs="+", default=[10000.0, 15000.0, 25000.0])
    parser.add_argument("--links", type=int, nargs="+", default=[10, 20, 40])
    parser.add_argument(
        "--deflection-ratio",
        type=float,
        default=0.02,
        help="the load makes delta_theory / L equal this for the softest modulus (stiffer ones deflect less)",
    )
    parser.add_argument("--damping-scale", type=float, default=50.0)
    parser.add_argument("--timestep", type=float, default=SimConfig().timestep_s)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if not 0 < args.deflection_ratio < 0.05:
        parser.error("--deflection-ratio must lie in (0, 0.05) to stay in the linear regime")

    base = RobotConfig()
    L = base.length_mm * 1e-3
    header = (
        "| E (Pa) | n_links | F (µN) | δ_sim (mm) | δ_theory (mm) | error vs theory % "
        "| δ_chain (mm) | sim vs chain % | sim time (s) |"
    )
    rule = "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    rows = []
    errors: dict[int, list[float]] = {n: [] for n in args.links}
    print(header)
    print(rule)
    t0 = time.perf_counter()
    # One load for every case, sized on the softest robot: stiffer ones deflect less, as 1/E.
    force = args.deflection_ratio * L * 3.0 * min(args.moduli) * materials.second_moment_of_area(base.radius_m) / L**3
    for E in args.moduli:
        theory = materials.cantilever_tip_deflection(force, L, E, base.radius_m)
        for n in args.links:
            cfg = replace(base, n_links=n, young_modulus=E)
            sim, t_sim, _ = static_tip_deflection(
                cfg, force, timestep_s=args.timestep, damping_scale=args.damping_scale
            )
            chain = chain_tip_deflection(force, cfg)
            errors[n].append((sim - theory) / theory)
            row = (
                f"| {E:.0f} | {n} | {force * 1e6:.3f} | {sim * 1e3:.4f} | {theory * 1e3:.4f} "
                f"| {100 * (sim - theory) / theory:+.2f} | {chain * 1e3:.4f} | {100 * (sim - chain) / chain:+.3f} "
                f"| {t_sim:.0f} |"
            )
            rows.append(row)
            print(row, flush=True)
    elapsed = time.perf_counter() - t0
    convergence = ", ".join(f"N={n}: {n * np.mean(e):+.2f}" for n, e in errors.items())
    print(f"\nerror x N (O(1/N) convergence when constant): {convergence}")

    notes = [
        "# Beam validation: static tip deflection vs Euler-Bernoulli",
        "",
        f"Robot: L = {base.length_mm:g} mm, r = {base.radius_mm:g} mm, I = π r⁴/4 = "
        f"{materials.second_moment_of_area(base.radius_m):.4e} m⁴; hinge stiffness k = E I / l. Clamped at the "
        "carriage (insertion slide and actuators removed), gravity off, discrete integrator, "
        f"dt = {args.timestep * 1e3:g} ms, joint damping × {args.damping_scale:g} to settle (statics do not "
        f"depend on damping). Lateral dead load F at the last link's free end, the same for every case, "
        f"sized so δ_theory/L = {args.deflection_ratio:.0%} for the softest robot (linear regime).",
        "",
        "δ_theory = F L³ / (3 E I). δ_chain = (F l / E I) Σ_{i=1}^{N-1} (L − i l)² is the exact answer for the "
        "discrete chain (link 0 is rigid, hinges at the link joints), δ_chain/δ_theory = (N−1)(2N−1)/(2N²) "
        "≈ 1 − 3/(2N): the lumped chain is stiffer than the beam by ~1.5/N, so the error vs theory is "
        'discretization error that shrinks as O(1/N), while "sim vs chain" measures MuJoCo\'s own accuracy.',
        "",
        header,
        rule,
        *rows,
        "",
        f"Relative error vs theory × N (constant for O(1/N) convergence; the chain model predicts → −1.5): "
        f'{convergence}. The small residual of "sim vs chain" grows as (δ/L)² (it quarters when the load is '
        "halved): it is the geometric nonlinearity of a finite deflection, absent from the linear formulas.",
        "",
        f"Wall time: {elapsed:.1f} s. Made on {machine_line(machine_info())}, "
        f"{datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')}; "
        "command: `PYTHONPATH=src python benchmarks/beam_validation.py`.",
        "",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(notes))
    print(f"\nwrote {args.out} ({elapsed:.1f} s)")


if __name__ == "__main__":
    main()
