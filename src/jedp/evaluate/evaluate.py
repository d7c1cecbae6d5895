"""``jedp evaluate``: a trained policy, or a registered controller, over the paper's 10,000-step sequence."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from jedp.anatomies import anatomy_of_env
from jedp.evaluate.metrics import DISTINCT_TIP_MM, per_branch, per_target, summarize
from jedp.evaluate.rollout import Policy, run_sequence
from jedp.methods import get_method
from jedp.runs import folder
from jedp.runs.config import check_steps
from jedp.runs.machine import machine_info


class TrainedPolicy:
    """A saved policy (loaded through its method) with its frozen observation normalization, deterministic.

    A recurrent method's policy (``Method.recurrent``, e.g. Recurrent-PPO) carries its LSTM state from step to
    step of an episode; :meth:`reset` (called at every episode start by ``run_episode``) starts it afresh.
    """

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = folder.check_trained_run(run_dir)
        method = folder.load_run_config(self.run_dir).method
        self.recurrent = get_method(method).recurrent
        self.model = folder.load_model(self.run_dir, method)
        self.obs_shape = self.model.observation_space.shape
        self._rms = None
        norm = folder.load_normalization(self.run_dir / "vecnormalize.pkl")
        if norm is not None:
            self._rms, self._clip, self._eps = norm.obs_rms, norm.clip_obs, norm.epsilon
        self.reset()

    def reset(self) -> None:
        """A new episode: a recurrent policy's next step starts from a fresh LSTM state."""
        self._state = None
        self._episode_start = np.ones((1,), dtype=bool)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self._rms is None:
            return obs
        z = (obs - self._rms.mean) / np.sqrt(self._rms.var + self._eps)
        return np.clip(z, -self._clip, self._clip).astype(np.float32)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if not self.recurrent:
            action, _ = self.model.predict(self.normalize(obs), deterministic=True)
            return action
        action, self._state = self.model.predict(
            self.normalize(obs), state=self._state, episode_start=self._episode_start, deterministic=True
        )
        self._episode_start = np.zeros((1,), dtype=bool)
        return action


def make_eval_env(run_dir: str | Path, env_id: str | None = None, **env_kwargs: Any) -> tuple[gym.Env, dict]:
    """The env a run's policy expects (wrapped as its method wraps it), under new conditions."""
    import jedp  # noqa: F401

    cfg = folder.load_run_config(run_dir)
    env_id = env_id or cfg.env_id
    kwargs = {k: v for k, v in cfg.env_kwargs.items() if k != "target_list"}
    kwargs.update({k: v for k, v in env_kwargs.items() if v is not None})
    env = get_method(cfg.method).make_env(env_id, kwargs, cfg.jacobian)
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


def _conditions(young_modulus, peristalsis_scale, tissue_young_modulus, tip_noise_mm=None) -> dict[str, float | None]:
    out = {
        "young_modulus": young_modulus,
        "peristalsis_scale": peristalsis_scale,
        "tissue_young_modulus": tissue_young_modulus,
    }
    if tip_noise_mm is not None:  # only when given: the names and records of noise-free evaluations stay as they were
        out["tip_noise_mm"] = tip_noise_mm
    return out


def _default_out(folder_: Path, env_id: str, target_list: str, conditions: dict, seed: int) -> Path:
    c = conditions
    tag = (
        f"{env_id.replace('/', '-')}__{target_list}__E{c['young_modulus'] or 'def'}"
        f"__P{c['peristalsis_scale'] or 'def'}__T{c['tissue_young_modulus'] or 'def'}"
        + (f"__N{c['tip_noise_mm']:g}" if c.get("tip_noise_mm") is not None else "")
    )
    return folder_ / f"{tag}__s{seed}.json"


def _run_and_write(
    env: gym.Env,
    policy: Policy,
    record: dict[str, Any],
    *,
    total_steps: int,
    seed: int,
    out: Path,
    progress: bool,
    on_step,
    label: str,
) -> dict[str, Any]:
    """The shared back half of an evaluation: the sequence, its metrics, the JSON (written atomically)."""
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total_steps, desc=f"evaluate {label[:40]}", unit="step", leave=False)
    hook = bar.update if bar else on_step
    result = run_sequence(env, policy, total_steps=total_steps, seed=seed, progress=hook)
    if bar:
        bar.close()
    env.close()
    episodes = result.episodes
    out_dict: dict[str, Any] = {
        **record,
        "total_steps": total_steps,
        "steps_run": result.steps_run,
        "incomplete_steps": result.incomplete_steps,
        "seed": seed,
        "code_version": code_version(),
        "machine": machine_info(),
        "distinct_tip_resolution_mm": DISTINCT_TIP_MM,
        "overall": summarize(episodes),
        "per_target": {str(k): v for k, v in per_target(episodes).items()},
        "episodes": [e.to_dict() for e in episodes],
    }
    if any(e.branch for e in episodes):
        out_dict["per_branch"] = per_branch(episodes, anatomy_of_env(record["env_id"]).branches)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out_dict, indent=1, default=float))
    os.replace(tmp, out)
    out_dict["json_path"] = str(out)
    return out_dict


