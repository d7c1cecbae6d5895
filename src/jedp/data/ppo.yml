# PPO hyperparameters for PPO-RL and JEDP-RL, in rl-zoo3's format (hyperparams/ppo.yml).
# Both methods use exactly these values; the only difference between them is the observation
# (JEDP-RL wraps the env in jedp.jacobian.JacobianExploration).
# policy_kwargs: the paper's MLP 256-128-64-32 with Tanh, separate policy and value networks.
# target_kl is the initial KL threshold delta_0; AdaptiveKL rescales it from the policy entropy.
JEDP/Stomach-v0:
  n_envs: 2
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 10.0}"
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.03
  policy_kwargs: "dict(net_arch=dict(pi=[256, 128, 64, 32], vf=[256, 128, 64, 32]), activation_fn=nn.Tanh, log_std_init=-0.5)"
  callback:
    - jedp.train.adaptive_kl.AdaptiveKL:
        min_ratio: 0.2
        max_ratio: 1.0

JEDP/Vessel-v0:
  n_envs: 2
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 10.0}"
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.03
  policy_kwargs: "dict(net_arch=dict(pi=[256, 128, 64, 32], vf=[256, 128, 64, 32]), activation_fn=nn.Tanh, log_std_init=-0.5)"
  callback:
    - jedp.train.adaptive_kl.AdaptiveKL:
        min_ratio: 0.2
        max_ratio: 1.0
