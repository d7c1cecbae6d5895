"""Accuracy and speed of MuJoCo solver settings on JEDP/Stomach-v1, against a 1 ms converged reference.

The v1 stomach is in contact most of the time, and MuJoCo's constraint solver is most of its step cost.
This benchmark decides the v1 anatomies' ``SimConfig`` (solver, cone, time step) by how far each candidate's
trajectory departs from a reference that is as exact as MuJoCo gets here: Newton, 1 ms steps, 100
iterations, tolerance 1e-12.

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
from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np

import jedp
from jedp.envs.layout import OBS_LAYOUT
from jedp.sim import SimConfig

ENV_ID = "JEDP/Stomach-v1"
REFERENCE = SimConfig(timestep_s=0.001, solver="newton", solver_iterations=100, solver_tolerance=1e-12)
CANDIDATES = {
    "newton 5 ms (v0's setting)": SimConfig(),
    "cg 5 ms": SimConfig(solver="cg"),
    "pgs 5 ms": SimConfig(solver="pgs"),
    "pgs elliptic 5 ms": SimConfig(solver="pgs", cone="elliptic"),
    "newton 1 ms, 30 iterations": SimConfig(timestep_s=0.001),
}


def scripted_action(i: int, ep: int) -> np.ndarray:
    """Insert at full speed with slowly turning cable pulls, then hold the depth and keep steering."""
    a = [0.25 * np.sin(i / 20 + ep), 0.2 * np.cos(i / 31 + 2 * ep), 0.1 * np.sin(i / 13), 0.1 * np.cos(i / 15), 0.4]
    if i >= 100 + 5 * ep:
        a[4] = 0.0
    return np.asarray(a, dtype=np.float32)


@dataclass
class Start:
    snapshot: object
    episode: int
    step: int
    tip_mm: np.ndarray


def collect_starts(episodes: int, every: int, horizon: int) -> tuple[list[Start], gym.Env]:
    env = gym.make(ENV_ID, sim=REFERENCE).unwrapped
    starts = []
    contact = OBS_LAYOUT.slice("contact_flag")
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        for i in range(150 - horizon):
            if obs[contact][0] > 0.5 and i % every == 0 and i > 0:
                starts.append(Start(env.save_state(), ep, i, env.physics.tip_pos_mm.copy()))
            obs, _, term, trunc, _ = env.step(scripted_action(i, ep))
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
        obs, _, term, _, info = env.step(scripted_action(start.step + k, start.episode))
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
        for i in range(150):
            _, _, term, trunc, info = env.step(scripted_action(i, ep))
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
    args = ap.parse_args()
    t_start = time.perf_counter()
    starts, ref_env = collect_starts(args.episodes, args.every, args.horizon)
    ref = [continue_from(ref_env, s, args.horizon) for s in starts]
    ref_final = full_episode_tips(ref_env, args.episodes)
    ref_motion = np.array([np.linalg.norm(r[0][-1] - s.tip_mm) for r, s in zip(ref, starts, strict=True)])
    rows = []
    for label, sim in CANDIDATES.items():
        env = gym.make(ENV_ID, sim=sim).unwrapped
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
        f"# Solver accuracy on {ENV_ID}",
        "",
        f"`python benchmarks/solver_accuracy.py{' --out ' + args.out if args.out else ''}` on {platform.platform()}, "
        f"{platform.processor() or 'cpu'}, Python {platform.python_version()}, MuJoCo {mujoco.__version__}, "
        f"jedp {jedp.__version__}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {elapsed / 60:.1f} min.",
        "",
        f"Reference: Newton, 1 ms, 100 iterations, tolerance 1e-12 ({ref_rate:.0f} RL steps/s). "
        f"{len(starts)} start states in wall contact from {args.episodes} scripted episodes; from each, "
        f"{args.horizon} RL steps ({args.horizon * 60} ms) of the same actions. The reference tip moves "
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
        "Whole episodes: each scripted episode run from reset (150 RL steps, ~100 of insertion) with the candidate;"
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
