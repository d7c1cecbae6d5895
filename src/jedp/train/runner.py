"""Phase 2 of JEDP-RL: training a registered method (PPO-RL, JEDP-RL, ...) into a resumable run folder.

``train`` starts a new run, fine-tunes a finished one (``finetune_from``) or resumes an interrupted one;
each mode is one small function. The run folder's layout is in ``jedp.runs.folder``.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym

from jedp.methods import get_method
from jedp.runs import folder
from jedp.runs.config import TrainConfig, check_steps, lockstep_vec_env, resolve_rollout
from jedp.runs.lock import FolderLock

__all__ = [
    "TrainConfig",
    "TrainingInterrupted",
    "make_env",
    "make_vec_env",
    "method_hyperparams",
    "train",
    "validate_new_run",
]


def make_env(env_id: str, method: str, env_kwargs: dict[str, Any], jacobian: dict[str, Any]) -> gym.Env:
    """One training env: gym.make, the method's wrapper (e.g. JacobianExploration), SB3's Monitor, and the
    outer wrapper whose state a checkpoint can take (exact resume)."""
    from stable_baselines3.common.monitor import Monitor

    import jedp  # noqa: F401  (registers the ids in subprocesses)
    from jedp.train.resume_state import SnapshotEnv

    env = get_method(method).make_env(env_id, env_kwargs, jacobian)
    env = Monitor(env, info_keywords=("is_success", "path_length_mm", "probe_path_mm", "distance_mm"))
    return SnapshotEnv(env)


def make_worker_env(env_id: str, method: str, env_kwargs: dict[str, Any], jacobian: dict[str, Any]) -> gym.Env:
    """``make_env`` in a ``SubprocVecEnv`` worker, which then ignores SIGINT and SIGTERM: the training process
    turns them into a checkpoint, which needs its workers alive to hand over their envs' states, and a
    terminal's Ctrl-C (or ``kill`` of the process group) reaches every process. The workers still end with the
    training: SB3 closes them, and a worker whose training died reads EOF on its pipe and exits."""
    import signal

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    return make_env(env_id, method, env_kwargs, jacobian)


def make_vec_env(cfg: TrainConfig, n_envs: int | None = None, seed: int | None = None):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from jedp.train.thread_vec_env import SubprocVecEnv32, ThreadVecEnv

    n = n_envs or cfg.n_envs
    kind = cfg.vec_env if cfg.vec_env != "auto" else lockstep_vec_env(n)
    factory = make_worker_env if kind == "subproc" else make_env
    fns = [partial(factory, cfg.env_id, cfg.method, cfg.env_kwargs, cfg.jacobian) for _ in range(n)]
    venv = {"thread": ThreadVecEnv, "subproc": SubprocVecEnv32, "dummy": DummyVecEnv}[kind](fns)
    venv.seed(cfg.seed if seed is None else seed)
    return venv


def _make_callbacks(hp: dict[str, Any]):
    out = []
    for name, kwargs in hp["callbacks"]:
        module, cls = name.rsplit(".", 1)
        out.append(getattr(importlib.import_module(module), cls)(**kwargs))
    return out


def method_hyperparams(cfg: TrainConfig) -> dict[str, Any]:
    """The run's hyperparameters (``cfg.hyperparams`` or ppo.yml) as its method trains with them (e.g.
    Recurrent-PPO's LSTM policy); ``config.yaml`` records these."""
    from jedp.train.hyperparams import load_hyperparams

    return get_method(cfg.method).resolve_hyperparams(load_hyperparams(cfg.env_id, cfg.hyperparams))


def validate_new_run(cfg: TrainConfig) -> None:
    """Every check a new run can fail, done before its folder exists (so a refused run leaves nothing)."""
    import jedp  # noqa: F401  (registers the ids)
    from jedp.envs.registration import check_env_id

    check_env_id(cfg.env_id)
    method_hyperparams(cfg)
    get_method(cfg.method).check_env_kwargs(cfg.env_kwargs)
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {cfg.out} is a file, not a folder")
    if cfg.finetune_from:
        src = folder.check_trained_run(cfg.finetune_from)
        folder.check_finetune_compatible(src, folder.load_run_config(src), cfg)
        folder.load_model_data(src / "model.zip")  # a corrupt source is refused before the new folder exists


