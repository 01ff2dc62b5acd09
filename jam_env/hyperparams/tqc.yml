# TQC (sb3-contrib) hyperparameters (rl-baselines3-zoo layout: keyed by env id;
# native YAML values as in ppo.yml; agents/train_sb3.py validates them).
# Same CPU budget as sac.yml: 4 envs and one gradient step per vector step, i.e. one update per 4 env steps
# (SB3's default is one per env step, about 4x slower per step on CPU).
JamDrag-v0: &jamdrag
  n_envs: 4
  n_timesteps: !!float 5e4
  policy: 'MlpPolicy'
  normalize: {norm_obs: true, norm_reward: false}
  learning_rate: !!float 3e-4
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.98
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  top_quantiles_to_drop_per_net: 2
  policy_kwargs:
    net_arch: [64, 64]
  env_kwargs: {}
JamDragFreeStop-v0: *jamdrag
