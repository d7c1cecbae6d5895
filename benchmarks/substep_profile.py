"""Where a MuJoCo substep's time goes in contact, per pipeline stage: v0 against v1.

Issue 12 asks for the v1 env at >= 0.8 of v0's RL-step rate *in contact*. An RL step of either version
is 12 substeps and >= 90 % of it is MuJoCo (``env_throughput.py``), so the ratio of rates is about the
inverse ratio of substep costs. This benchmark measures those costs stage by stage with MuJoCo's own
timers (``mjData.timer``), from the same contact states for every variant, interleaved over repeats:

- ``as built``: the env's model: robot-patch contacts through explicit geom pairs
  (``SimConfig.wall_pairs``), and on Stomach-v1 a frictionless oesophageal overtube;
- ``broadphase for the wall``: the same physics with the patches in MuJoCo's broadphase instead of
  explicit pairs (``wall_pairs=False``; the simulation is bit for bit the same, ``tests/test_wall_pairs.py``);
- ``overtube with friction`` (Stomach-v1): the guide's rods with condim 3 (mixed to the link's friction
  0.1), as v1 had it before; the shaft lies in the guide over most of its length, so most contacts are
  there;
- ``contacts off``: ``mjDSBL_CONTACT``, the floor of everything that is not contact (kinematics, inertia,
  tendons, passive forces, joint limits, integration); a bound, not a model.

A second table times whole RL steps with random actions (resets included) with and without the pairs,
for every registered env, interleaved over the repeats.

The contact states come from ``env_throughput.py``'s ``contact`` scenario (drive into the wall, then
jiggle against it), taken from the as-built env; every variant steps on from the same states.

Run: ``python benchmarks/substep_profile.py`` (a few minutes) on an idle machine.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import platform
import statistics
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

from jedp.anatomies.registry import anatomy_of_env

sys.path.insert(0, str(Path(__file__).resolve().parent))
# (env_throughput imports jedp, which registers the envs.)
from env_throughput import ACTION_LIMIT, CONTACT_CABLE, drive_into_wall, jiggle_action, run_random

RESULTS = Path(__file__).resolve().parent / "results" / "substep_profile.md"
ENVS = ("JEDP/Stomach-v0", "JEDP/Stomach-v1")
#: Envs of the explicit-pairs A/B (every anatomy with wall patches).
AB_ENVS = ("JEDP/Stomach-v0", "JEDP/Vessel-v0", "JEDP/Stomach-v1", "JEDP/Vessel-v1")
#: Name prefix of the stomach's entry guide rods (``StomachV1.build``).
GUIDE = "esophagus_"
#: The whole integration state, controls and applied forces included (the wall's motion is a generalized
#: force set every substep; without it the wall would spring back and the robot relax).
FULL = mujoco.mjtState.mjSTATE_INTEGRATION
#: (label, timer) rows of the table; the rest of a step is reported as "other".
STAGES = (
    ("kinematics", mujoco.mjtTimer.mjTIMER_POS_KINEMATICS),
    ("inertia", mujoco.mjtTimer.mjTIMER_POS_INERTIA),
    ("broadphase", mujoco.mjtTimer.mjTIMER_COL_BROAD),
    ("narrowphase", mujoco.mjtTimer.mjTIMER_COL_NARROW),
    ("make constraints", mujoco.mjtTimer.mjTIMER_POS_MAKE),
    ("project constraints", mujoco.mjtTimer.mjTIMER_POS_PROJECT),
    ("velocity", mujoco.mjtTimer.mjTIMER_VELOCITY),
    ("constraint solver", mujoco.mjtTimer.mjTIMER_CONSTRAINT),
)


def contact_states(env_id: str, n_states: int, seed: int) -> tuple[gym.Env, list[np.ndarray]]:
    """Drive into the wall, then jiggle against it; the full physics state every few RL steps."""
    env = gym.make(env_id)
    u = env.unwrapped
    pose = drive_into_wall(env, env_id, CONTACT_CABLE[env_id], seed)
    rng = np.random.default_rng(seed)
    m, d = u.physics.model, u.physics.data
    states = []
    for i in range(5 * n_states):
        u.step(jiggle_action(env, pose, rng.uniform(-0.05, 0.05, 5)))
        if i % 5 == 4:
            s = np.empty(mujoco.mj_stateSize(m, FULL))
            mujoco.mj_getState(m, d, s, FULL)
            states.append(s)
    return env, states


def variants(env_id: str, model: mujoco.MjModel) -> dict[str, mujoco.MjModel]:
    """The env's model and the variants of the module docstring (each with the same state layout)."""
    out = {"as built": model}
    sim = anatomy_of_env(env_id).sim_config()
    if sim.wall_pairs:
        broad = gym.make(env_id, sim=dataclasses.replace(sim, wall_pairs=False))
        out["broadphase for the wall"] = broad.unwrapped.physics.model
        broad.close()
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(model.ngeom)]
    guide = np.array([n.startswith(GUIDE) for n in names])
    if guide.any() and (model.geom_condim[guide] == 1).all():
        rough = copy.copy(model)
        rough.geom_condim[guide] = 3
        rough.geom_priority[guide] = 0
        out["overtube with friction"] = rough
    off = copy.copy(model)
    off.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    out["contacts off"] = off
    return out


