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
    """Parallel environments (see ``vec_env``)."""
    out: str = "runs"
    """Parent folder of the run folder."""
    hyperparams: str | None = None
    """rl-zoo3-style YAML of PPO hyperparameters (default: jedp/data/ppo.yml)."""
    checkpoint_every: int = 20_000
    """Environment steps between atomic checkpoints (taken between rollouts, after PPO's update)."""
    checkpoint_every_s: float = 120.0
    """Wall-clock seconds between checkpoints, whichever of the two comes first."""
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
        if not self.checkpoint_every_s > 0:
            raise ValueError(f"checkpoint_every_s must be > 0, got {self.checkpoint_every_s}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")


def make_env(env_id: str, method: str, env_kwargs: dict[str, Any], jacobian: dict[str, Any]) -> gym.Env:
    """One training env: gym.make, the Jacobian wrapper for JEDP-RL, then SB3's Monitor."""
    from stable_baselines3.common.monitor import Monitor

    import jedp  # noqa: F401  (registers the ids in subprocesses)
    from jedp.jacobian import JacobianExploration
    from jedp.train.resume_state import SnapshotEnv

    env = gym.make(env_id, **env_kwargs)
    if method == "jedp":
        env = JacobianExploration(env, **jacobian)
    env = Monitor(env, info_keywords=("is_success", "path_length_mm", "probe_path_mm", "distance_mm"))
    return SnapshotEnv(env)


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


def _observation_setting(cfg: TrainConfig) -> str:
    """The CLI flags that decide a run's observation, e.g. ``--method jedp --features all``."""
    if cfg.method == "jedp":
        return f"--method jedp --features {cfg.jacobian.get('features', 'all')}"
    return f"--method {cfg.method}"


def _observation_size(cfg: TrainConfig) -> int:
    from jedp.envs.endoscope_env import OBS_DIM
    from jedp.jacobian.wrapper import augmented_dim

    return augmented_dim(cfg.jacobian.get("features", "all")) if cfg.method == "jedp" else OBS_DIM


def check_finetune_compatible(src: Path, src_cfg: TrainConfig, cfg: TrainConfig) -> None:
    """Refuse to fine-tune a model whose observation differs from the new run's, naming settings and sizes."""
    a, b = _observation_setting(src_cfg), _observation_setting(cfg)
    if a != b:
        raise ValueError(
            f"{src} was trained with {a} ({_observation_size(src_cfg)}-D observations) but this run uses {b} "
            f"({_observation_size(cfg)}-D): fine-tune with the same settings as the model was trained with"
        )


def check_observation_compatible(model_shape: tuple[int, ...], env_shape: tuple[int, ...], source: str) -> None:
    """Raise a clear error when a saved policy and an env disagree on the observation size."""
    if tuple(model_shape) != tuple(env_shape):

        def kind(n: int) -> str:
            return "PPO-RL, no Jacobian" if n == 15 else "JEDP-RL, with vec(J)"

        raise ValueError(
            f"the model in {source} expects {model_shape[0]}-D observations ({kind(model_shape[0])}) but this "
            f"environment gives {env_shape[0]}-D ({kind(env_shape[0])}): train/fine-tune/evaluate with the same "
            f"--method and --features as the model was trained with"
        )


def load_run_config(run_dir: str | Path) -> TrainConfig:
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a run folder (no config.yaml)")
    raw = yaml.safe_load(path.read_text())
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    return TrainConfig(**{k: v for k, v in raw["train"].items() if k in names})


def load_vecnormalize(path: Path, venv):
    """``VecNormalize.load`` with a one-line error for a truncated or corrupt file."""
    import pickle

    from stable_baselines3.common.vec_env import VecNormalize

    try:
        return VecNormalize.load(str(path), venv)
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError, TypeError) as exc:
        raise ValueError(f"{path} is truncated or corrupt ({type(exc).__name__}: {exc})") from None


def load_ppo(path: Path, **kwargs):
    """``PPO.load`` with a one-line error for a truncated or corrupt model file."""
    import zipfile

    from stable_baselines3 import PPO

    try:
        return PPO.load(path, device="cpu", **kwargs)
    except (zipfile.BadZipFile, EOFError, KeyError, RuntimeError) as exc:
        raise ValueError(f"{path} is truncated or corrupt ({type(exc).__name__}: {exc})") from None


def validate_new_run(cfg: TrainConfig) -> None:
    """Every check a new run can fail, done before its folder exists (so a refused run leaves nothing)."""
    import jedp  # noqa: F401  (registers the ids)
    from jedp.envs.registration import check_env_id
    from jedp.train.hyperparams import load_hyperparams

    check_env_id(cfg.env_id)
    load_hyperparams(cfg.env_id, cfg.hyperparams)
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {cfg.out} is a file, not a folder")
    if cfg.finetune_from:
        src = Path(cfg.finetune_from)
        check_finetune_compatible(src, load_run_config(src), cfg)
        if not (src / "model.zip").is_file():
            raise FileNotFoundError(f"{src} has no model.zip (not a finished training run)")


