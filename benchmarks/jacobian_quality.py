"""How informative is each probing scheme's Jacobian? Measured against what an action really does.

The premise of JEDP-RL is that the probed J tells the policy how an action moves the robot. This benchmark
measures it, at states that matter (those a policy visits), for every probing scheme ``JacobianExploration``
offers, and how well resolved-rate control does on each:

- **Decision-level J** (the reference): the effect of each action DOF over one whole decision, from
  counterfactual copies of the env at the same state: ``(o(step(a + d e_i)) - o(step(a))) / d`` with
  ``d = 0.05`` (the probe size) around the driver's action ``a`` at that state, taken as applied (after the
  action-box and actuator-range clips: around a slack cable commanded below zero every perturbation would
  read zero); ``-d`` where ``+d`` would leave the box or the range.
- **Schemes**: ``physical`` (the paper's sequential probes on the robot), ``snapshot`` (each probe rewound:
  the ``jacobian`` controller's), ``snapshot-drift`` (rewound, with the zero-action reference probe
  subtracted: the drift-free oracle J), ``physical-drift`` (the paper's probes with the reference probe) and
  ``adaptive`` (physical probes only when J mispredicts the last step, Broyden updates between). Every J is
  the unshrunk least-squares one (ridge 0; the paper's ridge only scales J by a constant at dA = d I).
  A physical probing moves the robot: its J is compared with the decision-level and oracle J at the state
  it leaves (where the decision's action acts), with the same ``a``. The rewound schemes leave the state as
  it was. ``adaptive`` keeps history, so it runs in the loop (its probes executed on the robot as the driver
  acts) and is measured at its own states; the other schemes are probed from, then rewound to, the driver's
  states, so they share them.
- **Blocks**: J's columns for the tip position (3), the tip velocity (3) and the contact entries (force 3,
  flag 1), a 5 x k block each. Per block and state: the **cosine** of the scheme's block with the
  decision-level block (flattened), and the **relative distance** ``|J - J_oracle|_F / |J_oracle|_F`` to the
  oracle (``snapshot-drift``) block. A block that is zero in the reference (no contact) has no cosine there;
  the count of states with one is reported.
- **Drivers**: the ``jacobian`` controller and a trained PPO-RL policy, on targetlist B; one state sampled every
  ``--every`` decisions until ``--states`` states.
- **Closed loop**: resolved-rate control ``a = 0.8 pinv(J_tip^T) (target - tip)`` on each scheme's tip J
  (``features="tip"``, ridge 0), over the first ``--closed-loop-steps`` steps of Table I's sequence
  (targetlist B, evaluation seed 1000): its SR.

Run: ``python benchmarks/jacobian_quality.py`` (three envs, 200 states per driver; about 20 min on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import gymnasium as gym
import numpy as np

import jedp  # noqa: F401  (registers the envs)
from jedp.envs.layout import ACTION_LIMIT, OBS_LAYOUT
from jedp.jacobian import JacobianExploration, resolved_rate_action
from jedp.jacobian.estimator import DEFAULT_DELTA
from jedp.runs.machine import machine_info, machine_line

SCHEMES: dict[str, dict] = {
    "physical": {"mode": "physical"},
    "snapshot": {"mode": "snapshot"},
    "snapshot-drift": {"mode": "snapshot", "drift_correction": True},
    "physical-drift": {"mode": "physical", "drift_correction": True},
    "adaptive": {"mode": "physical", "exploration": "adaptive"},
    # The probing issue's realizable candidates (no rewinding; the paper's six probe periods each):
    "loop": {"mode": "physical", "probing": "loop"},
    "multiplexed": {"mode": "physical", "probing": "multiplexed"},
    "physical-large": {"mode": "physical", "delta": 0.2},
    "loop-large": {"mode": "physical", "probing": "loop", "delta": 0.2},
    "multiplexed-large": {"mode": "physical", "probing": "multiplexed", "delta": 0.2},
    "loop-xl": {"mode": "physical", "probing": "loop", "delta": 0.3},
    "multiplexed-xl": {"mode": "physical", "probing": "multiplexed", "delta": 0.3},
}
#: The schemes of a run without ``--schemes`` (the Jacobian-and-learners issue's committed result).
DEFAULT_SCHEMES = ("physical", "snapshot", "snapshot-drift", "physical-drift", "adaptive")
ORACLE = "snapshot-drift"
BLOCKS = {
    "tip position": OBS_LAYOUT.slice("tip"),
    "tip velocity": OBS_LAYOUT.slice("tip_velocity"),
    "contact": slice(OBS_LAYOUT.slice("contact_force").start, OBS_LAYOUT.slice("contact_flag").stop),
}
#: The PPO-RL policies that drive the second state distribution (committed runs).
PPO_RUNS = {
    "JEDP/Stomach-v0": "docs/quick_v0_async/runs/JEDP-Stomach-v0__ppo__0__1797901348",
    "JEDP/Stomach-v1": "docs/study_v1/runs/JEDP-Stomach-v1__ppo__0__1797343744",
    "JEDP/Vessel-v1": "docs/study_v1/runs/JEDP-Vessel-v1__ppo__0__1797348127",
}
TINY = 1e-9


# ---------------------------------------------------------------- Jacobians at one state
@contextmanager
def sensor_off(base):
    """The references (decision-level and oracle J) read the true tip: the tip sensor's noise off meanwhile
    (at 0 the env draws no noise, so the noise stream the schemes see is not advanced)."""
    noise = base.tip_noise_mm
    base.tip_noise_mm = 0.0
    try:
        yield
    finally:
        base.tip_noise_mm = noise


def least_squares_j(prober: JacobianExploration, d_obs: np.ndarray) -> np.ndarray:
    """The unshrunk J of a probing (actions x features): ``dA^T J = dO``."""
    return np.linalg.solve(prober.d_actions.T, d_obs)


def probe_j(prober: JacobianExploration) -> np.ndarray | None:
    """J from ``prober``'s probes at the current state (the state then is where they leave it); None if unstable."""
    obs = prober.env.unwrapped.observation()
    d_obs, _, ok = prober.probe_observation_changes(obs)
    return least_squares_j(prober, d_obs) if ok else None


