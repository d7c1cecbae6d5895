"""The study's figures: Fig. 3a/3b (training in the training anatomy) and Fig. 5a-c (transfer)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from jedp.methods import get_method
from jedp.report.figures import annotate_bars, set_rate_ylim
from jedp.report.stats import Interval, band, interval
from jedp.report.study_data import StudyData, curve, table1, vessel_finetuned, vessel_zero_shot
from jedp.runs.convergence import smooth
from jedp.runs.learning import THRESHOLDS, smooth_success

#: Points of the common step grid the seeds' curves are interpolated to.
GRID_POINTS = 200


def smoothed(values: np.ndarray, key: str) -> np.ndarray:
    """The success flag as the plateau rule smooths it (``jedp.runs.learning``); other keys over 5 % of the
    episodes (at least 10)."""
    return smooth_success(values)[0] if key == "success" else smooth(values, max(10, len(values) // 20))


def seed_curves(runs: list[str], key: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(grid, seeds x grid) of the runs' smoothed ``key`` on a common step grid; None without episodes.

    The grid spans the steps every run reached (the overlap), so no seed's curve is extrapolated.
    """
    curves = []
    for run in runs:
        st, v = curve(run, key)
        if len(st):
            curves.append((st, smoothed(v, key)))
    if not curves:
        return None
    lo, hi = max(st.min() for st, _ in curves), min(st.max() for st, _ in curves)
    if lo > hi:  # no common range: fall back to the first run's
        lo, hi = curves[0][0].min(), curves[0][0].max()
    grid = np.linspace(lo, hi, GRID_POINTS)
    return grid, np.array([np.interp(grid, st, s) for st, s in curves])


def plot_curves(
    ax, runs_by_method: dict[str, list[str]], key: str, ylabel: str, *, rate: bool = False, per_seed: bool = False
) -> None:
    """Smoothed ``key`` against steps per method: the mean over seeds and, with >= 2 seeds, its 95 % band over
    seeds (``jedp.report.stats.band``); ``per_seed``: each seed's curve too, thin; ``rate``: a 0-1 quantity.
    Labels and colours: the registry."""
    plotted: list[float] = []
    for m, runs in runs_by_method.items():
        method = get_method(m)
        got = seed_curves(runs, key)
        if got is None:
            continue
        grid, y = got
        mean, lo, hi = band(y)
        plotted.append(float(max(mean.max() if hi is None else hi.max(), y.max() if per_seed else -np.inf)))
        ax.plot(grid, mean, color=method.color, label=method.label, lw=2)
        if lo is not None:
            ax.fill_between(grid, lo, hi, color=method.color, alpha=0.2, lw=0)
        if per_seed and len(y) > 1:
            for row in y:
                ax.plot(grid, row, color=method.color, lw=0.6, alpha=0.5)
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


def _xticks(ax, x: np.ndarray, labels: list[str]) -> None:
    """Method names under the bars, slanted where more than two would crowd each other."""
    ax.set_xticks(x, labels, rotation=20 if len(labels) > 2 else 0, ha="right" if len(labels) > 2 else "center")


def _bars(ax, x: np.ndarray, ivs: list[Interval], width: float, **kw) -> list[float]:
    """Bars of the means, with 95 % CI error bars where there are >= 2 seeds; returns the means."""
    means = [iv[0] for iv in ivs]
    err = np.array([[m - lo, hi - m] if np.isfinite(lo) else [0.0, 0.0] for m, lo, hi in ivs]).T.reshape(2, -1)
    ax.bar(x, means, width, yerr=err if np.any(err) else None, capsize=3, **kw)
    return means


_THRESHOLD_MARKERS = dict(zip(THRESHOLDS, ("o", "^", "*"), strict=False))


