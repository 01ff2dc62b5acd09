# A2C hyperparameters (rl-baselines3-zoo layout: keyed by env id;
# native YAML values as in ppo.yml; agents/train_sb3.py validates them).
# `env_kwargs` are passed to the env on top of the task's own keyword arguments.
JamDrag-v0: &jamdrag
  n_envs: 16
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  normalize: true  # norm_obs and norm_reward
  n_steps: 8
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 7e-4
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: {pi: [64, 64], vf: [64, 64]}
    log_std_init: -0.5
  env_kwargs: {}
JamDragFreeStop-v0: *jamdrag