def applied_action(base, action: np.ndarray) -> np.ndarray:
    """The part of ``action`` the clips let through (action box, then the actuator range), in action units."""
    low, high = base.actuation_limits_mm
    cmd, gains = base.physics.actuation_mm, base.action_gains_mm
    a = np.clip(np.asarray(action, np.float64), -ACTION_LIMIT, ACTION_LIMIT)
    return (np.clip(cmd + a * gains, low, high) - cmd) / gains


def decision_j(base, action: np.ndarray, delta: float = DEFAULT_DELTA) -> np.ndarray | None:
    """The decision-level J at the current state around ``action`` (the state is left as it was); None if a
    step went unstable.

    Around the applied action (``applied_action``): a slack cable commanded below zero would otherwise give a
    column of zeros that no probing could match. Each DOF is perturbed by ``+delta``, or by ``-delta`` where
    ``+delta`` would leave the action box or the actuator range, so every perturbation is applied in full.
    """
    snap = base.save_state()
    try:
        high = base.actuation_limits_mm[1]
        cmd, gains = base.physics.actuation_mm.copy(), base.action_gains_mm
        a0 = applied_action(base, action)
        o0, _, _, _, info = base.step(a0)
        if info.get("sim_unstable"):
            return None
        o0 = o0.astype(np.float64)
        rows = []
        for i in range(len(a0)):
            base.restore_state(snap)
            up = a0[i] + delta
            d = delta if up <= ACTION_LIMIT and cmd[i] + up * gains[i] <= high[i] else -delta
            a = a0.copy()
            a[i] += d
            o, _, _, _, info = base.step(a)
            if info.get("sim_unstable"):
                return None
            rows.append((o.astype(np.float64) - o0) / d)
        return np.array(rows)
    finally:
        base.restore_state(snap)


