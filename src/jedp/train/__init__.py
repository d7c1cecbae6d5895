"""Phase 2 of JEDP-RL: PPO training (SB3) with an adaptive KL constraint and resumable run folders."""

from jedp.train.runner import TrainConfig, load_run_config, make_env, make_vec_env, train

__all__ = ["TrainConfig", "load_run_config", "make_env", "make_vec_env", "train"]
