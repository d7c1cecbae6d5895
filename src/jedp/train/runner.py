"""Phase 2 of JEDP-RL: PPO training of PPO-RL and JEDP-RL, with resumable run folders.

A run folder ``runs/{env}__{method}__{seed}__{time}/`` holds:

| file                 | content                                                             |
|----------------------|---------------------------------------------------------------------|
| ``config.yaml``      | the resolved ``TrainConfig`` and hyperparameters, package versions  |
| ``command.txt``      | the exact command line                                              |
| ``tb/``              | TensorBoard logs (incl. ``train/kl_target``, the adaptive delta)    |
| ``episodes.csv``     | one row per training episode: step, reward, length, success, path  |
| ``checkpoints/``     | atomic checkpoints (model + VecNormalize) and ``latest.json``        |
| ``model.zip``, ``vecnormalize.pkl`` | the final policy and its observation statistics      |
| ``convergence.json`` | steps to convergence (see ``jedp.train.convergence``)               |
| ``summary.json``     | steps, wall time and throughput                                     |
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import platform
import shlex
import sys
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

METHODS = ("ppo", "jedp")
VEC_ENVS = ("auto", "thread", "subproc", "dummy")


@dataclass
class TrainConfig:
    """Everything that defines a training run (saved as ``config.yaml`` in the run folder)."""

    method: str = "jedp"
    """``ppo`` (PPO-RL: 15-D observation) or ``jedp`` (JEDP-RL: observation augmented with vec(J))."""
    env_id: str = "JEDP/Stomach-v0"
    """Registered environment id."""
    steps: int = 100_000
    """Total environment steps (summed over the vectorized envs)."""
    seed: int = 0
    """Seed of PPO and of the environments (env i gets seed + i)."""
    n_envs: int = field(default_factory=lambda: os.cpu_count() or 1)
    """Parallel environments (SubprocVecEnv when > 1)."""
    out: str = "runs"
    """Parent folder of the run folder."""
    hyperparams: str | None = None
    """rl-zoo3-style YAML of PPO hyperparameters (default: jedp/data/ppo.yml)."""
    checkpoint_every: int = 20_000
    """Environment steps between atomic checkpoints."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for ``gym.make`` (e.g. young_modulus, peristalsis_scale, target_list)."""
    jacobian: dict[str, Any] = field(default_factory=lambda: {"delta": 0.05, "ridge": 0.01, "mode": "physical"})
    """JacobianExploration settings (used when method is ``jedp``)."""
    finetune_from: str | None = None
    """Run folder whose final model (and normalization) initializes this run."""
    vec_env: str = "auto"
    """``thread`` (envs stepped in parallel threads: MuJoCo releases the GIL), ``subproc`` (SB3's
    SubprocVecEnv, one process per env), ``dummy`` (sequential) or ``auto`` (thread when n_envs > 1)."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.steps <= 0:
            raise ValueError(f"steps must be > 0, got {self.steps}")
        if self.n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {self.n_envs}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")


def make_env(env_id: str, method: str, env_kwargs: dict[str, Any], jacobian: dict[str, Any]) -> gym.Env:
    """One training env: gym.make, the Jacobian wrapper for JEDP-RL, then SB3's Monitor."""
    from stable_baselines3.common.monitor import Monitor

    import jedp  # noqa: F401  (registers the ids in subprocesses)
    from jedp.jacobian import JacobianExploration

    env = gym.make(env_id, **env_kwargs)
    if method == "jedp":
        env = JacobianExploration(env, **jacobian)
    return Monitor(env, info_keywords=("is_success", "path_length_mm", "probe_path_mm", "distance_mm"))


def make_vec_env(cfg: TrainConfig, n_envs: int | None = None, seed: int | None = None):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from jedp.train.thread_vec_env import ThreadVecEnv

    n = n_envs or cfg.n_envs
    fns = [partial(make_env, cfg.env_id, cfg.method, cfg.env_kwargs, cfg.jacobian) for _ in range(n)]
    kind = cfg.vec_env if cfg.vec_env != "auto" else ("thread" if n > 1 else "dummy")
    venv = {"thread": ThreadVecEnv, "subproc": SubprocVecEnv, "dummy": DummyVecEnv}[kind](fns)
    venv.seed(cfg.seed if seed is None else seed)
    return venv


def _run_name(cfg: TrainConfig) -> str:
    return f"{cfg.env_id.replace('/', '-')}__{cfg.method}__{cfg.seed}__{int(time.time())}"