def fit_to_rollout(cfg: TrainConfig, hp: dict) -> TrainConfig:
    """PPO always collects whole rollouts of n_envs x n_steps, so a total below one rollout trains one rollout
    (the first ``--n-envs 0 --steps 16`` ran 1,024 steps while its bar read "1,024/16"): say so, and record
    the steps that will run."""
    rollout = cfg.n_envs * int(hp["ppo"].get("n_steps", 2048))
    if cfg.steps >= rollout:
        return cfg
    print(
        f"--steps {cfg.steps} is less than one rollout ({cfg.n_envs} envs x {rollout // cfg.n_envs} steps): "
        f"training runs {rollout:,} steps"
    )
    return dataclasses.replace(cfg, steps=rollout)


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


@dataclass
class _Start:
    """Where a session starts: the model, and the bookkeeping carried over from earlier sessions."""

    model: Any
    episodes: int = 0
    wall_s: float = 0.0


def _new_model(cfg: TrainConfig, hp: dict, venv, run_dir: Path) -> _Start:
    from stable_baselines3.common.vec_env import VecNormalize

    if hp["normalize"]:
        venv = VecNormalize(venv, gamma=hp["ppo"].get("gamma", 0.99), **hp["normalize"])
    model = get_method(cfg.method).algorithm_class()(
        hp["policy"], venv, seed=cfg.seed, device="cpu", tensorboard_log=str(run_dir / "tb"), verbose=0, **hp["ppo"]
    )
    return _Start(_with_rollout(model, cfg))


def _with_rollout(model, cfg: TrainConfig):
    """The model with the rollout collection ``cfg.rollout`` asks for (SB3's lockstep one is the default)."""
    if cfg.rollout == "async":
        from jedp.train.async_rollouts import use_async_rollouts

        return use_async_rollouts(model)
    return model


def _finetune_model(cfg: TrainConfig, hp: dict, venv, run_dir: Path) -> _Start:
    """The source run's final model and normalization, with a fresh step count and KL reference."""
    from jedp.train.adaptive_kl import AdaptiveKL

    src = Path(cfg.finetune_from)
    src_cfg = folder.load_run_config(src)
    data = folder.load_model_data(src / "model.zip")
    folder.check_observation_compatible(data["observation_space"].shape, venv.observation_space.shape, str(src))
    if (src / "vecnormalize.pkl").exists():
        venv = folder.load_vecnormalize(src / "vecnormalize.pkl", venv)
        venv.training = True
    model = _with_rollout(folder.load_model(src, src_cfg.method, env=venv, tensorboard_log=str(run_dir / "tb")), cfg)
    model.num_timesteps = 0
    AdaptiveKL.forget_reference(model)
    if "target_kl" in hp["ppo"]:
        model.target_kl = hp["ppo"]["target_kl"]
    model.set_random_seed(cfg.seed)
    return _Start(model)


def _resume_model(run_dir: Path, cfg: TrainConfig, venv, ckpt: tuple[Path, dict]) -> _Start:
    """The checkpoint's model and normalization, and (when it holds them) the envs and RNGs exactly."""
    from jedp.train import resume_state

    path, meta = ckpt
    if (path / "vecnormalize.pkl").exists():
        venv = folder.load_vecnormalize(path / "vecnormalize.pkl", venv)
    model = folder.load_model(run_dir, cfg.method, path / "model.zip", env=venv, tensorboard_log=str(run_dir / "tb"))
    model = _with_rollout(model, cfg)
    exact = resume_state.restore(model, path / resume_state.RESUME_FILE)
    step = int(model.num_timesteps)
    kept = folder.truncate_episodes(run_dir / "episodes.csv", step)
    purged = folder.purge_tensorboard(run_dir / "tb", step)
    lstm = " and LSTM states" if getattr(model, "_last_lstm_states", None) is not None else ""
    how = f"exact: envs, RNGs and PPO's last observation{lstm} restored" if exact else "envs reset: no resume state"
    print(
        f"resuming {run_dir} from step {step} ({how}); kept {kept} episodes and {meta.get('wall_s', 0.0):.0f} s "
        f"of training, dropped {purged} TensorBoard records logged after the checkpoint",
        flush=True,  # a worker killed soon after (Ray, a preempted job) must not take the line with it
    )
    return _Start(model, episodes=kept, wall_s=float(meta.get("wall_s", 0.0)))