def block_scores(j: np.ndarray | None, ref: np.ndarray | None, oracle: np.ndarray | None) -> dict[str, list]:
    """Per block: [cosine with the decision-level J, relative distance to the oracle J] (NaN where undefined)."""
    out = {}
    for name, sl in BLOCKS.items():
        cos = dist = float("nan")
        if j is not None and ref is not None:
            a, b = j[:, sl].ravel(), ref[:, sl].ravel()
            na, nb = np.linalg.norm(a), np.linalg.norm(b)
            if nb > TINY and na > TINY:
                cos = float(a @ b / (na * nb))
        if j is not None and oracle is not None:
            o = oracle[:, sl].ravel()
            if np.linalg.norm(o) > TINY:
                dist = float(np.linalg.norm(j[:, sl].ravel() - o) / np.linalg.norm(o))
        out[name] = [cos, dist]
    return out


def measure_state(
    env: gym.Env, probers: dict[str, JacobianExploration], action: np.ndarray, schemes: list[str]
) -> dict[str, dict]:
    """The block scores of every scheme of ``schemes`` but ``adaptive`` at the current state (which is restored
    afterwards); ``probers`` holds them and the oracle's."""
    base = env.unwrapped
    snap = base.save_state()
    with sensor_off(base):
        oracle_here = probe_j(probers[ORACLE])
        base.restore_state(snap)
        ref_here = decision_j(base, action)
    out = {}
    for name, prober in probers.items():
        if name == ORACLE and ORACLE not in schemes:
            continue
        base.restore_state(snap)
        j = probe_j(prober)
        if prober.mode == "physical":  # the state the probes left: where the decision's action acts
            after = base.save_state()
            with sensor_off(base):
                oracle = probe_j(probers[ORACLE])
                base.restore_state(after)
                ref = decision_j(base, action)
        else:
            oracle, ref = oracle_here, ref_here
        out[name] = block_scores(j, ref, oracle)
    base.restore_state(snap)
    return out


# ---------------------------------------------------------------- drivers
class Driver:
    """Acts on the plain 15-D observation of ``env``: the ``jacobian`` controller or a trained policy."""

    def __init__(self, kind: str, env: gym.Env, env_id: str) -> None:
        self.kind = kind
        if kind == "jacobian":
            from jedp.controllers import make_controller

            self.policy = make_controller("jacobian", env)
            self.label = "the `jacobian` controller"
        else:
            from jedp.evaluate.evaluate import TrainedPolicy

            run = PPO_RUNS[env_id]
            self.policy = TrainedPolicy(run)
            self.label = f"PPO-RL (`{run}`)"

    def reset(self) -> None:
        self.policy.reset()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.policy(obs[: OBS_LAYOUT.dim]), np.float64)


def drive(env: gym.Env, driver: Driver, n_states: int, every: int, seed: int, sample) -> None:
    """Run ``driver`` in ``env`` over targetlist B episodes (targets cycled from 0, reset seed ``seed``) and call
    ``sample(action, info)`` before every ``every``-th decision's step, until it has been called ``n_states``
    times."""
    obs, info = env.reset(seed=seed, options={"target_index": 0})
    driver.reset()
    k = decisions = taken = 0
    while taken < n_states:
        action = driver(obs)
        if decisions % every == 0:
            sample(action, info)
            taken += 1
        obs, _, term, trunc, info = env.step(action)
        decisions += 1
        if term or trunc:
            k += 1
            obs, info = env.reset(options={"target_index": k % 10})
            driver.reset()


