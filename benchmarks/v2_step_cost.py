"""What a simulated second costs with Stomach-v2's time stepping against Stomach-v1's, on the same contact states.

The v2 issue asks that v2 make a simulated second cheaper: Stomach-v2's simulated seconds per core-second in
contact >= 1.5x Stomach-v1's, by choices of time stepping (time step, solver, tolerances, pairs, MuJoCo
options). Stomach-v1 and Stomach-v2 are one model (the same stomach, wall patches and robot; only
``SimConfig`` differs), so the choices can be timed on identical states: from each saved contact state,
250 ms of simulated time (one v2 decision) is stepped with v1's settings (50 steps of 5 ms, PGS, sparse
Jacobian, explicit pairs) and with each candidate's, back to back, in alternating order. The ratio of the two
times is the ratio of simulated seconds per core-second on that state; host drift (+-30 % on this VM between
runs) cancels within a pair.

States (every one in contact, with the wall's patches or the entry guide; saved with ``mjSTATE_INTEGRATION``):

- ``press, v1``: ``env_throughput.py``'s Stomach-v1 ``contact`` case (pull a cable, touch the wall at the
  cardia, jiggle against it);
- ``press, v2``: the same from Stomach-v2's stored starts (the tip pressed into the body's wall, more links on
  the wall);
- ``random``: uniform random actions from Stomach-v2's starts (the learners' early states);
- ``jacobian``: the ``jacobian`` controller's episodes on Stomach-v2's training targets (the study's states).

The controls and the wall's applied forces are held over the 250 ms (the cost, not the motion, is measured).

Run: ``python benchmarks/v2_step_cost.py --states 24 --repeats 5 --out benchmarks/results/v2_step_cost.md``
(about 1 min).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import fields, replace
from datetime import UTC, datetime
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from env_throughput import ACTION_LIMIT, CONTACT_CABLE, drive_into_wall, jiggle_action, machine_description
from jedp.anatomies.registry import anatomy_of_env
from jedp.controllers import make_controller

FULL = mujoco.mjtState.mjSTATE_INTEGRATION
SPAN_S = 0.25
V1, V2 = "JEDP/Stomach-v1", "JEDP/Stomach-v2"


def candidates() -> dict[str, object]:
    """Label -> SimConfig: v1's setting, each of v2's choices added in turn, and v2's registered setting."""
    v1 = anatomy_of_env(V1).sim_config()
    v2 = anatomy_of_env(V2).sim_config()
    step = replace(v1, timestep_s=v2.timestep_s)
    return {
        "v1: pgs, 5 ms, sparse, pairs": v1,
        "6.25 ms": step,
        "6.25 ms, dense": replace(step, jacobian="dense"),
        "6.25 ms, dense, broadphase": replace(step, jacobian="dense", wall_pairs=False),
        "v2: newton, 6.25 ms, dense, broadphase": v2,
    }


def _snapshot(env: gym.Env) -> np.ndarray:
    phys = env.unwrapped.physics
    s = np.empty(mujoco.mj_stateSize(phys.model, FULL))
    mujoco.mj_getState(phys.model, phys.data, s, FULL)
    return s


def _in_contact(env: gym.Env) -> bool:
    """Any contact: the wall's patches or the entry guide."""
    return bool(env.unwrapped.physics.data.ncon > 0)


def press_states(env_id: str, n: int, seed: int) -> list[np.ndarray]:
    env = gym.make(env_id)
    u = env.unwrapped
    pose = drive_into_wall(env, env_id, CONTACT_CABLE[env_id], seed)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        u.step(jiggle_action(env, pose, rng.uniform(-0.05, 0.05, 5)))
        if _in_contact(env):
            out.append(_snapshot(env))
    env.close()
    return out


def random_states(n: int, seed: int) -> list[np.ndarray]:
    env = gym.make(V2)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        _, _, term, trunc, _ = env.step(rng.uniform(-ACTION_LIMIT, ACTION_LIMIT, 5).astype(np.float32))
        if _in_contact(env):
            out.append(_snapshot(env))
        if term or trunc:
            env.reset()
    env.close()
    return out


def controller_states(n: int, seed: int) -> list[np.ndarray]:
    env = gym.make(V2, target_list="A")
    policy = make_controller("jacobian", env)
    obs, _ = env.reset(seed=seed)
    policy.reset()
    out, t = [], 0
    while len(out) < n:
        obs, _, term, trunc, _ = env.step(policy(obs))
        t += 1
        if t % 3 == 0 and _in_contact(env):
            out.append(_snapshot(env))
        if term or trunc:
            obs, _ = env.reset()
            policy.reset()
    env.close()
    return out


