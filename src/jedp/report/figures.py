"""Figures: rollouts, training curves, bar charts. Matplotlib with the Agg backend (headless)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def set_rate_ylim(ax, values: Iterable[float], full: float = 1.0) -> None:
    """Start a rate axis at 0 and show at least its full scale (``full``: 1 or 100 %).

    Rates are never negative, yet an all-zero panel gets matplotlib's default window of -0.04 to 0.04; a
    fixed 0-to-full axis also makes panels comparable. 5 % headroom keeps a curve at the top off the frame.
    """
    finite = [float(v) for v in values if v is not None and np.isfinite(v)]
    ax.set_ylim(0.0, max([full, *finite]) * 1.05)


def annotate_bars(
    ax, xs: Iterable[float], values: Iterable[float], fmt: str = "{:.1f}", tops: Iterable[float] | None = None
) -> None:
    """Write each bar's value above it (above ``tops``, e.g. its error bar's upper end, where given, so that the
    two do not collide), or "n/a" at its base where the value is missing: a NaN bar is drawn as nothing, which
    would otherwise leave a legend entry with no bar and no explanation."""
    values = list(values)
    tops = list(tops) if tops is not None else values
    for x, v, top in zip(xs, values, tops, strict=True):
        ok = v is not None and np.isfinite(v)
        y = (top if top is not None and np.isfinite(top) else v) if ok else 0.0
        ax.text(x, y, fmt.format(v) if ok else "n/a", ha="center", va="bottom", fontsize=8)


def try_render(env, camera: str | None = None) -> np.ndarray | None:
    """A rendered frame, or None where no GL context can be made (headless machine without EGL/OSMesa)."""
    try:
        return env.render_rgb(camera)
    except Exception:
        return None


def plot_rollout(env, paths, episodes, out: Path, title: str = "") -> Path:
    """Side (x-z) and top (x-y) views of tip paths, targets and wall patches, plus a rendered frame."""
    frame = try_render(env)
    ncols = 3 if frame is not None else 2
    fig, axes = plt.subplots(1, ncols, figsize=(5.2 * ncols, 4.6))
    walls = env.physics.data.geom_xpos[env.physics.model.geom_bodyid > 0] * 1e3
    for ax, (i, j, name) in zip(axes[:2], [(0, 2, "side (x-z)"), (0, 1, "top (x-y)")], strict=True):
        ax.scatter(walls[:, i], walls[:, j], s=4, c="#d88", alpha=0.25, label="wall / robot geoms")
        for k, (p, ep) in enumerate(zip(paths, episodes, strict=True)):
            if len(p) == 0:
                continue
            color = f"C{k % 10}"
            ax.plot(p[:, i], p[:, j], "-", color=color, lw=1.4)
            tgt = env.target_positions_mm[ep.target_index]
            ax.plot(
                tgt[i],
                tgt[j],
                "*",
                color=color,
                ms=12,
                mec="k",
                label=f"target {ep.target_index} ({'hit' if ep.success else 'miss'})",
            )
            ax.plot(p[0, i], p[0, j], "o", color="k", ms=4)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel(("z" if j == 2 else "y") + " (mm)")
        ax.set_title(name)
        ax.set_aspect("equal")
    axes[0].legend(fontsize=7, loc="lower left")
    if frame is not None:
        axes[2].imshow(frame)
        axes[2].axis("off")
        axes[2].set_title("MuJoCo render (last state)")
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