def sample_states(
    env_id: str, driver_kind: str, n_states: int, every: int, seed: int, schemes: list[str], noise: float = 0.0
) -> dict:
    """Drive episodes, measure the shared-state schemes every ``every`` decisions, until ``n_states``."""
    env = gym.make(env_id, target_list="B", tip_noise_mm=noise)
    driver = Driver(driver_kind, env, env_id)
    names = [n for n in schemes if n != "adaptive"]
    probers = {name: JacobianExploration(env, ridge=0.0, **SCHEMES[name]) for name in dict.fromkeys([*names, ORACLE])}
    scores: dict[str, list] = {name: [] for name in names}
    contact: list[bool] = []

    def sample(action: np.ndarray, info: dict) -> None:
        for name, s in measure_state(env, probers, action, names).items():
            scores[name].append(s)
        contact.append(bool(env.unwrapped.physics.in_contact))

    drive(env, driver, n_states, every, seed, sample)
    env.close()
    return {"label": driver.label, "scores": scores, "in_contact": contact}


def sample_adaptive(env_id: str, driver_kind: str, n_states: int, every: int, seed: int, noise: float = 0.0) -> dict:
    """The adaptive scheme in the loop: the driver acts, the wrapper probes or updates J; its J is scored at
    its own states against the decision-level and oracle J there."""
    env = gym.make(env_id, target_list="B", tip_noise_mm=noise)
    wrapped = JacobianExploration(env, ridge=0.0, **SCHEMES["adaptive"])
    driver = Driver(driver_kind, env, env_id)
    oracle_prober = JacobianExploration(env, ridge=0.0, **SCHEMES[ORACLE])
    base = env.unwrapped
    scores, probed = [], []

    def sample(action: np.ndarray, info: dict) -> None:
        snap = base.save_state()
        with sensor_off(base):
            oracle = probe_j(oracle_prober)
            base.restore_state(snap)
            ref = decision_j(base, action)
        base.restore_state(snap)
        # The unshrunk J the wrapper holds: probed at this decision, or Broyden-updated since the last probing.
        scores.append(block_scores(wrapped._j_ls, ref, oracle))
        probed.append(bool(info.get("probed", True)))

    drive(wrapped, driver, n_states, every, seed, sample)
    env.close()
    return {"scores": scores, "probed_share": float(np.mean(probed))}


# ---------------------------------------------------------------- closed loop
def closed_loop_sr(env_id: str, scheme: str, steps: int, seed: int, noise: float = 0.0) -> dict:
    """Resolved-rate control on ``scheme``'s tip J over the first ``steps`` of Table I's sequence (the tip
    sensor's noise on what it observes: its J and its tip - target)."""
    from jedp.evaluate.metrics import summarize
    from jedp.evaluate.rollout import run_sequence

    env = JacobianExploration(
        gym.make(env_id, target_list="B", tip_noise_mm=noise), ridge=0.0, features="tip", **SCHEMES[scheme]
    )
    tip = OBS_LAYOUT.slice("tip")

    def policy(aug: np.ndarray) -> np.ndarray:
        jac = aug[OBS_LAYOUT.dim :].reshape(5, 3).astype(np.float64)
        err = -aug[tip].astype(np.float64)  # the observation's tip entries are tip - target
        return resolved_rate_action(jac, err)

    res = run_sequence(env, policy, total_steps=steps, seed=seed)
    env.close()
    m = summarize(res.episodes)
    return {"SR": m["SR"], "episodes": len(res.episodes), "NS": m.get("NS")}


# ---------------------------------------------------------------- report
def quartiles(values: list[float]) -> tuple[float, float, float, int]:
    v = np.array([x for x in values if np.isfinite(x)])
    if len(v) == 0:
        return float("nan"), float("nan"), float("nan"), 0
    q1, q2, q3 = np.percentile(v, [25, 50, 75])
    return float(q2), float(q1), float(q3), len(v)


def fmt(q: tuple[float, float, float, int]) -> str:
    med, lo, hi, n = q
    return "-" if n == 0 else f"{med:.2f} [{lo:.2f}, {hi:.2f}]"


