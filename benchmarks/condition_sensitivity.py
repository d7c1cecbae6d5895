"""Does each Table II condition change what the robot does? Measured by physics, per condition vs nominal.

The acceptance measures of the v1 anatomy issue, for one env (default ``JEDP/Stomach-v1``), over episodes
with the same seeds and wave phases in every condition (targetlist_B, each target with ``--seeds`` seeds):

1. **contact**: the share of RL steps of successful nominal episodes that end with a passive link touching
   the anatomy's wall: its patches (and the vessel's carina), not the rigid entry guide (target >= 50 %);
2. **robot E reaches the tip**: median ||J(10k) - J(25k)||_F / ||J(15k)||_F of the drift-free tip Jacobian
   (probe minus a zero-action reference probe, from the same snapshot, contacts on) at the contact poses
   reached by replaying the same nominal actions at each E (target >= 0.2);
3. **peristalsis and tissue reach the robot**: at fixed actuation (straight insertion to several depths,
   then held for one wave period), the tip's peak-to-peak motion at x2 peristalsis with half tissue E
   against x1 (target: differs by >= 3 mm), and the mean contact force with half tissue E alone against
   nominal (target: differs by >= 20 %);
4. **open loop fails**: replaying each successful nominal action sequence (same seed and phase) misses the
   3 mm radius in >= 30 % of episodes in every changed condition;
5. **headroom and solvability**: the fixed-Jacobian controller's SR stays below 90 % in at least two of the
   three changed conditions, while some non-oracle controller reaches >= 80 % nominal SR (else a trained
   policy has to show it).

No observation noise, horizon cuts or delays are added: every difference comes from the physics.

    python benchmarks/condition_sensitivity.py            # JEDP/Stomach-v1, 2 seeds x 10 targets
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import gymnasium as gym
import numpy as np

import jedp
from jedp.anatomies.registry import anatomy_of_env
from jedp.controllers import make_controller
from jedp.envs.layout import ACTION_LIMIT
from jedp.runs.machine import machine_info, machine_line
from jedp.sim.anatomy import wall_geom_ids
from jedp.study.conditions import TABLE2

RESULTS = Path(__file__).parent / "results"
CONTROLLERS = ("fixed-jacobian", "jacobian-physical", "jacobian")
#: Controllers that use no rewound probes (what a real robot could run).
NON_ORACLE = ("fixed-jacobian", "jacobian-physical")
DEPTHS_MM = (110.0, 150.0, 190.0)


#: Envs the acceptance thresholds are set for (issue 10: Stomach-v1; the v2 issue: Stomach-v2; the vessels' measures
#: are reported).
THRESHOLD_ENVS = ("JEDP/Stomach-v1", "JEDP/Stomach-v2")


def wall_geoms(base) -> set[int]:
    """The anatomy's own wall (``jedp.sim.anatomy.wall_geom_ids``): patches and the vessel's carina, not the guide."""
    return wall_geom_ids(base.physics)


def passive_contact(base, wall: set[int] | None = None) -> tuple[bool, bool]:
    """Whether a link of the passive shaft (not the bending section) touches (the anatomy's wall, anything)."""
    phys = base.physics
    m, d = phys.model, phys.data
    wall = wall_geoms(base) if wall is None else wall
    n_passive = base.robot_cfg.n_links - base.robot_cfg.n_bending_links
    passive = set(phys.link_bodies[:n_passive].tolist())
    robot = set(phys.link_bodies.tolist())
    on_wall = on_any = False
    for c in d.contact[: d.ncon]:
        for ga, gb in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            if m.geom_bodyid[ga] in passive and m.geom_bodyid[gb] not in robot:
                on_any = True
                on_wall |= gb in wall
    return on_wall, on_any


def tip_jacobian(base, delta: float = 0.05) -> np.ndarray:
    """Drift-free tip Jacobian (5 x 3, mm per unit action): each probe minus a zero-action probe."""
    snap = base.save_state()
    ref, _ = base.probe(np.zeros(5), contacts=True)
    ref = base.physics.tip_pos_mm.copy()
    base.restore_state(snap)
    jac = np.zeros((5, 3))
    for i in range(5):
        a = np.zeros(5)
        a[i] = delta
        base.probe(a, contacts=True)
        jac[i] = (base.physics.tip_pos_mm - ref) / delta
        base.restore_state(snap)
    return jac


def run_controller(env_id: str, kwargs: dict, controller: str, episodes: list[tuple[int, int]]) -> dict:
    """Episodes of a registered controller, or of a trained run when ``controller`` is a run folder."""
    if Path(controller).is_dir():
        from jedp.evaluate.evaluate import TrainedPolicy, make_eval_env

        env, _ = make_eval_env(controller, env_id, target_list="B", **kwargs)
        policy = TrainedPolicy(controller)
    else:
        env = gym.make(env_id, target_list="B", **kwargs)
        policy = make_controller(controller, env)
    base = env.unwrapped
    wall = wall_geoms(base)
    out = []
    for seed, target in episodes:
        obs, info = env.reset(seed=seed, options={"target_index": target})
        getattr(policy, "reset", lambda: None)()
        actions, contact_steps, any_steps, steps = [], 0, 0, 0
        while True:
            a = policy(obs)
            actions.append(np.asarray(a, np.float32))
            obs, _, term, trunc, info = env.step(a)
            steps += 1
            on_wall, on_any = passive_contact(base, wall)
            contact_steps += on_wall
            any_steps += on_any
            if term or trunc:
                break
        out.append(
            {
                "seed": seed,
                "target": target,
                "success": bool(info["is_success"]),
                "error_mm": float(info["distance_mm"]),
                "steps": steps,
                "passive_contact_share": contact_steps / steps,
                "passive_any_contact_share": any_steps / steps,
                "unstable": bool(info.get("sim_unstable", False)),
                "actions": actions,
            }
        )
    env.close()
    return {
        "episodes": out,
        "SR": 100.0 * np.mean([e["success"] for e in out]),
        "unstable": int(sum(e["unstable"] for e in out)),
    }


def replay(env_id: str, kwargs: dict, episode: dict, jacobian_every: int = 0) -> dict:
    """Open-loop replay of an episode's actions; optionally drift-free tip Jacobians at contact poses."""
    env = gym.make(env_id, target_list="B", **kwargs)
    base = env.unwrapped
    env.reset(seed=episode["seed"], options={"target_index": episode["target"]})
    hit, jacs = False, {}
    for t, a in enumerate(episode["actions"]):
        _, _, term, trunc, _ = env.step(a)
        if jacobian_every and t % jacobian_every == 0:
            jacs[t] = (tip_jacobian(base), passive_contact(base)[0])
        if term:
            hit = True
            break
        if trunc:
            break
    env.close()
    return {"hit": hit, "jacobians": jacs}


def hold_motion(env_id: str, kwargs: dict, depth_mm: float, seed: int) -> tuple[float, float]:
    """Insert straight to ``depth_mm``, hold one wave period: (tip peak-to-peak mm, mean |contact force| N)."""
    env = gym.make(env_id, target_list="B", **kwargs)
    base = env.unwrapped
    env.reset(seed=seed, options={"target_index": 0})
    gain = base.action_gains_mm[4]
    depth_mm = min(depth_mm, base.robot_cfg.insertion_max_mm)  # Vessel-v1's drive stops at 160 mm
    while base.physics.insertion_mm < depth_mm - 1e-9:
        step = min(ACTION_LIMIT, (depth_mm - base.physics.insertion_mm) / gain)
        env.step(np.array([0, 0, 0, 0, step], np.float32))
    period = base.physics.anatomy.motion_period_s
    sim = base.physics.sim_cfg
    # Sampled once per decision, at most every 60 ms (v1's decision): v2's 250 ms would see a heartbeat 4 times.
    sample_s = min(sim.control_period_s, 0.06)
    chunk = max(1, int(round(sample_s / sim.timestep_s)))
    n = int(np.ceil(period / (chunk * sim.timestep_s)))
    tips, forces = [], []
    for _ in range(n):
        if chunk == sim.substeps:
            base.step(np.zeros(5, np.float32))
        else:  # the actuation held, as a zero action would
            base.physics.step(chunk)
        tips.append(base.physics.tip_pos_mm.copy())
        forces.append(float(np.linalg.norm(base.physics.contact_force_n)))
    env.close()
    tips = np.array(tips)
    return float(np.linalg.norm(np.ptp(tips, axis=0))), float(np.mean(forces))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="JEDP/Stomach-v1")
    p.add_argument("--seeds", type=int, default=2, help="episodes per target (2 x 10 targets = 20)")
    p.add_argument("--jacobian-every", type=int, default=6, help="RL steps between Jacobian samples")
    p.add_argument("--out", default=str(RESULTS / "condition_sensitivity.md"))
    p.add_argument(
        "--run",
        default=None,
        help="a trained run folder to evaluate beside the controllers (the solvability witness)",
    )
    p.add_argument("--timestep-ms", type=float, default=None, help="override the env's MuJoCo time step")
    p.add_argument("--solver-iterations", type=int, default=None, help="override the env's solver iterations")
    args = p.parse_args()
    t0 = time.time()
    env_id = args.env
    n_targets = len(gym.make(env_id, target_list="B").unwrapped.target_positions_mm)
    episodes = [(1000 + s, i) for s in range(args.seeds) for i in range(n_targets)]
    # A time-stepping candidate (solver_accuracy.py's) checked the same way: every env of the run gets it.
    overrides = {}
    if args.timestep_ms is not None:
        overrides["timestep_s"] = args.timestep_ms / 1e3
    if args.solver_iterations is not None:
        overrides["solver_iterations"] = args.solver_iterations
    sim = {"sim": replace(anatomy_of_env(env_id).sim_config(), **overrides)} if overrides else {}
    conditions = {"nominal": {**sim}, **{c.key: {**sim, **c.env_kwargs} for c in TABLE2}}

    # 5. Controllers in every condition (and the actions of successful nominal episodes).
    ctrl = {c: {k: run_controller(env_id, kw, c, episodes) for k, kw in conditions.items()} for c in CONTROLLERS}
    trained = {}
    if args.run:
        trained = {k: run_controller(env_id, kw, args.run, episodes) for k, kw in conditions.items()}
    print(f"controllers done ({time.time() - t0:.0f} s)", flush=True)
    nominal_ok = [e for c in CONTROLLERS for e in ctrl[c]["nominal"]["episodes"] if e["success"]]

    # 1. Contact along successful nominal episodes.
    contact_share = float(np.mean([e["passive_contact_share"] for e in nominal_ok])) if nominal_ok else float("nan")
    any_share = float(np.mean([e["passive_any_contact_share"] for e in nominal_ok])) if nominal_ok else float("nan")

    # 4. Open-loop replay in the changed conditions.
    replay_miss = {}
    for key, kw in conditions.items():
        if key == "nominal":
            continue
        hits = [replay(env_id, kw, e)["hit"] for e in nominal_ok]
        replay_miss[key] = 100.0 * (1.0 - np.mean(hits)) if hits else float("nan")
    print(f"replays done ({time.time() - t0:.0f} s)", flush=True)

    # 2. Drift-free tip Jacobian at the contact poses, robot E 10k / 15k / 25k.
    ratios = []
    for e in nominal_ok[: max(1, len(nominal_ok) // 2)]:
        by_e = {
            E: replay(env_id, {**sim, "young_modulus": E}, e, args.jacobian_every)["jacobians"]
            for E in (1e4, 1.5e4, 2.5e4)
        }
        for t, (j15, in_contact) in by_e[1.5e4].items():
            if in_contact and t in by_e[1e4] and t in by_e[2.5e4]:
                ratios.append(np.linalg.norm(by_e[1e4][t][0] - by_e[2.5e4][t][0]) / np.linalg.norm(j15))
    j_ratio = float(np.median(ratios)) if ratios else float("nan")
    print(f"jacobians done ({time.time() - t0:.0f} s)", flush=True)

    # 3. Fixed actuation: peristalsis and tissue, at depths inside the drive's range.
    reach = anatomy_of_env(env_id).robot_config().insertion_max_mm
    depths = sorted({min(d, reach) for d in DEPTHS_MM})
    hold = {}
    for key, kw in {
        "nominal": {**sim},
        "peristalsis_x2_altered_tissue": conditions["peristalsis_x2_altered_tissue"],
        "tissue_half": {
            **sim,
            "tissue_young_modulus": conditions["peristalsis_x2_altered_tissue"]["tissue_young_modulus"],
        },
        "still": {**sim, "peristalsis_scale": 0.0},
    }.items():
        hold[key] = [hold_motion(env_id, kw, d, seed=7) for d in depths]
    ptp = {k: [v[0] for v in vals] for k, vals in hold.items()}
    force = {k: [v[1] for v in vals] for k, vals in hold.items()}
    ptp_diff = float(np.mean(np.array(ptp["peristalsis_x2_altered_tissue"]) - np.array(ptp["nominal"])))
    # Ratio of the means over the depths: a single depth's force can be near zero.
    force_change = float(abs(np.mean(force["tissue_half"]) / np.mean(force["nominal"]) - 1.0))

    sr = {c: {k: ctrl[c][k]["SR"] for k in conditions} for c in CONTROLLERS}
    unstable = {c: {k: ctrl[c][k]["unstable"] for k in conditions} for c in CONTROLLERS}
    if trained:
        sr["trained run"] = {k: v["SR"] for k, v in trained.items()}
        unstable["trained run"] = {k: v["unstable"] for k, v in trained.items()}
    changed = [k for k in conditions if k != "nominal"]
    checks = {
        "passive link on the anatomy's wall >= 50 % of steps (successful nominal episodes)": contact_share >= 0.5,
        "median ||J(10k)-J(25k)|| / ||J(15k)|| >= 0.2 at contact poses": j_ratio >= 0.2,
        "tip peak-to-peak at x2 / half tissue differs from x1 by >= 3 mm": abs(ptp_diff) >= 3.0,
        "half tissue E changes the mean contact force by >= 20 %": force_change >= 0.2,
        "open-loop replay misses in >= 30 % of episodes in every changed condition": all(
            v >= 30.0 for v in replay_miss.values()
        ),
        "fixed-Jacobian SR < 90 % in >= 2 of 3 changed conditions": sum(sr["fixed-jacobian"][k] < 90 for k in changed)
        >= 2,
        "a non-oracle controller or the trained run reaches >= 80 % nominal SR": any(
            sr[c]["nominal"] >= 80 for c in (*NON_ORACLE, *(["trained run"] if trained else []))
        ),
    }
    wall = time.time() - t0
    thresholds = env_id in THRESHOLD_ENVS
    lines = [
        f"# Condition sensitivity: {env_id}",
        "",
        f"`python benchmarks/condition_sensitivity.py {' '.join(sys.argv[1:])}`".replace(" `", "`"),
        f"on {machine_line(machine_info())} ({platform.platform()}), Python {platform.python_version()}, "
        f"jedp {jedp.__version__}; {datetime.now(UTC):%Y-%m-%d %H:%M} UTC; "
        f"{wall / 60:.1f} min. {'Trained run: ' + args.run + '. ' if args.run else ''}"
        f"{len(episodes)} episodes per condition (targetlist_B x {args.seeds} seeds, the "
        "same seeds and wave phases in every condition).",
        "",
        "## Acceptance",
        "",
        *(
            []
            if thresholds
            else [
                "The issue sets thresholds for the stomach only (on the vessel these measures are reported: the v0 "
                "vessel already discriminates); the last column says whether the stomach's threshold would be met.",
                "",
            ]
        ),
        f"| check | measured | {'passes' if thresholds else 'meets the stomach threshold'} |",
        "|---|---|---|",
        f"| contact: passive link touching the anatomy's wall (patches, carina) at the end of an RL step "
        f"| {100 * contact_share:.0f} % of steps | {'yes' if checks[next(iter(checks))] else 'no'} |",
        f"| (for reference: passive link touching anything, the entry guide included) | {100 * any_share:.0f} % "
        "of steps | |",
        f"| robot E: median drift-free tip-Jacobian change 10k vs 25k, over ||J(15k)|| ({len(ratios)} contact "
        f"poses) | {j_ratio:.2f} | {'yes' if j_ratio >= 0.2 else 'no'} |",
        f"| peristalsis: tip peak-to-peak over one period, x2 + half tissue minus x1 (depths "
        f"{', '.join(f'{d:.0f}' for d in depths)} mm) | {ptp_diff:+.1f} mm | "
        f"{'yes' if abs(ptp_diff) >= 3 else 'no'} |",
        f"| tissue: mean contact-force change with half tissue E | {100 * force_change:.0f} % | "
        f"{'yes' if force_change >= 0.2 else 'no'} |",
        *[
            f"| open loop: replayed nominal successes that miss, {k} | {v:.0f} % | {'yes' if v >= 30 else 'no'} |"
            for k, v in replay_miss.items()
        ],
        *[f"| SR of `{c}`, {k} | {v:.0f} % ({unstable[c][k]} unstable) | |" for c in sr for k, v in sr[c].items()],
        "",
        f"| criterion | {'met' if thresholds else 'stomach threshold met'} |",
        "|---|---|",
        *[f"| {k} | {'**yes**' if v else '**no**'} |" for k, v in checks.items()],
        "",
        "## Fixed actuation (one wave period held at each depth)",
        "",
        "| condition | tip peak-to-peak [mm] per depth | mean contact force [N] per depth |",
        "|---|---|---|",
        *[
            f"| {k} | {' / '.join(f'{x:.1f}' for x in ptp[k])} | {' / '.join(f'{x:.3f}' for x in force[k])} |"
            for k in ptp
        ],
        "",
    ]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines))
    summary = {
        "env_id": env_id,
        "checks": checks,
        "contact_share": contact_share,
        "any_contact_share": any_share,
        "jacobian_ratio_median": j_ratio,
        "jacobian_ratios": ratios,
        "ptp_mm": ptp,
        "contact_force_n": force,
        "replay_miss_pct": replay_miss,
        "sr": sr,
        "unstable_episodes": unstable,
        "wall_s": wall,
    }
    out.with_suffix(".json").write_text(json.dumps(summary, indent=1, default=float))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