def fig3a(data: StudyData):
    """Fig. 3a: training SR per seed (thin), its mean and 95 % band over seeds, the SR thresholds (dotted)
    and every seed's first step at each (markers), with the convergence steps of runs at plateau (ticks);
    beside it the episode reward."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    ax = axes[0]
    plot_curves(ax, data.runs, "success", "training success rate (smoothed)", rate=True, per_seed=True)
    for t, marker in _THRESHOLD_MARKERS.items():
        ax.axhline(t, color="gray", ls=":", lw=0.8)
        for m in data.methods:
            hits = [lr.reached[t] for lr in data.learning[m] if lr is not None and lr.reached[t] is not None]
            ax.plot(hits, [t] * len(hits), marker, color=get_method(m).color, ms=6, mec="k", mew=0.5, ls="none")
    for m in data.methods:
        for step in (c for c in data.conv[m] if c is not None):
            ax.axvline(step, color=get_method(m).color, ls="--", lw=0.8)
    ax.set_title("Fig. 3a: training SR per seed; markers: first step at SR 0.5 / 0.8 / 0.9", fontsize=9)
    plot_curves(axes[1], data.runs, "reward", "episode reward (smoothed)")
    axes[1].set_title("episode reward", fontsize=9)
    bands = "bands: 95 % interval over seeds; " if data.n_seeds > 1 else ""
    fig.suptitle(f"Training in the stomach ({bands}dashed: convergence of runs at plateau)", fontsize=10)
    return fig


#: Line styles of the controllers' reference lines (a controller has no registry colour: it is no learner).
CONTROLLER_STYLES = (("black", ":"), ("dimgray", "--"), ("gray", "-."), ("silver", ":"))


def _controller_lines(ax, data: StudyData, getter, key: str, what: str) -> None:
    """Each controller's mean ``key`` over seeds as a horizontal reference line, labelled."""
    for c, (color, ls) in zip(data.controllers, CONTROLLER_STYLES, strict=False):
        mean = interval(data.scores(getter, c, key))[0]
        if np.isfinite(mean):
            ax.axhline(mean, color=color, ls=ls, lw=1.2, label=f"controller {c}: {what} {mean:.1f}")


def fig3b(data: StudyData, paper: dict):
    """Fig. 3b: navigation steps after convergence, ours (value or n/a above each bar and its interval) beside
    the paper's, with the controllers' Table I NS as reference lines."""
    from matplotlib.patches import Patch

    fig, ax = plt.subplots(figsize=(max(6.0, 1.4 * len(data.methods) + 2), 4.2))
    labels, colors = _labels_colors(data.methods)
    x = np.arange(len(data.methods))
    ivs = [interval(data.ns_after[m]) for m in data.methods]
    ours = _bars(ax, x - 0.2, ivs, 0.4, color=colors)
    annotate_bars(ax, x - 0.2, ours, tops=[hi for _, _, hi in ivs])
    theirs = [paper["ns_after_convergence"].get(m, float("nan")) for m in data.methods]
    ax.bar(x + 0.2, theirs, 0.4, color="gray")
    _controller_lines(ax, data, table1, "NS", "Table I NS")
    _xticks(ax, x, labels)
    ax.set_ylabel("NS [RL steps], successful episodes")
    ax.set_title("Fig. 3b: NS after convergence (ours: last 20 % of training)", fontsize=10)
    handles = [
        Patch(facecolor="white", edgecolor="black", label="ours (the method's colour)"),
        Patch(facecolor="gray", label="paper"),
        *ax.get_legend_handles_labels()[0],
    ]
    ax.legend(handles=handles, fontsize=8)
    return fig


def fig5(data: StudyData):
    """Fig. 5a-c: fine-tuning curves in the vessel, best average episode length, zero-shot vs fine-tuned SR, with the
    controllers' zero-shot SR as reference lines."""
    from matplotlib.patches import Patch

    fig, axes = plt.subplots(1, 3, figsize=(15 + max(0, len(data.methods) - 2), 4))
    labels, colors = _labels_colors(data.methods)
    x = np.arange(len(data.methods))
    plot_curves(axes[0], data.vessel_runs, "reward", "episode reward (smoothed)")
    axes[0].set_title("Fig. 5a: fine-tuning in the vessel")
    _bars(axes[1], x, [interval(data.best_len[m]) for m in data.methods], 0.8, color=colors)
    _xticks(axes[1], x, labels)
    axes[1].set_ylabel("best average episode length [RL steps]")
    axes[1].set_title("Fig. 5b: best average episode length")
    zs = [interval(data.scores(vessel_zero_shot, m, "SR")) for m in data.methods]
    ft = [interval(data.scores(vessel_finetuned, m, "SR")) for m in data.methods]
    zero_shot = _bars(axes[2], x - 0.2, zs, 0.4, label="zero-shot", color="lightgray", edgecolor=colors, linewidth=2)
    finetuned = _bars(axes[2], x + 0.2, ft, 0.4, label="fine-tuned", color=colors)
    _controller_lines(axes[2], data, vessel_zero_shot, "SR", "zero-shot SR")
    set_rate_ylim(axes[2], zero_shot + finetuned, full=100.0)
    _xticks(axes[2], x, labels)
    axes[2].set_ylabel("SR on vessel targetlist_B (%)")
    axes[2].set_title("Fig. 5c: zero-shot vs fine-tuned SR")
    handles = [
        Patch(facecolor="lightgray", edgecolor="black", linewidth=2, label="zero-shot (edge: the method's colour)"),
        Patch(facecolor="white", edgecolor="black", label="fine-tuned (the method's colour)"),
        *[h for h, lab in zip(*axes[2].get_legend_handles_labels(), strict=True) if lab.startswith("controller")],
    ]
    axes[2].legend(handles=handles, fontsize=8, loc="upper left")
    return fig