def scheme_scores(cell: dict, scheme: str) -> list[dict]:
    return cell["adaptive"]["scores"] if scheme == "adaptive" else cell["states"]["scores"][scheme]


def report(results: dict, args, wall_s: float) -> str:
    lines = [
        "# Jacobian quality: each probing scheme's J against what an action does",
        "",
        f"Machine: {machine_line(machine_info())}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"wall time {wall_s / 60:.1f} min.",
        f"Command: `python {' '.join(sys.argv)}`",
        "",
        f"Tip-sensor noise: {args.tip_noise_mm:g} mm SD per axis on every tip position the schemes observe (their "
        "probes and the closed loop's tip - target); the references (decision-level and oracle J) read the true tip.",
        "",
        f"{args.states} states per env and driver, one every {args.every} decisions of targetlist B episodes "
        f"(reset seed {args.seed}). Cosine: of each scheme's J block with the decision-level J (the effect of "
        "each action over one whole decision, from counterfactual env copies), median [quartiles] over the states "
        "where the reference block is non-zero (n). Distance: |J - J_oracle| / |J_oracle| to the drift-corrected "
        "snapshot J (`snapshot-drift`, the oracle). The rewound schemes and the physical ones are probed from the "
        "driver's states (physical ones scored where their probes leave the robot); `adaptive` runs in the loop "
        "at its own states. Closed loop: resolved-rate control (gain 0.8) on the scheme's tip J, "
        f"over the first {args.closed_loop_steps} steps of Table I's sequence (targetlist B, seed "
        f"{args.eval_seed}); SR % (episodes). `benchmarks/jacobian_quality.py` says how each number is made.",
        "",
    ]
    for env_id, per_env in results.items():
        lines += [f"## {env_id}", ""]
        loop = per_env["closed_loop"]
        lines += [
            "Closed-loop resolved-rate SR: "
            + ", ".join(f"`{s}` {v['SR']:.1f} % ({v['episodes']})" for s, v in loop.items())
            + ".",
            "",
        ]
        for cell in per_env["drivers"].values():
            share = np.mean(cell["states"]["in_contact"])
            adaptive = (
                f"; `adaptive` probed at {cell['adaptive']['probed_share']:.0%} of its sampled decisions"
                if "adaptive" in cell
                else ""
            )
            lines += [
                f"**States of {cell['states']['label']}** ({len(cell['states']['in_contact'])} states, in contact "
                f"in {share:.0%}{adaptive}):",
                "",
                "| scheme | "
                + " | ".join(f"cosine: {b}" for b in BLOCKS)
                + " | "
                + " | ".join(f"distance: {b}" for b in BLOCKS)
                + " | n (tip / vel / contact) |",
                "|---|" + "---:|" * (2 * len(BLOCKS) + 1),
            ]
            for scheme in loop:
                rows = scheme_scores(cell, scheme)
                cos = [quartiles([r[b][0] for r in rows]) for b in BLOCKS]
                dist = [quartiles([r[b][1] for r in rows]) for b in BLOCKS]
                lines.append(
                    f"| `{scheme}` | "
                    + " | ".join(fmt(q) for q in cos)
                    + " | "
                    + " | ".join(fmt(q) for q in dist)
                    + " | "
                    + " / ".join(str(q[3]) for q in cos)
                    + " |"
                )
            lines.append("")
    lines += [f"![tip-position cosine]({Path(args.out).with_suffix('.png').name})", ""]
    return "\n".join(lines)


