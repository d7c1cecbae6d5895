"""The study's figures: Fig. 3a/3b (training in the training anatomy) and Fig. 5a-c (transfer)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from jedp.methods import get_method
from jedp.report.figures import annotate_bars, set_rate_ylim
from jedp.report.stats import bootstrap_ci
from jedp.report.study_data import StudyData, curve
from jedp.runs.convergence import smooth


def plot_curves(
    ax, runs_by_method: dict[str, list[str]], key: str, ylabel: str, conv=None, *, rate: bool = False
) -> None:
    """Smoothed ``key`` against steps, mean over runs (band: min-max) per method; ``rate``: a 0-1 quantity."""
    plotted: list[float] = []
    for m, runs in runs_by_method.items():
        method = get_method(m)
        grid = None
        ys = []
        for run in runs:
            st, v = curve(run, key)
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
        ax.plot(grid, y.mean(0), color=method.color, label=method.label)
        if len(ys) > 1:
            ax.fill_between(grid, y.min(0), y.max(0), color=method.color, alpha=0.2)
        if conv and m in conv and conv[m] is not None:
            ax.axvline(conv[m], color=method.color, ls="--", lw=1)
    if rate:
        set_rate_ylim(ax, plotted)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.legend()
    ax.grid(alpha=0.3)


def write_figures(out: Path, data: StudyData, paper: dict) -> None:
    """Fig. 3a (training curves), Fig. 3b (NS after convergence) and Fig. 5a-c (vessel)."""
    for name, fig in (
        ("fig3a_training_curves.png", fig3a(data)),
        ("fig3b_navigation_steps.png", fig3b(data, paper)),
        ("fig5_vessel.png", fig5(data)),
    ):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)


def _labels_colors(methods) -> tuple[list[str], list[str]]:
    return [get_method(m).label for m in methods], [get_method(m).color for m in methods]


def fig3a(data: StudyData):
    """Fig. 3a: training curves in the training anatomy, beside the training success rate."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    plot_curves(axes[0], data.runs, "reward", "episode reward (smoothed)", {m: data.conv[m][0] for m in data.methods})
    axes[0].set_title("Fig. 3a: training in the stomach (dashed: convergence, seed 0)")
    plot_curves(axes[1], data.runs, "success", "success rate (smoothed)", rate=True)
    axes[1].set_title("training success rate")
    return fig


def fig3b(data: StudyData, paper: dict):
    """Fig. 3b: navigation steps after convergence, ours (value or n/a written on each bar) beside the paper's."""
    fig, ax = plt.subplots(figsize=(5, 4))
    labels, colors = _labels_colors(data.methods)
    x = np.arange(len(data.methods))
    ours = [bootstrap_ci(data.ns_after[m])[0] for m in data.methods]
    ax.bar(x - 0.2, ours, 0.4, label="ours", color=colors)
    annotate_bars(ax, x - 0.2, ours)
    theirs = [paper["ns_after_convergence"].get(m, float("nan")) for m in data.methods]
    ax.bar(x + 0.2, theirs, 0.4, label="paper", color="gray")
    ax.set_xticks(x, labels)
    ax.set_ylabel("navigation steps after convergence")
    ax.set_title("Fig. 3b: NS after convergence")
    ax.legend()
    return fig


def fig5(data: StudyData):
    """Fig. 5a-c: fine-tuning curves in the vessel, best average episode length, zero-shot vs fine-tuned SR."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    labels, colors = _labels_colors(data.methods)
    x = np.arange(len(data.methods))
    plot_curves(axes[0], data.vessel_runs, "reward", "episode reward (smoothed)")
    axes[0].set_title("Fig. 5a: fine-tuning in the vessel")
    axes[1].bar(x, [bootstrap_ci(data.best_len[m])[0] for m in data.methods], color=colors)
    axes[1].set_xticks(x, labels)
    axes[1].set_ylabel("best average episode length")
    axes[1].set_title("Fig. 5b: best average episode length")
    zero_shot = [bootstrap_ci(data.zero_shot[m])[0] for m in data.methods]
    finetuned = [bootstrap_ci(data.finetuned[m])[0] for m in data.methods]
    axes[2].bar(x - 0.2, zero_shot, 0.4, label="zero-shot", color="lightgray", edgecolor=colors, linewidth=2)
    axes[2].bar(x + 0.2, finetuned, 0.4, label="fine-tuned", color=colors)
    set_rate_ylim(axes[2], zero_shot + finetuned, full=100.0)
    axes[2].set_xticks(x, labels)
    axes[2].set_ylabel("SR on vessel targetlist_B (%)")
    axes[2].set_title("Fig. 5c: zero-shot vs fine-tuned SR")
    axes[2].legend()
    return fig
