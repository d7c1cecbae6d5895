"""The study's grid of stages: train, fine-tune and evaluate, per method x seed x condition, as data."""

from __future__ import annotations

import math

from jedp.controllers import CONTROLLERS
from jedp.methods import get_method
from jedp.runs.config import auto_rollout
from jedp.study.conditions import TABLE1, TABLE2
from jedp.study.config import StudyConfig
from jedp.study.stages import EVALUATE, FINETUNE, TRAIN, Stage

EVAL_TARGETS = "B"
"""Every evaluation uses the unseen targets."""
FINETUNE_TARGETS = "A"
"""Fine-tuning uses the training targets of the transfer anatomy."""
EVAL_SEED_OFFSET = 1000
"""Evaluation seed = training seed + this, so evaluation episodes never replay training resets."""
ZERO_SHOT, FINETUNED = "zero_shot", "finetuned"
"""Conditions of the two transfer-anatomy evaluations (keys of the results' ``vessel`` entries)."""


def steps_trained(env_id: str, steps: int, n_envs: int) -> int:
    """PPO stops after the rollout that reaches ``steps``: the env steps a run of ``steps`` really takes."""
    from jedp.train.hyperparams import load_hyperparams

    rollout = int(load_hyperparams(env_id)["ppo"].get("n_steps", 2048)) * n_envs
    return math.ceil(steps / rollout) * rollout


# Stage keys keep the names of earlier state.json files (anatomy words included), so old folders resume.
def train_key(method: str, seed: int) -> str:
    return f"stomach_{method}_s{seed}"


def finetune_key(method: str, seed: int) -> str:
    return f"vessel_finetune_{method}_s{seed}"


def condition_eval_key(condition: str, method: str, seed: int) -> str:
    """Key of the training-anatomy evaluation under ``condition`` (Table I, or a Table II condition key)."""
    return f"table1_{method}_s{seed}" if condition == TABLE1.key else f"table2_{condition}_{method}_s{seed}"


def evaluation_stage(
    key: str,
    run_key: str,
    env_id: str,
    condition: str,
    method: str,
    seed: int,
    eval_steps: int,
    step_cost: float = 1.0,
    **env_kwargs,
) -> Stage:
    """Evaluate the run of stage ``run_key`` in ``env_id`` (targetlist_B) under ``env_kwargs``; ``step_cost``:
    the run's method's (``Method.step_cost``)."""
    params = {
        "env_id": env_id,
        "target_list": EVAL_TARGETS,
        "total_steps": eval_steps,
        "seed": EVAL_SEED_OFFSET + seed,
        **env_kwargs,
    }
    return Stage(
        EVALUATE,
        key,
        params,
        inputs={"run_dir": run_key},
        steps=eval_steps,
        method=method,
        seed=seed,
        condition=condition,
        step_cost=step_cost,
    )


def controller_evaluation_stage(
    key: str, controller: str, env_id: str, condition: str, seed: int, eval_steps: int, **env_kwargs
) -> Stage:
    """Evaluate the registered ``controller`` in ``env_id`` (targetlist_B) on seed ``seed``'s sequence: no inputs."""
    params = {
        "controller": controller,
        "env_id": env_id,
        "target_list": EVAL_TARGETS,
        "total_steps": eval_steps,
        "seed": EVAL_SEED_OFFSET + seed,
        **env_kwargs,
    }
    cost = CONTROLLERS[controller].step_cost
    return Stage(
        EVALUATE, key, params, steps=eval_steps, method=controller, seed=seed, condition=condition, step_cost=cost
    )


def controller_condition_stages(config: StudyConfig, controller: str, seed: int) -> list[Stage]:
    """The controller's Table I and Table II evaluations in the training anatomy on seed ``seed``'s sequence."""
    return [
        controller_evaluation_stage(
            condition_eval_key(c.key, controller, seed),
            controller,
            config.train_env,
            c.key,
            seed,
            config.steps.eval_steps,
            **c.env_kwargs,
        )
        for c in (TABLE1, *TABLE2)
    ]


def zero_shot_key(name: str, seed: int) -> str:
    return f"vessel_zeroshot_{name}_s{seed}"


def rollout_params(config: StudyConfig, method: str) -> dict[str, str]:
    """How ``method``'s trainings and fine-tunings collect rollouts: always explicit, since ``TrainConfig``'s
    default (``auto``) is not what a lockstep study (every folder from before ``auto``) trained with. Async
    ones run in actor processes: the threaded loops' results bit for bit, without a shared GIL (faster)."""
    rollout = auto_rollout(method, config.n_envs) if config.rollout == "auto" else config.rollout
    return {"rollout": "async", "vec_env": "subproc"} if rollout == "async" else {"rollout": "lockstep"}


def build_grid(config: StudyConfig) -> list[Stage]:
    """Every stage of the study, each after the stages it depends on.

    The order is the order a single process runs them in (and the progress bar counts): per seed, every
    method's training first, then per method Table I, Table II, transfer zero-shot, fine-tune, fine-tuned,
    then per controller Table I, Table II and transfer zero-shot.
    Stage keys are those of earlier ``state.json`` files, so old report folders resume.
    """
    b = config.steps
    trained = steps_trained(config.train_env, b.train_steps, config.n_envs)
    finetuned = steps_trained(config.transfer_env, b.finetune_steps, config.n_envs)
    stages: list[Stage] = []
    for seed in range(config.seeds):
        common = {"n_envs": config.n_envs, "checkpoint_every": b.checkpoint_every, "seed": seed}
        for m in config.methods:
            params = {
                **common,
                **rollout_params(config, m),
                "method": m,
                "env_id": config.train_env,
                "steps": b.train_steps,
            }
            cost = get_method(m).step_cost
            stages.append(Stage(TRAIN, train_key(m, seed), params, steps=trained, method=m, seed=seed, step_cost=cost))
        for m in config.methods:
            run, ft, cost = train_key(m, seed), finetune_key(m, seed), get_method(m).step_cost
            ev = {"method": m, "seed": seed, "eval_steps": b.eval_steps, "step_cost": cost}
            for c in (TABLE1, *TABLE2):
                key = condition_eval_key(c.key, m, seed)
                stages.append(evaluation_stage(key, run, config.train_env, c.key, **ev, **c.env_kwargs))
            stages.append(evaluation_stage(zero_shot_key(m, seed), run, config.transfer_env, ZERO_SHOT, **ev))
            params = {
                **common,
                **rollout_params(config, m),
                "method": m,
                "env_id": config.transfer_env,
                "steps": b.finetune_steps,
                "env_kwargs": {"target_list": FINETUNE_TARGETS},
            }
            stages.append(
                Stage(
                    FINETUNE,
                    ft,
                    params,
                    inputs={"finetune_from": run},
                    steps=finetuned,
                    method=m,
                    seed=seed,
                    step_cost=cost,
                )
            )
            stages.append(evaluation_stage(f"vessel_finetuned_{m}_s{seed}", ft, config.transfer_env, FINETUNED, **ev))
        for c in config.controllers:
            stages += controller_condition_stages(config, c, seed)
            key = zero_shot_key(c, seed)
            stages.append(controller_evaluation_stage(key, c, config.transfer_env, ZERO_SHOT, seed, b.eval_steps))
    return stages
