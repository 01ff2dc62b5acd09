# TD3 hyperparameters (rl-baselines3-zoo layout: keyed by env id;
# native YAML values as in ppo.yml; agents/train_sb3.py validates them).
# CPU budget as in sac.yml: 4 envs, one gradient step per vector step (one update per 4 env steps).
JamDrag-v0: &jamdrag
  n_envs: 4
  n_timesteps: !!float 5e4
  policy: 'MlpPolicy'
  normalize: {norm_obs: true, norm_reward: false}
  learning_rate: !!float 1e-3
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.98
  train_freq: 1
  gradient_steps: 1
  noise_type: 'normal'
  noise_std: 0.1
  policy_kwargs:
    net_arch: [64, 64]
  env_kwargs: {}
JamDragFreeStop-v0: *jamdrag
