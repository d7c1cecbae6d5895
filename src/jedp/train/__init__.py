"""Phase 2 of JEDP-RL: training (SB3) with an adaptive KL constraint into resumable run folders."""

from jedp.runs import TrainConfig, load_run_config
from jedp.train.runner import TrainingInterrupted, make_env, make_vec_env, train

__all__ = ["TrainConfig", "TrainingInterrupted", "load_run_config", "make_env", "make_vec_env", "train"]
