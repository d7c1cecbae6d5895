"""Turn a finished study (runs + evaluations) into ``report.md``, figures, videos and ``results.json``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from jedp.report.figures import annotate_bars, set_rate_ylim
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
    """Does the per-seed difference (jedp - ppo) have the claimed sign (+1 / -1)?

    A tie (every difference exactly 0, e.g. 0 % vs 0 % SR at a tiny budget) is never support, not even for a
    ">=" claim: the paper's claims are that JEDP-RL does better, and equal numbers show no such thing.
    """
    m, lo, hi = bootstrap_ci(diffs)
    if not np.isfinite(m):
        return "no data"
    finite = [d for d in diffs if d is not None and np.isfinite(d)]
    n = len(finite)
    if all(d == 0 for d in finite):
        return "not supported (tie" + (", 1 seed, no CI)" if n == 1 else ")")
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


def _plot_curves(
    ax, runs_by_method: dict[str, list[str]], key: str, ylabel: str, conv=None, *, rate: bool = False
) -> None:
    """Smoothed ``key`` against steps, mean over runs (band: min-max) per method; ``rate``: a 0-1 quantity."""
    plotted: list[float] = []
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
        plotted.append(float(y.max()))
        ax.plot(grid, y.mean(0), color=COLOR[m], label=LABEL[m])
        if len(ys) > 1:
            ax.fill_between(grid, y.min(0), y.max(0), color=COLOR[m], alpha=0.2)
        if conv and m in conv and conv[m] is not None:
            ax.axvline(conv[m], color=COLOR[m], ls="--", lw=1)
    if rate:
        set_rate_ylim(ax, plotted)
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
@dataclass
class StudyData:
    """The per-seed numbers the report is built from, gathered once from ``results``."""

    seeds: list[dict]
    runs: dict[str, list[str]]
    """Stomach training run folders per method (one per seed)."""
    vessel_runs: dict[str, list[str]]
    """Vessel fine-tuning run folders per method."""
    conv: dict[str, list]
    """Steps to convergence (episode reward) per method."""
    ns_after: dict[str, list[float]]
    """Navigation steps after convergence per method."""
    ratio: list[float]
    """Convergence ratio PPO-RL / JEDP-RL per seed."""
    best_len: dict[str, list[float]]
    """Best average episode length during vessel fine-tuning per method."""
    zero_shot: dict[str, list[float]]
    """Vessel zero-shot SR per method."""
    finetuned: dict[str, list[float]]
    """Vessel fine-tuned SR per method."""

    @classmethod
    def from_results(cls, results: dict) -> StudyData:
        from jedp.train.runner import write_convergence

        seeds = results["seeds"]
        runs = {m: [s["runs"][m] for s in seeds] for m in METHODS}
        vruns = {m: [s["runs"][f"vessel_{m}"] for s in seeds] for m in METHODS}
        conv = {
            m: [write_convergence(Path(r))["episode_reward"]["converged_at_step"] for r in runs[m]] for m in METHODS
        }
        return cls(
            seeds=seeds,
            runs=runs,
            vessel_runs=vruns,
            conv=conv,
            ns_after={m: [_ns_after(r, c) for r, c in zip(runs[m], conv[m], strict=True)] for m in METHODS},
            ratio=[(cp / cj) if cp and cj else float("nan") for cp, cj in zip(conv["ppo"], conv["jedp"], strict=True)],
            best_len={m: [_best_episode_length(r) for r in vruns[m]] for m in METHODS},
            zero_shot={m: [s["vessel"][m]["zero_shot"]["SR"] for s in seeds] for m in METHODS},
            finetuned={m: [s["vessel"][m]["finetuned"]["SR"] for s in seeds] for m in METHODS},
        )

    def metric(self, getter, m: str, k: str) -> list[float]:
        """Metric ``k`` of method ``m`` in the evaluation ``getter(seed_result)``, one value per seed."""
        return [getter(s)[m][k] for s in self.seeds]

    def diffs(self, getter, k: str) -> list[float]:
        """JEDP-RL minus PPO-RL for metric ``k``, per seed."""
        return [getter(s)["jedp"][k] - getter(s)["ppo"][k] for s in self.seeds]

    def branch_sr(self, m: str, which: str, branch: str) -> list[float]:
        """SR on one vessel branch (``which``: zero_shot or finetuned), per seed."""
        out = []
        for s in self.seeds:
            per_branch = s["vessel"][m][f"{which}_branch"]
            out.append(per_branch[branch]["SR"] if per_branch else float("nan"))
        return out


def write_report(out: Path, results: dict, info: dict, *, video_steps: int = 100, video_size=(360, 480)) -> Path:
    """Write report.md, report.html, results.json, the figures and the videos into ``out``."""
    paper = paper_values()
    data = StudyData.from_results(results)
    _write_figures(out, data, paper)
    videos = record_videos(out, results, video_steps, video_size)
    claims = _claims(data, paper)
    md = _markdown(out, data, paper, claims, videos, info)
    (out / "report.md").write_text("\n".join(md))
    summary = {
        "info": info,
        "claims": [{"claim": c, "paper": p, "ours": o, "verdict": v} for c, p, o, v in claims],
        "convergence_steps": data.conv,
        "convergence_ratio_ppo_over_jedp": data.ratio,
        "ns_after_convergence": data.ns_after,
        "best_episode_length_vessel": data.best_len,
        "seeds": data.seeds,
        "videos": videos,
    }
    (out / "results.json").write_text(json.dumps(summary, indent=1, default=float))
    _write_html(out, md)
    return out / "report.md"


def _write_figures(out: Path, data: StudyData, paper: dict) -> None:
    """Fig. 3a (training curves), Fig. 3b (NS after convergence) and Fig. 5a-c (vessel)."""
    for name, fig in (
        ("fig3a_training_curves.png", _fig3a(data)),
        ("fig3b_navigation_steps.png", _fig3b(data, paper)),
        ("fig5_vessel.png", _fig5(data)),
    ):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)


def _fig3a(data: StudyData):
    """Fig. 3a: training curves in the stomach, beside the training success rate."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    _plot_curves(axes[0], data.runs, "reward", "episode reward (smoothed)", {m: data.conv[m][0] for m in METHODS})
    axes[0].set_title("Fig. 3a: training in the stomach (dashed: convergence, seed 0)")
    _plot_curves(axes[1], data.runs, "success", "success rate (smoothed)", rate=True)
    axes[1].set_title("training success rate")
    return fig


