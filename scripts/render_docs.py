"""Render the pictures of both environments committed under docs/ (headless: MUJOCO_GL=egl)."""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import matplotlib

import jedp  # noqa: F401  (registers the envs, selects headless GL)
from jedp.controllers import make_controller

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="docs")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for env_id, name, target in (("JEDP/Stomach-v0", "stomach", 2), ("JEDP/Vessel-v0", "vessel", 1)):
        env = gym.make(env_id, render_mode="rgb_array", width=800, height=600)
        policy = make_controller("jacobian", env)
        obs, _ = env.reset(seed=0, options={"target_index": target})
        start = {cam: env.unwrapped.render_rgb(cam) for cam in ("side", "top")}
        for _ in range(150):
            obs, _, term, trunc, info = env.step(policy(obs))
            if term or trunc:
                break
        end = {cam: env.unwrapped.render_rgb(cam) for cam in ("side", "top")}
        fig, axes = plt.subplots(2, 2, figsize=(12, 9))
        for row, (label, frames) in enumerate((("initial pose", start), ("tip at the target", end))):
            for col, cam in enumerate(("side", "top")):
                axes[row, col].imshow(frames[cam])
                axes[row, col].set_title(f"{env_id}: {label}, {cam} view")
                axes[row, col].axis("off")
        fig.suptitle(
            f"{env_id} - endoscope (blue passive section, orange bending section), compliant wall patches, "
            f"green zone and target\n(reached: {info['is_success']}, error {info['distance_mm']:.1f} mm, "
            "Jacobian resolved-rate controller)"
        )
        fig.tight_layout()
        fig.savefig(out / f"{name}.png", dpi=90)
        plt.close(fig)
        env.close()
        print(f"wrote {out / (name + '.png')}")


if __name__ == "__main__":
    main()