def _versions() -> dict[str, str]:
    import mujoco
    import stable_baselines3
    import torch

    import jedp

    return {
        "jedp": jedp.__version__,
        "mujoco": mujoco.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": str(torch.__version__),
        "gymnasium": gym.__version__,
        "python": platform.python_version(),
        "machine": f"{platform.platform()} ({os.cpu_count()} CPUs)",
    }


def _make_callbacks(hp: dict[str, Any]):
    out = []
    for name, kwargs in hp["callbacks"]:
        module, cls = name.rsplit(".", 1)
        out.append(getattr(importlib.import_module(module), cls)(**kwargs))
    return out


def check_observation_compatible(model_shape: tuple[int, ...], env_shape: tuple[int, ...], source: str) -> None:
    """Raise a clear error when a saved policy and an env disagree on the observation size."""
    if tuple(model_shape) != tuple(env_shape):

        def kind(n: int) -> str:
            return "PPO-RL, no Jacobian" if n == 15 else "JEDP-RL, with vec(J)"

        raise ValueError(
            f"the model in {source} expects {model_shape[0]}-D observations ({kind(model_shape[0])}) but this "
            f"environment gives {env_shape[0]}-D ({kind(env_shape[0])}): train/fine-tune/evaluate with the same "
            f"--method as the model was trained with"
        )


def load_run_config(run_dir: str | Path) -> TrainConfig:
    raw = yaml.safe_load((Path(run_dir) / "config.yaml").read_text())
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    return TrainConfig(**{k: v for k, v in raw["train"].items() if k in names})


