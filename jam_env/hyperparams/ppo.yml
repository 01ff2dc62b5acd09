# PPO hyperparameters (rl-baselines3-zoo layout: keyed by env id; a task without a block uses JamDrag-v0's).
# `env_kwargs` are passed to the env; command-line overrides win.  Values are native YAML
# (rl-baselines3-zoo evaluates strings such as "dict(...)" but takes mappings as they are).
#
# JamDrag-v0 (hidden medium): longer rollouts than the fixed scene's and gamma 0.99, so that a
# probe's cost and the committed K's gain over the following decisions are in one return; 1M steps
# (docs/agents.md, "Training budget").
JamDrag-v0:
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: true  # norm_obs and norm_reward
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      vf: [64, 64]
    log_std_init: -0.5
  env_kwargs: {}

# The fixed scene (the second release's default task, and the first release's), as tuned then.
JamDragStroke-v0: &fixed_scene
  n_envs: 16
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  normalize: true
  n_steps: 128
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      vf: [64, 64]
    log_std_init: -0.5
  env_kwargs: {}

JamDragFreeStop-v0: *fixed_scene
