train:
  method: jedp
  env_id: JEDP/Vessel-v2
  steps: 19456
  seed: 0
  n_envs: 2
  out: /tmp/w/quick/study/runs
  hyperparams: null
  checkpoint_every: 10240
  checkpoint_every_s: 120.0
  env_kwargs:
    target_list: A
  jacobian:
    delta: 0.05
    ridge: 0.01
    mode: physical
  finetune_from: /tmp/w/quick/study/runs/JEDP-Stomach-v2__jedp__0__1798214035
  vec_env: subproc
  rollout: async
hyperparams:
  ppo:
    n_steps: 512
    batch_size: 256
    n_epochs: 10
    gamma: 0.99
    gae_lambda: 0.95
    learning_rate: 0.0003
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    target_kl: 0.03
    policy_kwargs:
      net_arch:
        pi:
        - 256
        - 128
        - 64
        - 32
        vf:
        - 256
        - 128
        - 64
        - 32
      activation_fn: torch.nn.modules.activation.Tanh
      log_std_init: -0.5
  policy: MlpPolicy
  normalize:
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
  callbacks:
  - - jedp.train.adaptive_kl.AdaptiveKL
    - min_ratio: 0.2
      max_ratio: 1.0
  n_envs: 2
  n_timesteps: 300000
  source: /work/main/src/jedp/data/ppo.yml
versions:
  jedp: 0.1.0
  mujoco: 4.2.0
  stable_baselines3: 2.9.2
  sb3_contrib: 2.9.0
  torch: 2.13.0+cpu
  numpy: 2.4.6
  gymnasium: 1.4.0
  python: 3.11.7
  machine: Linux-7.3.0-fc-v793-x86_64-with-glibc2.36 (2 CPUs)
  cpu: AMD EPYC
  cpu_features: AVX AVX2 BMI BMI2 CX16 F16C FMA3 LAHF LZCNT MMX MOVBE POPCNT SSE SSE2
    SSE3 SSE41 SSE42 SSSE3 VAES VPCLMULQDQ X86_V2 X86_V3
  cores: 2
