"""RL-Zoo's ``--conf-file jam_env.hyperparams.ppo``: the PPO hyperparameters of every registered task."""

from . import zoo_hyperparams

hyperparams = zoo_hyperparams("ppo")
