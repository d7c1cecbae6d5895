"""``jedp evaluate``: a trained policy over the paper's 10,000-step data-acquisition sequence."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from jedp.evaluate.metrics import per_branch, per_target, summarize
from jedp.evaluate.rollout import run_sequence


class TrainedPolicy:
    """A saved SB3 policy with its frozen observation normalization, acting deterministically."""

    def __init__(self, run_dir: str | Path) -> None:
        import pickle

        from jedp.train.runner import load_ppo

        self.run_dir = Path(run_dir)
        if not (self.run_dir / "model.zip").exists():
            raise FileNotFoundError(f"{self.run_dir} has no model.zip (not a finished training run)")
        self.model = load_ppo(self.run_dir / "model.zip")
        self.obs_shape = self.model.observation_space.shape
        self._rms = None
        vn = self.run_dir / "vecnormalize.pkl"
        if vn.exists():
            try:
                with vn.open("rb") as fh:
                    norm = pickle.load(fh)
            except (pickle.UnpicklingError, EOFError, AttributeError, ValueError) as exc:
                raise ValueError(f"{vn} is truncated or corrupt ({type(exc).__name__}: {exc})") from None
            self._rms, self._clip, self._eps = norm.obs_rms, norm.clip_obs, norm.epsilon

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self._rms is None:
            return obs
        z = (obs - self._rms.mean) / np.sqrt(self._rms.var + self._eps)
        return np.clip(z, -self._clip, self._clip).astype(np.float32)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(self.normalize(obs), deterministic=True)
        return action


def make_eval_env(run_dir: str | Path, env_id: str | None = None, **env_kwargs: Any) -> tuple[gym.Env, dict]:
    """The env a run's policy expects (with the Jacobian wrapper for JEDP-RL runs), under new conditions."""
    import jedp  # noqa: F401
    from jedp.jacobian import JacobianExploration
    from jedp.train.runner import load_run_config

    cfg = load_run_config(run_dir)
    env_id = env_id or cfg.env_id
    kwargs = {k: v for k, v in cfg.env_kwargs.items() if k != "target_list"}
    kwargs.update({k: v for k, v in env_kwargs.items() if v is not None})
    env = gym.make(env_id, **kwargs)
    if cfg.method == "jedp":
        env = JacobianExploration(env, **cfg.jacobian)
    return env, {"method": cfg.method, "env_id": env_id, "env_kwargs": kwargs, "train_env_id": cfg.env_id}


def code_version() -> str:
    import jedp

    try:
        rev = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return f"jedp {jedp.__version__}" + (f" ({rev})" if rev else "")


def evaluate_run(
    run_dir: str | Path,
    *,
    env_id: str | None = None,
    target_list: str = "B",
    total_steps: int = 10_000,
    young_modulus: float | None = None,
    peristalsis_scale: float | None = None,
    tissue_young_modulus: float | None = None,
    seed: int = 0,
    out: str | Path | None = None,
    progress: bool = True,
    on_step=None,
) -> dict[str, Any]:
    """Evaluate ``run_dir``'s final policy; write and return the JSON result."""
    from jedp.train.runner import check_observation_compatible

    if total_steps <= 0:
        raise ValueError(f"--steps must be > 0, got {total_steps}")
    policy = TrainedPolicy(run_dir)
    env, meta = make_eval_env(
        run_dir,
        env_id,
        target_list=target_list,
        young_modulus=young_modulus,
        peristalsis_scale=peristalsis_scale,
        tissue_young_modulus=tissue_young_modulus,
    )
    check_observation_compatible(policy.obs_shape, env.observation_space.shape, str(run_dir))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total_steps, desc=f"evaluate {Path(run_dir).name[:40]}", unit="step", leave=False)
    hook = bar.update if bar else on_step
    result = run_sequence(env, policy, total_steps=total_steps, seed=seed, progress=hook)
    if bar:
        bar.close()
    env.close()
    episodes = result.episodes
    out_dict: dict[str, Any] = {
        "run_dir": str(run_dir),
        "method": meta["method"],
        "env_id": meta["env_id"],
        "train_env_id": meta["train_env_id"],
        "target_list": target_list,
        "env_kwargs": {k: v for k, v in meta["env_kwargs"].items()},
        "total_steps": total_steps,
        "steps_run": result.steps_run,
        "incomplete_steps": result.incomplete_steps,
        "seed": seed,
        "code_version": code_version(),
        "overall": summarize(episodes),
        "per_target": {str(k): v for k, v in per_target(episodes).items()},
        "episodes": [e.to_dict() for e in episodes],
    }
    if any(e.branch for e in episodes):
        out_dict["per_branch"] = per_branch(episodes)
    if out is None:
        tag = (
            f"{meta['env_id'].replace('/', '-')}__{target_list}__E{young_modulus or 'def'}"
            f"__P{peristalsis_scale or 'def'}__T{tissue_young_modulus or 'def'}"
        )
        out = Path(run_dir) / "eval" / f"{tag}__s{seed}.json"
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out_dict, indent=1, default=float))
    os.replace(tmp, out)
    out_dict["json_path"] = str(out)
    return out_dict


def print_report(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"{result['method']} on {result['env_id']} (targetlist_{result['target_list']}, "
        f"{result['steps_run']} steps)"
    )
    for col in ("target", "episodes", "SR %", "AE mm", "NS", "TL mm", "TL probe mm"):
        table.add_column(col, justify="right")

    def row(name: str, m: dict) -> None:
        table.add_row(
            name,
            str(m["episodes"]),
            f"{m['SR']:.1f}",
            f"{m['AE']:.2f}",
            f"{m['NS']:.1f}",
            f"{m['TL']:.1f}",
            f"{m['TL_probe']:.1f}",
        )

    for k, m in result["per_target"].items():
        row(k, m)
    row("overall", result["overall"])
    console = Console()
    console.print(table)
    if "per_branch" in result:
        pb = result["per_branch"]
        console.print(
            f"SR upper {pb['upper']['SR']:.1f} %, lower {pb['lower']['SR']:.1f} %, "
            f"ratio {pb['ratio']['upper_to_lower_SR']:.2f}"
        )
    console.print(f"written to {result.get('json_path')}")