def _fig3b(data: StudyData, paper: dict):
    """Fig. 3b: navigation steps after convergence, ours (value or n/a written on each bar) beside the paper's."""
    fig, ax = plt.subplots(figsize=(5, 4))
    x = np.arange(2)
    ours = [bootstrap_ci(data.ns_after[m])[0] for m in METHODS]
    ax.bar(x - 0.2, ours, 0.4, label="ours", color=[COLOR[m] for m in METHODS])
    annotate_bars(ax, x - 0.2, ours)
    ax.bar(x + 0.2, [paper["ns_after_convergence"][m] for m in METHODS], 0.4, label="paper", color="gray")
    ax.set_xticks(x, [LABEL[m] for m in METHODS])
    ax.set_ylabel("navigation steps after convergence")
    ax.set_title("Fig. 3b: NS after convergence")
    ax.legend()
    return fig


def _fig5(data: StudyData):
    """Fig. 5a-c: fine-tuning curves in the vessel, best average episode length, zero-shot vs fine-tuned SR."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    x = np.arange(2)
    _plot_curves(axes[0], data.vessel_runs, "reward", "episode reward (smoothed)")
    axes[0].set_title("Fig. 5a: fine-tuning in the vessel")
    axes[1].bar(x, [bootstrap_ci(data.best_len[m])[0] for m in METHODS], color=[COLOR[m] for m in METHODS])
    axes[1].set_xticks(x, [LABEL[m] for m in METHODS])
    axes[1].set_ylabel("best average episode length")
    axes[1].set_title("Fig. 5b: best average episode length")
    zero_shot = [bootstrap_ci(data.zero_shot[m])[0] for m in METHODS]
    finetuned = [bootstrap_ci(data.finetuned[m])[0] for m in METHODS]
    axes[2].bar(
        x - 0.2,
        zero_shot,
        0.4,
        label="zero-shot",
        color="lightgray",
        edgecolor=[COLOR[m] for m in METHODS],
        linewidth=2,
    )
    axes[2].bar(x + 0.2, finetuned, 0.4, label="fine-tuned", color=[COLOR[m] for m in METHODS])
    set_rate_ylim(axes[2], zero_shot + finetuned, full=100.0)
    axes[2].set_xticks(x, [LABEL[m] for m in METHODS])
    axes[2].set_ylabel("SR on vessel targetlist_B (%)")
    axes[2].set_title("Fig. 5c: zero-shot vs fine-tuned SR")
    axes[2].legend()
    return fig


def _table1(s: dict) -> dict:
    return s["table1"]


def _vessel_zero_shot(s: dict) -> dict:
    return {m: s["vessel"][m]["zero_shot"] for m in METHODS}


def _vessel_finetuned(s: dict) -> dict:
    return {m: s["vessel"][m]["finetuned"] for m in METHODS}


def _claims(data: StudyData, paper: dict) -> list[tuple[str, str, str, str]]:
    """The paper's claims one by one: (claim, paper's numbers, ours, verdict)."""
    conv, ns_after, best_len, t1 = data.conv, data.ns_after, data.best_len, _table1
    claims = [
        (
            "JEDP-RL converges faster than PPO-RL",
            "3.2x (0.36M vs 1.12M steps)",
            f"ratio PPO/JEDP {cell(data.ratio, 2)} (PPO {cell(conv['ppo'], 0)}, JEDP {cell(conv['jedp'], 0)} steps)",
            verdict([r - 1 for r in data.ratio], +1),
        ),
        (
            "JEDP-RL needs fewer navigation steps after convergence",
            "26 vs 32.5 (-25 %)",
            f"{cell(ns_after['jedp'])} vs {cell(ns_after['ppo'])}",
            verdict([j - p for j, p in zip(ns_after["jedp"], ns_after["ppo"], strict=True)], -1),
        ),
        (
            "Table I: JEDP-RL SR >= PPO-RL SR on unseen targets",
            "100 vs 99 %",
            f"{cell(data.metric(t1, 'jedp', 'SR'))} vs {cell(data.metric(t1, 'ppo', 'SR'))} %",
            verdict(data.diffs(t1, "SR"), +1),
        ),
        (
            "Table I: JEDP-RL has lower average error",
            "1.83 vs 2.20 mm",
            f"{cell(data.metric(t1, 'jedp', 'AE'), 2)} vs {cell(data.metric(t1, 'ppo', 'AE'), 2)} mm",
            verdict(data.diffs(t1, "AE"), -1),
        ),
        (
            "Table I: JEDP-RL's trajectory is slightly longer (probes)",
            "21.39 vs 19.55 mm (+9.4 %)",
            f"{cell(data.metric(t1, 'jedp', 'TL'))} vs {cell(data.metric(t1, 'ppo', 'TL'))} mm",
            verdict(data.diffs(t1, "TL"), +1),
        ),
    ]
    for cond in paper["table2"]:
        if cond == "source":
            continue
        g = lambda s, c=cond: s["table2"][c]
        pj, pp = paper["table2"][cond]["jedp"]["SR"], paper["table2"][cond]["ppo"]["SR"]
        claims.append(
            (
                f"Table II {cond}: JEDP-RL SR > PPO-RL SR",
                f"{pj:g} vs {pp:g} %",
                f"{cell(data.metric(g, 'jedp', 'SR'))} vs {cell(data.metric(g, 'ppo', 'SR'))} %",
                verdict(data.diffs(g, "SR"), +1),
            )
        )
    vz, vf = _vessel_zero_shot, _vessel_finetuned
    claims += [
        (
            "Vessel zero-shot: JEDP-RL SR > PPO-RL SR",
            "+11 points",
            f"{cell(data.metric(vz, 'jedp', 'SR'))} vs {cell(data.metric(vz, 'ppo', 'SR'))} %",
            verdict(data.diffs(vz, "SR"), +1),
        ),
        (
            "Vessel fine-tuned: JEDP-RL SR > PPO-RL SR",
            "83 vs 50 %",
            f"{cell(data.metric(vf, 'jedp', 'SR'))} vs {cell(data.metric(vf, 'ppo', 'SR'))} %",
            verdict(data.diffs(vf, "SR"), +1),
        ),
        (
            "Fine-tuning: PPO-RL's best average episode length is longer than JEDP-RL's",
            "+19 %",
            f"{cell(best_len['ppo'])} vs {cell(best_len['jedp'])} steps",
            verdict([p - j for p, j in zip(best_len["ppo"], best_len["jedp"], strict=True)], +1),
        ),
    ]
    up = {m: data.branch_sr(m, "finetuned", "upper") for m in METHODS}
    lo = {m: data.branch_sr(m, "finetuned", "lower") for m in METHODS}
    imbalance = {m: [abs(u - w) for u, w in zip(up[m], lo[m], strict=True)] for m in METHODS}
    claims.append(
        (
            "Vessel fine-tuned: JEDP-RL is more balanced across branches (|SR_up - SR_low| smaller)",
            "PPO 82/7 %, JEDP 82/69 %",
            f"PPO {cell(up['ppo'])}/{cell(lo['ppo'])} %, JEDP {cell(up['jedp'])}/{cell(lo['jedp'])} %",
            verdict([j - p for j, p in zip(imbalance["jedp"], imbalance["ppo"], strict=True)], -1),
        )
    )
    return claims


def _md_cell(text: str) -> str:
    """Escape pipes in a table cell: the branch-balance claim's "|SR_up - SR_low|" would split the row."""
    return text.replace("|", "\\|")


