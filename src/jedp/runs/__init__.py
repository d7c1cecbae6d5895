"""Run folders and their config: the one place train, evaluate and study read and write runs through."""

from jedp.runs.config import VEC_ENVS, TrainConfig
from jedp.runs.folder import (
    EPISODE_FIELDS,
    check_finetune_compatible,
    check_observation_compatible,
    latest_checkpoint,
    load_model,
    load_run_config,
    read_episodes,
)

__all__ = [
    "EPISODE_FIELDS",
    "VEC_ENVS",
    "TrainConfig",
    "check_finetune_compatible",
    "check_observation_compatible",
    "latest_checkpoint",
    "load_model",
    "load_run_config",
    "read_episodes",
]
