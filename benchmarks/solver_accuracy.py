"""Accuracy and speed of MuJoCo solver settings on JEDP/Stomach-v1 (or v2), against a 1 ms converged reference.

The v1 stomach is in contact most of the time, and MuJoCo's constraint solver is most of its step cost.
This benchmark decides the v1 anatomies' ``SimConfig`` (solver, cone, time step) by how far each candidate's
trajectory departs from a reference that is as exact as MuJoCo gets here: Newton, 1 ms steps, 100
iterations, tolerance 1e-12. ``--env JEDP/Stomach-v2`` runs v2's candidates (``CANDIDATES_V2``: v1's setting and
cheaper ones, each at v2's 250 ms decision) with the same scripted actions in simulated time (the v1 script's
mm/s), episodes starting at v2's stored starts.

Start states: ``--episodes`` scripted episodes (insert along the greater curvature with slowly varying cable
pulls, so the shaft leans on the wall) run with the reference; every ``--every`` RL steps once the robot
touches the wall, its state is saved. From each start state every candidate runs the same ``--horizon``
actions; reported are the tip's distance from the reference's tip after 1 RL step and after the horizon, as
median and 90th percentile, beside the reference's own tip motion over the horizon (the scale to compare
with), the contact force's error, the candidate's steps/s on those continuations, and unstable runs.

    python benchmarks/solver_accuracy.py --out benchmarks/results/solver_accuracy.md
"""

from __future__ import annotations

import argparse
import platform
import time
from dataclasses import dataclass, replace

import gymnasium as gym
import mujoco
import numpy as np

import jedp
from jedp.anatomies.registry import anatomy_of_env
from jedp.envs.layout import OBS_LAYOUT
from jedp.sim import SimConfig

ENV_ID = "JEDP/Stomach-v1"
REFERENCE = SimConfig(timestep_s=0.001, solver="newton", solver_iterations=100, solver_tolerance=1e-12)
V1_DECISION_S = 0.06
CANDIDATES = {
    "newton 5 ms (v0's setting)": SimConfig(),
    "cg 5 ms": SimConfig(solver="cg"),
    "pgs 5 ms": SimConfig(solver="pgs"),
    "pgs elliptic 5 ms": SimConfig(solver="pgs", cone="elliptic"),
    "newton 1 ms, 30 iterations": SimConfig(timestep_s=0.001),
}
#: Stomach-v2's candidates: v1's setting (PGS, elliptic, 5 ms) and the cheaper ones the v2 issue names (time step,
#: iterations, tolerance); each keeps v2's decision period (``_with_period``). 6.25 ms and 8.33 ms divide the 25 ms
#: probe period into 4 and 3 steps.
_PGS = SimConfig(solver="pgs", cone="elliptic", wall_pairs=True)
CANDIDATES_V2 = {
    "pgs elliptic 5 ms (v1's setting)": _PGS,
    "pgs elliptic 5 ms, 15 iterations": replace(_PGS, solver_iterations=15),
    "pgs elliptic 5 ms, tolerance 1e-6": replace(_PGS, solver_tolerance=1e-6),
    "pgs elliptic 6.25 ms": replace(_PGS, timestep_s=0.00625),
    "pgs elliptic 6.25 ms, 15 iterations": replace(_PGS, timestep_s=0.00625, solver_iterations=15),
    "pgs elliptic 6.25 ms, tolerance 1e-6": replace(_PGS, timestep_s=0.00625, solver_tolerance=1e-6),
    "pgs elliptic 6.25 ms, tolerance 1e-5": replace(_PGS, timestep_s=0.00625, solver_tolerance=1e-5),
    "pgs elliptic 6.25 ms, dense Jacobian": replace(_PGS, timestep_s=0.00625, jacobian="dense"),
    "newton elliptic 6.25 ms, dense Jacobian": replace(_PGS, timestep_s=0.00625, solver="newton", jacobian="dense"),
    "newton elliptic 8.33 ms, dense Jacobian": replace(_PGS, timestep_s=0.025 / 3, solver="newton", jacobian="dense"),
    "newton pyramidal 6.25 ms, dense Jacobian": replace(
        _PGS, timestep_s=0.00625, solver="newton", cone="pyramidal", jacobian="dense"
    ),
    "pgs elliptic 8.33 ms": replace(_PGS, timestep_s=0.025 / 3),
    "pgs elliptic 8.33 ms, 15 iterations": replace(_PGS, timestep_s=0.025 / 3, solver_iterations=15),
    "pgs elliptic 8.33 ms, tolerance 1e-6": replace(_PGS, timestep_s=0.025 / 3, solver_tolerance=1e-6),
}