def figure(results: dict, path: Path) -> None:
    """Box plots of the tip-block cosine per scheme: a row per driver, a column per env."""
    from jedp.report.study_figures import plt

    envs = list(results)
    drivers = list(next(iter(results.values()))["drivers"])
    fig, axes = plt.subplots(
        len(drivers), len(envs), figsize=(3.8 * len(envs), 3.3 * len(drivers)), sharey=True, squeeze=False
    )
    schemes = list(next(iter(results.values()))["closed_loop"])
    for row, driver in enumerate(drivers):
        for col, env_id in enumerate(envs):
            ax = axes[row][col]
            cell = results[env_id]["drivers"][driver]
            data = []
            for scheme in schemes:
                v = [r["tip position"][0] for r in scheme_scores(cell, scheme)]
                data.append([x for x in v if x is not None and np.isfinite(x)] or [np.nan])
            ax.boxplot(data, showfliers=False)
            ticks = schemes if row == len(drivers) - 1 else [""] * len(schemes)
            ax.set_xticks(range(1, len(schemes) + 1), ticks)
            if row == len(drivers) - 1:
                ax.tick_params(axis="x", labelrotation=40)
            ax.set_title(f"{env_id.split('/')[1]}, states of {'PPO-RL' if driver == 'ppo' else driver}", fontsize=9)
            ax.axhline(0.8, color="grey", lw=0.8, ls="--")
            ax.grid(alpha=0.3)
        axes[row][0].set_ylabel("tip-block cosine with\nthe decision-level J")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _rounded(x):
    """JSON-ready per-state scores: 4 decimals, NaN (undefined) as null."""
    if isinstance(x, float):
        return None if x != x else round(x, 4)
    if isinstance(x, list):
        return [_rounded(v) for v in x]
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    return x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", nargs="+", default=list(PPO_RUNS))
    ap.add_argument("--drivers", nargs="+", default=["jacobian", "ppo"], choices=["jacobian", "ppo"])
    ap.add_argument("--states", type=int, default=200)
    ap.add_argument("--every", type=int, default=3, help="sample one state every this many decisions")
    ap.add_argument("--seed", type=int, default=0, help="reset seed of the driven episodes")
    ap.add_argument("--closed-loop-steps", type=int, default=2000)
    ap.add_argument("--eval-seed", type=int, default=1000)
    ap.add_argument("--schemes", nargs="+", default=list(DEFAULT_SCHEMES), choices=list(SCHEMES))
    ap.add_argument(
        "--tip-noise-mm", type=float, default=0.0, help="the tip sensor's noise (SD per axis) the schemes observe"
    )
    ap.add_argument("--out", default="benchmarks/results/jacobian_quality.md")
    ap.add_argument("--replot", action="store_true", help="redraw the figure from the committed JSON; measure nothing")
    args = ap.parse_args()
    if args.replot:
        out = Path(args.out)
        figure(json.loads(out.with_suffix(".json").read_text())["results"], out.with_suffix(".png"))
        return
    t0 = time.time()
    noise = args.tip_noise_mm
    results: dict = {}
    for env_id in args.envs:
        per: dict = {"drivers": {}, "closed_loop": {}}
        for driver in args.drivers:
            cell = {"states": sample_states(env_id, driver, args.states, args.every, args.seed, args.schemes, noise)}
            if "adaptive" in args.schemes:
                cell["adaptive"] = sample_adaptive(env_id, driver, args.states, args.every, args.seed, noise)
            per["drivers"][driver] = cell
            print(f"{env_id}, {driver}: {args.states} states ({time.time() - t0:.0f} s)", flush=True)
        for scheme in args.schemes:
            per["closed_loop"][scheme] = closed_loop_sr(env_id, scheme, args.closed_loop_steps, args.eval_seed, noise)
            print(f"{env_id}, closed loop on {scheme}: {per['closed_loop'][scheme]}", flush=True)
        results[env_id] = per
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure(results, out.with_suffix(".png"))
    text = report(results, args, time.time() - t0)
    out.write_text(text)
    record = {"machine": machine_info(), "tip_noise_mm": noise, "results": _rounded(results)}
    out.with_suffix(".json").write_text(json.dumps(record, separators=(",", ":")))
    print(text)


if __name__ == "__main__":
    main()