def evaluate_run(
    run_dir: str | Path,
    *,
    env_id: str | None = None,
    target_list: str = "B",
    total_steps: int = 10_000,
    young_modulus: float | None = None,
    peristalsis_scale: float | None = None,
    tissue_young_modulus: float | None = None,
    tip_noise_mm: float | None = None,
    seed: int = 0,
    out: str | Path | None = None,
    progress: bool = True,
    on_step=None,
) -> dict[str, Any]:
    """Evaluate ``run_dir``'s final policy; write and return the JSON result."""
    check_steps(total_steps)
    policy = TrainedPolicy(run_dir)
    conditions = _conditions(young_modulus, peristalsis_scale, tissue_young_modulus, tip_noise_mm)
    env, meta = make_eval_env(run_dir, env_id, target_list=target_list, **conditions)
    folder.check_observation_compatible(policy.obs_shape, env.observation_space.shape, str(run_dir))
    record = {
        "run_dir": str(run_dir),
        "method": meta["method"],
        "env_id": meta["env_id"],
        "train_env_id": meta["train_env_id"],
        "target_list": target_list,
        "env_kwargs": dict(meta["env_kwargs"]),
    }
    out = (
        Path(out)
        if out is not None
        else _default_out(Path(run_dir) / "eval", meta["env_id"], target_list, conditions, seed)
    )
    return _run_and_write(
        env,
        policy,
        record,
        total_steps=total_steps,
        seed=seed,
        out=out,
        progress=progress,
        on_step=on_step,
        label=Path(run_dir).name,
    )


def evaluate_controller(
    controller: str,
    *,
    env_id: str,
    target_list: str = "B",
    total_steps: int = 10_000,
    young_modulus: float | None = None,
    peristalsis_scale: float | None = None,
    tissue_young_modulus: float | None = None,
    tip_noise_mm: float | None = None,
    seed: int = 0,
    out: str | Path | None = None,
    progress: bool = True,
    on_step=None,
) -> dict[str, Any]:
    """Evaluate a registered controller (``jedp.controllers``) over the same sequence as a trained policy."""
    import jedp  # noqa: F401
    from jedp.controllers import make_controller

    check_steps(total_steps)
    conditions = _conditions(young_modulus, peristalsis_scale, tissue_young_modulus, tip_noise_mm)
    kwargs = {k: v for k, v in conditions.items() if v is not None}
    env = gym.make(env_id, target_list=target_list, **kwargs)
    policy = make_controller(controller, env)
    record = {
        "run_dir": None,
        "method": None,
        "controller": controller,
        "env_id": env_id,
        "train_env_id": None,
        "target_list": target_list,
        "env_kwargs": kwargs,
    }
    out = (
        Path(out)
        if out is not None
        else _default_out(Path("reports") / "eval" / controller, env_id, target_list, conditions, seed)
    )
    return _run_and_write(
        env,
        policy,
        record,
        total_steps=total_steps,
        seed=seed,
        out=out,
        progress=progress,
        on_step=on_step,
        label=controller,
    )


def print_report(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    who = result["method"] or result.get("controller")
    table = Table(
        title=f"{who} on {result['env_id']} (targetlist_{result['target_list']}, {result['steps_run']} steps)"
    )
    table.add_column("target", justify="right", min_width=7)  # "overall" stays whole in an 80-column console
    for col in ("eps", "distinct", "SR %", "AE mm", "NS", "NT s", "TL mm", "probe mm", "TL/dec mm"):
        table.add_column(col, justify="right")

    def row(name: str, m: dict) -> None:
        # .get: a result JSON written before distinct_episodes / TL_decision existed still prints.
        distinct = m.get("distinct_episodes")
        table.add_row(
            name,
            str(m["episodes"]),
            "-" if distinct is None else str(distinct),
            f"{m['SR']:.1f}",
            f"{m['AE']:.2f}",
            f"{m['NS']:.1f}",
            f"{m.get('NT', float('nan')):.2f}",
            f"{m['TL']:.1f}",
            f"{m['TL_probe']:.1f}",
            f"{m.get('TL_decision', float('nan')):.1f}",
        )

    for k, m in result["per_target"].items():
        row(k, m)
    row("overall", result["overall"])
    console = Console()
    console.print(table)
    console.print(
        "NT: simulated seconds to success, probes included. "
        "distinct: episodes with different trajectories (target and final tip to "
        f"{result.get('distinct_tip_resolution_mm', DISTINCT_TIP_MM)} mm). TL: tip path summed every substep, "
        "probes' share in probe; TL/dec: sampled once per RL decision"
    )
    if "per_branch" in result:
        pb = dict(result["per_branch"])
        ratio = pb.pop("ratio", {})
        parts = [f"SR {b} {m['SR']:.1f} %" for b, m in pb.items()]
        parts += [f"{k.replace('_SR', '').replace('_to_', ':')} ratio {v:.2f}" for k, v in ratio.items()]
        console.print(", ".join(parts))
    console.print(f"written to {result.get('json_path')}")