def span_seconds(model: mujoco.MjModel, data: mujoco.MjData, state: np.ndarray) -> tuple[float, int]:
    """Wall seconds of ``SPAN_S`` simulated from ``state`` (controls held); and the contacts at the end."""
    mujoco.mj_setState(model, data, state, FULL)
    mujoco.mj_forward(model, data)
    n = int(round(SPAN_S / model.opt.timestep))
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, nstep=n)
    return time.perf_counter() - t0, int(data.ncon)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--states", type=int, default=12, help="contact states per source")
    p.add_argument("--repeats", type=int, default=3, help="timed pairs per state and candidate")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    t_start = time.time()
    load0 = " ".join(f"{x:.2f}" for x in os.getloadavg())
    sources = {
        "press, v1": press_states(V1, args.states, args.seed),
        "press, v2": press_states(V2, args.states, args.seed),
        "random": random_states(args.states, args.seed),
        "jacobian": controller_states(args.states, args.seed),
    }
    configs = candidates()
    models = {}
    for label, sim in configs.items():
        env = gym.make(V2, sim=replace(sim, control_period_s=SPAN_S))
        models[label] = (env.unwrapped.physics.model, mujoco.MjData(env.unwrapped.physics.model))
        env.close()
    base = next(iter(configs))
    ratios: dict[str, dict[str, list[float]]] = {s: {c: [] for c in configs if c != base} for s in sources}
    us: dict[str, dict[str, list[float]]] = {s: {c: [] for c in configs} for s in sources}
    ncon: dict[str, list[int]] = {s: [] for s in sources}
    for rep in range(args.repeats):
        for source, states in sources.items():
            for k, state in enumerate(states):
                for label in configs:
                    if label == base:
                        continue
                    order = (base, label) if (rep + k) % 2 == 0 else (label, base)
                    wall = {}
                    for lab in order:
                        m, d = models[lab]
                        wall[lab], c = span_seconds(m, d, state)
                        us[source][lab].append(wall[lab] / round(SPAN_S / m.opt.timestep) * 1e6)
                        if lab == base and rep == 0:
                            ncon[source].append(c)
                    ratios[source][label].append(wall[base] / wall[label])
        print(f"repeat {rep + 1}/{args.repeats} done ({time.time() - t_start:.0f} s)", flush=True)
    md = render(args, sources, configs, ratios, us, ncon, load0, time.time() - t_start)
    print(md)
    if args.out:
        args.out.write_text(md)
        print(f"wrote {args.out}")


def _q(xs: list[float]) -> str:
    q1, med, q3 = np.percentile(xs, [25, 50, 75])
    return f"**{med:.2f}** [{q1:.2f}, {q3:.2f}]"


def _changes(base, sim) -> str:
    """The ``SimConfig`` fields in which ``sim`` differs from ``base`` (the span is set apart)."""
    diff = [
        f"{f.name}={getattr(sim, f.name)!r}"
        for f in fields(sim)
        if f.name != "control_period_s" and getattr(sim, f.name) != getattr(base, f.name)
    ]
    return "`" + ", ".join(diff) + "`"


def render(args, sources, configs, ratios, us, ncon, load0, elapsed) -> str:
    machine = machine_description()
    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    labels = list(configs)
    base = labels[0]
    lines = [
        "# A simulated second of Stomach-v2 against Stomach-v1, on the same contact states",
        "",
        f"`python benchmarks/v2_step_cost.py --states {args.states} --repeats {args.repeats}"
        f"{' --out ' + str(args.out) if args.out else ''}` ({args.states} "
        f"states per source, {args.repeats} timed pairs each); {machine['platform']}, {machine['cpu']}, "
        f"{machine['cpu count']}, MuJoCo {mujoco.__version__}; {when}; load average at start {load0}; "
        f"{elapsed / 60:.1f} min.",
        "",
        "Each cell: the ratio of simulated seconds per core-second, candidate over v1's setting, on the same state "
        "(250 ms simulated with each, back to back, alternating order): median [quartiles] over states x "
        "repeats. Above 1 = the candidate makes a simulated second cheaper.",
        "",
        "| states | contacts (v1's setting, end of span) | " + " | ".join(labels[1:]) + " |",
        "|---|---:|" + "---:|" * (len(labels) - 1),
    ]
    for s in sources:
        row = [s, f"{statistics.mean(ncon[s]):.1f}"] + [_q(ratios[s][c]) for c in labels[1:]]
        lines.append("| " + " | ".join(row) + " |")
    pooled = {c: [x for s in sources for x in ratios[s][c]] for c in labels[1:]}
    lines.append("| all | | " + " | ".join(_q(pooled[c]) for c in labels[1:]) + " |")
    lines += [
        "",
        "MuJoCo µs per step (median), for scale:",
        "",
        "| states | " + " | ".join(labels) + " |",
        "|---|" + "---:|" * len(labels),
    ]
    for s in sources:
        lines.append("| " + s + " | " + " | ".join(f"{statistics.median(us[s][c]):.0f}" for c in labels) + " |")
    lines += [
        "",
        f"v1's setting: `{configs[base]}`; each candidate changes: "
        + "; ".join(f"{c}: {_changes(configs[base], configs[c])}" for c in labels[1:])
        + " (every span 250 ms).",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