def _with_period(sim: SimConfig, env_id: str) -> SimConfig:
    """``sim`` at the env's registered decision period (and its wall pairs)."""
    registered = anatomy_of_env(env_id).sim_config()
    return replace(sim, control_period_s=registered.control_period_s, wall_pairs=registered.wall_pairs)


def scripted_action(i: int, ep: int, dt: float = V1_DECISION_S) -> np.ndarray:
    """Insert at full speed with slowly turning cable pulls, then hold the depth and keep steering.

    Written for v1's 60 ms decisions; at another decision period ``dt`` (v2's 250 ms) decision ``i`` takes the
    v1 script's value at the same simulated time (exactly v1's numbers at 60 ms).
    """
    r = dt / V1_DECISION_S
    u = i * r  # the v1 decision at this decision's simulated time
    a = [0.25 * np.sin(u / 20 + ep), 0.2 * np.cos(u / 31 + 2 * ep), 0.1 * np.sin(u / 13), 0.1 * np.cos(u / 15), 0.4]
    if u >= 100 + 5 * ep:
        a[4] = 0.0
    return np.asarray(a, dtype=np.float32)  # v2's gains are v1's x dt / 60 ms: the same action, the same mm/s


@dataclass
class Start:
    snapshot: object
    episode: int
    step: int
    tip_mm: np.ndarray


def episode_decisions(env) -> int:
    """Decisions of a scripted episode: v1's 150 (9 s) in simulated time."""
    return int(round(150 * V1_DECISION_S / env.dt))


def collect_starts(env_id: str, episodes: int, every: int, horizon: int) -> tuple[list[Start], gym.Env]:
    env = gym.make(env_id, sim=_with_period(REFERENCE, env_id)).unwrapped
    starts = []
    contact = OBS_LAYOUT.slice("contact_flag")
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        for i in range(episode_decisions(env) - horizon):
            if obs[contact][0] > 0.5 and i % every == 0 and i > 0:
                starts.append(Start(env.save_state(), ep, i, env.physics.tip_pos_mm.copy()))
            obs, _, term, trunc, _ = env.step(scripted_action(i, ep, env.dt))
            if term or trunc:
                break
    return starts, env


def continue_from(env, start: Start, horizon: int) -> tuple[np.ndarray, np.ndarray, bool, float]:
    """Tip positions (horizon, 3) and contact forces (horizon, 3) of ``horizon`` actions from ``start``."""
    env.restore_state(start.snapshot)
    tips, forces = [], []
    t0 = time.perf_counter()
    ok = True
    for k in range(horizon):
        obs, _, term, _, info = env.step(scripted_action(start.step + k, start.episode, env.dt))
        tips.append(info["tip_mm"])
        forces.append(obs[OBS_LAYOUT.slice("contact_force")])
        if info["sim_unstable"]:
            ok = False
            break
        if term:
            break
    wall = time.perf_counter() - t0
    pad = horizon - len(tips)
    tips += [tips[-1]] * pad
    forces += [forces[-1]] * pad
    return np.array(tips, float), np.array(forces, float), ok, wall