class TrainingInterrupted(KeyboardInterrupt):
    """Training stopped on SIGINT/SIGTERM after saving a checkpoint; ``--resume`` continues it exactly."""

    def __init__(self, run_dir: Path, step: int, signum: int) -> None:
        import signal

        self.run_dir, self.step, self.signum = run_dir, step, signum
        super().__init__(
            f"{signal.Signals(signum).name}: checkpoint saved at step {step} in {run_dir}; "
            f"continue with: jedp train --resume {run_dir}"
        )


def _configure_torch() -> None:
    import torch

    # One intra-op thread: the policy is small, and idle OpenMP threads spin on the cores the env workers need
    # (2 threads made rollouts ~25 % slower on 2 cores).
    torch.set_num_threads(1)
    # The policy's Normal distribution re-validates its (always finite) arguments on every forward pass
    # otherwise: ~10 % of the per-step policy cost, on the critical path between env steps.
    torch.distributions.Distribution.set_default_validate_args(False)


def _create_run_dir(cfg: TrainConfig, hp: dict, argv: list[str] | None) -> Path:
    run_dir = Path(cfg.out) / _run_name(cfg)
    while run_dir.exists():  # two runs started within the same second
        time.sleep(1.0)
        run_dir = Path(cfg.out) / _run_name(cfg)
    run_dir.mkdir(parents=True)
    resolved = {"train": _jsonable(dataclasses.asdict(cfg)), "hyperparams": _jsonable(hp), "versions": _versions()}
    _write_atomic(run_dir / "command.txt", shlex.join(argv or sys.argv) + "\n")
    # config.yaml last: its presence is what marks a folder as a run (and a study as having started it).
    _write_atomic(run_dir / "config.yaml", yaml.safe_dump(resolved, sort_keys=False))
    return run_dir


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


@dataclass
class _Start:
    """Where a session starts: the model, and the bookkeeping carried over from earlier sessions."""

    model: Any
    episodes: int = 0
    wall_s: float = 0.0


def _new_model(cfg: TrainConfig, hp: dict, venv, run_dir: Path) -> _Start:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    if hp["normalize"]:
        venv = VecNormalize(venv, gamma=hp["ppo"].get("gamma", 0.99), **hp["normalize"])
    model = PPO(
        hp["policy"], venv, seed=cfg.seed, device="cpu", tensorboard_log=str(run_dir / "tb"), verbose=0, **hp["ppo"]
    )
    return _Start(model)


def _finetune_model(cfg: TrainConfig, hp: dict, venv, run_dir: Path) -> _Start:
    """The source run's final model and normalization, with a fresh step count and KL reference."""
    from stable_baselines3.common.save_util import load_from_zip_file

    from jedp.train.adaptive_kl import AdaptiveKL

    src = Path(cfg.finetune_from)
    data, _, _ = load_from_zip_file(src / "model.zip", device="cpu")
    check_observation_compatible(data["observation_space"].shape, venv.observation_space.shape, str(src))
    if (src / "vecnormalize.pkl").exists():
        venv = load_vecnormalize(src / "vecnormalize.pkl", venv)
        venv.training = True
    model = load_ppo(src / "model.zip", env=venv, tensorboard_log=str(run_dir / "tb"))
    model.num_timesteps = 0
    AdaptiveKL.forget_reference(model)
    if "target_kl" in hp["ppo"]:
        model.target_kl = hp["ppo"]["target_kl"]
    model.set_random_seed(cfg.seed)
    return _Start(model)


def _resume_model(run_dir: Path, venv, ckpt: tuple[Path, dict]) -> _Start:
    """The checkpoint's model and normalization, and (when it holds them) the envs and RNGs exactly."""
    from jedp.train import resume_state
    from jedp.train.callbacks import purge_tensorboard, truncate_episodes

    path, meta = ckpt
    if (path / "vecnormalize.pkl").exists():
        venv = load_vecnormalize(path / "vecnormalize.pkl", venv)
    model = load_ppo(path / "model.zip", env=venv, tensorboard_log=str(run_dir / "tb"))
    exact = resume_state.restore(model, path / resume_state.RESUME_FILE)
    step = int(model.num_timesteps)
    kept = truncate_episodes(run_dir / "episodes.csv", step)
    purged = purge_tensorboard(run_dir / "tb", step)
    how = "exact: envs, RNGs and PPO's last observation restored" if exact else "envs reset: no resume state"
    print(
        f"resuming {run_dir} from step {step} ({how}); kept {kept} episodes and {meta.get('wall_s', 0.0):.0f} s "
        f"of training, dropped {purged} TensorBoard records logged after the checkpoint"
    )
    return _Start(model, episodes=kept, wall_s=float(meta.get("wall_s", 0.0)))


