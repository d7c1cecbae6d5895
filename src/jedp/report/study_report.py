"""Turn a finished study (runs + evaluations) into ``report.md``, figures, videos and ``results.json``."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from jedp.train.callbacks import read_episodes
from jedp.train.convergence import smooth

METHODS = ("ppo", "jedp")
LABEL = {"ppo": "PPO-RL", "jedp": "JEDP-RL"}
COLOR = {"ppo": "tab:blue", "jedp": "tab:red"}
METRICS = ("SR", "AE", "NS", "TL")


def paper_values() -> dict[str, Any]:
    return json.loads((resources.files("jedp") / "data" / "paper_values.json").read_text())


# ---------------------------------------------------------------------------------------------- statistics
def bootstrap_ci(values, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Mean and 95 % bootstrap CI of the mean over seeds (NaN CI with fewer than 2 finite values)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if len(v) == 0:
        return float("nan"), float("nan"), float("nan")
    if len(v) == 1:
        return float(v[0]), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = rng.choice(v, size=(n_boot, len(v)), replace=True).mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(v.mean()), float(lo), float(hi)


def cell(values, digits: int = 1) -> str:
    m, lo, hi = bootstrap_ci(values)
    if not np.isfinite(m):
        return "n/a"
    if not np.isfinite(lo):
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def verdict(diffs, direction: int) -> str:
    """Does the per-seed difference (jedp - ppo) have the claimed sign (+1 / -1)?"""
    m, lo, hi = bootstrap_ci(diffs)
    if not np.isfinite(m):
        return "no data"
    n = sum(1 for d in diffs if d is not None and np.isfinite(d))
    if n == 1:
        return ("supported" if m * direction > 0 else "not supported") + " (1 seed, no CI)"
    if (lo * direction > 0) and (hi * direction > 0):
        return "supported"
    if (lo * direction < 0) and (hi * direction < 0):
        return "contradicted"
    return "inconclusive (CI spans 0)"


# ---------------------------------------------------------------------------------------------- curves
def _curve(run_dir: str, key: str = "reward"):
    rows = read_episodes(Path(run_dir) / "episodes.csv")
    steps = np.array([r["step"] for r in rows])
    vals = np.array([r[key] for r in rows])
    return steps, vals


def _plot_curves(ax, runs_by_method: dict[str, list[str]], key: str, ylabel: str, conv=None) -> None:
    for m, runs in runs_by_method.items():
        grid = None
        ys = []
        for run in runs:
            st, v = _curve(run, key)
            if len(st) == 0:
                continue
            s = smooth(v, max(10, len(v) // 20))
            g = np.linspace(st.min(), st.max(), 200) if grid is None else grid
            grid = g
            ys.append(np.interp(g, st, s))
        if not ys:
            continue
        y = np.array(ys)
        ax.plot(grid, y.mean(0), color=COLOR[m], label=LABEL[m])
        if len(ys) > 1:
            ax.fill_between(grid, y.min(0), y.max(0), color=COLOR[m], alpha=0.2)
        if conv and m in conv and conv[m] is not None:
            ax.axvline(conv[m], color=COLOR[m], ls="--", lw=1)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.legend()
    ax.grid(alpha=0.3)


def _ns_after(run: str, step: int | None) -> float:
    rows = read_episodes(Path(run) / "episodes.csv")
    if step is None:
        return float("nan")
    ok = [r["length"] for r in rows if r["step"] >= step and r["success"] > 0]
    return float(np.mean(ok)) if ok else float("nan")


def _best_episode_length(run: str) -> float:
    _, lengths = _curve(run, "length")
    if len(lengths) == 0:
        return float("nan")
    return float(smooth(lengths, max(10, len(lengths) // 20)).min())


# ---------------------------------------------------------------------------------------------- videos
def record_videos(out: Path, results: dict, steps: int, size: tuple[int, int]) -> list[str]:
    """One episode per policy per environment, as GIFs (skipped cleanly where there is no GL)."""
    import imageio.v2 as imageio

    from jedp.evaluate.evaluate import TrainedPolicy, make_eval_env

    seed0 = results["seeds"][0]
    made = []
    for m in METHODS:
        for env_id, run_key in (("JEDP/Stomach-v0", m), ("JEDP/Vessel-v0", f"vessel_{m}")):
            run = seed0["runs"][run_key]
            env, _ = make_eval_env(run, env_id, target_list="B", render_mode="rgb_array", height=size[0], width=size[1])
            policy = TrainedPolicy(run)
            obs, _ = env.reset(seed=0, options={"target_index": 0})
            try:
                frames = [env.unwrapped.render_rgb()]
            except Exception as exc:
                env.close()
                return [f"(videos skipped: no headless GL: {exc})"]
            for _ in range(steps):
                obs, _, term, trunc, _ = env.step(policy(obs))
                frames.append(env.unwrapped.render_rgb())
                if term or trunc:
                    break
            env.close()
            name = f"video_{env_id.split('/')[1].split('-')[0].lower()}_{m}.gif"
            imageio.mimsave(out / name, frames, duration=0.06, loop=0)
            made.append(name)
    return made


# ---------------------------------------------------------------------------------------------- report
def write_report(out: Path, results: dict, info: dict, *, video_steps: int = 100, video_size=(360, 480)) -> Path:
    from jedp.train.runner import write_convergence

    paper = paper_values()
    seeds = results["seeds"]
    runs = {m: [s["runs"][m] for s in seeds] for m in METHODS}
    vruns = {m: [s["runs"][f"vessel_{m}"] for s in seeds] for m in METHODS}
    conv = {m: [write_convergence(Path(r))["episode_reward"]["converged_at_step"] for r in runs[m]] for m in METHODS}
    ns_after = {m: [_ns_after(r, c) for r, c in zip(runs[m], conv[m], strict=True)] for m in METHODS}
    ratio = [(cp / cj) if cp and cj else float("nan") for cp, cj in zip(conv["ppo"], conv["jedp"], strict=True)]

    # Figures --------------------------------------------------------------------------------------
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    _plot_curves(axes[0], runs, "reward", "episode reward (smoothed)", {m: conv[m][0] for m in METHODS})
    axes[0].set_title("Fig. 3a: training in the stomach (dashed: convergence, seed 0)")
    _plot_curves(axes[1], runs, "success", "success rate (smoothed)")
    axes[1].set_title("training success rate")
    fig.tight_layout()
    fig.savefig(out / "fig3a_training_curves.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 4))
    x = np.arange(2)
    ours = [bootstrap_ci(ns_after[m])[0] for m in METHODS]
    ax.bar(x - 0.2, ours, 0.4, label="ours", color=[COLOR[m] for m in METHODS])
    ax.bar(x + 0.2, [paper["ns_after_convergence"][m] for m in METHODS], 0.4, label="paper", color="gray")
    ax.set_xticks(x, [LABEL[m] for m in METHODS])
    ax.set_ylabel("navigation steps after convergence")
    ax.set_title("Fig. 3b: NS after convergence")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig3b_navigation_steps.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    _plot_curves(axes[0], vruns, "reward", "episode reward (smoothed)")
    axes[0].set_title("Fig. 5a: fine-tuning in the vessel")
    best_len = {m: [_best_episode_length(r) for r in vruns[m]] for m in METHODS}
    axes[1].bar(x, [bootstrap_ci(best_len[m])[0] for m in METHODS], color=[COLOR[m] for m in METHODS])
    axes[1].set_xticks(x, [LABEL[m] for m in METHODS])
    axes[1].set_ylabel("best average episode length")
    axes[1].set_title("Fig. 5b: best average episode length")
    zs = {m: [s["vessel"][m]["zero_shot"]["SR"] for s in seeds] for m in METHODS}
    ft = {m: [s["vessel"][m]["finetuned"]["SR"] for s in seeds] for m in METHODS}
    axes[2].bar(
        x - 0.2,
        [bootstrap_ci(zs[m])[0] for m in METHODS],
        0.4,
        label="zero-shot",
        color="lightgray",
        edgecolor=[COLOR[m] for m in METHODS],
        linewidth=2,
    )
    axes[2].bar(
        x + 0.2, [bootstrap_ci(ft[m])[0] for m in METHODS], 0.4, label="fine-tuned", color=[COLOR[m] for m in METHODS]
    )
    axes[2].set_xticks(x, [LABEL[m] for m in METHODS])
    axes[2].set_ylabel("SR on vessel targetlist_B (%)")
    axes[2].set_title("Fig. 5c: zero-shot vs fine-tuned SR")
    axes[2].legend()
    fig.tight_layout()
    fig.savefig(out / "fig5_vessel.png", dpi=110)
    plt.close(fig)

    videos = record_videos(out, results, video_steps, video_size)

    # Tables ---------------------------------------------------------------------------------------
    def metric_vals(getter, m, k):
        return [getter(s)[m][k] for s in seeds]

    def table(getter, paper_rows, ym) -> list[str]:
        lines = [
            "| Policy | YM | SR [%] | AE [mm] | NS | TL [mm] (probes) | paper SR / AE / NS / TL |",
            "|---|---|---|---|---|---|---|",
        ]
        for m in METHODS:
            v = {k: metric_vals(getter, m, k) for k in (*METRICS, "TL_probe")}
            p = paper_rows[m]
            lines.append(
                f"| {LABEL[m]} | {ym} | {cell(v['SR'])} | {cell(v['AE'], 2)} | {cell(v['NS'])} | "
                f"{cell(v['TL'])} ({cell(v['TL_probe'])}) | {p['SR']:g} / {p['AE']:g} / {p['NS']:g} / {p['TL']:g} |"
            )
        return lines

    def diffs(getter, k):
        return [getter(s)["jedp"][k] - getter(s)["ppo"][k] for s in seeds]

    t1 = lambda s: s["table1"]
    claims = []

    def claim(text, paper_txt, ours_txt, v):
        claims.append((text, paper_txt, ours_txt, v))

    claim(
        "JEDP-RL converges faster than PPO-RL",
        "3.2x (0.36M vs 1.12M steps)",
        f"ratio PPO/JEDP {cell(ratio, 2)} (PPO {cell(conv['ppo'], 0)}, JEDP {cell(conv['jedp'], 0)} steps)",
        verdict([r - 1 for r in ratio], +1),
    )
    claim(
        "JEDP-RL needs fewer navigation steps after convergence",
        "26 vs 32.5 (-25 %)",
        f"{cell(ns_after['jedp'])} vs {cell(ns_after['ppo'])}",
        verdict([j - p for j, p in zip(ns_after["jedp"], ns_after["ppo"], strict=True)], -1),
    )
    claim(
        "Table I: JEDP-RL SR >= PPO-RL SR on unseen targets",
        "100 vs 99 %",
        f"{cell(metric_vals(t1, 'jedp', 'SR'))} vs {cell(metric_vals(t1, 'ppo', 'SR'))} %",
        verdict([d + 1e-9 for d in diffs(t1, "SR")], +1),
    )
    claim(
        "Table I: JEDP-RL has lower average error",
        "1.83 vs 2.20 mm",
        f"{cell(metric_vals(t1, 'jedp', 'AE'), 2)} vs {cell(metric_vals(t1, 'ppo', 'AE'), 2)} mm",
        verdict(diffs(t1, "AE"), -1),
    )
    claim(
        "Table I: JEDP-RL's trajectory is slightly longer (probes)",
        "21.39 vs 19.55 mm (+9.4 %)",
        f"{cell(metric_vals(t1, 'jedp', 'TL'))} vs {cell(metric_vals(t1, 'ppo', 'TL'))} mm",
        verdict(diffs(t1, "TL"), +1),
    )
    for cond in paper["table2"]:
        if cond == "source":
            continue
        g = lambda s, c=cond: s["table2"][c]
        pj, pp = paper["table2"][cond]["jedp"]["SR"], paper["table2"][cond]["ppo"]["SR"]
        claim(
            f"Table II {cond}: JEDP-RL SR > PPO-RL SR",
            f"{pj:g} vs {pp:g} %",
            f"{cell(metric_vals(g, 'jedp', 'SR'))} vs {cell(metric_vals(g, 'ppo', 'SR'))} %",
            verdict(diffs(g, "SR"), +1),
        )
    vz = lambda s: {m: s["vessel"][m]["zero_shot"] for m in METHODS}
    vf = lambda s: {m: s["vessel"][m]["finetuned"] for m in METHODS}
    claim(
        "Vessel zero-shot: JEDP-RL SR > PPO-RL SR",
        "+11 points",
        f"{cell(metric_vals(vz, 'jedp', 'SR'))} vs {cell(metric_vals(vz, 'ppo', 'SR'))} %",
        verdict(diffs(vz, "SR"), +1),
    )
    claim(
        "Vessel fine-tuned: JEDP-RL SR > PPO-RL SR",
        "83 vs 50 %",
        f"{cell(metric_vals(vf, 'jedp', 'SR'))} vs {cell(metric_vals(vf, 'ppo', 'SR'))} %",
        verdict(diffs(vf, "SR"), +1),
    )
    claim(
        "Fine-tuning: PPO-RL's best average episode length is longer than JEDP-RL's",
        "+19 %",
        f"{cell(best_len['ppo'])} vs {cell(best_len['jedp'])} steps",
        verdict([p - j for p, j in zip(best_len["ppo"], best_len["jedp"], strict=True)], +1),
    )

    def branch_vals(m, which, b):
        out_v = []
        for s in seeds:
            pb = s["vessel"][m][f"{which}_branch"]
            out_v.append(pb[b]["SR"] if pb else float("nan"))
        return out_v

    imbalance = {
        m: [
            abs(u - lo)
            for u, lo in zip(branch_vals(m, "finetuned", "upper"), branch_vals(m, "finetuned", "lower"), strict=True)
        ]
        for m in METHODS
    }
    claim(
        "Vessel fine-tuned: JEDP-RL is more balanced across branches (|SR_up - SR_low| smaller)",
        "PPO 82/7 %, JEDP 82/69 %",
        f"PPO {cell(branch_vals('ppo', 'finetuned', 'upper'))}/{cell(branch_vals('ppo', 'finetuned', 'lower'))} %, "
        f"JEDP {cell(branch_vals('jedp', 'finetuned', 'upper'))}/{cell(branch_vals('jedp', 'finetuned', 'lower'))} %",
        verdict([j - p for j, p in zip(imbalance["jedp"], imbalance["ppo"], strict=True)], -1),
    )

    # Markdown -------------------------------------------------------------------------------------
    md = [
        "# JEDP-RL study report",
        "",
        f"Generated by `{info['command']}` — budget **{info['budget']}** "
        f"({info['budget_steps']['train_steps']:,} training steps per method, "
        f"{info['budget_steps']['finetune_steps']:,} fine-tuning steps, "
        f"{info['budget_steps']['eval_steps']:,}-step evaluation sequences), {info['seeds']} seed(s), "
        f"on {info['machine']}; wall time {info['wall_s_total'] / 60:.1f} min.",
        "",
        "Cells: mean over seeds, with a 95 % bootstrap CI over seeds in brackets when there are >= 2 seeds. "
        "Paper values from `jedp/data/paper_values.json` (source table/figure given there). "
        "Numbers at the `smoke` budget are meaningless; they only exercise the pipeline.",
        "",
        "## Claims, one by one",
        "",
        "| claim | paper | ours | verdict |",
        "|---|---|---|---|",
        *[f"| {c} | {p} | {o} | **{v}** |" for c, p, o, v in claims],
        "",
        "## Training (stomach, E = 15000, targetlist_A)",
        "",
        "![training curves](fig3a_training_curves.png)",
        "",
        f"Steps to convergence (definition in `jedp.train.convergence`): PPO-RL {cell(conv['ppo'], 0)}, "
        f"JEDP-RL {cell(conv['jedp'], 0)}; ratio {cell(ratio, 2)} (paper 1.12M / 0.36M = 3.2). "
        f"NS after convergence: PPO-RL {cell(ns_after['ppo'])}, JEDP-RL {cell(ns_after['jedp'])} (paper 32.5 / 26).",
        "",
        "![NS after convergence](fig3b_navigation_steps.png)",
        "",
        "## Table I — training environment, targetlist_B",
        "",
        *table(t1, paper["table1"], 15000),
        "",
        "## Table II — generalization",
        "",
    ]
    names = {
        "peristalsis_x2_altered_tissue": ("doubled peristalsis, stomach wall E 3000 -> 1500 Pa", 15000),
        "robot_E_10000": ("robot E = 10000", 10000),
        "robot_E_25000": ("robot E = 25000", 25000),
    }
    for cond, (title, ym) in names.items():
        md += [f"**{title}**", "", *table(lambda s, c=cond: s["table2"][c], paper["table2"][cond], ym), ""]
    md += [
        "## Vessel — zero-shot and fine-tuned (targetlist_B)",
        "",
        "| Policy | zero-shot SR [%] | fine-tuned SR [%] | SR upper / lower (fine-tuned) | upper:lower ratio | "
        "best avg episode length |",
        "|---|---|---|---|---|---|",
    ]
    for m in METHODS:
        up, lo = branch_vals(m, "finetuned", "upper"), branch_vals(m, "finetuned", "lower")
        ratios = [u / lw if lw else float("nan") for u, lw in zip(up, lo, strict=True)]
        md.append(
            f"| {LABEL[m]} | {cell(zs[m])} | {cell(ft[m])} | {cell(up)} / {cell(lo)} | {cell(ratios, 2)} | "
            f"{cell(best_len[m])} |"
        )
    md += [
        "",
        "Paper: zero-shot JEDP-RL +11 points over PPO-RL; fine-tuned SR 83 % vs 50 %; "
        "branches PPO-RL 82/7 % (9.8:1), JEDP-RL 82/69 % (1.2:1); best episode length PPO-RL +19 %.",
        "",
        "![vessel](fig5_vessel.png)",
        "",
        "## Videos",
        "",
        *[f"- [{v}]({v})" if v.endswith(".gif") else f"- {v}" for v in videos],
        "",
        "## Where every number comes from",
        "",
        "| stage | run folder (config.yaml + command.txt inside) |",
        "|---|---|",
    ]
    for s in seeds:
        for k, r in s["runs"].items():
            md.append(f"| seed {s['seed']} {k} | `{Path(r).relative_to(out) if Path(r).is_relative_to(out) else r}` |")
    md += [
        "",
        "Evaluation JSONs (config and code version inside) are under `evals/`; `state.json` maps stages to "
        "their outputs.",
        "",
    ]
    (out / "report.md").write_text("\n".join(md))
    summary = {
        "info": info,
        "claims": [{"claim": c, "paper": p, "ours": o, "verdict": v} for c, p, o, v in claims],
        "convergence_steps": conv,
        "convergence_ratio_ppo_over_jedp": ratio,
        "ns_after_convergence": ns_after,
        "best_episode_length_vessel": best_len,
        "seeds": seeds,
        "videos": videos,
    }
    (out / "results.json").write_text(json.dumps(summary, indent=1, default=float))
    _write_html(out, md)
    return out / "report.md"


def _write_html(out: Path, md: list[str]) -> None:
    """A plain HTML page of the report: tables, images and text, without a Markdown dependency."""
    import html
    import re

    body, in_table = [], False
    for line in md:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if all(set(c) <= {"-", ":"} for c in cells):
                continue
            if not in_table:
                body.append("<table>")
                in_table = True
            body.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        img = re.match(r"!\[(.*)\]\((.*)\)", line)
        if img:
            body.append(f'<p><img src="{img.group(2)}" alt="{html.escape(img.group(1))}" style="max-width:100%"></p>')
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{html.escape(line.lstrip('# '))}</h{level}>")
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    if in_table:
        body.append("</table>")
    style = "body{font-family:sans-serif;max-width:1100px;margin:auto}td{border:1px solid #ccc;padding:3px 6px}"
    page = f"<!doctype html><html><head><meta charset='utf-8'><title>JEDP-RL report</title><style>{style}</style>"
    (out / "report.html").write_text(page + "</head><body>" + "\n".join(body) + "</body></html>")