def full_episode_tips(env, episodes: int) -> np.ndarray:
    """Final tip position (mm) of each whole scripted episode from reset: the long-horizon comparison."""
    tips = []
    for ep in range(episodes):
        env.reset(seed=ep)
        info = {"tip_mm": env.physics.tip_pos_mm.copy()}
        for i in range(episode_decisions(env)):
            _, _, term, trunc, info = env.step(scripted_action(i, ep, env.dt))
            if term or trunc:
                break
        tips.append(info["tip_mm"])
    return np.array(tips, float)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--every", type=int, default=10, help="RL steps between start states")
    ap.add_argument("--horizon", type=int, default=10, help="RL steps run from each start state")
    ap.add_argument("--out", default=None, help="write the Markdown report here")
    ap.add_argument("--env", default=ENV_ID, help="JEDP/Stomach-v1 (its candidates) or JEDP/Stomach-v2 (CANDIDATES_V2)")
    args = ap.parse_args()
    env_id = args.env
    candidates = CANDIDATES if env_id == ENV_ID else CANDIDATES_V2
    t_start = time.perf_counter()
    starts, ref_env = collect_starts(env_id, args.episodes, args.every, args.horizon)
    ref = [continue_from(ref_env, s, args.horizon) for s in starts]
    ref_final = full_episode_tips(ref_env, args.episodes)
    ref_motion = np.array([np.linalg.norm(r[0][-1] - s.tip_mm) for r, s in zip(ref, starts, strict=True)])
    rows = []
    for label, sim in candidates.items():
        env = gym.make(env_id, sim=sim if env_id == ENV_ID else _with_period(sim, env_id)).unwrapped
        err1, errh, ferr, walls, unstable = [], [], [], 0.0, 0
        for s, (rt, rf, _, _) in zip(starts, ref, strict=True):
            tips, forces, ok, wall = continue_from(env, s, args.horizon)
            unstable += not ok
            walls += wall
            err1.append(np.linalg.norm(tips[0] - rt[0]))
            errh.append(np.linalg.norm(tips[-1] - rt[-1]))
            ferr.append(np.abs(np.linalg.norm(forces, axis=1) - np.linalg.norm(rf, axis=1)).mean())
        final = np.linalg.norm(full_episode_tips(env, args.episodes) - ref_final, axis=1)
        rows.append(
            (
                label,
                sim,
                np.array(err1),
                np.array(errh),
                np.array(ferr),
                len(starts) * args.horizon / walls,
                unstable,
                final,
            )
        )
        env.close()
    elapsed = time.perf_counter() - t_start
    ref_rate = len(starts) * args.horizon / sum(r[3] for r in ref)
    lines = [
        f"# Solver accuracy on {env_id}",
        "",
        f"`python benchmarks/solver_accuracy.py{'' if env_id == ENV_ID else ' --env ' + env_id}"
        f"{'' if args.episodes == 4 else f' --episodes {args.episodes}'}"
        f"{'' if args.every == 10 else f' --every {args.every}'}"
        f"{'' if args.horizon == 10 else f' --horizon {args.horizon}'}"
        f"{' --out ' + args.out if args.out else ''}` on {platform.platform()}, "
        f"{platform.processor() or 'cpu'}, Python {platform.python_version()}, MuJoCo {mujoco.__version__}, "
        f"jedp {jedp.__version__}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {elapsed / 60:.1f} min.",
        "",
        f"Reference: Newton, 1 ms, 100 iterations, tolerance 1e-12 ({ref_rate:.0f} RL steps/s). "
        f"{len(starts)} start states in wall contact from {args.episodes} scripted episodes; from each, "
        f"{args.horizon} RL steps ({args.horizon * ref_env.dt * 1e3:.0f} ms) of the same actions. "
        "The reference tip moves "
        f"{np.median(ref_motion):.1f} mm (median; 90th percentile {np.percentile(ref_motion, 90):.1f} mm) "
        "over the horizon.",
        "",
        "| candidate | tip error after 1 step, median / p90 [mm] | after the horizon, median / p90 [mm] "
        "| contact-force error, mean [mN] | whole episodes: final tip error per episode [mm] | RL steps/s "
        "| unstable |",
        "|---|---|---|---|---|---:|---:|",
    ]
    for label, _, e1, eh, fe, rate, unst, final in rows:
        lines.append(
            f"| {label} | {np.median(e1):.3f} / {np.percentile(e1, 90):.3f} | {np.median(eh):.2f} / "
            f"{np.percentile(eh, 90):.2f} | {1e3 * fe.mean():.1f} | {' / '.join(f'{x:.1f}' for x in final)} "
            f"| {rate:.0f} | {unst} |"
        )
    lines += [
        "",
        "Contact-force error: the mean over the horizon of | |F| - |F_ref| | (the observation's contact force).",
        f"Whole episodes: each scripted episode run from reset ({episode_decisions(ref_env)} RL steps, 9 s) with the "
        "candidate;"
        " the distance of its final tip from the reference's. Over a whole insertion the shaft's pose is path-"
        "dependent (where it buckles along the curvature), so tiny per-step differences can end centimetres apart;"
        " compare each candidate with Newton at 5 ms, the setting v0 uses.",
        "Steps/s are of the continuations in one process, one after another in this run (compare ratios).",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