def time_variant(model: mujoco.MjModel, states: list[np.ndarray], steps_per_state: int) -> dict[str, float]:
    """Mean µs per mj_step, per stage, from every state; plus mean contacts and constraint rows."""
    d = mujoco.MjData(model)
    totals = {label: 0.0 for label, _ in STAGES}
    step_s, ncon, nefc, n = 0.0, 0, 0, 0
    for s in states:
        mujoco.mj_setState(model, d, s, FULL)
        mujoco.mj_forward(model, d)
        for t in range(len(d.timer)):
            d.timer[t].duration, d.timer[t].number = 0.0, 0
        t0 = time.perf_counter()
        for _ in range(steps_per_state):
            mujoco.mj_step(model, d)
        step_s += time.perf_counter() - t0
        for label, timer in STAGES:
            totals[label] += d.timer[int(timer)].duration
        ncon += d.ncon
        nefc += d.nefc
        n += steps_per_state
    out = {label: totals[label] / n * 1e6 for label in totals}
    out["step"] = step_s / n * 1e6
    out["other"] = out["step"] - sum(out[label] for label, _ in STAGES)
    out["ncon"] = ncon / len(states)
    out["nefc"] = nefc / len(states)
    return out


def random_steps_ab(env_id: str, steps: int, repeats: int, seed: int) -> dict[bool, list[float]]:
    """RL steps/s with random actions, explicit wall pairs on and off, interleaved: {wall_pairs: rates}."""
    sim = anatomy_of_env(env_id).sim_config()
    envs = {wp: gym.make(env_id, sim=dataclasses.replace(sim, wall_pairs=wp)) for wp in (True, False)}
    actions = np.random.default_rng(seed).uniform(-ACTION_LIMIT, ACTION_LIMIT, (steps, 5)).astype(np.float32)
    rates: dict[bool, list[float]] = {True: [], False: []}
    for rep in range(repeats):
        for wp, env in envs.items():
            wall_s, *_ = run_random(env, actions, seed + rep)
            rates[wp].append(steps / wall_s)
    for env in envs.values():
        env.close()
    return rates


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--states", type=int, default=10, help="contact states per env")
    p.add_argument("--steps", type=int, default=100, help="mj_step calls from each state")
    p.add_argument("--repeats", type=int, default=3, help="interleaved repeats (the table gives medians)")
    p.add_argument("--ab-steps", type=int, default=200, help="RL steps per env and repeat of the pairs A/B")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    t_start = time.perf_counter()
    load = Path("/proc/loadavg").read_text().split()[:3] if Path("/proc/loadavg").exists() else ["?"] * 3

    setups = {}
    for env_id in ENVS:
        env, states = contact_states(env_id, args.states, args.seed)
        m = env.unwrapped.physics.model
        models = variants(env_id, m)
        setups[env_id] = (env, states, models, (m.nbody, m.nv))
    runs: dict[tuple[str, str], list[dict[str, float]]] = {}
    for _ in range(args.repeats):
        for env_id, (_, states, models, _) in setups.items():
            for name, model in models.items():
                runs.setdefault((env_id, name), []).append(time_variant(model, states, args.steps))
    med = {k: {f: statistics.median(r[f] for r in v) for f in v[0]} for k, v in runs.items()}

    v0 = med[("JEDP/Stomach-v0", "as built")]["step"]
    cols = [label for label, _ in STAGES] + ["other"]
    lines = [
        "# MuJoCo substep profile in contact: Stomach-v0 against Stomach-v1",
        "",
        f"Machine: {platform.platform()}, {platform.processor() or platform.machine()}, Python "
        f"{platform.python_version()}, MuJoCo {mujoco.__version__}; {datetime.now(UTC):%Y-%m-%d %H:%M} UTC; "
        f"load average at start {' '.join(load)}. {args.states} contact states per env x {args.steps} "
        f"`mj_step` each, {args.repeats} interleaved repeats (medians); {time.perf_counter() - t_start:.0f} s.",
        f"Command: `python benchmarks/substep_profile.py --states {args.states} --steps {args.steps} "
        f"--repeats {args.repeats} --ab-steps {args.ab_steps}`",
        "",
        "| env | variant | bodies | dofs | contacts (end of run) | constraint rows (end of run) | "
        + " | ".join(cols)
        + " | step [µs] | v0 step / this step |",
        "|---|---|---:|---:|---:|---:|" + "---:|" * len(cols) + "---:|---:|",
    ]
    for (env_id, name), r in med.items():
        nbody, nv = setups[env_id][3]
        stages = " | ".join(f"{r[c]:.0f}" for c in cols)
        lines.append(
            f"| {env_id} | {name} | {nbody} | {nv} | {r['ncon']:.1f} | {r['nefc']:.0f} | {stages} | "
            f"{r['step']:.0f} | **{v0 / r['step']:.2f}** |"
        )
    v1 = {name: r["step"] for (env_id, name), r in med.items() if env_id == "JEDP/Stomach-v1"}
    lines += [
        "",
        "Stage columns are µs per `mj_step` from MuJoCo's timers; contacts and constraint rows are counted after",
        "the last step from each state (mean over states); `other` is the rest of the step (tendons,",
        "passive forces, actuation, sensors, the solver's set-up, integration). The last column approximates",
        "the v1 / v0 ratio of RL-step rates in contact that each variant would allow (both versions run 12",
        "substeps per RL step and spend >= 90 % of it in MuJoCo). Issue 12's goal is 0.8.",
        "",
        f"Stomach-v1 as built allows {v0 / v1['as built']:.2f}"
        + "".join(
            f"; {label} {v0 / v1[name]:.2f}"
            for name, label in (
                ("broadphase for the wall", "with the wall in the broadphase it would be"),
                ("overtube with friction", "with the overtube's friction"),
                ("contacts off", "and with no contacts at all"),
            )
            if name in v1
        )
        + ".",
    ]
    lines += [
        "",
        "## Explicit wall pairs: RL steps with random actions",
        "",
        f"{args.ab_steps} RL steps per env and repeat, resets included, pairs on and off alternating. The two "
        "simulations are identical bit for bit (`tests/test_wall_pairs.py`).",
        "",
        "| env | pairs [RL steps/s] | broadphase [RL steps/s] | pairs / broadphase (median of the repeats) |",
        "|---|---:|---:|---:|",
    ]
    for env_id in AB_ENVS:
        rates = random_steps_ab(env_id, args.ab_steps, args.repeats, args.seed)
        ratio = statistics.median(a / b for a, b in zip(rates[True], rates[False], strict=True))
        lines.append(
            f"| {env_id} | {statistics.median(rates[True]):.0f} | {statistics.median(rates[False]):.0f} | "
            f"**{ratio:.2f}** |"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    for env, *_ in setups.values():
        env.close()


if __name__ == "__main__":
    main()
