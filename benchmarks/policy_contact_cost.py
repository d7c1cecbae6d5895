"""What a trained policy's steps cost in MuJoCo: contact, constraint rows and the time of each pipeline stage.

A study's stages cost what its policies make the robot do: a policy that keeps the shaft on the wall pays for
every contact at every substep. For each run folder given, this steps the run's own env (its method's
wrappers; ``--env`` for another anatomy) with the run's deterministic policy, one process, and reports

- ms per RL step, the share of steps in contact, and the mean contacts, constraint rows and solver iterations
  at the end of each step;
- from ``--states`` states sampled along that run, ``--substeps`` bare ``mj_step`` calls each, with MuJoCo's
  stage timers (µs per step): as built, with the PGS or the CG solver instead of the env's own (what a solver
  change would save there), and with contacts off, for scale.

Run: ``python benchmarks/policy_contact_cost.py RUN_DIR [RUN_DIR ...]`` (e.g. the quick study's run folders under
``reports/.../runs``). Timings on this VM swing by ±30 %: compare rows measured in one run.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import mujoco

from jedp.evaluate.evaluate import TrainedPolicy, make_eval_env
from jedp.runs import folder
from substep_profile import STAGES  # the same stage columns as the substep profile (benchmarks/ is on the path)


def run_policy(run_dir: Path, env_id: str | None, steps: int, n_states: int, seed: int):
    """Step the run's policy; return its per-step figures, the env, and ``n_states`` saved states along the way."""
    env, _ = make_eval_env(run_dir, env_id)
    policy = TrainedPolicy(run_dir)
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    d = base.physics.data
    flag = base.layout.slice("contact_flag")
    contact = ncon = nefc = niter = episodes = 0
    states, every = [], max(1, steps // n_states)
    t0 = time.perf_counter()
    for i in range(steps):
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        contact += int(obs[flag][0] > 0.5)
        ncon, nefc, niter = ncon + d.ncon, nefc + d.nefc, niter + int(d.solver_niter[0])
        if i % every == every - 1 and len(states) < n_states:
            states.append(base.save_state())
        if terminated or truncated:
            episodes += 1
            obs, _ = env.reset()
            policy.reset()
    wall = time.perf_counter() - t0
    figures = {
        "ms/step": 1e3 * wall / steps,
        "contact %": 100 * contact / steps,
        "contacts": ncon / steps,
        "rows": nefc / steps,
        "iterations": niter / steps,
        "episodes": episodes,
    }
    return figures, env, states


#: variant -> ``model.opt`` fields it sets for the stage timers (the env itself always runs as built).
VARIANTS: dict[str, dict[str, int]] = {
    "as built": {},
    "PGS solver": {"solver": int(mujoco.mjtSolver.mjSOL_PGS)},
    "CG solver": {"solver": int(mujoco.mjtSolver.mjSOL_CG)},
    "contacts off": {"disableflags": int(mujoco.mjtDisableBit.mjDSBL_CONTACT)},
}


def time_substeps(env, states, substeps: int, variant: str) -> dict[str, float]:
    """µs per bare ``mj_step`` (and per stage) from each saved state in ``variant``, MuJoCo's timers."""
    base = env.unwrapped
    m, d = base.physics.model, base.physics.data
    changes = VARIANTS[variant]
    old = {k: getattr(m.opt, k) for k in changes}
    for k, v in changes.items():
        setattr(m.opt, k, (old[k] | v) if k == "disableflags" else v)
    d.timer.duration[:] = 0
    d.timer.number[:] = 0
    try:
        for s in states:
            base.restore_state(s)
            for _ in range(substeps):
                mujoco.mj_step(m, d)
    finally:
        for k, v in old.items():
            setattr(m.opt, k, v)

    def per_step(timer) -> float:
        i = int(timer)
        return 1e6 * d.timer.duration[i] / max(int(d.timer.number[i]), 1)

    out = {name: per_step(t) for name, t in STAGES}
    out["step"] = per_step(mujoco.mjtTimer.mjTIMER_STEP)
    out["other"] = out["step"] - sum(out[name] for name, _ in STAGES)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders (each with model.zip)")
    ap.add_argument("--env", default=None, help="env id to run them in (default: each run's own)")
    ap.add_argument("--steps", type=int, default=600, help="RL steps per run")
    ap.add_argument("--states", type=int, default=10, help="states sampled along each run for the stage timers")
    ap.add_argument("--substeps", type=int, default=50, help="mj_step calls from each sampled state")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results/policy_contact_cost.md")
    args = ap.parse_args(argv)
    t_start = time.time()
    rows, stage_rows = [], []
    for run in args.runs:
        cfg = folder.load_run_config(run)
        figures, env, states = run_policy(run, args.env, args.steps, args.states, args.seed)
        label = f"{cfg.method} ({run.name}) in {args.env or cfg.env_id}"
        rows.append((label, figures))
        for variant in VARIANTS:
            stage_rows.append((label, variant, time_substeps(env, states, args.substeps, variant)))
    lines = [
        "# What trained policies' steps cost in MuJoCo",
        "",
        f"Machine: {platform.platform()}, Python {platform.python_version()}, MuJoCo {mujoco.__version__}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime(t_start))}; {time.time() - t_start:.0f} s. One process.",
        "Command: `python benchmarks/policy_contact_cost.py "
        + " ".join(str(r) for r in args.runs)
        + (f" --env {args.env}" if args.env else "")
        + f" --steps {args.steps} --states {args.states} --substeps {args.substeps}`",
        "",
        f"**{args.steps} RL steps of each run's deterministic policy** (resets included); contacts, constraint rows "
        "and solver iterations at the end of each step (means):",
        "",
        "| run | ms / RL step | RL steps/s | steps in contact [%] | contacts | constraint rows | solver iterations "
        "| episodes |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label, f in rows:
        lines.append(
            f"| {label} | {f['ms/step']:.1f} | {1e3 / f['ms/step']:.0f} | {f['contact %']:.0f} | {f['contacts']:.1f} | "
            f"{f['rows']:.1f} | {f['iterations']:.1f} | {f['episodes']} |"
        )
    names = [name for name, _ in STAGES]
    lines += [
        "",
        f"**MuJoCo stages** (µs per `mj_step`, MuJoCo's timers), {args.substeps} steps from each of {args.states} "
        "states sampled along the run above; `other` is the rest of the step (passive forces, tendons, actuation, "
        "the solver's set-up, integration):",
        "",
        "| run | variant | " + " | ".join(names) + " | other | step [µs] |",
        "|---|---|" + "---:|" * (len(names) + 2),
    ]
    for label, variant, t in stage_rows:
        lines.append(f"| {label} | {variant} | " + " | ".join(f"{t[n]:.0f}" for n in [*names, "other", "step"]) + " |")
    text = "\n".join(lines) + "\n"
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