def train(
    cfg: TrainConfig,
    *,
    resume: str | Path | None = None,
    progress_bar: bool = True,
    argv: list[str] | None = None,
    total_steps: int | None = None,
    on_start=None,
    on_step=None,
) -> Path:
    """Train a new run from ``cfg``, or continue ``resume`` (optionally to a new ``total_steps``).

    Returns the run folder.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecNormalize

    from jedp.train.callbacks import (
        Checkpoint,
        EpisodeLog,
        StepHook,
        latest_checkpoint,
        save_checkpoint,
        truncate_episodes,
    )
    from jedp.train.hyperparams import load_hyperparams

    # One intra-op thread: the policy is small, and idle OpenMP threads spin on the cores the env workers need
    # (2 threads made rollouts ~25 % slower on 2 cores).
    torch.set_num_threads(1)
    # The policy's Normal distribution re-validates its (always finite) arguments on every forward pass
    # otherwise: ~10 % of the per-step policy cost, on the critical path between env steps.
    torch.distributions.Distribution.set_default_validate_args(False)
    if resume is not None:
        run_dir = Path(resume)
        if not (run_dir / "config.yaml").exists():
            raise FileNotFoundError(f"{run_dir} is not a run folder (no config.yaml)")
        cfg = load_run_config(run_dir)
        done = (
            json.loads((run_dir / "summary.json").read_text())["num_timesteps"]
            if (run_dir / "summary.json").exists()
            else None
        )
        if total_steps is not None and total_steps != cfg.steps:
            cfg = dataclasses.replace(cfg, steps=int(total_steps))
            _update_config_steps(run_dir, cfg.steps)
        if done is not None and done >= cfg.steps:
            print(f"run {run_dir} is already complete ({done} steps)")
            return run_dir
    else:
        run_dir = Path(cfg.out) / _run_name(cfg)
        while run_dir.exists():  # two runs started within the same second
            time.sleep(1.0)
            run_dir = Path(cfg.out) / _run_name(cfg)
        run_dir.mkdir(parents=True)
    hp = load_hyperparams(cfg.env_id, cfg.hyperparams)
    if resume is None:
        resolved = {"train": _jsonable(dataclasses.asdict(cfg)), "hyperparams": _jsonable(hp), "versions": _versions()}
        (run_dir / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
        (run_dir / "command.txt").write_text(shlex.join(argv or sys.argv) + "\n")
    if on_start is not None:
        on_start(run_dir)

    venv = make_vec_env(cfg)
    ckpt = latest_checkpoint(run_dir) if resume is not None else None
    episodes_csv = run_dir / "episodes.csv"
    start_episode = 0
    if ckpt is not None:
        path, meta = ckpt
        venv = VecNormalize.load(str(path / "vecnormalize.pkl"), venv) if (path / "vecnormalize.pkl").exists() else venv
        model = PPO.load(path / "model.zip", env=venv, device="cpu", tensorboard_log=str(run_dir / "tb"))
        start_episode = truncate_episodes(episodes_csv, meta["num_timesteps"])
        if on_step is not None:
            on_step(int(model.num_timesteps))
        print(f"resuming {run_dir} from step {model.num_timesteps} ({start_episode} episodes kept)")
    elif cfg.finetune_from:
        src = Path(cfg.finetune_from)
        src_cfg = load_run_config(src)
        if src_cfg.method != cfg.method:
            raise ValueError(f"{src} was trained with --method {src_cfg.method}; fine-tune it with the same method")
        from stable_baselines3.common.save_util import load_from_zip_file

        data, _, _ = load_from_zip_file(src / "model.zip", device="cpu")
        check_observation_compatible(data["observation_space"].shape, venv.observation_space.shape, str(src))
        if (src / "vecnormalize.pkl").exists():
            venv = VecNormalize.load(str(src / "vecnormalize.pkl"), venv)
            venv.training = True
        model = PPO.load(src / "model.zip", env=venv, device="cpu", tensorboard_log=str(run_dir / "tb"))
        model.num_timesteps = 0
        model._jedp_kl_reference = None
        if "target_kl" in hp["ppo"]:
            model.target_kl = hp["ppo"]["target_kl"]
        model.set_random_seed(cfg.seed)
    else:
        if resume is not None:
            truncate_episodes(episodes_csv, 0) if episodes_csv.exists() else None
        if hp["normalize"]:
            venv = VecNormalize(venv, gamma=hp["ppo"].get("gamma", 0.99), **hp["normalize"])
        model = PPO(
            hp["policy"], venv, seed=cfg.seed, device="cpu", tensorboard_log=str(run_dir / "tb"), verbose=0, **hp["ppo"]
        )
    ep_log = EpisodeLog(episodes_csv, start_episode=start_episode)
    extra = [StepHook(on_step)] if on_step is not None else []
    callbacks = CallbackList([*_make_callbacks(hp), ep_log, Checkpoint(run_dir, cfg.checkpoint_every, ep_log), *extra])
    remaining = cfg.steps - int(model.num_timesteps)
    t0 = time.time()
    steps0 = int(model.num_timesteps)
    if remaining > 0:
        model.learn(
            total_timesteps=remaining,
            callback=callbacks,
            reset_num_timesteps=False,
            tb_log_name="ppo",
            progress_bar=progress_bar,
        )
    wall = time.time() - t0
    save_checkpoint(model, run_dir, episodes=ep_log.episode)
    _save_final(model, run_dir)
    write_convergence(run_dir)
    prev = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").exists() else {}
    summary = {
        "env_id": cfg.env_id,
        "method": cfg.method,
        "seed": cfg.seed,
        "num_timesteps": int(model.num_timesteps),
        "wall_s_this_session": round(wall, 2),
        "steps_per_s_this_session": round((int(model.num_timesteps) - steps0) / max(wall, 1e-9), 1),
        "wall_s_total": round(prev.get("wall_s_total", 0.0) + wall, 2),
        "n_envs": cfg.n_envs,
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    venv.close()
    return run_dir


def _update_config_steps(run_dir: Path, steps: int) -> None:
    path = run_dir / "config.yaml"
    raw = yaml.safe_load(path.read_text())
    raw["train"]["steps"] = steps
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(yaml.safe_dump(raw, sort_keys=False))
    os.replace(tmp, path)


def _save_final(model, run_dir: Path) -> None:
    tmp = run_dir / ".model.zip.tmp.zip"
    model.save(tmp)
    os.replace(tmp, run_dir / "model.zip")
    venv = model.get_vec_normalize_env()
    if venv is not None:
        t2 = run_dir / ".vecnormalize.pkl.tmp"
        venv.save(str(t2))
        os.replace(t2, run_dir / "vecnormalize.pkl")


def write_convergence(run_dir: Path) -> dict:
    from jedp.train.callbacks import read_episodes
    from jedp.train.convergence import detect_convergence

    rows = read_episodes(run_dir / "episodes.csv")
    steps = np.array([r["step"] for r in rows])
    out = {
        "episode_reward": detect_convergence(steps, np.array([r["reward"] for r in rows])).to_dict(),
        "success_rate": detect_convergence(
            steps, np.array([r["success"] for r in rows]), metric="success_rate"
        ).to_dict(),
    }
    (run_dir / "convergence.json").write_text(json.dumps(out, indent=1))
    return out


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, type):
        return f"{obj.__module__}.{obj.__name__}"
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, str):
        return str(obj)
    return obj