def _restart_in_place(run_dir: Path) -> None:
    """A run killed before its first checkpoint starts again in its folder: drop what it had logged."""
    import shutil

    (run_dir / "episodes.csv").unlink(missing_ok=True)
    shutil.rmtree(run_dir / "tb", ignore_errors=True)
    print(f"{run_dir} has no checkpoint yet: starting it again from step 0")


def _open_resume(resume: str | Path, total_steps: int | None) -> tuple[Path, TrainConfig, bool]:
    """The run folder, its config (with a new total if given), and whether it is already complete."""
    run_dir = Path(resume)
    cfg = load_run_config(run_dir)
    if total_steps is not None and total_steps != cfg.steps:
        if total_steps <= 0:
            raise ValueError(f"--steps must be > 0, got {total_steps}")
        cfg = dataclasses.replace(cfg, steps=int(total_steps))
        _update_config_steps(run_dir, cfg.steps)
    summary = run_dir / "summary.json"
    done = json.loads(summary.read_text())["num_timesteps"] if summary.exists() else None
    return run_dir, cfg, done is not None and done >= cfg.steps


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

    Returns the run folder. On SIGINT/SIGTERM it checkpoints after the current rollout's update and
    raises :class:`TrainingInterrupted`.
    """
    from stable_baselines3.common.callbacks import CallbackList

    from jedp.train.callbacks import Checkpoint, EpisodeLog, StepHook, StopRequest, latest_checkpoint
    from jedp.train.hyperparams import load_hyperparams

    _configure_torch()
    if resume is not None:
        run_dir, cfg, complete = _open_resume(resume, total_steps)
        if complete:
            print(f"run {run_dir} is already complete ({cfg.steps} steps)")
            return run_dir
        ckpt = latest_checkpoint(run_dir)
    else:
        validate_new_run(cfg)
        run_dir = _create_run_dir(cfg, load_hyperparams(cfg.env_id, cfg.hyperparams), argv)
        ckpt = None
    hp = load_hyperparams(cfg.env_id, cfg.hyperparams)
    if on_start is not None:
        on_start(run_dir)

    venv = make_vec_env(cfg)
    if ckpt is not None:
        start = _resume_model(run_dir, venv, ckpt)
    else:
        if resume is not None:
            _restart_in_place(run_dir)
        start = (_finetune_model if cfg.finetune_from else _new_model)(cfg, hp, venv, run_dir)
    model = start.model
    if on_step is not None and model.num_timesteps:
        on_step(int(model.num_timesteps))
    ep_log = EpisodeLog(run_dir / "episodes.csv", start_episode=start.episodes, wall_offset_s=start.wall_s)
    with StopRequest() as stop:
        checkpoint = Checkpoint(run_dir, cfg.checkpoint_every, cfg.checkpoint_every_s, ep_log, stop)
        extra = [StepHook(on_step)] if on_step is not None else []
        callbacks = CallbackList([*_make_callbacks(hp), ep_log, checkpoint, *extra])
        t0 = time.time()
        steps0 = int(model.num_timesteps)
        remaining = cfg.steps - steps0
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=callbacks,
                reset_num_timesteps=False,
                tb_log_name="ppo",
                progress_bar=progress_bar,
            )
        if checkpoint.stopped:
            venv.close()
            raise TrainingInterrupted(run_dir, int(checkpoint.num_timesteps), stop.signum)
    wall = time.time() - t0
    _finish(model, run_dir, cfg, ep_log, wall, steps0)
    venv.close()
    return run_dir


def _finish(model, run_dir: Path, cfg: TrainConfig, ep_log, wall: float, steps0: int) -> None:
    """Final checkpoint, model, convergence and summary of a completed session."""
    from jedp.train.callbacks import save_checkpoint

    save_checkpoint(model, run_dir, episodes=ep_log.episode, wall_s=ep_log.wall_s())
    _save_final(model, run_dir)
    write_convergence(run_dir)
    summary = {
        "env_id": cfg.env_id,
        "method": cfg.method,
        "seed": cfg.seed,
        "num_timesteps": int(model.num_timesteps),
        "wall_s_this_session": round(wall, 2),
        "steps_per_s_this_session": round((int(model.num_timesteps) - steps0) / max(wall, 1e-9), 1),
        # The training time of every session, up to each one's last checkpoint (work a kill lost is redone).
        "wall_s_total": round(ep_log.wall_s(), 2),
        "n_envs": cfg.n_envs,
    }
    _write_atomic(run_dir / "summary.json", json.dumps(summary, indent=1))


def _update_config_steps(run_dir: Path, steps: int) -> None:
    path = run_dir / "config.yaml"
    raw = yaml.safe_load(path.read_text())
    raw["train"]["steps"] = steps
    _write_atomic(path, yaml.safe_dump(raw, sort_keys=False))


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