def _restart_in_place(run_dir: Path) -> None:
    """A run killed before its first checkpoint starts again in its folder: drop what it had logged."""
    import shutil

    (run_dir / "episodes.csv").unlink(missing_ok=True)
    shutil.rmtree(run_dir / "tb", ignore_errors=True)
    print(f"{run_dir} has no checkpoint yet: starting it again from step 0", flush=True)


def _open_resume(resume: str | Path, total_steps: int | None) -> tuple[Path, TrainConfig, bool]:
    """The run folder, its config (with a new total if given), and whether it is already complete."""
    run_dir = Path(resume)
    cfg = folder.load_run_config(run_dir)
    if total_steps is not None and total_steps != cfg.steps:
        check_steps(total_steps)
        cfg = dataclasses.replace(cfg, steps=int(total_steps))
        folder.update_config_steps(run_dir, cfg.steps)
    done = folder.read_summary(run_dir).get("num_timesteps")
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
    _configure_torch()
    if resume is not None:
        run_dir, cfg, complete = _open_resume(resume, total_steps)
        cfg = resolve_rollout(cfg)  # a recorded rollout stays; only an 'auto' (none is written) would change
        if complete:
            print(f"run {run_dir} is already complete ({cfg.steps} steps)")
            return run_dir
        ckpt = folder.latest_checkpoint(run_dir)
    else:
        validate_new_run(cfg)
        hp = method_hyperparams(cfg)
        cfg = resolve_rollout(fit_to_rollout(cfg, hp))
        # The run config records the settings the method really uses (jedp-oracle's mode is its own).
        cfg = dataclasses.replace(cfg, jacobian=get_method(cfg.method).resolve_settings(cfg.jacobian))
        run_dir = folder.create_run_dir(cfg, hp, argv)
        ckpt = None
    with FolderLock(run_dir):  # one writer per run folder: a second --resume of it is refused
        return _train_in(run_dir, cfg, ckpt, resume, progress_bar, on_start, on_step)


def _train_in(run_dir: Path, cfg: TrainConfig, ckpt, resume, progress_bar: bool, on_start, on_step) -> Path:
    """``train``'s session in its (locked) run folder."""
    from stable_baselines3.common.callbacks import CallbackList

    from jedp.train.callbacks import Checkpoint, EpisodeLog, StepHook, StopRequest

    hp = method_hyperparams(cfg)
    if on_start is not None:
        on_start(run_dir)

    venv = make_vec_env(cfg)
    if ckpt is not None:
        start = _resume_model(run_dir, cfg, venv, ckpt)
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
            raise TrainingInterrupted(run_dir, checkpoint.last_step, stop.signum)
    wall = time.time() - t0
    _finish(model, run_dir, cfg, ep_log, wall, steps0)
    venv.close()
    return run_dir


def _finish(model, run_dir: Path, cfg: TrainConfig, ep_log, wall: float, steps0: int) -> None:
    """Final checkpoint, model, convergence and summary of a completed session."""
    from jedp.train.callbacks import save_checkpoint

    save_checkpoint(model, run_dir, episodes=ep_log.episode, wall_s=ep_log.wall_s())
    _save_final(model, run_dir)
    folder.write_convergence(run_dir)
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
        "rollout": cfg.rollout,
    }
    folder.write_atomic(run_dir / "summary.json", json.dumps(summary, indent=1))


def _save_final(model, run_dir: Path) -> None:
    tmp = run_dir / ".model.zip.tmp.zip"
    model.save(tmp)
    os.replace(tmp, run_dir / "model.zip")
    venv = model.get_vec_normalize_env()
    if venv is not None:
        t2 = run_dir / ".vecnormalize.pkl.tmp"
        venv.save(str(t2))
        os.replace(t2, run_dir / "vecnormalize.pkl")