def _metrics_table(data: StudyData, getter, paper_rows: dict, ym: int) -> list[str]:
    """Markdown rows of SR/AE/NS/TL per method for one evaluation, beside the paper's values."""
    lines = [
        "| Policy | YM | SR [%] | AE [mm] | NS | TL [mm] (probes) | paper SR / AE / NS / TL |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in METHODS:
        v = {k: data.metric(getter, m, k) for k in (*METRICS, "TL_probe")}
        p = paper_rows[m]
        lines.append(
            f"| {LABEL[m]} | {ym} | {cell(v['SR'])} | {cell(v['AE'], 2)} | {cell(v['NS'])} | "
            f"{cell(v['TL'])} ({cell(v['TL_probe'])}) | {p['SR']:g} / {p['AE']:g} / {p['NS']:g} / {p['TL']:g} |"
        )
    return lines


def _markdown(out: Path, data: StudyData, paper: dict, claims: list, videos: list[str], info: dict) -> list[str]:
    conv, ns_after = data.conv, data.ns_after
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
        *[f"| {_md_cell(c)} | {_md_cell(p)} | {_md_cell(o)} | **{_md_cell(v)}** |" for c, p, o, v in claims],
        "",
        "## Training (stomach, E = 15000, targetlist_A)",
        "",
        "![training curves](fig3a_training_curves.png)",
        "",
        f"Steps to convergence (definition in `jedp.train.convergence`): PPO-RL {cell(conv['ppo'], 0)}, "
        f"JEDP-RL {cell(conv['jedp'], 0)}; ratio {cell(data.ratio, 2)} (paper 1.12M / 0.36M = 3.2). "
        f"NS after convergence: PPO-RL {cell(ns_after['ppo'])}, JEDP-RL {cell(ns_after['jedp'])} (paper 32.5 / 26).",
        "",
        "![NS after convergence](fig3b_navigation_steps.png)",
        "",
        "## Table I — training environment, targetlist_B",
        "",
        *_metrics_table(data, _table1, paper["table1"], 15000),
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
        table = _metrics_table(data, lambda s, c=cond: s["table2"][c], paper["table2"][cond], ym)
        md += [f"**{title}**", "", *table, ""]
    md += [
        "## Vessel — zero-shot and fine-tuned (targetlist_B)",
        "",
        "| Policy | zero-shot SR [%] | fine-tuned SR [%] | SR upper / lower (fine-tuned) | upper:lower ratio | "
        "best avg episode length |",
        "|---|---|---|---|---|---|",
    ]
    for m in METHODS:
        up, lo = data.branch_sr(m, "finetuned", "upper"), data.branch_sr(m, "finetuned", "lower")
        ratios = [u / lw if lw else float("nan") for u, lw in zip(up, lo, strict=True)]
        md.append(
            f"| {LABEL[m]} | {cell(data.zero_shot[m])} | {cell(data.finetuned[m])} | {cell(up)} / {cell(lo)} | "
            f"{cell(ratios, 2)} | {cell(data.best_len[m])} |"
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
    for s in data.seeds:
        for k, r in s["runs"].items():
            md.append(f"| seed {s['seed']} {k} | `{Path(r).relative_to(out) if Path(r).is_relative_to(out) else r}` |")
    md += [
        "",
        "Evaluation JSONs (config and code version inside) are under `evals/`; `state.json` maps stages to "
        "their outputs.",
        "",
    ]
    return md


_STYLE = (
    "body{font-family:sans-serif;max-width:1100px;margin:auto;padding:0 1em}"
    "table{border-collapse:collapse;margin:.5em 0}th,td{border:1px solid #ccc;padding:3px 6px}"
    "th{background:#f3f3f3}img{max-width:100%}code{background:#f3f3f3;padding:0 2px}"
)


def render_html(md: list[str]) -> str:
    """The report's Markdown as a standalone HTML page (CommonMark + GitHub tables, raw HTML not passed through)."""
    from markdown_it import MarkdownIt

    body = MarkdownIt("commonmark", {"html": False}).enable("table").render("\n".join(md))
    head = f"<meta charset='utf-8'><title>JEDP-RL report</title><style>{_STYLE}</style>"
    return f"<!doctype html><html><head>{head}</head><body>\n{body}</body></html>\n"


def _write_html(out: Path, md: list[str]) -> None:
    (out / "report.html").write_text(render_html(md))
